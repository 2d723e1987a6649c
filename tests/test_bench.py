"""`hmas-mj bench`: the phase split adds up to the loop's time, and the bare loop does the stated work."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import PAPER
from hmas_mj.bench import bench, peak_rss_mib, report
from hmas_mj.cli import main

SHORT = ["run.duration=0.5", "run.eval_window=[0.0,0.5]", "output.rrd=false"]


def test_phases_account_for_the_step_loop() -> None:
    r = bench(PAPER, SHORT, recording=True)
    assert r.steps == 50 and r.agents == 6 and r.extra["completed"]
    total = sum(r.phases_us.values())
    # The phases are timed inside the loop; what is left is the loop's own bookkeeping.
    assert 0.8 * r.step_us <= total <= r.step_us
    c = r.controller_us
    assert c["barrier_assembly"] > 0 and c["qp"] > 0 and c["rest"] > 0
    assert sum(c.values()) == pytest.approx(r.phases_us["control"])
    assert r.bare_parts_us["physics"] > 0 and r.bare_parts_us["qp"] > 0 and r.ratio > 0
    assert r.recording_us > 0
    text = report(r)
    assert "full / bare" in text and "barrier_assembly" in text
    assert peak_rss_mib() > 10


def test_bench_command_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    sets = [a for s in SHORT for a in ("--set", s)]
    assert main(["bench", str(PAPER), *sets, "--no-recording", "--json", str(out)]) == 0
    data = json.loads(out.read_text())["bench"]
    assert data["steps"] == 50 and data["recording_us"] == 0 and data["full_over_bare"] > 0
    assert "real time" in capsys.readouterr().out
    assert main(["bench", str(PAPER), "--set", "run.bogus=1"]) == 2
