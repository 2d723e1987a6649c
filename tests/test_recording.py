"""The Rerun recording: Rerun's own reader accepts it, with the expected entities and one row per step."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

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
    assert any("with 100 rows" in ln for ln in lines), lines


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
