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

    from hmas_mj.config.scenario import load_scenario
    from hmas_mj.sim.scene import build_scene

    model = build_scene(load_scenario(out / "config.toml")).model
    with np.load(out / "trajectory.npz") as tr:
        assert tr["obstacle_half_heights"][0] == model.geom_size[model.geom("intruder_shape").id, 1]
        assert model.geom_type[model.geom("intruder_shape").id] == mujoco.mjtGeom.mjGEOM_CYLINDER
    assert any("Cylinders3D:lengths" in ln for ln in lines), lines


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
    from hmas_mj.viz.recording import views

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
        names, kinds = [str(n) for n in tr["agent_names"]], [str(k) for k in tr["agent_kinds"]]
    for _, name, _, contents in views(names, kinds, privacy=True):
        for rule in contents:
            prefix = rule.removeprefix("+ ").removesuffix("/**")
            assert any(e == prefix or e.startswith(prefix + "/") for e in entities), (name, rule)
    assert "TimePanelBlueprint:timeline" in subprocess.run(
        [_rerun(), "rrd", "print", "-v", str(tmp_path / "run0" / "run.rrd")], capture_output=True, text=True,
        timeout=120,
    ).stdout  # the viewer opens on a chosen timeline (sim_time, set in blueprint())
