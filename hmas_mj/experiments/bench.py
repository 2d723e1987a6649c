"""``hmas-mj bench``: where a control step's time goes, against the bare physics + solver limit.

For one scenario, measured in one process on this machine:

* the full loop: real-time factor and wall time per control step split into the runner's phases
  (read state = sensing, comms + observer, controller, actuators, physics, record), the controller
  further split into barrier assembly (spatial query + ECBF rows + tilt rows), QP (batch fill + the
  ProxSuite solves) and the rest (tracker, CLF rows, fast-path checks); then the recording (``run.rrd``
  from the trajectory, after the run) as a per-step cost;
* the bare loop on the same compiled model: ``mj_step`` for the same substeps plus one ProxSuite solve
  per agent of the same QP size (3 variables, the agent's row capacity) on kept objects, started cold as
  the controller's are (the warm-started time is reported too), nothing else. It is the
  floor a Python testbed built on MuJoCo and ProxSuite could reach with this design;
* the floor: the run's own ``mj_step`` calls alone, timed from states sampled during the timed run, in
  windows alternating with it (:func:`interleaved_run`): the same contacts and constraints as the full
  loop's, without platforms, control or Python inner loops. The bare loop's physics starts from the
  initial state with no inputs, so its bodies fall or sit still and its ``mj_step`` is cheaper than the
  run's (reported beside it);
* the ratios full / bare and full / the floor (MuJoCo's own cost).

Timings on shared machines are noisy: compare figures from one ``bench`` call, not across calls.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from proxsuite import proxqp

from hmas_mj.control.qp import _BIG
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation
from hmas_mj.sim.trajectory import RunResult


@dataclass
class BenchResult:
    scenario: str
    agents: int
    steps: int
    sim_time: float  # [s] simulated
    wall_time: float  # [s] of the step loop
    phases_us: dict[str, float]  # mean wall time per control step [us]
    controller_us: dict[str, float]  # the controller phase split [us per step]
    recording_us: float  # run.rrd written after the run, per control step [us]
    bare_us: float  # the bare loop per control step [us]
    bare_parts_us: dict[str, float]
    qp_solves: int  # ProxSuite solves in the full loop
    mj_step_us: float = float("nan")  # the floor: the run's own mj_step calls per control step [us]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def step_us(self) -> float:
        return 1e6 * self.wall_time / self.steps

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time

    @property
    def ratio(self) -> float:
        return self.step_us / self.bare_us

    @property
    def over_mj_step(self) -> float:
        """The full loop over MuJoCo's own cost: the run's own ``mj_step`` calls alone
        (:func:`interleaved_run`; the bare loop adds a ProxSuite solve per agent, mostly the library's Python
        call overhead)."""
        return self.step_us / self.mj_step_us

    def as_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "agents": self.agents,
            "steps": self.steps,
            "sim_time": self.sim_time,
            "wall_time": self.wall_time,
            "real_time_factor": self.real_time_factor,
            "step_us": self.step_us,
            "per_agent_step_us": self.step_us / self.agents,
            "phases_us": self.phases_us,
            "controller_us": self.controller_us,
            "recording_us": self.recording_us,
            "bare_us": self.bare_us,
            "bare_parts_us": self.bare_parts_us,
            "full_over_bare": self.ratio,
            "mj_step_us": self.mj_step_us,
            "full_over_mj_step": self.over_mj_step,
            "qp_solves": self.qp_solves,
            **self.extra,
        }


def bare_loop(
    sim: Simulation, steps: int, seed: int = 0, warm: bool = False
) -> tuple[float, dict[str, float]]:
    """Per control step [us]: ``substeps`` mj_step calls plus one ProxSuite solve per agent.

    The QPs have the controller's sizes (3 variables, each agent's row capacity) with random feasible
    unit rows, on kept objects updated every step as the controller's are; each step changes the linear
    term a little, as a moving reference does. ``warm``: start from the previous answer instead of the
    controller's cold start (see :mod:`hmas_mj.control.qp` for why the controller starts cold).
    """
    data = sim.scene.make_data()  # the scenario's initial state
    rng = np.random.default_rng(seed)
    caps = getattr(getattr(sim.controller, "layout", None), "capacity", np.full(sim.n_agents, 1 + 5))
    H = np.diag([2.0, 2.0, 2000.0])
    qps = []
    for r in caps:
        C = rng.normal(size=(int(r), 3))
        C /= np.linalg.norm(C, axis=1, keepdims=True)
        u = np.abs(rng.normal(size=int(r))) + 0.5  # x = 0 is strictly feasible
        qp = proxqp.dense.QP(3, 0, int(r), True)
        qp.settings.eps_abs = 1e-6
        qp.settings.eps_rel = 0.0
        qp.settings.verbose = False
        qp.settings.initial_guess = (
            proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            if warm
            else proxqp.InitialGuess.NO_INITIAL_GUESS
        )
        lb, ub = np.array([-15.0, -15.0, 0.0]), np.array([15.0, 15.0, _BIG])
        qp.init(H, np.zeros(3), None, None, C, np.full(int(r), -_BIG), u, lb, ub)
        qps.append((qp, C, u, lb, ub))
    g = rng.normal(size=(len(qps), 3)) * 4.0
    t_phys = t_qp = 0.0
    clock = time.perf_counter
    for k in range(steps):
        t0 = clock()
        sim.scene.step_physics(data, sim.substeps)
        t1 = clock()
        gk = g * np.cos(0.01 * k)
        for i, (qp, C, u, lb, ub) in enumerate(qps):
            # The same update the controller makes (ProxSuite 0.8 crashes on an update of g alone
            # when the problem has box constraints).
            qp.update(g=gk[i], C=C, u=u, l_box=lb, u_box=ub, update_preconditioner=False)
            qp.solve()
        t_qp += clock() - t1
        t_phys += t1 - t0
    parts = {"physics": 1e6 * t_phys / steps, "qp": 1e6 * t_qp / steps}
    return parts["physics"] + parts["qp"], parts


def replayed_steps(sim: Simulation, data: Any, states: Sequence[np.ndarray]) -> float:
    """Wall time [s] of ``sim.substeps`` ``mj_step`` calls from each of ``states`` (integration states of
    ``sim``'s scene), each set into ``data`` first (untimed)."""
    scene, clock, total = sim.scene, time.perf_counter, 0.0
    for state in states:
        scene.set_integration_state(data, state)
        t0 = clock()
        scene.step_physics(data, sim.substeps)
        total += clock() - t0
    return total


def interleaved_run(sim: Simulation, chunk: int = 200, samples: int = 400) -> tuple[float, float, list[int]]:
    """Run ``sim`` to its duration and measure the floor beside it: (wall time of the steps [s], the floor
    [us per control step], the sampled steps).

    The floor is the run's own ``mj_step`` calls alone: every few steps (at most ``samples``) the
    integration state (positions, velocities, controls, mocap poses, warm start) is kept as the step
    begins, and after every ``chunk`` steps the chunk's states are set into a scratch ``MjData`` and stepped
    ``substeps`` times, timed. Full loop and floor are so timed in alternating windows a fraction of a
    second apart: on a shared machine whose speed drifts over minutes, both see the same machine. The
    states are the full loop's, so are the contacts and constraint counts; the controls are those held as
    the step begins (the inner loops change them within the step, which does not change what ``mj_step``
    computes).
    """
    n = sim.scenario.run.n_steps
    stride = max(1, n // samples)
    scratch = sim.scene.make_data()
    clock = time.perf_counter
    wall = floor = 0.0
    ks: list[int] = []
    while sim.k < n:
        kept = []
        t_chunk = 0.0
        for _ in range(min(chunk, n - sim.k)):
            if sim.k % stride == 0:
                ks.append(sim.k)
                kept.append(sim.scene.integration_state(sim.data))
            t0 = clock()
            sim.step()
            t_chunk += clock() - t0
        wall += t_chunk
        floor += replayed_steps(sim, scratch, kept)
    return wall, 1e6 * floor / max(1, len(ks)), ks


def bench(path: str | Path, overrides: Sequence[str] = (), recording: bool = True) -> BenchResult:
    """Run a scenario with phase timing, then the bare loop for as many steps, in this process.

    A few control steps run first, untimed: numba compiles the row kernels on their first call in a fresh
    install (or loads them from its cache), some seconds once per process that would otherwise land in
    the first step's time (about 300 us on the mean of 10000 steps).
    """
    Simulation(load_scenario(path, [*overrides, "run.duration=0.05", "run.eval_window=[0.0, 0.05]"])).run()
    scenario = load_scenario(path, overrides)
    sim = Simulation(scenario)
    phase = sim.enable_phase_timing()
    # the QP controller's own counters: row assembly, QP (fill + solves); none for other controllers
    enable = getattr(sim.controller, "enable_timing", None)
    ctrl = enable() if callable(enable) else np.zeros(2)
    wall, floor, _ = interleaved_run(sim)
    result = RunResult(scene=sim.scene, trajectory=sim.trajectory, completed=True, wall_time=wall)
    n = max(1, sim.k)
    us = 1e6 / n
    phases = {name: float(phase[j] * us) for j, name in enumerate(sim.PHASES)}
    control = phases["control"]
    controller = {
        "barrier_assembly": float(ctrl[0] * us),
        "qp": float(ctrl[1] * us),
        "rest": float(control - (ctrl[0] + ctrl[1]) * us),
    }
    rec_us = 0.0
    if recording:
        import tempfile

        from hmas_mj.analysis.rundir import trajectory_arrays
        from hmas_mj.viz.recording import write_recording

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            write_recording(Path(tmp) / "run.rrd", trajectory_arrays(result), scenario.run.name)
            rec_us = (time.perf_counter() - t0) * us
    bare, parts = bare_loop(sim, n)
    parts["qp_warm_start"] = bare_loop(sim, n, warm=True)[1]["qp"]
    tr = sim.trajectory.arrays()
    solves = int(np.count_nonzero(tr["qp_iterations"] > 0))
    return BenchResult(
        scenario=scenario.run.name,
        agents=sim.n_agents,
        steps=n,
        sim_time=n * sim.dt,
        wall_time=wall,
        phases_us=phases,
        controller_us=controller,
        recording_us=rec_us,
        bare_us=bare,
        bare_parts_us=parts,
        qp_solves=solves,
        mj_step_us=floor,
        extra={"completed": sim.k == scenario.run.n_steps, "error": None},
    )


def report(r: BenchResult) -> str:
    """A plain-text table of one bench result."""
    lines = [
        f"scenario {r.scenario}: {r.agents} agents, {r.steps} control steps ({r.sim_time:.1f} s simulated)",
        f"  full loop      {r.step_us:9.1f} us/step   {r.real_time_factor:8.1f}x real time   "
        f"{r.step_us / r.agents:7.1f} us per agent-step",
    ]
    for name, v in r.phases_us.items():
        lines.append(f"    {name:<12} {v:9.1f} us  ({v / r.step_us:5.1%})")
        if name == "control":
            for part, w in r.controller_us.items():
                lines.append(f"      {part:<16} {w:9.1f} us")
    lines += [
        f"  recording      {r.recording_us:9.1f} us/step (run.rrd, after the run)",
        f"  bare loop      {r.bare_us:9.1f} us/step   (mj_step x substeps from the initial "
        f"state {r.bare_parts_us['physics']:.1f} us + one ProxSuite solve per agent "
        f"{r.bare_parts_us['qp']:.1f} us, as the controller solves; warm-started "
        f"{r.bare_parts_us['qp_warm_start']:.1f} us)",
        f"  full / bare    {r.ratio:9.2f}",
        f"  full / mj_step {r.over_mj_step:9.2f}   (the floor: the run's own mj_step calls alone, "
        f"{r.mj_step_us:.1f} us/step, replayed from its states)",
        f"  ProxSuite solves in the full loop: {r.qp_solves} ({r.qp_solves / (r.steps * r.agents):.1%} "
        f"of agent-steps; the rest took the exact fast path)",
    ]
    return "\n".join(lines)


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far [MiB]: the kernel's VmHWM where /proc has it.

    Not ru_maxrss on Linux: across fork and exec it keeps the parent's peak, so a small process started by a
    large one (a bench of one team per process, a test) reported the parent's memory.
    """
    import resource
    import sys
    from pathlib import Path

    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024  # kB
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024 * 1024) if sys.platform == "darwin" else rss / 1024  # (bytes on macOS, KiB elsewhere)


def scaling(paths: Sequence[str | Path], overrides: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Bench each scenario in a fresh process (so each peak RSS is its own); returns their dicts."""
    import json
    import subprocess
    import sys

    out = []
    for path in paths:
        code = (
            "import json, sys\n"
            "from hmas_mj.experiments.bench import bench, peak_rss_mib\n"
            "r = bench(sys.argv[1], sys.argv[2:], recording=False)\n"
            "d = r.as_dict(); d['peak_rss_mib'] = peak_rss_mib()\n"
            "print(json.dumps(d))\n"
        )
        proc = subprocess.run(
            [sys.executable, "-c", code, str(path), *overrides], capture_output=True, text=True, check=False
        )
        if proc.returncode != 0:
            raise RuntimeError(f"bench of {path} failed:\n{proc.stderr[-2000:]}")
        out.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return out


def scaling_report(rows: Sequence[dict[str, Any]]) -> str:
    base = rows[0]["per_agent_step_us"]
    lines = [
        "| scenario | agents | real-time factor | us per step | us per agent-step | vs the first | "
        "full / bare | full / mj_step | peak RSS [MiB] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['agents']} | {r['real_time_factor']:.1f}x | {r['step_us']:.0f} "
            f"| {r['per_agent_step_us']:.1f} | {r['per_agent_step_us'] / base:.2f} "
            f"| {r['full_over_bare']:.2f} | {r['full_over_mj_step']:.2f} | {r['peak_rss_mib']:.0f} |"
        )
    return "\n".join(lines)
