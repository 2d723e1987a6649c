"""The publication figures: which are written for which run, that the files are sound, and the numbers
drawn agree with ``metrics.json``."""

from __future__ import annotations

import json
import re
import zlib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from conftest import ROOT
from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.analysis.rundir import load_run as _load_run
from hmas_mj.loading import load_scenario
from hmas_mj.outputs import write_outputs
from hmas_mj.sim.runner import Simulation
from hmas_mj.viz import figures
from hmas_mj.viz.figures import (
    DPI,
    FIGSIZE,
    closest_approaches,
    plot_errors,
    plot_inputs,
    plot_masks,
    plot_privacy,
    save_figure,
    write_figures,
)

ALWAYS = {"fig3_errors", "fig4_trajectories_3d", "fig5_inputs", "distances"}
OBSTACLE = {"fig6_obstacles_3d", "fig6_obstacles_top"}


def _load(run_dir: Path) -> tuple[dict, dict | None]:
    run = _load_run(run_dir)
    return run.arrays, run.metrics


def _run(out: Path, scenario: str, duration: float, *extra: str) -> Path:
    sc = load_scenario(
        ROOT / "scenarios" / f"{scenario}.toml",
        [f"run.duration={duration}", f"run.eval_window=[1.0,{duration}]", "output.rrd=false", *extra],
    )
    res = Simulation(sc).run()
    write_outputs(out, res, compute_metrics(res), figures=False)  # each test draws what it checks
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, list[Path]]]:
    """Three short real runs, each with its figures written once: (run folder, written paths)."""
    base = tmp_path_factory.mktemp("figures")
    out = {}
    for key, scenario, duration, extra in (
        ("privacy", "privacy_agent4", 3.0, ()),
        ("obstacle", "obstacle_high_speed_headon", 3.0, ("observer.kind=true_leader",)),  # the ablation
        ("paper", "paper_formation", 1.5, ()),
    ):
        run_dir = _run(base / key, scenario, duration, *extra)
        out[key] = (run_dir, write_figures(run_dir))
    return out


def _names(paths: list[Path]) -> set[str]:
    return {p.stem for p in paths}


def _pdf_streams(data: bytes) -> list[bytes]:
    out = []
    for raw in re.findall(rb"stream\r?\n(.*?)endstream", data, flags=re.S):
        try:
            out.append(zlib.decompress(raw))
        except zlib.error:
            out.append(raw)
    return out


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        ("privacy", ALWAYS | {"masks", "privacy"}),
        ("obstacle", ALWAYS | OBSTACLE),  # the true leader stands in for the observer: no masks, no tap
        ("paper", ALWAYS | {"masks"}),  # no eavesdropper, no obstacle
    ],
)
@pytest.mark.slow
def test_each_run_gets_the_figures_its_data_supports(runs, key, expected):
    run_dir, paths = runs[key]
    assert _names(paths) == expected
    assert sorted(paths) == sorted((run_dir / "figures").iterdir())  # no temporary files left
    assert {p.suffix for p in paths} == {".png", ".pdf"}
    assert all(p.parent == run_dir / "figures" and p.stat().st_size > 0 for p in paths)
    # Written in FIGURES order, each name's formats together.
    order = [n for n in figures.FIGURES if n in expected]
    assert [p.stem for p in paths[::2]] == order


def test_pngs_decode_at_the_stated_size_and_are_not_blank(runs):
    for _, paths in runs.values():
        for path in (p for p in paths if p.suffix == ".png"):
            img = imread(path)
            assert img.shape[:2] == (round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI)), path.name
            rgb = img[..., :3]
            assert rgb.std() > 0.01, path.name
            assert (rgb.min(axis=2) < 0.5).mean() > 0.005, f"{path.name}: almost nothing drawn"


def test_pdfs_are_vector_with_embedded_truetype_fonts(runs):
    for _, paths in runs.values():
        for path in (p for p in paths if p.suffix == ".pdf"):
            data = path.read_bytes()
            assert data.startswith(b"%PDF"), path.name
            assert b"/Subtype /Image" not in data, f"{path.name} embeds a raster image"
            assert b"/FontFile2" in data and b"/Type3" not in data, path.name
            content = b"\n".join(_pdf_streams(data))
            assert re.search(rb"\d m\n", content) and re.search(rb"\d l\n", content), path.name
            assert len(data) < 400_000, path.name


