"""The step loop end to end: convergence, determinism, outputs, interruption and errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER, child_env, default_sigint
from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.cli.main import main
from hmas_mj.loading import load_scenario
from hmas_mj.outputs import write_outputs
from hmas_mj.sim.runner import Simulation


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    assert main(["run", str(PAPER), "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def nominal_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("nominal")
    assert main(["run", str(PAPER), "--out", str(out), "--quiet", "--set", "controller.kind=nominal"]) == 0
    return out


@pytest.mark.slow
@pytest.mark.parametrize("run", ["nominal_run", "paper_run"])
def test_paper_formation_converges_under_0p3_m(run: str, request: pytest.FixtureRequest) -> None:
    paper_run = request.getfixturevalue(run)
    m = json.loads((paper_run / "metrics.json").read_text())
    assert m["completed"] is True and m["steps"] == 10000 and m["sim_time"] == pytest.approx(100.0)
    assert m["formation_rmse"] < 0.3
    assert m["safety_violations"] == 0
    # max_input is the controller's output before clipping, so this holds only if the controller itself
    # respects the applied bound: the QP does; the plain tracker asks a UGV for more (4.46 > 2.70 m/s^2 on
    # ugv2 here) and is clipped, which shows the check can fail.
    limits = m["effective_input_limit"]
    within = [m["max_input"][n] <= limits[n] * (1 + 1e-6) for n in m["max_input"]]
    if run == "paper_run":
        assert all(within) and m["input_clipped_steps_total"] == 0
    else:
        assert not all(within) and m["input_clipped_steps_total"] > 0
    # Converging: the error shrinks from the start to 25 s to the end.
    tr = np.load(paper_run / "trajectory.npz")
    err = np.linalg.norm(tr["positions"][:, :, :2] - tr["references"], axis=2)
    assert err[0].max() > 1.0 > err[2500].max() >= err[-1].max()


def test_uavs_fly_at_the_scenarios_altitude() -> None:
    # The altitude is where the scene attaches each UAV (it has no z joint): another value must move them.
    over = ["run.duration=0.5", "run.eval_window=[0.0,0.5]", "formation.uav_altitude=12.5"]
    sc = load_scenario(PAPER, over)
    pos = Simulation(sc).run().trajectory.arrays()["positions"]
    assert pos[:, 0::2, 2] == pytest.approx(12.5) and np.all(pos[:, 1::2, 2] < 0.2)


def test_outputs_follow_the_contract(paper_run: Path) -> None:
    tr = np.load(paper_run / "trajectory.npz")
    T, N = 10000, 6
    shapes = {
        "time": (T,),
        "positions": (T, N, 3),
        "references": (T, N, 2),
        "inputs": (T, N, 2),
        "leader": (T, 4),
        "estimates": (T, N, 4),
        "obstacle_positions": (T, 0, 3),
        "safe_distances": (N, N),
    }
    for key, shape in shapes.items():
        assert tr[key].shape == shape, key
    assert list(tr["agent_names"]) == ["uav1", "ugv2", "uav3", "ugv4", "uav5", "ugv6"]
    assert list(tr["agent_kinds"]) == ["uav", "ugv"] * 3
    assert tr["positions"][:, 0::2, 2] == pytest.approx(20.0)  # UAVs at formation.uav_altitude
    assert np.all(tr["positions"][:, 1::2, 2] < 0.2)  # UGV look-ahead points near the floor
    m = json.loads((paper_run / "metrics.json").read_text())
    for key in (
        "scenario",
        "seed",
        "completed",
        "sim_time",
        "wall_time",
        "real_time_factor",
        "eval_window",
        "formation_rmse",
        "formation_error_mean",
        "observer_rmse",
        "min_distance_obstacle",
        "min_distance_agents",
        "safety_violations",
        "worst_safety_margin",
        "max_input",
        "input_limit",
        "qp",
    ):
        assert key in m, key
    assert set(m["qp"]) >= {"infeasible_steps", "solve_time_us_median", "solve_time_us_p99"}
    assert load_scenario(paper_run / "config.toml") == load_scenario(PAPER)
    assert not list(paper_run.glob(".*.tmp"))


@pytest.mark.slow
def test_same_seed_same_trajectory_bit_for_bit(tmp_path: Path) -> None:
    args = ["--set", "run.duration=5", "--set", "run.eval_window=[0.0,5.0]", "--quiet"]
    assert main(["run", str(PAPER), "--out", str(tmp_path / "a"), *args]) == 0
    assert main(["run", str(PAPER), "--out", str(tmp_path / "b"), *args]) == 0
    a, b = np.load(tmp_path / "a" / "trajectory.npz"), np.load(tmp_path / "b" / "trajectory.npz")
    assert a.files == b.files
    for key in a.files:
        if key.endswith("_time_us"):
            continue  # measured wall-clock times, not results
        assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), key


def test_interrupted_run_keeps_valid_incomplete_outputs(tmp_path: Path) -> None:
    sim = Simulation(load_scenario(PAPER))

    def stop_at_300(k: int) -> None:
        if k == 300:
            raise KeyboardInterrupt

    result = sim.run(stop_at_300)
    assert not result.completed and result.interrupted
    metrics = compute_metrics(result)
    write_outputs(tmp_path, result, metrics)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["completed"] is False and m["steps"] == 300 and m["stopped_by"] == "interrupt"
    assert m["sim_time"] == pytest.approx(3.0)
    tr = np.load(tmp_path / "trajectory.npz")
    assert tr["positions"].shape == (300, 6, 3) and not bool(tr["completed"])
    assert np.all(np.isfinite(tr["positions"]))


@pytest.mark.parametrize(("sig", "code", "word", "stopped_by"), [
    (signal.SIGINT, 130, b"interrupted", "interrupt"),
    (signal.SIGTERM, 143, b"terminated", "terminate"),
])  # fmt: skip
@pytest.mark.slow
def test_ctrl_c_and_sigterm_on_the_command_line_stop_cleanly(
    tmp_path: Path, sig: signal.Signals, code: int, word: bytes, stopped_by: str
) -> None:
    out = tmp_path / "run"
    env = child_env()
    # numba's one-time compile first, in a run of its own: with a cold cache (a fresh clone whose first
    # subprocess this is) the compile alone took over 7 s of CPU and the signal came before the first step
    warm = [sys.executable, "-m", "hmas_mj.cli.main", "run", str(PAPER), "--out", str(tmp_path / "warm"),
            "--quiet", "--set", "run.duration=0.05", "--set", "output.figures=false",
            "--set", "output.rrd=false"]  # fmt: skip
    subprocess.run(warm, env=env, cwd=tmp_path, check=True, capture_output=True, timeout=300)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hmas_mj.cli.main",
            "run",
            str(PAPER),
            "--out",
            str(out),
            "--set",
            "run.duration=2000",
            "--set",
            "run.eval_window=[0.0,2000.0]",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        cwd=tmp_path,
        preexec_fn=default_sigint,
    )
    _wait_for_cpu(proc.pid, 7.0)  # start-up takes about 4 s of CPU here: then some 2000 steps
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err.decode()
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and 0 < m["steps"] < 200000 and m["stopped_by"] == stopped_by
    assert word in err and b'completed": false' in err and b"Traceback" not in err
    assert np.load(out / "trajectory.npz")["time"].shape == (m["steps"],)


def _wait_for_cpu(pid: int, seconds: float, limit: float = 180.0) -> None:
    """Wait until process pid has used ``seconds`` of CPU time (user + system, from /proc): unlike a fixed
    sleep, this reaches the same point of the run however loaded the machine is."""
    tick = os.sysconf("SC_CLK_TCK")
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        if (int(fields[11]) + int(fields[12])) / tick >= seconds:
            return
        time.sleep(0.1)
    raise AssertionError(f"process {pid} used under {seconds} s of CPU in {limit} s")


@pytest.mark.slow
def test_a_signal_during_start_up_prints_one_line(tmp_path: Path) -> None:
    env = child_env()
    cmd = [sys.executable, "-m", "hmas_mj.cli.main", "run", str(PAPER), "--out", str(tmp_path / "run")]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, env=env, cwd=tmp_path)
    time.sleep(2.0)  # past the interpreter start, the scene being built: no run yet
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    text = err.decode()
    assert b"Traceback" not in err, text
    if proc.returncode == 143 and not (tmp_path / "run" / "metrics.json").exists():
        # before the scene was built, or before the first step was done (then: "... nothing written")
        assert text.strip().splitlines()[-1].startswith("hmas-mj: terminated"), text
        assert not (tmp_path / "run").exists()
    else:  # a fast machine was already simulating: the run's own handling, tested above
        assert proc.returncode == 143 and "terminated" in text


def test_error_mid_run_is_recorded_and_exits_1(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from hmas_mj.control import controller

    real, fused = controller.NominalTracker.regulate, controller.NominalTracker.regulate_with_clf
    calls = {"n": 0}

    def count_step() -> None:
        calls["n"] += 1
        if calls["n"] > 50:
            raise RuntimeError("injected failure")

    def failing(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
        count_step()
        return real(self, *a, **k)

    def failing_fused(self, *a, **k):  # noqa: ANN001, ANN002, ANN003 - the one-call path a step takes
        out = fused(self, *a, **k)
        if out is not None:  # (None: the step calls regulate, which counts it)
            count_step()
        return out

    monkeypatch.setattr(controller.NominalTracker, "regulate", failing)
    monkeypatch.setattr(controller.NominalTracker, "regulate_with_clf", failing_fused)
    code = main(["run", str(PAPER), "--out", str(tmp_path), "--quiet"])
    assert code == 1
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["completed"] is False and m["steps"] == 50 and "injected failure" in m["error"]


def test_bad_scenario_exits_2_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "never"
    assert main(["run", str(PAPER), "--out", str(out), "--set", "run.physics_dt=0.003"]) == 2
    assert (
        "run.control_dt: 0.01 s is not a whole multiple of run.physics_dt = 0.003 s"
        in capsys.readouterr().err
    )
    assert not out.exists()


def test_validate_command(capsys: pytest.CaptureFixture) -> None:
    assert main(["validate", str(PAPER)]) == 0
    assert "valid (6 agents, 0 obstacles, 10000 control steps)" in capsys.readouterr().err
    assert main(["validate", str(PAPER), "--set", "graph.edges=[]"]) == 2


def test_clip_counter_sees_an_output_beyond_the_limit() -> None:
    """A tracker far from its target with a tight bound: its output exceeds the bound, the platform clips
    it, and the metrics see the unclipped value and count the steps (they read u_qp, not the inputs)."""
    from conftest import make_scenario

    agents = [{"name": "a", "kind": "ugv", "drive": "holonomic", "initial_position": [4.0, 13.5],
               "input_limit": 0.2}]  # fmt: skip
    sc = make_scenario(agents, run={"duration": 1.0, "eval_window": [0.0, 1.0]}, controller={"kind": "nominal"},
                       observer={"kind": "true_leader"})  # fmt: skip
    result = Simulation(sc).run()
    m = compute_metrics(result)
    tr = result.trajectory.arrays()
    beyond = np.any(np.abs(tr["u_qp"]) > 0.2, axis=2)[:, 0]
    assert beyond.sum() > 10
    assert m["input_clipped_steps"]["a"] == beyond.sum() == m["input_clipped_steps_total"]
    assert m["max_input"]["a"] == pytest.approx(np.abs(tr["u_qp"]).max()) and m["max_input"]["a"] > 0.2
    assert m["max_input_applied"]["a"] <= 0.2
    np.testing.assert_array_equal(tr["inputs"], np.clip(tr["u_qp"], -0.2, 0.2))


@pytest.mark.slow
def test_qp_inputs_are_as_smooth_as_the_trackers_where_no_barrier_binds() -> None:
    """Paper scenario, 25-40 s (no barrier binds): the QP's input-rate RMS is within 2x of the plain
    tracker's; errata 11's CLF row that cancels the observer's correction chatters (> 10x)."""
    over = ["run.duration=40", "run.eval_window=[25.0,40.0]"]
    rate = {}
    for name, extra in (("nominal", ["controller.kind=nominal"]), ("iss", []),
                        ("cancel", ["controller.clf_observer_term=cancel"])):  # fmt: skip
        result = Simulation(load_scenario(PAPER, over + extra)).run()
        m = compute_metrics(result)
        if name == "iss":
            k = int(25.0 / result.scene.scenario.run.control_dt)
            assert not result.trajectory.arrays()["barrier_active"][k:].any()
        rate[name] = m["input_rate_rms"]
    assert rate["iss"] <= 2 * rate["nominal"]
    assert rate["cancel"] > 10 * rate["nominal"]


