"""The step loop: one control step = named phases in a fixed order.

    read state -> comms -> observer -> controller -> actuators -> physics (substeps) -> record

Each phase is a method, so recording, metrics and later layers attach without touching control code.
The loop is deterministic: the same scenario (and seed) gives the same trajectory, bit for bit.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.controller import make_controller
from hmas_mj.control.dynamics import formation_initial_state, formation_matrices, leader_matrices, transition
from hmas_mj.control.interface import ControlRecord, Sensing
from hmas_mj.control.platform import Plant
from hmas_mj.cyber.comms import Channel, draw_clocks, tap
from hmas_mj.cyber.eavesdroppers import check_attackers
from hmas_mj.cyber.observer import make_observer
from hmas_mj.errors import NonFiniteError, Terminated
from hmas_mj.sim.disturbances import Wind
from hmas_mj.sim.encounters import resolve_encounters
from hmas_mj.sim.envelope import assess
from hmas_mj.sim.obstacle_sensing import ObstacleFilter, make_neighbour_filter, make_obstacle_filter
from hmas_mj.sim.obstacles import ObstacleMotions
from hmas_mj.sim.phases import PhasedLoop, hook_names
from hmas_mj.sim.physics_step import physics_phase
from hmas_mj.sim.platforms import PlatformGroup, make_groups
from hmas_mj.sim.scene import Scene, build_scene
from hmas_mj.sim.shapes import pose_bodies
from hmas_mj.sim.team_sensing import team_sensor
from hmas_mj.sim.trajectory import RunResult, StepSnapshot, Trajectory

__all__ = ["RunResult", "Simulation", "StepSnapshot", "Trajectory"]


_W = mujoco.mjtWarning
_BAD_STATE = (_W.mjWARN_BADQPOS, _W.mjWARN_BADQVEL, _W.mjWARN_BADQACC)


class Simulation(PhasedLoop):
    """A scenario's scene, state and per-step phases."""

    PHASES = ("read_state", "comms", "observe", "control", "actuate", "physics", "record")
    HOOKS = hook_names(PHASES)

    def __init__(self, scenario: Scenario, scene: Scene | None = None):
        scenario = resolve_encounters(scenario)  # (as written, from hmas_mj.config: drawn here)
        self.scenario = scenario
        self.scene = scene if scene is not None else build_scene(scenario)
        self.model = self.scene.model
        self.data = self.scene.make_data()
        self._bad_state = [self.data.warning[w] for w in _BAD_STATE]  # views: their counts stay current
        self.groups: list[PlatformGroup] = make_groups(self.model, scenario.agents, scenario.plant)
        # the substeps in one compiled call where every inner loop is compiled, else stepped from Python
        self.physics = physics_phase(self.model, self.data, self.groups)
        self.n_agents = len(scenario.agents)
        run = scenario.run
        self.dt = run.control_dt
        self.substeps = run.substeps
        # Reference systems, advanced exactly (transition matrices) at the control rate.
        A_eta, self.C_eta = leader_matrices(scenario.leader.omega)
        A_f, _ = formation_matrices(scenario.formation.omega)
        self._eta_step = transition(A_eta, self.dt)
        self._f_step = transition(A_f, self.dt)
        self.eta = np.array(scenario.leader.initial_state, dtype=float)
        self.f = np.array(
            [formation_initial_state(scenario.formation_radius(a), a.phase) for a in scenario.agents]
        )
        # Independent seeded streams (losses, mask noise, clocks, initial estimates, wind, sensing): the same
        # seed gives the same run; one stream's use does not shift another's (a child depends on its index).
        rng_loss, rng_noise, rng_clock, rng_init, rng_wind, rng_sense, rng_neigh, rng_attack = (
            np.random.default_rng(s) for s in np.random.SeedSequence(run.seed).spawn(8)
        )
        clocks = draw_clocks(scenario, rng_clock)
        self.channel = Channel(scenario, rng_loss, rng_noise, clocks, self._eta_step, rng_attack)
        self.wind = Wind.for_scene(scenario, self.model, rng_wind)
        n_obs = len(scenario.obstacles)
        self.obstacle_filter = make_obstacle_filter(scenario.sensing, n_obs, self.dt, rng_sense)
        self.neighbour_filter = make_neighbour_filter(scenario.sensing, self.n_agents, self.dt, rng_neigh)
        self.observer = make_observer(scenario, self.channel.sender, self.channel.receiver, self.eta, rng_init)
        self.eavesdropper, self.eavesdrop_edge = tap(scenario, self.channel)
        self._min_h = np.full(self.n_agents, np.inf)
        # The controller sees the scene as a plain description, never MuJoCo (hmas_mj.control.platform).
        self.plant = Plant(
            tuple(g.spec() for g in self.groups), self.scene.safe_distances, self.scene.obstacle_safe_distances
        )
        self.controller = make_controller(scenario, self.plant)
        check_attackers(scenario)  # plug-in eavesdroppers run after the run: a bad import path must not wait
        # Diff-drive rows (``wheel_rows``) and unicycle states (the backup gate) sensed only where asked for.
        wants, c = bool(getattr(self.controller, "wheel_rows", False)), scenario.controller
        gate = getattr(self.controller, "gate", None) is not None
        self.sensor = team_sensor(self.data, self.groups, c.yaw_rate_max if wants else None,
                                  c.yaw_rate_reverse_speed, gate)  # fmt: skip
        wire = bool(scenario.privacy.tapped) and self.observer.communicates  # the eavesdropped messages
        self.trajectory = Trajectory.allocate(run.n_steps, self.n_agents, len(scenario.obstacles),
                                              self.channel.sender.size, self.model.nq, wire=wire)  # fmt: skip
        self._pose_bodies = pose_bodies(self.model, scenario.agent_names)  # drawn in the recording
        self._pose_views = (self.data.qpos, self.data.xpos, self.data.xquat)  # (MjData's: views kept)
        self.k = 0
        self._init_phases()
        self._obstacles = np.zeros((len(scenario.obstacles), 5, 2))
        self._motions = ObstacleMotions(scenario.obstacles)
        self._move_obstacles(0.0)
        # Decided before the first step, from the scenario and the platforms' limits alone.
        self.envelope = assess(scenario, self.scene, self.groups)

    # ---- phases -------------------------------------------------------------------------------------

    def _read_state(self, snap: StepSnapshot) -> None:
        qpos, xpos, xquat = self._pose_views
        snap.qpos, snap.body_positions = qpos.copy(), xpos[self._pose_bodies]
        snap.body_quaternions = xquat[self._pose_bodies]
        snap.sensing, snap.positions = self.sensor.sense(self._obstacles)
        truth = self._obstacles[:, 0]
        snap.sensing = tracked(snap.sensing, self.obstacle_filter, self.neighbour_filter, truth)
        snap.states, snap.velocities = snap.sensing.states, snap.sensing.v
        snap.obstacle_positions = self._obstacle_pos
        snap.obstacle_velocities = self._obstacles[:, 1]

    def _comms(self, snap: StepSnapshot) -> None:
        if self.observer.communicates:
            snap.messages = self.channel.step(snap.t, self.eta, self.observer.eta_hat, self._min_h)

    def _observe(self, snap: StepSnapshot) -> None:
        snap.estimates, snap.eps = self.observer.update(self.eta, snap.messages)

    def _control(self, snap: StepSnapshot) -> None:
        n = self.n_agents
        zeta_hat, eps = np.empty((n, 6)), np.zeros((n, 6))  # (eta^_i, f_i); f_i is known exactly: eps 0
        zeta_hat[:, :4], zeta_hat[:, 4:] = snap.estimates, self.f
        eps[:, :4] = snap.eps
        t0 = time.perf_counter()
        snap.u, snap.control = self.controller.compute(snap.sensing, zeta_hat, eps)
        snap.u_qp = snap.u.copy()
        self._min_h = _threat_values(snap.control, self.scenario.privacy.threat_rows)  # next step's trigger
        snap.controller_time_us = (time.perf_counter() - t0) * 1e6

    def _actuate(self, snap: StepSnapshot) -> None:
        self.physics.command(snap.u)

    def _physics(self, snap: StepSnapshot) -> None:
        d = self.data
        self.wind.apply(d, snap.k * self.dt)  # t_k (the open-loop tests pass a bare step counter)
        # each substep: the inner loops, then step2 and step1 (as dm_control does), so that positions,
        # velocities and sensors stay current for the next phase
        finite = self.physics.step(self.substeps)
        # MuJoCo resets the state itself on a non-finite position, velocity or acceleration (its BADQPOS,
        # BADQVEL, BADQACC warnings) and goes on: a run that continued from there would be silently wrong.
        bad_qpos, bad_qvel, bad_qacc = self._bad_state
        if bad_qpos.number or bad_qvel.number or bad_qacc.number or not finite:
            raise NonFiniteError(f"the physics state is not finite after step {snap.k} (t = {snap.t:.2f} s)")
        self._move_obstacles((snap.k + 1) * self.dt)

    def _record(self, snap: StepSnapshot) -> None:
        tr, k = self.trajectory, snap.k
        tr.record(snap)
        if snap.messages is not None and self.eavesdropper is not None:
            j = self.eavesdropper.sender
            tr.eavesdrop_message[k] = self.eavesdropper.estimate(snap.messages.sent)
            tr.eavesdrop_private[k] = snap.estimates[j - 1]
            if self.eavesdrop_edge is not None:
                tr.eavesdrop_neighbour[k] = snap.messages.decoded[self.eavesdrop_edge]

    # ---- helpers --------------------------------------------------------------------------------------

    def _move_obstacles(self, t: float) -> None:
        """Kinematic obstacles: put each mocap body at its scripted position for time t [s]."""
        if not self.scenario.obstacles:
            self._obstacle_pos = np.zeros((0, 3))
            return
        self._obstacles = self._motions.at(t)
        self.data.mocap_pos[self.scene.obstacle_mocap, :2] = self._obstacles[:, 0]
        self._obstacle_pos = self.data.mocap_pos[self.scene.obstacle_mocap].copy()

    def effective_input_limits(self) -> np.ndarray:
        """(N,) the |u|_inf bound each agent's platform applies."""
        out = np.zeros(self.n_agents)
        for g in self.groups:
            out[g.indices] = g.input_limit
        return out

    def step(self) -> None:
        """Advance one control step through every phase (and the hooks around them, if any)."""
        snap = StepSnapshot(k=self.k, t=self.k * self.dt, eta=self.eta, f=self.f)
        self._run_phases(snap)
        # (record, last: the snapshot holds the state at t_k and the input applied over [t_k, t_k+1))
        self.eta = self._eta_step @ self.eta
        self.f = self.f @ self._f_step.T
        self.k += 1

    def run(
        self, progress: Callable[[int], None] | None = None, time_limit: float | None = None
    ) -> RunResult:
        """Run to the scenario's duration. Ctrl-C or an error stops cleanly with what was recorded.

        Args:
            progress: called with the step count after every control step.
            time_limit: wall-clock seconds [s] after which the run stops where it is, as failed with
                ``"stopped_by": "timeout"`` (a sweep's ``--timeout``); ``None``: no limit.
        """
        n = self.scenario.run.n_steps
        start = time.perf_counter()
        error: str | None = None
        interrupted = False
        stopped_by = None
        first: float | None = None  # [s] the run's first step: numba's one-time compile (or cache load)
        try:
            while self.k < n:
                self.step()
                if first is None:
                    first = time.perf_counter() - start
                if progress is not None:
                    progress(self.k)
                if time_limit is not None and time.perf_counter() - start > time_limit:
                    stopped_by = "timeout"
                    error = (
                        f"time limit of {time_limit:g} s reached at t = {self.k * self.dt:.2f} s "
                        f"of {self.scenario.run.duration:g} s"
                    )
                    break
        except (KeyboardInterrupt, Exception) as e:  # noqa: BLE001 - recorded, reported, run marked incomplete
            if (stop := _interruption(e)) is not None:
                interrupted, stopped_by = True, "terminate" if isinstance(stop, Terminated) else "interrupt"
            else:
                error = f"{type(e).__name__}: {e}"
        wall = time.perf_counter() - start
        return RunResult(
            scene=self.scene,
            trajectory=self.trajectory,
            completed=self.k == n and error is None and not interrupted,
            wall_time=wall,
            error=error,
            interrupted=interrupted,
            extra={**_counters(self), "stopped_by": stopped_by, "first_step_wall_time": first},
        )


