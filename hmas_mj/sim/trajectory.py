"""What a run produces, step by step: the per-step arrays (:class:`Trajectory`), one step's working
record (:class:`StepSnapshot`) and the finished run (:class:`RunResult`). Plain numpy: reading a run needs
no MuJoCo."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from hmas_mj.control.interface import ControlRecord, Sensing
from hmas_mj.cyber.comms import Messages

if TYPE_CHECKING:
    from hmas_mj.sim.scene import Scene


@dataclass
class Trajectory:
    """Per-control-step arrays (see docs/outputs.md, for every field and its unit)."""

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
    body_positions: np.ndarray
    body_quaternions: np.ndarray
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
            # float32 (7 digits: 2e-6 m at 20 m) wherever neither safety, the input limits nor privacy
            # are judged by the array (positions, inputs, u_qp, estimates stay float64): less memory.
            velocities=np.zeros((T, N, 2), dtype=np.float32),
            references=np.zeros((T, N, 2), dtype=np.float32),
            inputs=np.zeros((T, N, 2)),
            u_qp=np.zeros((T, N, 2)),
            leader=np.zeros((T, 4)),
            estimates=np.zeros((T, N, 4)),  # float64: the private values the privacy metrics judge by
            obstacle_positions=np.zeros((T, K, 3)),
            obstacle_velocities=np.zeros((T, K, 2)),
            u_nominal=np.zeros((T, N, 2), dtype=np.float32),
            qp_status=np.zeros((T, N), dtype=np.int8),
            qp_iterations=np.zeros((T, N), dtype=np.int32),
            qp_slack=np.zeros((T, N), dtype=np.float32),
            qp_soft_slack=np.zeros((T, N), dtype=np.float32),
            barrier_active=np.zeros((T, N), dtype=np.int16),
            barrier_min_h=np.zeros((T, N)),
            qp_solve_time_us=np.zeros((T, N), dtype=np.float32),
            head_on_offset=np.zeros((T, N, 2), dtype=np.float32),
            controller_time_us=np.zeros(T, dtype=np.float32),
            attitudes=np.zeros((T, N, 2), dtype=np.float32),
            mask_norms=np.zeros((T, N + 1), dtype=np.float32),
            packets_lost=np.zeros((T, E), dtype=bool),
            threat_open=np.zeros((T, N), dtype=bool),
            eavesdrop_message=np.full((T, 4), np.nan),
            eavesdrop_private=np.full((T, 4), np.nan),
            eavesdrop_neighbour=np.full((T, 4), np.nan),
            wire_sent=np.zeros((T, N + 1 if wire else 0, 4)),
            wire_decoded=np.zeros((T, E if wire else 0, 4)),
            # float32: for drawing (the replay renders qpos; 2e-6 m and 1e-7 rad are far below a pixel)
            qpos=np.zeros((T, nq), dtype=np.float32),
            body_positions=np.zeros((T, N, 3), dtype=np.float32),
            body_quaternions=np.zeros((T, N, 4), dtype=np.float32),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled rows of every per-step array."""
        return {f.name: getattr(self, f.name)[: self.steps] for f in fields(self) if f.name != "steps"}

    def record(self, snap: StepSnapshot) -> None:
        """Enter step ``snap.k`` (the eavesdropper's columns are the run loop's to fill)."""
        k = snap.k
        plan = self.__dict__.get("_plan")
        if plan is None:
            plan = self._plan = self._copy_plan()
        from_snapshot, from_control = plan
        for row, attr in from_snapshot:
            row[k] = getattr(snap, attr)
        control = snap.control
        for row, attr in from_control:
            row[k] = getattr(control, attr)
        np.add(snap.eta[:2], snap.f, out=self.references[k])  # (cast to the row's float32 as it is stored)
        self.attitudes[k] = snap.sensing.theta
        msg = snap.messages
        if msg is not None:
            m = msg.masks
            self.mask_norms[k] = np.sqrt(np.add.reduce(m * m, axis=1))  # np.linalg.norm's own arithmetic
            self.packets_lost[k] = msg.lost
            self.threat_open[k] = msg.threat_open
            if self.wire_sent.shape[1]:
                self.wire_sent[k] = msg.sent
                self.wire_decoded[k] = msg.decoded
        self.steps = k + 1

    def _copy_plan(self) -> tuple[tuple[tuple[np.ndarray, str], ...], ...]:
        """(array, attribute) of every field :meth:`record` copies, the empty ones left out (no obstacles:
        nothing to copy, and a step copies two dozen arrays). Made at the first :meth:`record`: a field
        replaced by another array after that is not written."""

        def plan(pairs: tuple[tuple[str, str], ...]) -> tuple[tuple[np.ndarray, str], ...]:
            arrays = ((getattr(self, name), attr) for name, attr in pairs)
            return tuple((a, attr) for a, attr in arrays if a.size)

        return plan(_FROM_SNAPSHOT), plan(_FROM_CONTROL)


# Trajectory field <- StepSnapshot attribute (qpos: the full MuJoCo pose at t_k, what `hmas-mj render` replays)
_FROM_SNAPSHOT = (
    ("time", "t"), ("positions", "positions"), ("velocities", "velocities"), ("inputs", "u"),
    ("u_qp", "u_qp"), ("leader", "eta"), ("estimates", "estimates"), ("obstacle_positions", "obstacle_positions"),
    ("obstacle_velocities", "obstacle_velocities"), ("controller_time_us", "controller_time_us"), ("qpos", "qpos"),
    ("body_positions", "body_positions"), ("body_quaternions", "body_quaternions"),
)  # fmt: skip
# Trajectory field <- ControlRecord attribute
_FROM_CONTROL = (
    ("u_nominal", "u_nominal"), ("qp_status", "status"), ("qp_iterations", "iterations"), ("qp_slack", "slack"),
    ("qp_soft_slack", "soft_slack"), ("barrier_active", "active_rows"), ("barrier_min_h", "min_h"),
    ("qp_solve_time_us", "solve_time_us"), ("head_on_offset", "offset"),
)  # fmt: skip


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
    body_positions: np.ndarray | None = None  # (N, 3) world position of each agent's pose body
    body_quaternions: np.ndarray | None = None  # (N, 4) its orientation (w, x, y, z)


@dataclass
class RunResult:
    """A finished (or stopped) run: its scene, trajectory and how it ended (``extra``: counters and the
    design-envelope verdict, see :meth:`hmas_mj.sim.runner.Simulation.run`)."""

    scene: Scene
    trajectory: Trajectory
    completed: bool
    wall_time: float
    error: str | None = None
    interrupted: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
