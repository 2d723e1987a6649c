"""The step loop: one control step = named phases in a fixed order.

    read state -> comms -> observer -> controller -> actuators -> physics (substeps) -> record

Each phase is a method, so recording, metrics and later layers attach without touching control code.
The loop is deterministic: the same scenario (and seed) gives the same trajectory, bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import mujoco
import numpy as np

from hmas_mj.agents import DiffUgvGroup, PlatformGroup, UavGroup, make_groups
from hmas_mj.comms import Channel, Eavesdropper, Messages
from hmas_mj.controller import ControlRecord, Sensing, make_controller
from hmas_mj.dynamics import formation_initial_state, formation_matrices, leader_matrices, transition
from hmas_mj.envelope import assess
from hmas_mj.errors import NonFiniteError, Terminated
from hmas_mj.observer import DistributedObserver, TrueLeaderObserver
from hmas_mj.obstacles import obstacle_derivatives
from hmas_mj.scenario import Scenario
from hmas_mj.scene import Scene, build_scene


@dataclass
class Trajectory:
    """Per-control-step arrays (see README, "Outputs", for every field and its unit)."""

    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    references: np.ndarray
    inputs: np.ndarray
    u_qp: np.ndarray
    leader: np.ndarray
    estimates: np.ndarray
    obstacle_positions: np.ndarray
    obstacle_velocities: np.ndarray
    u_nominal: np.ndarray
    qp_status: np.ndarray
    qp_iterations: np.ndarray
    qp_slack: np.ndarray
    qp_soft_slack: np.ndarray
    barrier_active: np.ndarray
    barrier_min_h: np.ndarray
    qp_solve_time_us: np.ndarray
    head_on_offset: np.ndarray
    controller_time_us: np.ndarray
    attitudes: np.ndarray
    mask_norms: np.ndarray
    packets_lost: np.ndarray
    threat_open: np.ndarray
    eavesdrop_message: np.ndarray
    eavesdrop_private: np.ndarray
    eavesdrop_neighbour: np.ndarray
    wire_sent: np.ndarray
    wire_decoded: np.ndarray
    qpos: np.ndarray
    steps: int = 0  # how many rows are filled

    @classmethod
    def allocate(
        cls, n_steps: int, n_agents: int, n_obstacles: int, n_edges: int = 0, nq: int = 0, wire: bool = False
    ) -> Trajectory:
        """Zeroed arrays; ``wire`` also keeps every sent and decoded message (for the eavesdroppers)."""
        T, N, K, E = n_steps, n_agents, n_obstacles, n_edges
        return cls(
            time=np.zeros(T),
            positions=np.zeros((T, N, 3)),
            velocities=np.zeros((T, N, 2)),
            references=np.zeros((T, N, 2)),
            inputs=np.zeros((T, N, 2)),
            u_qp=np.zeros((T, N, 2)),
            leader=np.zeros((T, 4)),
            estimates=np.zeros((T, N, 4)),
            obstacle_positions=np.zeros((T, K, 3)),
            obstacle_velocities=np.zeros((T, K, 2)),
            u_nominal=np.zeros((T, N, 2)),
            qp_status=np.zeros((T, N), dtype=np.int8),
            qp_iterations=np.zeros((T, N), dtype=np.int32),
            qp_slack=np.zeros((T, N)),
            qp_soft_slack=np.zeros((T, N)),
            barrier_active=np.zeros((T, N), dtype=np.int16),
            barrier_min_h=np.zeros((T, N)),
            qp_solve_time_us=np.zeros((T, N)),
            head_on_offset=np.zeros((T, N, 2)),
            controller_time_us=np.zeros(T),
            attitudes=np.zeros((T, N, 2)),
            mask_norms=np.zeros((T, N + 1)),
            packets_lost=np.zeros((T, E), dtype=bool),
            threat_open=np.zeros((T, N), dtype=bool),
            eavesdrop_message=np.full((T, 4), np.nan),
            eavesdrop_private=np.full((T, 4), np.nan),
            eavesdrop_neighbour=np.full((T, 4), np.nan),
            wire_sent=np.zeros((T, N + 1 if wire else 0, 4)),
            wire_decoded=np.zeros((T, E if wire else 0, 4)),
            qpos=np.zeros((T, nq)),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled rows of every per-step array."""
        return {f.name: getattr(self, f.name)[: self.steps] for f in fields(self) if f.name != "steps"}


