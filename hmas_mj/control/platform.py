"""What the control layer knows of the plant: a plain description, built by the simulator from the
compiled MuJoCo model (:meth:`hmas_mj.sim.platforms.PlatformGroup.spec`), so that controllers, the
design and the QP never touch MuJoCo themselves."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from hmas_mj.control.dynamics import LinearModel


@dataclass(frozen=True, eq=False)
class PlatformSpec:
    """One platform group: agents that share an airframe or vehicle model.

    Attributes:
        kind: ``uav`` or ``ugv``.
        drive: how the input reaches the body: ``torque`` (UAV pitch/roll torques), ``diff`` (a
            diff-drive UGV's look-ahead point, feedback-linearised) or ``holonomic`` (point acceleration).
        indices: (n,) positions of these agents in the scenario's agent order.
        input_limit: (n,) |u|_inf bound each agent's platform accepts (the scenario's, or less where the
            platform cannot deliver it) [rad/s^2 per F for UAVs, m/s^2 for UGVs].
        model: the linear model (22) or (30) the design uses.
        F: (n, 2) UAV input gains on pitch and roll [rad/s^2 per unit input]; zeros for UGVs.
        g: gravitational acceleration [m/s^2] (the UAVs' tilt-to-acceleration gain).
        lookahead: (n,) diff-drive UGVs' look-ahead distance l ahead of the axle [m]; None for others.
    """

    kind: Literal["uav", "ugv"]
    drive: Literal["torque", "diff", "holonomic"]
    indices: np.ndarray
    input_limit: np.ndarray
    model: LinearModel
    F: np.ndarray
    g: float
    lookahead: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.indices)


@dataclass(frozen=True, eq=False)
class Plant:
    """The scene as a controller sees it: its platform groups and the distances it must keep.

    Attributes:
        platforms: one spec per platform group, in the scene's order.
        safe_distances: (N, N) required distance between agents of the same layer [m]; NaN where they
            cannot meet (other layer, or the diagonal).
        obstacle_safe_distances: (N, K) required distance from each agent to each obstacle that shares
            its layer [m]; NaN elsewhere.
    """

    platforms: tuple[PlatformSpec, ...]
    safe_distances: np.ndarray
    obstacle_safe_distances: np.ndarray

    @property
    def n_agents(self) -> int:
        return int(self.safe_distances.shape[0])