def test_rewriting_overwrites_cleanly_and_removes_a_stale_figure(runs):
    run_dir, first = runs["paper"]
    before = {p: p.read_bytes() for p in first}
    stale = run_dir / "figures" / "privacy.png"  # as left by an earlier run with an eavesdropper
    stale.write_bytes(b"old")
    again = write_figures(run_dir)
    assert again == first
    assert not stale.exists()
    assert sorted((run_dir / "figures").iterdir()) == sorted(first)
    assert all(p.read_bytes() == before[p] for p in again), "the same run must give the same bytes"


def test_formats_are_chosen_and_checked(runs, tmp_path):
    run_dir, _ = runs["paper"]
    arrays, _ = _load(run_dir)
    fig = plot_masks(arrays)
    assert fig is not None
    svg = save_figure(fig, tmp_path / "masks.svg")
    assert svg.read_text().lstrip().startswith("<?xml")
    with pytest.raises(ValueError, match=r"unknown figure format.*'eps'.*png, pdf, svg"):
        write_figures(run_dir, formats=("png", "eps"))
    with pytest.raises(ValueError, match="unknown format 'jpg'"):
        save_figure(fig, tmp_path / "masks.jpg")


def test_a_failed_save_leaves_the_old_file_and_no_temporary(runs, tmp_path, monkeypatch):
    arrays, _ = _load(runs["paper"][0])
    fig = plot_masks(arrays)
    target = tmp_path / "masks.png"
    target.write_bytes(b"previous")

    def broken(*args, **kwargs):
        Path(args[0]).write_bytes(b"half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        save_figure(fig, target)
    assert target.read_bytes() == b"previous"
    assert sorted(tmp_path.iterdir()) == [target]


def test_a_missing_trajectory_names_the_path(tmp_path):
    (tmp_path / "metrics.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / "trajectory.npz"))):
        write_figures(tmp_path)
    assert not (tmp_path / "figures").exists()
    (tmp_path / "trajectory.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable trajectory"):
        write_figures(tmp_path)


def test_privacy_figure_matches_table_one_metrics(runs):
    run_dir, _ = runs["privacy"]
    arrays, metrics = _load(run_dir)
    window = tuple(metrics["eval_window"])
    fig = plot_privacy(arrays, window, metrics["privacy"]["tapped_agent"])
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    ours = [float(re.search(r"RMSE ([0-9.]+) m", s).group(1)) for s in labels[:2]]
    theirs = metrics["privacy"]["against_private"]
    assert ours == pytest.approx([theirs["attacker_rmse"], theirs["neighbour_rmse"]], abs=1e-3)
    assert "evaluation window" in labels
    assert "ugv4" in ax.get_ylabel()
    # NaN rows (steps without a message) are left out; with no eavesdropper at all, no figure.
    tapped = dict(arrays)
    tapped["eavesdrop_message"] = arrays["eavesdrop_message"].copy()
    tapped["eavesdrop_message"][:10] = np.nan
    assert len(plot_privacy(tapped).axes[0].get_lines()[0].get_xdata()) == len(arrays["time"]) - 10
    tapped["eavesdrop_message"][:] = np.nan
    assert plot_privacy(tapped) is None


def test_masks_skipped_when_all_zero(runs):
    arrays, _ = _load(runs["privacy"][0])
    zero = dict(arrays, mask_norms=np.zeros_like(arrays["mask_norms"]))
    assert plot_masks(zero) is None
    lines = plot_masks(arrays).axes[0].get_lines()
    assert [ln.get_label() for ln in lines] == ["leader", *[str(n) for n in arrays["agent_names"]]]


def test_closest_approaches_agree_with_metrics(runs):
    run_dir, _ = runs["obstacle"]
    arrays, metrics = _load(run_dir)
    approaches = closest_approaches(arrays)
    assert [a["agent"] for a in approaches] == [str(n) for n in arrays["agent_names"]]  # layer "both"
    assert min(a["distance"] for a in approaches) == pytest.approx(metrics["min_distance_obstacle"])
    a = approaches[0]
    gap = arrays["positions"][a["step"], 0, :2] - arrays["obstacle_positions"][a["step"], 0, :2]
    assert np.linalg.norm(gap) == pytest.approx(a["distance"])
    assert closest_approaches(_load(runs["paper"][0])[0]) == []


def test_agent_colours_and_limits_are_consistent(runs):
    arrays, _ = _load(runs["privacy"][0])
    names = [str(n) for n in arrays["agent_names"]]
    colour = {ln.get_label(): ln.get_color() for ln in plot_errors(arrays).axes[1].get_lines()}
    assert list(colour) == names
    fig5 = plot_inputs(arrays)
    for ax in fig5.axes:
        for ln in ax.get_lines():
            if ln.get_label() in colour:
                assert ln.get_color() == colour[ln.get_label()]
    # Fig. 5's dashed lines are the bounds actually applied, one panel per kind.
    limits = {
        float(np.atleast_1d(ln.get_ydata())[0])
        for ax in fig5.axes
        for ln in ax.get_lines()
        if ln.get_linestyle() == "--"
    }
    assert sorted(limits) == pytest.approx(np.unique(arrays["effective_input_limits"]))
    assert [ax.get_title(loc="left").split()[0] for ax in fig5.axes] == ["UAV", "UGV"]  # one panel per kind


def test_a_run_without_observer_says_so(runs):
    arrays, _ = _load(runs["obstacle"][0])
    texts = [t.get_text() for t in plot_errors(arrays).axes[0].texts]
    assert any("true leader" in t for t in texts)


def test_metrics_json_is_optional(runs, tmp_path):
    run_dir, _ = runs["privacy"]
    (tmp_path / "trajectory.npz").write_bytes((run_dir / "trajectory.npz").read_bytes())
    paths = write_figures(tmp_path, formats=("png",))
    assert "privacy" in _names(paths)  # drawn without the window shading
    assert json.loads((run_dir / "metrics.json").read_text())["eval_window"] == [1.0, 3.0]


def test_a_run_with_no_steps_gets_no_figures(runs):
    arrays, metrics = _load(runs["privacy"][0])
    empty = dict(arrays, time=arrays["time"][:0])
    assert all(build(empty, metrics) is None for build in figures.FIGURES.values())


def test_fig5_shows_what_the_controller_asked_not_the_clipped_input(runs):
    """A controller output over its platform's bound must show above the dashed line (the applied input,
    clipped, never could)."""
    arrays, _ = _load(runs["privacy"][0])
    arrays = dict(arrays)
    limit = float(arrays["effective_input_limits"][0])
    u_qp = arrays["u_qp"].copy()
    u_qp[5, 0, 0] = 2.0 * limit
    arrays["u_qp"] = u_qp
    name = str(arrays["agent_names"][0])
    line = next(ln for ax in plot_inputs(arrays).axes for ln in ax.get_lines() if ln.get_label() == name)
    assert np.max(line.get_ydata()) == pytest.approx(2.0 * limit)
    assert np.abs(arrays["inputs"][:, 0]).max() <= limit * (1 + 1e-9)


def test_fig5_panels_scale_to_their_curves_not_to_a_far_bound(runs):
    """The UAV panel of the paper run: torque commands far under the UAVs' 15 fill the panel."""
    arrays, _ = _load(runs["privacy"][0])
    fig5 = plot_inputs(arrays)
    uav = fig5.axes[0]
    is_uav = np.array([str(k) == "uav" for k in arrays["agent_kinds"]])
    names = {str(n) for n in arrays["agent_names"][is_uav]}
    peak = max(float(np.max(ln.get_ydata())) for ln in uav.get_lines() if ln.get_label() in names)
    limit = float(arrays["effective_input_limits"][is_uav][0])
    assert limit > 2 * peak  # the run's fact this test is about: 15 against commands of a few units
    assert uav.get_ylim()[1] == pytest.approx(1.15 * peak)
    assert any("above the axis" in t.get_text() for t in uav.texts)


def test_distance_margins_agree_with_the_metrics_safety_check(runs):
    """Oracle: metrics.json's worst margins, computed by the metrics' own code from the same arrays."""
    from hmas_mj.viz.figures import distance_margins, plot_distances

    arrays, metrics = _load(runs["obstacle"][0])
    agents, obstacles = distance_margins(arrays)
    assert np.nanmin(obstacles) == pytest.approx(metrics["worst_obstacle_margin"], abs=1e-9)
    worst = min(np.nanmin(agents), np.nanmin(obstacles))
    assert worst == pytest.approx(metrics["worst_safety_margin"], abs=1e-9)
    fig = plot_distances(arrays)
    assert len(fig.axes) == 2 and all(ax.get_lines() for ax in fig.axes)


def test_fig6_top_labels_each_closest_approach_with_its_time(runs):
    from hmas_mj.viz.figures import closest_approaches, plot_obstacles_top

    arrays, metrics = _load(runs["obstacle"][0])
    approaches = closest_approaches(arrays)
    texts = {t.get_text() for t in plot_obstacles_top(arrays).axes[0].texts}
    assert approaches and all(f"{a['time']:.1f} s" in texts for a in approaches)
    # the closest of them is the run's closest approach to an obstacle (metrics.json, its own code)
    assert min(a["distance"] for a in approaches) == pytest.approx(metrics["min_distance_obstacle"], abs=1e-9)


def _colour_pixels(fig, colour: str) -> int:
    """Pixels of a rendered figure within a few levels of ``colour`` (anti-aliased edges left out)."""
    import matplotlib.colors
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgb = np.asarray(canvas.buffer_rgba())[..., :3].astype(int)
    want = np.round(255 * np.array(matplotlib.colors.to_rgb(colour))).astype(int)
    return int((np.abs(rgb - want).max(axis=2) <= 12).sum())


@pytest.mark.parametrize("plot", ["trajectories_3d", "obstacles_top"])
def test_agents_on_one_path_all_stay_visible(plot: str) -> None:
    """Two UAVs and two UGVs follow one circle a quarter turn apart, a UAV above each UGV (as the paper
    team's agents do): in the top view all four paths coincide. Oracle: each agent drawn alone. With
    the team drawn, each agent's colour must keep over 12 % of the pixels it has alone (the worst
    measured: 16 %); with one line style the last drawn hid the others (uav3: 0.4 %)."""
    t = np.linspace(0.0, 40.0, 801)
    phase = np.array([0.0, 0.0, 0.5 * np.pi, 0.5 * np.pi])
    angle = 0.3 * t[:, None] + phase[None]
    z = np.array([20.0, 0.0, 20.0, 0.0])
    positions = np.stack([8 * np.cos(angle), 8 * np.sin(angle), np.broadcast_to(z, angle.shape)], axis=2)
    names, kinds = np.array(["uav1", "ugv2", "uav3", "ugv4"]), np.array(["uav", "ugv", "uav", "ugv"])
    obstacle = np.stack([np.stack([-20 + t, np.zeros_like(t), np.full_like(t, 10.0)], 1)], 1)

    def arrays(keep: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "time": t, "positions": positions * keep[None, :, None], "agent_names": names,
            "agent_kinds": kinds, "references": positions[:, :, :2] * keep[None, :, None],
            "obstacle_positions": obstacle, "obstacle_radii": np.array([1.0]),
            "obstacle_names": np.array(["o"]), "obstacle_layers": np.array(["both"]),
            "obstacle_safe_distances": np.full((4, 1), 2.0),
        }  # fmt: skip

    plot_fn = getattr(figures, f"plot_{plot}")
    colours = figures.agent_colours(4)
    team = plot_fn(arrays(np.ones(4)))
    for i in range(4):
        # the others collapsed onto the centre (same figure, box and legend), agent i drawn alone
        alone = plot_fn(arrays(np.eye(4)[i] + 1e-9))
        share = _colour_pixels(team, colours[i]) / _colour_pixels(alone, colours[i])
        assert share > 0.12, (names[i], share)  # one style for all: 0.004 for uav3 in the top view