def _interruption(e: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM behind e, if any: one that lands inside a numba-compiled call comes out as a
    SystemError ("returned a result with an exception set"), often several nested (one per compiled
    frame it unwinds), with the KeyboardInterrupt at the end of the chain."""
    seen: set[int] = set()
    while isinstance(e, SystemError) and id(e) not in seen:
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return e if isinstance(e, KeyboardInterrupt) else None


def _counters(sim: Simulation) -> dict[str, Any]:
    """The run's counters and verdicts for RunResult.extra (metrics.json reads them)."""
    return {
        "ugv_torque_saturated_substeps": _saturated(sim.groups, "ugv"),
        "uav_rotor_saturated_substeps": _saturated(sim.groups, "uav"),
        "ugv_traction_control_substeps": sum(g.traction_substeps for g in sim.groups),
        "effective_input_limits": sim.effective_input_limits(),
        "psi_checks": 0,
        "psi_negative": 0,
        "repoled": 0,
        "barrier_rows_dropped": 0,
        # a controller may report counters of its own (the QP controller: ECBF rows, dropped rows)
        **(sim.controller.stats() if callable(getattr(sim.controller, "stats", None)) else {}),
        "envelope": sim.envelope.to_dict(),
        "obstacle_sensing": None if sim.obstacle_filter is None else sim.obstacle_filter.summary(),
        "neighbour_sensing": None if sim.neighbour_filter is None else sim.neighbour_filter.summary(),
        "channel_security": sim.channel.security_summary(),
        "privacy_accounting": getattr(sim.channel.masker, "accounting", None),
    }


def _saturated(groups: list[PlatformGroup], kind: str) -> int:
    """Physics steps in which a platform of this kind scaled its actuators down (UGV wheel torques, UAV
    rotors), summed over its groups."""
    return sum(g.saturated_substeps for g in groups if g.kind == kind)


def _threat_values(rec: ControlRecord, rows: str) -> np.ndarray:
    """(N,) the barrier values the threat trigger reads (``privacy.threat_rows``): the obstacles' rows alone
    for ``"obstacles"`` where the controller kept them (a plug-in's record may not), else every row's."""
    return rec.min_h_obstacle if rows == "obstacles" and rec.min_h_obstacle is not None else rec.min_h


def tracked(s: Sensing, obstacles: ObstacleFilter | None, neighbours: ObstacleFilter | None,
            truth: np.ndarray) -> Sensing:  # fmt: skip
    """The step's sensing with the filters' tracks in place of the script (imperfect sensing): the
    obstacles' estimate from their (K, 2) true positions ``truth`` and, with ``sensing.neighbours =
    "measured"``, the agents' own, each with its robust margins (hmas_mj.sim.obstacle_sensing)."""
    if obstacles is not None:
        est, grow = obstacles.step(truth, s.p)
        margin = obstacles.speed_margin
        s = dataclasses.replace(s, obstacles=est, obstacle_inflation=grow, obstacle_speed_margin=margin)
    if neighbours is not None:
        est, grow = neighbours.step(s.p, s.p)
        margin = neighbours.speed_margin
        s = dataclasses.replace(s, neighbours=est, neighbour_inflation=grow, neighbour_speed_margin=margin)
    return s
