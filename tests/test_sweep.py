"""Sweeps: every grid point is the same run as by hand; nothing is lost to kills, failures or Ctrl-C."""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from conftest import ROOT, child_env, default_sigint
from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.errors import ScenarioError
from hmas_mj.experiments import sweep
from hmas_mj.experiments.sweep import plot as sweep_plot
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

SCEN = ROOT / "scenarios" / "privacy_agent4.toml"
SHORT = ("run.duration=1.0", "run.eval_window=[0.0,1.0]")
GRID = ("comms.loss_follower=0,0.1", "observer.gain=1.5,3.0")
SEEDS = (0, 1)
# Metrics that depend on the machine's speed, not on the simulation: left out of every comparison.
MACHINE_DEPENDENT = {
    "wall_time",
    "real_time_factor",
    "first_step_wall_time",
    "real_time_factor_after_first_step",
    "qp.solve_time_us_median",
    "qp.solve_time_us_p99",
    "qp.controller_time_us_median",
    "qp.controller_time_us_p99",
    "qp.proxsuite_share",
}


def _strip(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in sweep.flatten(metrics).items() if k not in MACHINE_DEPENDENT}


def _cli(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    sweep.add_parser(sub)
    return sweep.command(p.parse_args(["sweep", *argv]))


def _short_args(out: Path, *extra: str) -> list[str]:
    base = [f"--set={s}" for s in SHORT]
    return [str(SCEN), *base, "--out", str(out), *extra]


def _mtimes(out: Path) -> dict[str, int]:
    return {p.parent.name: p.stat().st_mtime_ns for p in sorted((out / "runs").glob("*/metrics.json"))}


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, sweep.SweepResult]:
    out = tmp_path_factory.mktemp("sweep") / "grid"
    points = sweep.grid_points(sweep.parse_grid(GRID))
    return out, sweep.run_sweep(SCEN, points, SEEDS, out, base=SHORT, workers=2)


# ---- the grid -----------------------------------------------------------------------------------


def test_parse_grid_splits_on_top_level_commas_and_links_keys() -> None:
    grid = sweep.parse_grid(
        [
            "comms.loss_leader+comms.loss_follower=0:0, 0.01:0.05",
            "run.eval_window=[0.0,1.0],[0.5,1.0]",
            'privacy.scheme="ipp",none',
        ]
    )
    assert grid == {
        "comms.loss_leader+comms.loss_follower": ["0:0", "0.01:0.05"],
        "run.eval_window": ["[0.0,1.0]", "[0.5,1.0]"],
        "privacy.scheme": ['"ipp"', "none"],
    }
    points = sweep.grid_points(grid)
    assert len(points) == 8  # 2 linked pairs x 2 windows x 2 schemes, not 2 x 2 x 2 x 2
    assert points[0] == {
        "comms.loss_leader": "0",
        "comms.loss_follower": "0",
        "run.eval_window": "[0.0,1.0]",
        "privacy.scheme": '"ipp"',
    }
    assert points[-1]["comms.loss_follower"] == "0.05" and points[-1]["privacy.scheme"] == "none"


def test_grid_points_is_the_cross_product_first_key_slowest() -> None:
    points = sweep.grid_points({"a.x": ["1", "2"], "b.y": ["p", "q", "r"]})
    assert [(p["a.x"], p["b.y"]) for p in points] == [
        ("1", "p"), ("1", "q"), ("1", "r"), ("2", "p"), ("2", "q"), ("2", "r"),
    ]  # fmt: skip
    assert sweep.grid_points({}) == [{}]  # a sweep over seeds only


@pytest.mark.parametrize(
    ("specs", "match"),
    [
        (["comms.loss_follower"], "expected KEY=V1,V2"),
        (["=0,1"], "expected KEY=V1,V2"),
        (["comms.loss_follower="], "expected KEY=V1,V2"),
        (["comms.loss_follower=0,,0.1"], "empty value"),
        (["comms.loss_follower=0,0"], "repeated value"),
        (["run.eval_window=[0.0,1.0"], "unclosed bracket"),
        (["comms.loss_leader+comms.loss_follower=0:0,0.01"], "needs 2 non-empty parts"),
        (["comms.loss_follower=0", "comms.loss_follower=0.1"], "already swept"),
        (["comms.loss_leader+comms.loss_follower=0:0", "comms.loss_leader=0.1"], "already swept"),
        (["run.seed=1,2"], "--seeds"),
        (["output.rrd=true"], "--keep rrd"),
        (["comms..loss=1"], "not a dotted scenario key"),
    ],
)
def test_parse_grid_rejects_malformed_specs(specs: list[str], match: str) -> None:
    with pytest.raises(sweep.SweepError, match=match):
        sweep.parse_grid(specs)


