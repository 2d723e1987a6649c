"""What passes between the run loop and a controller each control step: the measurements in
(:class:`Sensing`), the inputs and a :class:`ControlRecord` out, and the :class:`Controller` protocol a
built-in or plug-in controller meets."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from hmas_mj.control.qp import QpResult


@dataclass
class ControlRecord:
    """What the controller did in one step, per agent (scenario order)."""

    u_nominal: np.ndarray  # (N, 2)
    status: np.ndarray  # (N,) QP_SOLVED, QP_FALLBACK, QP_FAILED (-1 for the nominal controller)
    iterations: np.ndarray  # (N,)
    slack: np.ndarray  # (N,) CLF slack delta
    soft_slack: np.ndarray  # (N,) barrier-softening slack of the fallback (0 otherwise)
    active_rows: np.ndarray  # (N,) barrier rows binding at the solution
    min_h: np.ndarray  # (N,) smallest barrier value h over the agent's rows [m^2] (inf without rows)
    solve_time_us: np.ndarray  # (N,) time inside ProxSuite (update + solve) [us]
    offset: np.ndarray  # (N, 2) head-on target shift [m]
    # (N,) smallest h over the agent's obstacle rows alone [m^2] (inf without), for ``privacy.threat_rows =
    # "obstacles"``; None (as :meth:`start` leaves it): not kept, and the threat trigger reads ``min_h``
    min_h_obstacle: np.ndarray | None = None

    @classmethod
    def start(cls, u_nominal: np.ndarray, status: int, offset: np.ndarray) -> ControlRecord:
        """A record for a step before any QP is solved: no slack, no rows, no solver time."""
        n = u_nominal.shape[0]
        status_, min_h = np.empty(n, int), np.empty(n)
        status_.fill(status)
        min_h.fill(np.inf)
        z, zi = np.zeros(n), np.zeros(n, int)  # (a copy costs less than a new array)
        return cls(
            u_nominal.copy(),
            status_,
            zi,
            z,
            z.copy(),
            zi.copy(),
            min_h,
            z.copy(),
            offset.copy(),
        )

    def put(self, i: int, res: QpResult) -> None:
        """Enter agent i's solve."""
        self.status[i], self.iterations[i] = res.status, res.iterations
        self.slack[i], self.soft_slack[i] = res.slack, res.soft_slack
        self.active_rows[i], self.solve_time_us[i] = res.active_barriers, res.solver_us


@dataclass
class Sensing:
    """What the controllers measure this step (all from MuJoCo state or the obstacles' scripted motion).

    Attributes:
        states: per platform group, the (n, state_dim) linear states.
        p, v: (N, 2) every agent's output-point position [m] and velocity [m/s].
        theta, q: (N, 2) UAV tilt angles [rad] and rates [rad/s] (zero rows for UGVs).
        obstacles: (K, 5, 2) obstacle position and its first four time derivatives (the scripted motion,
            or a filter's estimate under imperfect sensing: hmas_mj.sim.obstacle_sensing).
        drive_rows: the diff-drive UGVs' wheel-torque and yaw-rate limits as rows on u (zero rows for other
            agents), when ``controller.wheel_torque_rows`` is on
            (:meth:`hmas_mj.sim.platforms.DiffUgvGroup.drive_rows`).
    """

    states: list[np.ndarray]
    p: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    obstacles: np.ndarray
    drive_rows: tuple[np.ndarray, np.ndarray] | None = None  # (N, 6, 2), (N, 6) diff UGV drive rows
    obstacle_inflation: np.ndarray | None = None  # (K,) [m] added to each obstacle's barrier distance
    # (K,) [m/s] how much faster than estimated each obstacle may close in on an agent (sensing.robust)
    obstacle_speed_margin: np.ndarray | None = None
    # sensing.neighbours = "measured": (N, 5, 2) each agent's motion as its neighbours estimate it (position,
    # velocity, acceleration with the "ca" filter, then zeros) and (N,) [m] added to its pairs' distance
    neighbours: np.ndarray | None = None
    neighbour_inflation: np.ndarray | None = None
    neighbour_speed_margin: np.ndarray | None = None  # (N,) [m/s], as obstacle_speed_margin
    # (N, 3) diff-drive UGVs' heading [rad], forward speed [m/s] and yaw rate [rad/s] (zero rows for others)
    unicycle: np.ndarray | None = None


class Controller(Protocol):
    """What the run loop asks of a controller (the built-in ones, or a plug-in named by its import path in
    ``controller.kind = "package.module:Name"``).

    It is built once per run as ``Name(scenario, plant)``, with the scene as a plain
    :class:`hmas_mj.control.platform.Plant` (platform groups and required distances), and asked every
    control step for every agent's input. ``compute`` gets the step's :class:`Sensing` (positions,
    velocities, tilts, obstacle motion, drive rows), the estimated reference state zeta^ = (eta^_i, f_i)
    per agent (N, 6) and the observer's correction eps (N, 6); it returns the (N, 2) inputs in each
    platform's units (a UAV's normalised torques, a UGV's point acceleration [m/s^2]; the platforms clip
    them to their limits) and a :class:`ControlRecord` (:meth:`ControlRecord.start` gives one for a
    controller without a QP).

    Two members are optional: ``wheel_rows = True`` asks the run loop for the diff-drive UGVs' drive rows
    in :attr:`Sensing.drive_rows`, and ``stats()`` returns counters (``{name: int}``) that the run's
    metrics report (the QP controller's ``psi_checks``, ``psi_negative``, ``barrier_rows_dropped``).
    """

    def compute(
        self, sense: Sensing, zeta_hat: np.ndarray, eps: np.ndarray
    ) -> tuple[np.ndarray, ControlRecord]: ...