def test_a_bad_out_folder_is_refused_before_the_simulation(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from hmas_mj.cli.main import main

    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert main(["run", str(PAPER), "--out", str(a_file)]) == 2
    err = capsys.readouterr().err
    assert f"--out {a_file}: exists and is not a folder" in err and "wall time" not in err  # nothing ran
    assert main(["run", str(PAPER), "--out", str(a_file / "under")]) == 2
    assert "cannot write there" in capsys.readouterr().err
    assert a_file.read_text() == "x"


def test_a_non_finite_qp_input_stops_the_run_before_proxsuite(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # ProxSuite can loop on a NaN: the controller refuses to hand it one and the run stops with an error.
    from hmas_mj.control import controller, qp

    real = controller.NominalTracker.regulate
    calls = {"n": 0, "solves_after": 0}

    def poisoned(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
        calls["n"] += 1
        u, chis = real(self, *a, **k)
        if calls["n"] > 30:
            u = u.copy()
            u[1] = np.nan
        return u, chis

    real_solve = qp.AgentQp.solve

    def counting(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
        if calls["n"] > 30:
            calls["solves_after"] += 1
        return real_solve(self, *a, **k)

    fused = controller.NominalTracker.regulate_with_clf

    def poisoned_fused(self, *a, **k):  # noqa: ANN001, ANN002, ANN003 - the one-call path a step takes
        out = fused(self, *a, **k)
        if out is None:  # (the step calls regulate, which counts it)
            return None
        calls["n"] += 1
        u, clf_a, clf_b = out
        if calls["n"] > 30:
            u = u.copy()
            u[1] = np.nan
        return u, clf_a, clf_b

    monkeypatch.setattr(controller.NominalTracker, "regulate", poisoned)
    monkeypatch.setattr(controller.NominalTracker, "regulate_with_clf", poisoned_fused)
    monkeypatch.setattr(qp.AgentQp, "solve", counting)
    sc = load_scenario(PAPER, ["run.duration=2", "run.eval_window=[0.0,2.0]", "controller.objective=filter"])
    result = Simulation(sc).run()
    assert not result.completed and result.trajectory.steps == 30
    assert "NonFiniteError" in result.error and "ugv2" in result.error
    assert calls["solves_after"] == 0


def test_a_non_finite_physics_state_stops_the_run(monkeypatch: pytest.MonkeyPatch) -> None:
    sc = load_scenario(PAPER, ["run.duration=2", "run.eval_window=[0.0,2.0]"])
    sim = Simulation(sc)
    for _ in range(10):
        sim.step()
    sim.data.qvel[0] = np.inf
    result = sim.run()
    assert not result.completed and "physics state is not finite" in result.error


@pytest.mark.slow
def test_a_folder_holding_a_run_is_refused_unless_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "run"
    short = ["--set", "run.duration=2", "--set", "run.eval_window=[0.5,2.0]", "--quiet"]
    assert main(["run", str(PAPER), "--out", str(out), *short]) == 0
    assert (out / "run.rrd").is_file() and (out / "figures").is_dir()
    before = (out / "metrics.json").read_text()
    assert main(["run", str(PAPER), "--out", str(out), *short]) == 2
    err = capsys.readouterr().err
    assert "holds the run 'paper_formation' (completed, 200 steps); pass --overwrite" in err
    assert (out / "metrics.json").read_text() == before  # untouched
    # --overwrite: the new run replaces the old, and what it does not write is gone (no mix of two runs)
    again = ["--set", "run.duration=1", "--set", "run.eval_window=[0.5,1.0]", "--set", "output.rrd=false",
             "--set", "output.figures=false", "--quiet", "--overwrite"]  # fmt: skip
    assert main(["run", str(PAPER), "--out", str(out), *again]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "metrics.json", "trajectory.npz"]
    assert json.loads((out / "metrics.json").read_text())["steps"] == 100
    assert np.load(out / "trajectory.npz")["time"].shape == (100,)


@pytest.mark.slow
@pytest.mark.parametrize("exchange", [True, False])
def test_a_crash_while_writing_never_leaves_metrics_beside_another_runs_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, exchange: bool
) -> None:
    # Fail the k-th rename, for every k: whenever metrics.json is there, every file is its run's. Without
    # the folder exchange (a system or file system that lacks it) the commit moves files one by one.
    from hmas_mj.analysis import rundir as outputs

    if not exchange:
        monkeypatch.setattr(outputs, "_EXCHANGE", None)

    off = ["output.rrd=false", "output.figures=false"]  # the three files whose renames are counted
    sc = load_scenario(PAPER, ["run.duration=1", "run.eval_window=[0.5,1.0]", *off])
    old = Simulation(sc).run()
    sc2 = load_scenario(PAPER, ["run.duration=2", "run.eval_window=[0.5,2.0]", *off])
    new = Simulation(sc2).run()
    real = os.replace
    # renames: 3 staged files (config, trajectory, metrics), then, without the exchange, 3 moves into place
    for k in range(3 if exchange else 6):
        out = tmp_path / f"k{k}"
        write_outputs(out, old, compute_metrics(old))
        calls = {"n": 0}

        def failing(a, b, calls=calls, k=k):  # noqa: ANN001, ANN202
            calls["n"] += 1
            if calls["n"] > k:
                raise OSError("disk full (injected)")
            return real(a, b)

        monkeypatch.setattr(outputs.os, "replace", failing)
        with pytest.raises(OSError, match="injected"):
            write_outputs(out, new, compute_metrics(new))
        monkeypatch.setattr(outputs.os, "replace", real)
        if (out / "metrics.json").exists():
            steps = json.loads((out / "metrics.json").read_text())["steps"]
            assert np.load(out / "trajectory.npz")["time"].shape == (steps,)
            assert f"duration = {steps / 100:.1f}" in (out / "config.toml").read_text()
        stray = [p for p in out.rglob("*.tmp") if ".partial" not in p.parts]
        assert not stray


def test_an_interrupt_under_nested_numba_errors_counts_as_an_interruption() -> None:
    """A Ctrl-C that lands in a numba-compiled call surfaces as SystemErrors nested one per compiled frame
    (seen 3 and 6 deep here), the KeyboardInterrupt at the end of the chain; a SystemError without one
    is an error."""
    from hmas_mj.sim.runner import _interruption

    stop = KeyboardInterrupt()
    e: BaseException = stop
    for _ in range(6):
        outer = SystemError("returned a result with an exception set")
        outer.__cause__ = e
        e = outer
    assert _interruption(e) is stop
    assert _interruption(stop) is stop
    assert _interruption(SystemError("plain")) is None
    wrapped = SystemError("x")
    wrapped.__context__ = ValueError("y")
    assert _interruption(wrapped) is None


@pytest.mark.slow
def test_the_printed_real_time_factor_leaves_out_the_one_time_compile(tmp_path: Path) -> None:
    """A first run after installing compiles the numba loops inside its first step (an empty
    NUMBA_CACHE_DIR stands for the fresh install): that step holds most of a short run's wall time, the
    factor after it is the loop's own, and it is what ``hmas-mj run`` prints (issue 38, defect 10)."""
    env = child_env(NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "hmas_mj.cli.main", "run", str(PAPER), "--out", str(out), "--set",
         "run.duration=2", "--set", "run.eval_window=[0.0,2.0]", "--set", "output.figures=false",
         "--set", "output.rrd=false"],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    first, wall = m["first_step_wall_time"], m["wall_time"]
    assert first > 0.5 * wall  # the compile
    steady = (m["sim_time"] - 0.01) / (wall - first)
    assert m["real_time_factor_after_first_step"] == pytest.approx(steady, rel=1e-12)
    assert steady > 2 * m["real_time_factor"]
    assert f"{steady:.1f}x real time after the first step" in proc.stdout