@dataclass
class StepSnapshot:
    """What one control step saw and did (filled phase by phase)."""

    k: int = 0
    t: float = 0.0
    eta: np.ndarray | None = None  # true leader state at t
    f: np.ndarray | None = None  # (N, 2) formation states at t
    states: list[np.ndarray] = field(default_factory=list)
    positions: np.ndarray | None = None
    velocities: np.ndarray | None = None
    estimates: np.ndarray | None = None
    u: np.ndarray | None = None
    u_qp: np.ndarray | None = None  # the controller's output before the platforms clip it
    obstacle_positions: np.ndarray | None = None
    obstacle_velocities: np.ndarray | None = None
    sensing: Sensing | None = None
    messages: Messages | None = None
    eps: np.ndarray | None = None
    control: ControlRecord | None = None
    controller_time_us: float = 0.0
    qpos: np.ndarray | None = None


@dataclass
class RunResult:
    scene: Scene
    trajectory: Trajectory
    completed: bool
    wall_time: float
    error: str | None = None
    interrupted: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


_W = mujoco.mjtWarning
_BAD_STATE = (_W.mjWARN_BADQPOS, _W.mjWARN_BADQVEL, _W.mjWARN_BADQACC)


class Simulation:
    """A scenario's scene, state and per-step phases."""

    def __init__(self, scenario: Scenario, scene: Scene | None = None):
        self.scenario = scenario
        self.scene = scene if scene is not None else build_scene(scenario)
        self.model = self.scene.model
        self.data = self.scene.make_data()
        self.groups: list[PlatformGroup] = make_groups(self.model, scenario.agents)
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
        # Independent seeded streams (losses, mask noise, clocks, initial estimates): the same seed gives
        # the same run, and one stream's use does not shift another's.
        rng_loss, rng_noise, rng_clock, rng_init = (
            np.random.default_rng(s) for s in np.random.SeedSequence(run.seed).spawn(4)
        )
        tau = scenario.comms.clock_offset
        clocks = (
            np.concatenate([[0.0], rng_clock.uniform(-tau, tau, self.n_agents)])
            if tau > 0
            else np.zeros(self.n_agents + 1)
        )
        self.channel = Channel(scenario, rng_loss, rng_noise, clocks, self._eta_step)
        if scenario.observer.kind == "distributed":
            std_p, std_v = scenario.observer.initial_error_std
            std = np.array([std_p, std_p, std_v, std_v])
            initial = self.eta + rng_init.normal(size=(self.n_agents, 4)) * std
            self.observer = DistributedObserver(
                scenario.leader.omega,
                scenario.observer.gain,
                self.channel.sender,
                self.channel.receiver,
                self.n_agents,
                self.dt,
                initial,
            )
        else:
            self.observer = TrueLeaderObserver(self.n_agents)
        names = list(scenario.agent_names)
        self.eavesdropper: Eavesdropper | None = None
        self.eavesdrop_edge: int | None = None
        if scenario.privacy.eavesdrop is not None:
            j = names.index(scenario.privacy.eavesdrop) + 1
            self.eavesdropper = Eavesdropper(j)
            out = np.nonzero(self.channel.sender == j)[0]
            # The legitimate neighbour compared with the attacker: the tapped agent's first receiver.
            self.eavesdrop_edge = int(out[np.argmin(self.channel.receiver[out])]) if out.size else None
        self._min_h = np.full(self.n_agents, np.inf)
        self.controller = make_controller(scenario, self.scene, self.groups)
        self._check_attackers()
        self._wheel_rows = bool(getattr(self.controller, "wheel_rows", False))
        self.trajectory = Trajectory.allocate(
            run.n_steps,
            self.n_agents,
            len(scenario.obstacles),
            self.channel.sender.size,
            self.model.nq,
            wire=bool(scenario.privacy.tapped) and isinstance(self.observer, DistributedObserver),
        )
        self.k = 0
        self._phases = tuple(getattr(self, f"_{name}") for name in self.PHASES)
        self._hooks: dict[str, list[Callable[[Simulation, StepSnapshot], None]]] = {}
        self.phase_times: np.ndarray | None = None
        self._obstacles = np.zeros((len(scenario.obstacles), 5, 2))
        self._move_obstacles(0.0)
        # Decided before the first step, from the scenario and the platforms' limits alone.
        self.envelope = assess(scenario, self.scene, self.groups)

    def _check_attackers(self) -> None:
        """Build every plug-in eavesdropper now: they run after the run, a bad import path must not wait."""
        p = self.scenario.privacy
        plugins = [a for a in p.attackers if ":" in a]
        if p.tapped and plugins:
            from hmas_mj.eavesdroppers import make_attacker, public_knowledge

            public = public_knowledge(self.scenario)
            for name in plugins:
                make_attacker(name, public)

    # ---- phases -------------------------------------------------------------------------------------

    def _read_state(self, snap: StepSnapshot) -> None:
        d = self.data
        snap.qpos = d.qpos.copy()
        snap.states = [g.read(d) for g in self.groups]
        n = self.n_agents
        snap.positions = np.empty((n, 3))
        snap.velocities = np.empty((n, 2))
        theta, q = np.zeros((n, 2)), np.zeros((n, 2))
        for g, x in zip(self.groups, snap.states, strict=True):
            snap.positions[g.indices] = g.positions(d)
            snap.velocities[g.indices] = x[:, 2:4]
            if isinstance(g, UavGroup):
                theta[g.indices], q[g.indices] = x[:, 4:6], x[:, 6:8]
        snap.obstacle_positions = self._obstacle_pos
        snap.obstacle_velocities = self._obstacles[:, 1]
        drive_rows = None
        if self._wheel_rows:
            wa, wb = np.zeros((n, 6, 2)), np.ones((n, 6))
            c = self.scenario.controller
            for g in self.groups:
                if isinstance(g, DiffUgvGroup):
                    wa[g.indices], wb[g.indices] = g.drive_rows(d, c.yaw_rate_max)
            drive_rows = (wa, wb)
        snap.sensing = Sensing(
            snap.states, snap.positions[:, :2], snap.velocities, theta, q, self._obstacles, drive_rows
        )

    def _comms(self, snap: StepSnapshot) -> None:
        if isinstance(self.observer, DistributedObserver):
            snap.messages = self.channel.step(snap.t, self.eta, self.observer.eta_hat, self._min_h)

    def _observe(self, snap: StepSnapshot) -> None:
        if snap.messages is None:  # the true-leader observer: exact, so it obeys A^eta (eps = 0)
            snap.estimates = self.observer.update(self.eta)
            snap.eps = np.zeros_like(snap.estimates)
        else:
            snap.estimates, snap.eps = self.observer.update(snap.messages.decoded)

    def _control(self, snap: StepSnapshot) -> None:
        zeta_hat = np.hstack([snap.estimates, self.f])
        eps = np.hstack([snap.eps, np.zeros_like(self.f)])  # f_i is known exactly
        t0 = time.perf_counter()
        snap.u, snap.control = self.controller.compute(snap.sensing, zeta_hat, eps)
        snap.u_qp = snap.u.copy()
        self._min_h = snap.control.min_h  # the threat trigger of the next step's masks
        snap.controller_time_us = (time.perf_counter() - t0) * 1e6

    def _actuate(self, snap: StepSnapshot) -> None:
        for g in self.groups:
            snap.u[g.indices] = g.command(self.data, snap.u[g.indices])

    def _physics(self, snap: StepSnapshot) -> None:
        m, d = self.model, self.data
        for _ in range(self.substeps):
            for g in self.groups:
                g.substep(d)
            # step2 then step1 (as dm_control does): positions, velocities and sensors stay current.
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
        # MuJoCo resets the state itself on a non-finite position, velocity or acceleration (its BADQPOS,
        # BADQVEL, BADQACC warnings) and goes on: a run that continued from there would be silently wrong.
        if any(d.warning[w].number for w in _BAD_STATE) or not (
            np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
        ):
            raise NonFiniteError(f"the physics state is not finite after step {snap.k} (t = {snap.t:.2f} s)")
        self._move_obstacles((snap.k + 1) * self.dt)

    def _record(self, snap: StepSnapshot) -> None:
        tr, k = self.trajectory, snap.k
        tr.time[k] = snap.t
        tr.positions[k] = snap.positions
        tr.velocities[k] = snap.velocities
        tr.references[k] = snap.eta[:2] + snap.f
        tr.inputs[k] = snap.u
        tr.u_qp[k] = snap.u_qp
        tr.leader[k] = snap.eta
        tr.estimates[k] = snap.estimates
        tr.obstacle_positions[k] = snap.obstacle_positions
        tr.obstacle_velocities[k] = snap.obstacle_velocities
        c = snap.control
        tr.u_nominal[k] = c.u_nominal
        tr.qp_status[k] = c.status
        tr.qp_iterations[k] = c.iterations
        tr.qp_slack[k] = c.slack
        tr.qp_soft_slack[k] = c.soft_slack
        tr.barrier_active[k] = c.active_rows
        tr.barrier_min_h[k] = c.min_h
        tr.qp_solve_time_us[k] = c.solve_time_us
        tr.head_on_offset[k] = c.offset
        tr.controller_time_us[k] = snap.controller_time_us
        tr.attitudes[k] = snap.sensing.theta
        tr.qpos[k] = snap.qpos  # the full MuJoCo pose at t_k: what `hmas-mj render` replays
        msg = snap.messages
        if msg is not None:
            tr.mask_norms[k] = np.linalg.norm(msg.masks, axis=1)
            tr.packets_lost[k] = msg.lost
            tr.threat_open[k] = msg.threat_open
            if tr.wire_sent.shape[1]:
                tr.wire_sent[k] = msg.sent
                tr.wire_decoded[k] = msg.decoded
            if self.eavesdropper is not None:
                j = self.eavesdropper.sender
                tr.eavesdrop_message[k] = self.eavesdropper.estimate(msg.sent)
                tr.eavesdrop_private[k] = snap.estimates[j - 1]
                if self.eavesdrop_edge is not None:
                    tr.eavesdrop_neighbour[k] = msg.decoded[self.eavesdrop_edge]
        tr.steps = k + 1

    # ---- helpers --------------------------------------------------------------------------------------

    def _move_obstacles(self, t: float) -> None:
        """Kinematic obstacles: put each mocap body at its scripted position for time t [s]."""
        if not self.scenario.obstacles:
            self._obstacle_pos = np.zeros((0, 3))
            return
        self._obstacles = obstacle_derivatives(self.scenario.obstacles, t)
        self.data.mocap_pos[self.scene.obstacle_mocap, :2] = self._obstacles[:, 0]
        self._obstacle_pos = self.data.mocap_pos[self.scene.obstacle_mocap].copy()

    def effective_input_limits(self) -> np.ndarray:
        """(N,) the |u|_inf bound each agent's platform applies."""
        out = np.zeros(self.n_agents)
        for g in self.groups:
            out[g.indices] = g.input_limit
        return out

    def _extra(self) -> dict[str, Any]:
        return {
            "ugv_torque_saturated_substeps": sum(getattr(g, "saturated_substeps", 0) for g in self.groups),
            "ugv_traction_control_substeps": sum(getattr(g, "traction_substeps", 0) for g in self.groups),
            "effective_input_limits": self.effective_input_limits(),
            "psi_checks": getattr(self.controller, "psi_checks", 0),
            "psi_negative": getattr(self.controller, "psi_negative", 0),
            "barrier_rows_dropped": getattr(getattr(self.controller, "neighbours", None), "dropped", 0),
            "envelope": self.envelope.to_dict(),
        }

    PHASES = ("read_state", "comms", "observe", "control", "actuate", "physics", "record")
    HOOKS = tuple(f"{when}_{name}" for name in PHASES for when in ("before", "after"))

    def add_hook(self, name: str, fn: Callable[[Simulation, StepSnapshot], None]) -> None:
        """Call ``fn(sim, snap)`` before or after a phase of every step (``"after_control"``, ...).

        ``snap`` is the step's :class:`StepSnapshot` (time ``t`` [s], step ``k``, and what the phases so
        far have put on it: ``positions``, ``estimates``, ``u``, ``u_qp``, ``control``, ...); a hook may
        read anything and log it, and whatever it changes on ``snap`` or ``sim`` the next phases see.
        Hooks of one name run in the order they were added.

        Raises:
            ValueError: ``name`` is not one of :attr:`HOOKS`.
        """
        if name not in self.HOOKS:
            raise ValueError(f"unknown hook '{name}'; hooks are {', '.join(self.HOOKS)}")
        self._hooks.setdefault(name, []).append(fn)

    def enable_phase_timing(self) -> np.ndarray:
        """Accumulate wall time [s] per phase (in ``PHASES`` order) into the returned array, from now on."""
        self.phase_times = np.zeros(len(self.PHASES))
        return self.phase_times

    def step(self) -> None:
        """Advance one control step through every phase (and the hooks around them, if any)."""
        snap = StepSnapshot(k=self.k, t=self.k * self.dt, eta=self.eta, f=self.f)
        if self._hooks:
            hooks = self._hooks
            for name, phase in zip(self.PHASES, self._phases, strict=True):
                for fn in hooks.get(f"before_{name}", ()):
                    fn(self, snap)
                phase(snap)
                for fn in hooks.get(f"after_{name}", ()):
                    fn(self, snap)
        elif self.phase_times is None:
            for phase in self._phases:
                phase(snap)
        else:
            clock, acc = time.perf_counter, self.phase_times
            for j, phase in enumerate(self._phases):
                t0 = clock()
                phase(snap)
                acc[j] += clock() - t0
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
        try:
            while self.k < n:
                self.step()
                if progress is not None:
                    progress(self.k)
                if time_limit is not None and time.perf_counter() - start > time_limit:
                    stopped_by = "timeout"
                    error = (
                        f"time limit of {time_limit:g} s reached at t = {self.k * self.dt:.2f} s "
                        f"of {self.scenario.run.duration:g} s"
                    )
                    break
        except KeyboardInterrupt as e:
            interrupted = True
            stopped_by = "terminate" if isinstance(e, Terminated) else "interrupt"
        except Exception as e:  # noqa: BLE001 - recorded, reported, and the run marked incomplete
            error = f"{type(e).__name__}: {e}"
        wall = time.perf_counter() - start
        return RunResult(
            scene=self.scene,
            trajectory=self.trajectory,
            completed=self.k == n and error is None and not interrupted,
            wall_time=wall,
            error=error,
            interrupted=interrupted,
            extra={**self._extra(), "stopped_by": stopped_by},
        )
