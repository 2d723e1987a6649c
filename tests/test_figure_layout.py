"""Figures with nothing cut at the edges and no two labels on top of each other (issue 38), checked on the
drawn figure's own extents (matplotlib's tight bounding boxes and each text's window extent) for every
figure of every shipped scenario."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D

from conftest import ROOT
from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.analysis.rundir import load_run
from hmas_mj.loading import load_scenario
from hmas_mj.outputs import write_outputs
from hmas_mj.sim.runner import Simulation
from hmas_mj.viz import figures

# long enough for each scenario's encounters (the goldens' durations), short enough for the slow tier
RUNS = {
    "paper_formation.toml": 30.0, "privacy_agent4.toml": 30.0, "obstacle_low_speed_crossing.toml": 60.0,
    "obstacle_medium_speed_cutin.toml": 60.0, "obstacle_high_speed_headon.toml": 60.0,
    "encounter_campaign.toml": 70.0, "heterogeneous_team.toml": 50.0, "heterogeneous_formation.toml": 20.0,
    "swarm_16.toml": 30.0, "swarm_64.toml": 10.0, "swarm_256.toml": 2.0,
}  # fmt: skip


def _drawn_ticklabels(axis) -> list:  # noqa: ANN001 - a matplotlib Axis
    """The tick labels matplotlib draws: those of ticks within the view interval."""
    lo, hi = sorted(axis.get_view_interval())
    pad = 1e-9 * max(1.0, hi - lo)
    return [lab for tick in axis.get_major_ticks() if lo - pad <= tick.get_loc() <= hi + pad
            for lab in (tick.label1, tick.label2) if lab.get_visible() and lab.get_text()]  # fmt: skip


def layout_problems(fig: Figure) -> list[str]:
    """What is cut at the figure's edges (its drawn artists' tight box beyond the figure) and which texts
    overlap (titles, axis and tick labels, annotations, legend entries), as the figure is drawn."""
    FigureCanvasAgg(fig)
    out = []
    with figures._style():
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        tight, (w, h) = fig.get_tightbbox(r), fig.get_size_inches()
        tol = 1.0 / fig.dpi
        if tight.x0 < -tol or tight.y0 < -tol or tight.x1 > w + tol or tight.y1 > h + tol:
            out.append(f"drawn beyond the figure: {np.round(tight.bounds, 2)} in a {w:.2f} x {h:.2f} in figure")
        texts = []
        for ax in fig.axes:
            cands = [*ax.texts, ax.title, ax._left_title, ax._right_title]
            if not isinstance(ax, Axes3D):
                cands += [ax.xaxis.label, ax.yaxis.label, *_drawn_ticklabels(ax.xaxis), *_drawn_ticklabels(ax.yaxis)]
            texts += [t for t in cands if t.get_visible() and t.get_text().strip()]
        for leg in [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]:
            texts += list(leg.get_texts())
        boxes = [(t.get_text(), t.get_window_extent(r)) for t in texts]
        for (a, ba), (b, bb) in itertools.combinations(boxes, 2):
            if ba.width > 0 and bb.width > 0 and ba.overlaps(bb):
                out.append(f"{a!r} overlaps {b!r}")
    return out


def test_the_check_finds_a_cut_legend_and_overlapping_labels() -> None:
    fig = Figure(figsize=(3.0, 2.0))
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], label="a line with a long name")
    ax.text(0.5, 0.5, "one label")
    ax.text(0.5, 0.5, "another label")
    fig.legend(loc="center left", bbox_to_anchor=(0.9, 0.5))  # half off the right edge
    found = layout_problems(fig)
    assert any("drawn beyond the figure" in p for p in found), found
    assert any("'one label' overlaps 'another label'" in p for p in found), found


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(RUNS))
def test_no_figure_of_a_shipped_scenario_cuts_or_overlaps(name: str, tmp_path: Path) -> None:
    duration = RUNS[name]
    over = [f"run.duration={duration}", f"run.eval_window=[{duration / 4},{duration}]", "output.rrd=false",
            "output.figures=false"]  # fmt: skip
    result = Simulation(load_scenario(ROOT / "scenarios" / name, over)).run()
    write_outputs(tmp_path / "run", result, compute_metrics(result))
    run = load_run(tmp_path / "run")  # as `hmas-mj figures DIR` reads it
    arrays, metrics = run.arrays, run.metrics
    problems = []
    drawn = 0
    for fig_name, build in figures.FIGURES.items():
        fig = build(arrays, metrics)
        if fig is not None:
            drawn += 1
            problems += [f"{fig_name}: {p}" for p in layout_problems(fig)]
    assert drawn >= 4 and not problems, problems