def test_flatten_names_nested_values_with_dots() -> None:
    flat = sweep.flatten({"a": 1, "b": {"c": None, "d": {"e": "x"}}, "w": [0.0, 2.5]})
    assert flat == {"a": 1, "b.c": None, "b.d.e": "x", "w.0": 0.0, "w.1": 2.5}


# ---- a sweep is the same runs as by hand ----------------------------------------------------------


@pytest.mark.slow
def test_grid_and_seeds_give_the_single_runs_metrics(local_sweep: tuple[Path, sweep.SweepResult]) -> None:
    out, res = local_sweep
    assert (res.n_ok, res.n_failed, res.n_skipped, res.n_pending, res.interrupted) == (8, 0, 0, 0, False)
    points = sweep.grid_points(sweep.parse_grid(GRID))
    expected_order = [(p, s) for p in points for s in SEEDS]
    assert [(r.point, r.seed) for r in res.runs] == expected_order
    for rec, row, (point, seed) in zip(res.runs, res.rows, expected_order, strict=True):
        overrides = [*SHORT, *(f"{k}={v}" for k, v in point.items()), f"run.seed={seed}"]
        direct = json.loads(json.dumps(compute_metrics(Simulation(load_scenario(SCEN, overrides)).run())))
        assert _strip(rec.metrics) == _strip(direct), rec.name
        assert row["status"] == "ok" and row["seed"] == seed and row["error"] is None
        assert row["comms.loss_follower"] == point["comms.loss_follower"]
        assert row["formation_rmse"] == direct["formation_rmse"]
        assert (
            row["privacy.against_private.attacker_rmse"]
            == direct["privacy"]["against_private"]["attacker_rmse"]
        )
        files = {p.name for p in rec.path.iterdir()}
        assert files == {"config.toml", "metrics.json", "point.json"}  # no trajectory, no recording
        assert json.loads((rec.path / "point.json").read_text())["seed"] == seed
    assert len({r.metrics["observer_rmse"] for r in res.runs}) == 8  # every run differs


