"""The Rerun recording: Rerun's own reader accepts it, with the expected entities and one row per step."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from hmas_mj.cli.main import main


def _rerun() -> str:
    exe = Path(sys.executable).with_name("rerun")
    found = str(exe) if exe.exists() else shutil.which("rerun")
    if found is None:
        pytest.fail("the rerun CLI (shipped with rerun-sdk) is not installed")
    return found


@pytest.mark.slow
def test_run_writes_a_recording_rerun_verifies(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = [
        "run",
        str(ROOT / "scenarios" / "privacy_agent4.toml"),
        "--out",
        str(out),
        "--quiet",
        "--set",
        "run.duration=3",
        "--set",
        "run.eval_window=[0.0,3.0]",
    ]
    assert main(args) == 0
    rrd = out / "run.rrd"
    assert rrd.stat().st_size > 10_000
    verify = subprocess.run(
        [_rerun(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
    )
    assert verify.returncode == 0, verify.stderr
    listing = subprocess.run(
        [_rerun(), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=120
    )
    text = listing.stdout + listing.stderr
    for entity in (
        "/world/agents/uav1",
        "/world/leader",
        "/metrics/formation_error/ugv4",
        "/inputs/ugv2/limit",
        "/privacy/attacker_error",
        "/world/safety/uav3",
        "/qp/status/ugv2",
        "/comms/mask/leader",
        "/comms/mask/uav5",
    ):
        lines = [ln for ln in text.splitlines() if ln.rstrip().endswith(entity) or f" - {entity} -" in ln]
        assert lines, f"{entity} missing"
        assert any("with 300 rows" in ln for ln in lines), lines  # one row per control step
    for static in ("/graph", "/world/arena"):  # logged once
        assert any(f" - {static} -" in ln and "with 1 rows" in ln for ln in text.splitlines()), static
    assert "GraphEdges:edges" in text and "Ellipsoids3D:half_sizes" in text
    assert not list(out.glob(".*.tmp"))


def test_obstacles_are_recorded_with_one_row_per_step(tmp_path: Path) -> None:
    out = tmp_path / "run"
    crossing = ROOT / "scenarios" / "obstacle_low_speed_crossing.toml"
    short = ["--set", "run.duration=1", "--set", "run.eval_window=[0.0,1.0]", "--set", "output.figures=false"]
    assert main(["run", str(crossing), "--out", str(out), "--quiet", *short]) == 0
    listing = subprocess.run(
        [_rerun(), "rrd", "print", str(out / "run.rrd")], capture_output=True, text=True, timeout=120
    )
    lines = [ln for ln in (listing.stdout + listing.stderr).splitlines() if "/world/obstacles/intruder" in ln]
    assert any("with 100 rows" in ln and "Cylinders3D:centers" in ln for ln in lines), lines
    # drawn as MuJoCo draws it: the cylinder's height is the compiled model's (oracle: the geom itself)
    import mujoco

    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.scene import build_scene

    model = build_scene(load_scenario(out / "config.toml")).model
    with np.load(out / "trajectory.npz") as tr:
        assert tr["obstacle_half_heights"][0] == model.geom_size[model.geom("intruder_shape").id, 1]
        assert model.geom_type[model.geom("intruder_shape").id] == mujoco.mjtGeom.mjGEOM_CYLINDER
    assert any("Cylinders3D:lengths" in ln for ln in lines), lines


def _mat(wxyz: np.ndarray) -> np.ndarray:
    import mujoco

    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(wxyz, float))
    return m.reshape(3, 3)


def test_bodies_are_drawn_where_mujoco_puts_their_geoms(tmp_path: Path) -> None:
    """Oracle: MuJoCo's own geom frames from the recorded qpos (mj_kinematics). The recorded pose of each
    agent's pose body composed with each geom's offset must land every visible geom where MuJoCo puts it,
    for a UAV, a diff-drive and a holonomic UGV; a pose one physics step late, a wrong quaternion order
    or a wrong offset fails. The recording carries the same poses (read back from run.rrd)."""
    import mujoco
    import rerun.chunk

    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.scene import build_scene

    out = tmp_path / "run"
    crossing = ROOT / "scenarios" / "obstacle_low_speed_crossing.toml"
    args = ["run", str(crossing), "--out", str(out), "--quiet", "--set", "run.duration=3",
            "--set", "run.eval_window=[0.0,3.0]", "--set", "output.figures=false",
            "--set", "agents.3.drive=holonomic"]  # fmt: skip
    assert main(args) == 0
    scene = build_scene(load_scenario(out / "config.toml"))
    model, data = scene.model, mujoco.MjData(scene.model)
    with np.load(out / "trajectory.npz") as tr:
        arrays = dict(tr)
    names = [str(n) for n in arrays["agent_names"]]
    assert {a.drive for a in scene.scenario.agents if a.kind == "ugv"} == {"diff", "holonomic"}
    for k in (0, 150, len(arrays["time"]) - 1):
        data.qpos[:] = arrays["qpos"][k]
        mujoco.mj_kinematics(model, data)
        for i, n in enumerate(names):
            root = model.body(f"{n}/").id
            mine = [b for b in range(model.nbody) if model.body_rootid[b] == root]
            pose_body = min(b for b in mine if model.body_jntnum[b])  # the first of its bodies that moves
            visible = [g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == root
                       and model.geom_group[g] < 3 and model.geom_rgba[g, 3] > 0]  # fmt: skip
            sel = arrays["agent_geom_agent"] == i
            assert len(visible) == sel.sum() > 0, n
            R, p = _mat(arrays["body_quaternions"][k, i]), arrays["body_positions"][k, i]
            world = p + arrays["agent_geom_pos"][sel] @ R.T
            np.testing.assert_allclose(world, data.geom_xpos[visible], atol=1e-4, err_msg=n)
            for g, q in zip(visible, arrays["agent_geom_quat"][sel], strict=True):
                drawn, true = R @ _mat(q), data.geom_xmat[g].reshape(3, 3)
                # a wheel turns about its axle, its cylinder's own z axis: the drawing is the same
                np.testing.assert_allclose(drawn[:, 2], true[:, 2], atol=1e-4, err_msg=n)
                if model.geom_bodyid[g] == pose_body or not model.body_jntnum[model.geom_bodyid[g]]:
                    np.testing.assert_allclose(drawn, true, atol=1e-4, err_msg=n)  # rigidly attached
    moved = np.linalg.norm(arrays["body_positions"][-1] - arrays["body_positions"][0], axis=1)
    assert (moved > 0.1).all(), moved  # the poses are per step, not the initial pose repeated
    got = {}
    for chunk in rerun.chunk.RrdReader(out / "run.rrd").stream():
        if chunk.entity_path.startswith("/world/bodies/") and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = next(c for c in batch.schema.names if c.endswith("quaternion"))
            got[chunk.entity_path] = np.array(batch.column(col).to_pylist(), float).reshape(-1, 4)
    for i, n in enumerate(names):  # Rerun's (x, y, z, w) from MuJoCo's (w, x, y, z)
        xyzw = arrays["body_quaternions"][:, i][:, [1, 2, 3, 0]]
        np.testing.assert_array_equal(got[f"/world/bodies/{n}"], xyzw)


@pytest.mark.slow
def test_recording_can_be_switched_off(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert (
        main(
            [
                "run",
                str(ROOT / "scenarios" / "paper_formation.toml"),
                "--out",
                str(out),
                "--quiet",
                "--set",
                "run.duration=1",
                "--set",
                "run.eval_window=[0.0,1.0]",
                "--set",
                "output.rrd=false",
            ]
        )
        == 0
    )
    assert not (out / "run.rrd").exists() and (out / "metrics.json").exists()


def _entities(listing: str) -> set[str]:
    """The entity paths `rerun rrd print` lists (``... rows (...) - /path - data columns: ...``)."""
    return {m.group(1) for m in re.finditer(r" - (/[^ ]*) - data columns", listing)}


def _store_ids(listing: str) -> set[str]:
    return set(re.findall(r'StoreId\(\s*Recording,\s*"hmas-mj",\s*"([^"]+)"', listing))


def test_two_runs_of_one_scenario_are_two_recordings_and_every_view_has_its_entities(tmp_path: Path) -> None:
    """Rerun merges recordings that share an id (the scenario name was the id: two runs opened together
    averaged their plots). Each run now has its own id, recorded in metrics.json, and the blueprint's
    views select entities the recording holds."""
    from hmas_mj.viz.recording import input_scales, views

    ids, listings = [], []
    for k in range(2):
        out = tmp_path / f"run{k}"
        args = ["run", str(ROOT / "scenarios" / "privacy_agent4.toml"), "--out", str(out), "--quiet",
                "--set", "run.duration=1", "--set", "run.eval_window=[0.0,1.0]",
                "--set", "output.figures=false"]  # fmt: skip
        assert main(args) == 0
        text = subprocess.run([_rerun(), "rrd", "print", str(out / "run.rrd")], capture_output=True,
                              text=True, timeout=120).stdout  # fmt: skip
        listings.append(text)
        (rid,) = _store_ids(text)
        assert json.loads((out / "metrics.json").read_text())["recording_id"] == rid
        ids.append(rid)
    assert ids[0] != ids[1]
    entities = _entities(listings[0])
    with np.load(tmp_path / "run0" / "trajectory.npz") as tr:
        arrays = dict(tr)
    names, kinds = [str(n) for n in arrays["agent_names"]], [str(k) for k in arrays["agent_kinds"]]
    for view in views(names, kinds, privacy=True, scales=input_scales(arrays)):
        for rule in view.contents:  # inclusions and exclusions alike name what the recording holds
            prefix = rule[2:].removesuffix("/**")
            assert any(e == prefix or e.startswith(prefix + "/") for e in entities), (view.name, rule)
    for n in names:  # a body, its path and its marker per agent
        assert {f"/world/bodies/{n}", f"/world/trails/{n}", f"/world/agents/{n}"} <= set(entities), n
    assert (
        "TimePanelBlueprint:timeline"
        in subprocess.run(
            [_rerun(), "rrd", "print", "-v", str(tmp_path / "run0" / "run.rrd")],
            capture_output=True,
            text=True,
            timeout=120,
        ).stdout
    )  # the viewer opens on a chosen timeline (sim_time, set in blueprint())
    full = subprocess.run([_rerun(), "rrd", "print", "-vvv", str(tmp_path / "run0" / "run.rrd")],
                          capture_output=True, text=True, timeout=120).stdout  # fmt: skip
    assert "[privacy_agent4, seed 0, qp, distributed, ipp, set run.duration=1 run.eval_window" in full


def test_the_3d_eye_frames_the_team_not_the_arena() -> None:
    """The 3-D view's eye looks at where the team goes: every agent position (a drifting team of two
    layers) lies within 27 deg of its view axis, inside the viewer's default 55-60 deg field of view,
    although the arena is 160 m across."""
    from hmas_mj.viz.recording import team_eye

    t = np.linspace(0.0, 100.0, 1001)
    offsets = np.array([[3.0, 0.0, 20.0], [-3.0, 0.0, 20.0], [0.0, 4.0, 0.0], [0.0, -4.0, 0.0]])
    centre = np.stack([40.0 + 0.3 * t, -20.0 + 10 * np.sin(0.05 * t), np.zeros_like(t)], axis=1)
    positions = centre[:, None, :] + offsets[None]
    eye = team_eye(positions)
    axis = np.subtract(eye.target, eye.position)
    rays = positions.reshape(-1, 3) - np.array(eye.position)
    angle = np.degrees(np.arccos(rays @ axis / np.linalg.norm(rays, axis=1) / np.linalg.norm(axis)))
    assert angle.max() < 27.0, angle.max()
    assert eye.position[2] > positions[..., 2].max()  # from above: the UAV layer does not hide the UGVs
    assert np.linalg.norm(axis) < 120.0  # not the whole arena


def test_safety_discs_take_the_colour_of_the_agents_smaller_margin() -> None:
    """Oracle: the margins themselves. A disc is its agent's colour while both margins are NEAR or more,
    amber below NEAR, red below zero; the smaller of the pair and obstacle margins decides, and a missing
    margin (no neighbour, NaN) does not."""
    from hmas_mj.viz.recording import _AMBER, _CLEAR, _RED, NEAR, disc_colours

    pair = np.array([[2.0], [0.3], [-0.2], [np.nan], [1.0], [NEAR]])
    obstacle = np.array([[3.0], [5.0], [4.0], [0.1], [-0.05], [NEAR]])
    colours = disc_colours((10, 20, 30), {"agent": pair, "obstacle": obstacle}, 0, 6)
    expected = [(10, 20, 30, _CLEAR), _AMBER, _RED, _AMBER, _RED, (10, 20, 30, _CLEAR)]
    assert [tuple(c) for c in colours] == [tuple(e) for e in expected]
    alone = disc_colours((10, 20, 30), {"agent": None, "obstacle": None}, 0, 3)
    assert (alone == (10, 20, 30, _CLEAR)).all()


def test_the_formation_ring_passes_through_the_references_at_the_scenarios_radius(tmp_path: Path) -> None:
    """Oracle: the scenario's own formation radius (3.5 m) and the leader's position: every point of each
    layer's ring lies that far from the leader, at the layer's altitude, and the recording holds the rings."""
    from hmas_mj.viz.recording import formation_rings

    out = tmp_path / "run"
    paper = str(ROOT / "scenarios" / "paper_formation.toml")
    args = ["run", paper, "--out", str(out), "--quiet", "--set", "run.duration=1", "--set",
            "run.eval_window=[0.0,1.0]", "--set", "output.figures=false"]  # fmt: skip
    assert main(args) == 0
    with np.load(out / "trajectory.npz") as tr:
        arrays = dict(tr)
    at = np.arange(0, len(arrays["time"]), 10)
    rings = formation_rings(arrays, at)
    assert set(rings) == {"uav", "ugv"}
    for kind, ring in rings.items():
        r = np.linalg.norm(ring[..., :2] - arrays["leader"][at, None, :2], axis=2)
        np.testing.assert_allclose(r, 3.5, atol=1e-4)  # formation.radius of paper_formation.toml
        sel = np.array([str(k) for k in arrays["agent_kinds"]]) == kind
        height = np.median(arrays["positions"][at][:, sel, 2], axis=1)
        np.testing.assert_allclose(ring[..., 2], np.broadcast_to(height[:, None], ring.shape[:2]))
    listing = subprocess.run([_rerun(), "rrd", "print", str(out / "run.rrd")], capture_output=True, text=True,
                             timeout=120).stdout  # fmt: skip
    assert {"/world/formation/uav", "/world/formation/ugv"} <= _entities(listing)


def test_the_distance_plot_shows_zero_and_the_worst_margin_and_the_viewer_opens_on_the_encounter() -> None:
    """The distance plot's range holds the zero line and the worst margin, and is not stretched to far
    agents; the first encounter is the first closest approach within 2 NEAR m, 5 s either side."""
    from hmas_mj.viz.recording import NEAR, distance_range, first_encounter

    t = np.arange(0.0, 60.0, 0.1)
    gap = np.abs(t - 40.0) - 0.3  # agent 0's distance to the obstacle less the required 1 m [m]
    zero = np.zeros_like(t)
    arrays = {
        "positions": np.stack(
            [np.stack([1.0 + gap, zero, zero], 1), np.stack([zero + 200.0, zero, zero], 1)], 1
        ),
        "safe_distances": np.full((2, 2), np.nan),
        "obstacle_positions": np.zeros((t.size, 1, 3)),
        "obstacle_safe_distances": np.array([[1.0], [1.0]]),
    }
    lo, hi = distance_range(arrays)
    assert lo < -0.3 and lo <= -0.25 and 1.0 <= hi <= 6.0
    window = first_encounter(arrays, t)
    assert window is not None
    np.testing.assert_allclose(window, (35.0, 45.0), atol=0.11)
    assert gap.min() < 2 * NEAR
    far = {**arrays, "obstacle_positions": np.full((t.size, 1, 3), 500.0)}
    assert first_encounter(far, t) is None


def test_the_web_viewer_reads_the_recording_as_a_file_and_nothing_else(tmp_path: Path) -> None:
    """``view --web`` serves the recording over HTTP (the viewer then reports when it has loaded it, and
    shows no latency badge): the file with the header that lets the viewer's page read it, and a 404 for
    anything else in or above the folder."""
    import urllib.error
    import urllib.request

    from hmas_mj.cli.view import RecordingServer, web_viewer_url

    (tmp_path / "run.rrd").write_bytes(b"RRF2 not really")
    (tmp_path / "metrics.json").write_text("{}")
    with RecordingServer(tmp_path / "run.rrd") as url:
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.read() == b"RRF2 not really"
            assert r.headers["Access-Control-Allow-Origin"] == "*"
        base = url.rsplit("/", 1)[0]
        for other in ("metrics.json", "", "../run.rrd.x", "%2e%2e/etc/passwd"):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(f"{base}/{other}", timeout=10)
            assert e.value.code == 404, other
    from urllib.parse import parse_qs, urlparse

    page = urlparse(web_viewer_url(9090, url))
    assert (page.netloc, parse_qs(page.query)["url"]) == ("127.0.0.1:9090", [url])  # the file's URL, intact


@pytest.mark.slow
def test_the_screenshot_example_waits_for_the_whole_recording_and_refuses_a_part(tmp_path: Path) -> None:
    """``examples/viewer_screenshot.py`` in headless Chromium (where Playwright and a Chromium are
    installed): it saves the picture only once the viewer reports the recording loaded and its time cursor
    where asked, and with too little time to load it exits 1 and saves nothing (it used to report success
    on a picture of 2 of 6 agents at the wrong time)."""
    pytest.importorskip("playwright")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no Chromium on PATH")
    out = tmp_path / "run"
    crossing = str(ROOT / "scenarios" / "obstacle_low_speed_crossing.toml")
    assert main(["run", crossing, "--out", str(out), "--quiet", "--set", "output.figures=false"]) == 0
    script = [sys.executable, str(ROOT / "examples" / "viewer_screenshot.py"), str(out)]
    partial = subprocess.run([*script, "--out", str(tmp_path / "early.png"), "--load", "1"],
                             capture_output=True, text=True, timeout=300)  # fmt: skip
    assert partial.returncode == 1, partial.stderr
    assert "had not loaded" in partial.stderr and not (tmp_path / "early.png").exists()
    done = subprocess.run([*script, "--out", str(tmp_path / "at51.png"), "--time", "51"], capture_output=True,
                          text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["time"] == pytest.approx(51.0)
    from PIL import Image

    with Image.open(tmp_path / "at51.png") as im:
        assert im.size == (1600, 900)
