"""`hmas-mj bench`: the phase split adds up to the loop's time, and the bare loop does the stated work."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER
from hmas_mj.cli.main import main
from hmas_mj.experiments.bench import bench, report
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

SHORT = ["run.duration=0.5", "run.eval_window=[0.0,0.5]", "output.rrd=false"]


def test_phases_account_for_the_step_loop() -> None:
    r = bench(PAPER, SHORT, recording=True)
    assert r.steps == 50 and r.agents == 6 and r.extra["completed"]
    # The phases are timed inside the loop's own timer, so their sum cannot pass it (a structural check:
    # no ratio of two timings is asserted, those flake on a loaded machine; the bench prints them)
    assert tuple(r.phases_us) == Simulation.PHASES
    assert sum(r.phases_us.values()) <= r.step_us
    c = r.controller_us
    assert sum(c.values()) == pytest.approx(r.phases_us["control"])  # the controller's split is complete
    assert r.recording_us > 0
    text = report(r)
    assert "full / bare" in text and "barrier_assembly" in text


@pytest.mark.slow
def test_peak_rss_follows_an_allocation() -> None:
    """After a fresh process writes 300 MiB the peak is at least that, and it is the kernel's own VmHWM
    (/proc), in MiB: the child's own, not the larger peak of the process that started it (ru_maxrss keeps
    the parent's across fork and exec)."""
    import subprocess
    import sys

    from hmas_mj.experiments.bench import peak_rss_mib

    parent = np.ones(600 * 2**20 // 8)  # this process is now larger than the child will be
    code = (
        "import numpy as np, pathlib; from hmas_mj.experiments.bench import peak_rss_mib\n"
        "a = peak_rss_mib(); x = np.ones(300 * 2**20 // 8); b = peak_rss_mib()\n"
        "st = pathlib.Path('/proc/self/status')\n"
        "hwm = [l for l in st.read_text().splitlines() if l.startswith('VmHWM')] if st.exists() else []\n"
        "print(a, b, int(hwm[0].split()[1]) / 1024 if hwm else b)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    before, after, kernel = map(float, out.split())
    assert after >= 300 and after >= before
    assert after == pytest.approx(kernel, abs=2.0)
    assert after < before + 300 + 50 < peak_rss_mib()  # the child's imports and its 300 MiB, not ours
    del parent


def test_bench_command_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    sets = [a for s in SHORT for a in ("--set", s)]
    assert main(["bench", str(PAPER), *sets, "--no-recording", "--json", str(out)]) == 0
    data = json.loads(out.read_text())["bench"]
    assert data["steps"] == 50 and data["recording_us"] == 0 and data["full_over_bare"] > 0
    # the floor is the run's own mj_step calls: the full loop is further above it than above the bare loop
    assert data["full_over_mj_step"] == pytest.approx(data["step_us"] / data["mj_step_us"])
    assert 0 < data["mj_step_us"] < data["bare_us"] and data["full_over_mj_step"] > data["full_over_bare"]
    assert "real time" in capsys.readouterr().out
    assert main(["bench", str(PAPER), "--set", "run.bogus=1"]) == 2


def test_the_floor_replays_the_runs_own_states() -> None:
    """The floor's states are the full loop's as each sampled step begins (not the initial state's fall),
    and the run beside it is the plain run, bit for bit."""
    from hmas_mj.experiments.bench import interleaved_run

    scenario = load_scenario(PAPER, ["run.duration=0.5", "run.eval_window=[0.0, 0.5]"])
    sim = Simulation(scenario)
    kept: list[np.ndarray] = []
    integration_state = sim.scene.integration_state

    def keeping(data: object) -> np.ndarray:
        kept.append(integration_state(data))
        return kept[-1]

    sim.scene.integration_state = keeping  # type: ignore[method-assign]
    wall, floor, ks = interleaved_run(sim, chunk=7, samples=10)
    assert ks == list(range(0, 50, 5)) and wall > 0 and floor > 0 and sim.k == 50
    plain = Simulation(scenario).run().trajectory.arrays()
    ours = sim.trajectory.arrays()
    for name in plain:
        if name != "controller_time_us":
            np.testing.assert_array_equal(ours[name], plain[name], err_msg=name)
    nq = sim.model.nq
    # mjSTATE_INTEGRATION begins with the time, then qpos: the recorded pose at t_k, step by step
    got = np.array([s[1 : 1 + nq] for s in kept], dtype=np.float32)
    np.testing.assert_array_equal(got, plain["qpos"][ks])
    assert not np.allclose(got[-1], got[0])  # the team moved: later samples are other states


def test_physics_options_study_applies_each_option() -> None:
    """Each row ran under its own option (the step it names), the reference row is the zero of the changes,
    and the floors are compared with the default's."""
    from hmas_mj.experiments.physics_options import OPTIONS, study, table

    picked = [o for o in OPTIONS if o.name in ("reference", "default", "fast")]
    rows = study([PAPER], picked, ["run.duration=0.3", "run.eval_window=[0.0, 0.3]"], passes=1)
    assert [r["physics_dt"] for r in rows] == [0.001, 0.002, 0.005]
    assert rows[0]["d_formation_error_mean"] == 0.0 and rows[0]["d_worst_safety_margin"] == 0.0
    assert rows[1]["floor_vs_default"] == 1.0 and all(r["completed"] for r in rows)
    assert rows[1]["formation_error_mean"] != rows[0]["formation_error_mean"]  # another step, another run
    assert "--set run.physics_dt=0.005" in table(rows)


def test_solver_options_reach_the_compiled_model() -> None:
    import mujoco

    sim = Simulation(load_scenario(PAPER, SHORT))
    opt = sim.model.opt
    island = mujoco.mjtDisableBit.mjDSBL_ISLAND
    assert opt.integrator == mujoco.mjtIntegrator.mjINT_EULER and not opt.disableflags & island
    sim.scene.set_solver_options("implicitfast", islands=False)
    assert opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert opt.disableflags & island
    sim.scene.set_solver_options(islands=True)
    assert not opt.disableflags & island