def test_sweep_writes_tidy_tables_and_a_plot(local_sweep: tuple[Path, sweep.SweepResult]) -> None:
    out, res = local_sweep
    rows = _csv_rows(out / "results.csv")
    assert len(rows) == 8
    assert list(rows[0])[:6] == ["comms.loss_follower", "observer.gain", "seed", "run", "status", "error"]
    assert rows[3]["observer.gain"] == "3.0" and rows[3]["seed"] == "1" and rows[3]["run"] == "p001_s01"
    assert float(rows[3]["observer_rmse"]) == res.runs[3].metrics["observer_rmse"]  # full precision
    summary = _csv_rows(out / "summary.csv")
    assert len(summary) == 4 and all(s["n_ok"] == "2" for s in summary)
    pair = [r.metrics["formation_rmse"] for r in res.runs[2:4]]
    assert float(summary[1]["formation_rmse.mean"]) == pytest.approx(sum(pair) / 2, rel=1e-12)
    assert float(summary[1]["formation_rmse.max"]) == max(pair)
    assert float(summary[1]["formation_rmse.std"]) == pytest.approx(abs(pair[0] - pair[1]) / 2**0.5)
    assert (out / "summary.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    desc = json.loads((out / "sweep.json").read_text())
    assert desc["seeds"] == list(SEEDS) and desc["base"] == list(SHORT) and len(desc["points"]) == 4
    assert not list(out.rglob(".*.tmp"))  # atomic writes leave no temporary files


def test_rerun_skips_done_runs_and_refuses_another_sweep(
    local_sweep: tuple[Path, sweep.SweepResult], capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = local_sweep
    before = _mtimes(out)
    grid = [f"--grid={g}" for g in GRID]
    assert _cli([*_short_args(out, "--seeds", "2", "--workers", "2"), *grid]) == 0
    assert "8 ok (8 already done)" in capsys.readouterr().err
    assert _mtimes(out) == before
    # Another grid into the same folder: refused before anything is written.
    assert _cli([*_short_args(out, "--seeds", "2"), "--grid=comms.loss_follower=0,0.2"]) == 2
    assert "holds a different sweep (the grid differ" in capsys.readouterr().err
    assert _mtimes(out) == before


def test_bad_key_fails_fast_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bad"
    assert _cli(_short_args(out, "--grid=comms.loss_follower=0,0.1", "--grid=observer.gian=1,2")) == 2
    err = capsys.readouterr().err
    assert "sweep point 0" in err and "observer.gian: unknown key" in err
    assert _cli(_short_args(out, "--grid=comms.loss_follower=0,1.5")) == 2  # invalid in point 1 only
    assert "sweep point 1 (comms.loss_follower=1.5)" in capsys.readouterr().err
    assert _cli(_short_args(out, "--grid=comms.loss_follower=0,0.1,")) == 2
    assert "empty value" in capsys.readouterr().err
    assert _cli(_short_args(out, "--seeds=0")) == 2
    assert not out.exists()
    with pytest.raises(ScenarioError, match="not found"):
        sweep.run_sweep(tmp_path / "none.toml", [{}], [0], out)


# ---- nothing lost ---------------------------------------------------------------------------------

_KILLED_SCRIPT = """
import sys
from test_sweep import _cli
if __name__ == "__main__":
    sys.exit(_cli(sys.argv[1:]))
"""


@pytest.mark.slow
def test_killed_sweep_is_completed_by_a_rerun_without_redoing_runs(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    script = tmp_path / "sweep_script.py"
    script.write_text(_KILLED_SCRIPT)
    argv = [*_short_args(out, "--seeds", "2", "--workers", "2", "--quiet"), *(f"--grid={g}" for g in GRID)]
    env = child_env(ROOT / "tests")
    proc = subprocess.Popen(
        [sys.executable, str(script), *argv], env=env, start_new_session=True, preexec_fn=default_sigint
    )
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").glob("*/metrics.json")) and proc.poll() is None:
            assert time.monotonic() < deadline, "the sweep wrote no run in 120 s"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)  # the sweep's process, mid-sweep
        proc.wait()
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # and its orphaned workers
        except ProcessLookupError:
            pass
    done = _mtimes(out)
    assert 1 <= len(done) < 8, "kill the sweep midway"
    points = sweep.grid_points(sweep.parse_grid(GRID))
    res = sweep.run_sweep(SCEN, points, SEEDS, out, base=SHORT, workers=2)
    assert (res.n_ok, res.n_skipped, res.n_failed) == (8, len(done), 0)
    assert {r.name for r in res.runs if r.skipped} == set(done)
    assert {k: v for k, v in _mtimes(out).items() if k in done} == done  # finished runs not redone
    assert len(_csv_rows(out / "results.csv")) == 8


@pytest.mark.slow
def test_ctrl_c_stops_the_pool_and_keeps_finished_runs(tmp_path: Path) -> None:
    out = tmp_path / "ctrl_c"
    script = tmp_path / "sweep_script.py"
    script.write_text(_KILLED_SCRIPT)
    argv = [
        *_short_args(out, "--seeds", "4", "--workers", "2", "--quiet"),
        "--grid=comms.loss_follower=0,0.1",
    ]
    env = child_env(ROOT / "tests")
    proc = subprocess.Popen(
        [sys.executable, str(script), *argv], env=env, start_new_session=True, preexec_fn=default_sigint
    )
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").glob("*/metrics.json")) and proc.poll() is None:
            assert time.monotonic() < deadline, "the sweep wrote no run in 120 s"
            time.sleep(0.005)
        # A worker writes the run folder before the parent hears of it: give the parent a moment, or the
        # finished run is (rightly) not yet counted (CI hit that race once, 2026-12-22).
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole process group
        assert proc.wait(timeout=60) == 130
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    statuses = [r["status"] for r in _csv_rows(out / "results.csv")]
    assert "pending" in statuses and "ok" in statuses and "failed" not in statuses
    assert statuses.count("ok") == len(_mtimes(out))


@pytest.mark.slow
def test_failing_point_is_recorded_and_the_others_complete(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A mask sharpness of 1e9 parses, but the masks' design (built with the Simulation, in the worker)
    # refuses it: the bump's peak exp(-4e9) is 0.
    out = tmp_path / "failing"
    grid = "--grid=privacy.sharpness=0.02,1e9"
    args = [*_short_args(out, grid, "--grid=observer.gain=1.5,3.0"), "--set=privacy.scheme='ipp'"]
    assert _cli([*args, "--workers=2"]) == 1
    err = capsys.readouterr().err
    assert "run p002_s00 failed: DesignError" in err and "run p003_s00 failed: DesignError" in err
    rows = _csv_rows(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "failed"]
    assert rows[2]["error"].startswith("DesignError") and rows[2]["formation_rmse"] == ""
    assert "privacy.sharpness = 1e+09" in rows[2]["error"]
    failed = json.loads((out / "runs" / "p002_s00" / "failed.json").read_text())
    assert failed["error"].startswith("DesignError") and "Traceback" in failed["traceback"]
    assert "privacy.sharpness=1e9" in failed["overrides"]
    summary = _csv_rows(out / "summary.csv")
    assert [(s["n_ok"], s["n_failed"]) for s in summary] == [("1", "0")] * 2 + [("0", "1")] * 2
    # A rerun redoes only the failed runs (which fail again).
    before = _mtimes(out)
    assert _cli([*args, "--workers=1"]) == 1
    assert "2 ok (2 already done), 2 failed" in capsys.readouterr().err
    assert _mtimes(out) == before


def _fail_at(monkeypatch: pytest.MonkeyPatch, seed: int, exc: type[BaseException], at_step: int = 20) -> None:
    """Make Simulation.step raise for one seed (in-process runs only: workers=1)."""
    step = Simulation.step

    def failing(self: Simulation) -> None:
        if self.scenario.run.seed == seed and self.k == at_step:
            raise exc("injected failure")
        step(self)

    monkeypatch.setattr(Simulation, "step", failing)


@pytest.mark.slow
def test_run_that_stops_early_is_failed_and_redone_later(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "incomplete"
    argv = _short_args(out, "--grid=comms.loss_follower=0,0.1", "--seeds=3", "--workers=1")
    _fail_at(monkeypatch, seed=1, exc=RuntimeError)
    assert _cli([*argv, "--metrics=observer_rmse,no_such_metric"]) == 1
    err = capsys.readouterr().err
    assert "run p000_s01 failed: RuntimeError: injected failure" in err and "no_such_metric" in err
    run = out / "runs" / "p000_s01"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["steps"] == 20  # kept what was recorded
    assert json.loads((run / "failed.json").read_text())["error"] == "RuntimeError: injected failure"
    assert [r["status"] for r in _csv_rows(out / "results.csv")] == ["ok", "failed", "ok"] * 2
    monkeypatch.undo()
    before = _mtimes(out)
    assert _cli(argv) == 0
    assert "6 ok (4 already done)" in capsys.readouterr().err
    assert not (run / "failed.json").exists()
    after = _mtimes(out)
    assert {k: v for k, v in after.items() if k in before and "s01" not in k} == {
        k: v for k, v in before.items() if "s01" not in k
    }


@pytest.mark.slow
def test_ctrl_c_stops_keeps_finished_runs_and_exits_130(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "interrupted"
    argv = _short_args(
        out, "--grid=comms.loss_follower=0,0.1", "--seeds=2", "--workers=1", "--keep=trajectory"
    )
    _fail_at(monkeypatch, seed=1, exc=KeyboardInterrupt)
    assert _cli(argv) == 130
    assert "sweep interrupted" in capsys.readouterr().err
    assert [r["status"] for r in _csv_rows(out / "results.csv")] == ["ok", "pending", "pending", "pending"]
    assert (out / "runs" / "p000_s00" / "trajectory.npz").exists()  # --keep trajectory
    assert not (out / "runs" / "p000_s01").exists()  # the interrupted run left nothing behind
    monkeypatch.undo()
    assert _cli(argv) == 0
    assert "4 ok (1 already done)" in capsys.readouterr().err
    # With sweep.json deleted the folder is reused, but runs of another configuration are redone.
    (out / "sweep.json").unlink()
    before = _mtimes(out)
    assert _cli([*argv, "--set=observer.gain=2.0"]) == 0
    err = capsys.readouterr().err
    assert "4 finished run(s) had another configuration" in err and "4 ok (0 already done)" in err
    assert all(before[k] != v for k, v in _mtimes(out).items())


@pytest.mark.slow
def test_dead_worker_loses_no_finished_run(tmp_path: Path) -> None:
    out = tmp_path / "dead_worker"
    points = sweep.grid_points(sweep.parse_grid(GRID))
    killed: list[int] = []

    def kill_workers() -> None:  # SIGKILL every pool worker, as the OOM killer would
        for victim in multiprocessing.active_children():
            os.kill(victim.pid, signal.SIGKILL)
            killed.append(victim.pid)

    def kill_a_worker(rec: sweep.RunRecord) -> None:
        # Not from this callback itself: here the worker that just answered is idle and the other one's
        # run started with it and may have ended too. A moment later both are in the middle of runs.
        if not timer.is_alive() and not killed:
            timer.start()

    timer = threading.Timer(0.3, kill_workers)

    res = sweep.run_sweep(SCEN, points, SEEDS, out, base=SHORT, workers=2, on_run=kill_a_worker)
    timer.join()
    assert killed and res.n_ok >= 1 and res.n_failed >= 1 and res.n_ok + res.n_failed == 8
    assert all("worker process died" in r.error for r in res.runs if r.status == "failed")
    ok = {r.name for r in res.runs if r.status == "ok"}
    again = sweep.run_sweep(SCEN, points, SEEDS, out, base=SHORT, workers=2)
    assert (again.n_ok, again.n_skipped) == (8, len(ok))


# ---- executors ------------------------------------------------------------------------------------


def test_ray_executor_gives_the_local_pools_table(
    local_sweep: tuple[Path, sweep.SweepResult], tmp_path: Path
) -> None:
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'hmas-mj[ray]')")
    _, local = local_sweep
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        points = sweep.grid_points(sweep.parse_grid(GRID))
        res = sweep.run_sweep(SCEN, points, SEEDS, tmp_path / "ray", base=SHORT, executor="ray")
    finally:
        ray.shutdown()
    assert res.n_ok == 8
    assert [_strip(r) for r in res.rows] == [_strip(r) for r in local.rows]


def test_ray_missing_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(sweep.SweepError, match=r"pip install 'hmas-mj\[ray\]'"):
        sweep.run_sweep(SCEN, [{}], [0], tmp_path / "ray", base=SHORT, executor="ray")
    assert _cli(_short_args(tmp_path / "ray", "--executor=ray")) == 2
    assert "--executor ray needs the ray extra" in capsys.readouterr().err
    assert not (tmp_path / "ray").exists()


def test_plot_handles_linked_and_categorical_keys() -> None:
    summary = [
        {"a.x": x, "a.y": y, "s.k": k, "m.mean": 1.0 + i, "m.std": None, "m.min": 1.0, "m.max": 2.0 + i}
        for i, (x, y, k) in enumerate(
            [("0", "0", "p"), ("0.1", "0.5", "p"), ("0", "0", "q"), ("0.1", "0.5", "q")]
        )
    ]
    png = sweep_plot._plot(summary, ["a.x", "a.y", "s.k"], ["m"], "test")
    assert png[:4] == b"\x89PNG"
    categorical = [
        {"privacy.scheme": s, "m.mean": 1.0, "m.std": 0.1, "m.min": 0.9, "m.max": 1.1} for s in "ab"
    ]
    assert sweep_plot._plot(categorical, ["privacy.scheme"], ["m"], "test")[:4] == b"\x89PNG"
    assert sweep_plot._plot([], [], [], "empty")[:4] == b"\x89PNG"


def test_the_hmas_mj_command_runs_a_sweep(tmp_path: Path) -> None:
    """`hmas-mj sweep` is wired into the main command line."""
    from hmas_mj.cli.main import main

    out = tmp_path / "s"
    argv = ["sweep", str(SCEN), "--grid", "comms.loss_follower=0,0.2", "--seeds", "1", "--out", str(out)]
    argv += ["--set", "run.duration=0.5", "--set", "run.eval_window=[0.0,0.5]", "--workers", "1", "--quiet"]
    assert main(argv) == 0
    rows = list(csv.DictReader((out / "results.csv").read_text().splitlines()))
    assert [r["comms.loss_follower"] for r in rows] == ["0", "0.2"] and {r["status"] for r in rows} == {"ok"}


@pytest.mark.slow
def test_a_campaign_sweep_writes_one_row_per_encounter_with_its_class(tmp_path: Path) -> None:
    """Runs with drawn encounters get campaign.csv/md/png: a row per obstacle of each run's own draw,
    classified as the run's metrics say, and the table counts the runs."""
    from hmas_mj.experiments import campaign

    scen = ROOT / "scenarios" / "encounter_campaign.toml"
    base = ("run.duration=6.0", "run.eval_window=[0.0,6.0]", "encounters.time=[3.0,5.0]")
    out = tmp_path / "campaign"
    res = sweep.run_sweep(scen, [{}], (0, 1), out, base=base, workers=2)
    assert res.n_ok == 2
    rows = _csv_rows(out / "campaign.csv")
    expected = [
        (run_name(0, s), o.name, o.motion.target)
        for s in (0, 1)
        for o in load_scenario(scen, [*base, f"run.seed={s}"]).obstacles
    ]
    assert [(r["run"], r["obstacle"], r["target"]) for r in rows] == expected
    for r in rows:
        m = json.loads((out / "runs" / r["run"] / "metrics.json").read_text())
        reasons = [x for x in m["envelope"]["reasons"] if r["obstacle"] in x.split()]
        assert (r["inside"] == "True") == (not reasons)
        assert float(r["obstacle_margin"]) == pytest.approx(m["obstacle_margin_per_obstacle"][r["obstacle"]])
        assert int(r["run_unsafe_steps"]) == m["safety_violations"]
    md = (out / "campaign.md").read_text()
    assert "| all | 2 |" in md
    assert (out / "campaign.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert campaign.encounter_rows([]) == []


def run_name(point: int, seed: int) -> str:
    return sweep.run_name(point, seed, 1)


@pytest.mark.slow
def test_a_run_past_its_time_limit_is_recorded_as_timeout_and_the_sweep_goes_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The second point asks for 4000 s of simulation (ten minutes here) under a 10 s limit, which the
    # 1 s point meets with room to spare even on a loaded machine (2 s was not: both timed out in CI).
    out = tmp_path / "timeout"
    long_point = "--grid=run.duration+run.eval_window=1.0:[0.0,1.0],4000.0:[0.0,4000.0]"
    t0 = time.monotonic()
    assert _cli([str(SCEN), "--out", str(out), long_point, "--workers=2", "--timeout=10", "--quiet"]) == 1
    assert time.monotonic() - t0 < 60
    assert "run p001_s00 timed out: time limit of 10 s reached at t = " in capsys.readouterr().err
    rows = _csv_rows(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "timeout"]
    stopped = json.loads((out / "runs" / "p001_s00" / "metrics.json").read_text())
    assert stopped["stopped_by"] == "timeout" and not stopped["completed"] and 0 < stopped["sim_time"] < 4000
    assert [s["n_timeout"] for s in _csv_rows(out / "summary.csv")] == ["0", "1"]


def _children(pid: int) -> list[int]:
    """Pool workers whose parent is pid (from /proc; not multiprocessing's resource tracker)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            cmd = (stat.parent / "cmdline").read_bytes()
            if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
                out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_no_worker_outlives_a_killed_sweep_by_10_s(tmp_path: Path) -> None:
    out = tmp_path / "kill9"
    script = tmp_path / "sweep_script.py"
    script.write_text(_KILLED_SCRIPT)
    long = ["--set=run.duration=500.0", "--set=run.eval_window=[0.0,500.0]"]  # a minute or more a run
    argv = [str(SCEN), "--out", str(out), *long, "--seeds=4", "--workers=2", "--quiet"]
    env = child_env(ROOT / "tests")
    proc = subprocess.Popen([sys.executable, str(script), *argv], env=env, start_new_session=True)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2:
            assert time.monotonic() < deadline and proc.poll() is None, "the sweep started no workers"
            time.sleep(0.1)
            workers = _children(proc.pid)
        time.sleep(2.0)  # the workers are simulating
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10.0
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in workers if _alive(p)], "a worker was still running 10 s after kill -9"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.mark.slow
def test_a_sweep_run_with_video_on_gets_the_run_commands_video_and_no_figures(tmp_path: Path) -> None:
    """A sweep's run files come from the one run writer (hmas_mj.outputs.write_outputs): with
    ``output.video`` on, the video is rendered with the scenario's options (its quality included) and
    ``figures/`` is left out even where ``output.figures`` is on."""
    import mediapy

    from hmas_mj.experiments.sweep.jobs import run_job

    sc = load_scenario(ROOT / "scenarios" / "paper_formation.toml",
                       ["run.duration=1.0", "run.eval_window=[0.0,1.0]", "output.rrd=false",
                        "output.video=true", "output.video_size=[96,64]", "output.fps=10",
                        "output.figures=true"])  # fmt: skip
    job = run_job(sc, trajectory=True)
    assert job["status"] == "ok", job["error"]
    assert set(job["files"]) == {"config.toml", "metrics.json", "trajectory.npz", "video.mp4"}
    (tmp_path / "v.mp4").write_bytes(job["files"]["video.mp4"])
    frames = mediapy.read_video(tmp_path / "v.mp4")
    assert frames.shape[0] == 10 and frames.shape[1:3] == (64, 96)
