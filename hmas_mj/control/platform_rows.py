"""The platform rows of an agent's QP: a UAV's tilt limits (errata 13), a diff-drive UGV's wheel torques
and yaw rate (``controller.wheel_torque_rows``), six row slots per agent."""

from __future__ import annotations

import numpy as np

from hmas_mj.config.scenario import ControllerConfig
from hmas_mj.control.interface import Sensing
from hmas_mj.control.limits import AgentLimits
from hmas_mj.control.qp_kernels import platform_rows


class PlatformRows:
    """Builds each step's (N, 6, 2) coefficients and (N, 6) right-hand sides."""

    def __init__(self, cfg: ControllerConfig, lim: AgentLimits):
        self.cfg = cfg
        self.lim = lim
        n = lim.n
        # Tilt rows: +-F_axis on u_axis (static), and the most |F u| can reach.
        self._tilt_A = np.zeros((n, 6, 2))  # a UAV's 4 tilt rows (the diff UGVs' 6 drive rows come per step)
        for axis in range(2):
            self._tilt_A[:, 2 * axis, axis] = lim.F[:, axis]
            self._tilt_A[:, 2 * axis + 1, axis] = -lim.F[:, axis]
        self._tilt_reach = np.abs(self._tilt_A).sum(axis=2) * lim.u_max[:, None]
        self.wheel_rows = (
            cfg.wheel_torque_rows and cfg.barrier_limits == "platform" and bool(lim.is_diff.any())
        )
        self._no_drive = (np.zeros((0, 6, 2)), np.zeros((0, 6)))
        # rows each agent's QP holds: 4 tilt rows per UAV, 6 drive rows per diff UGV (when on)
        self.count = 4 * lim.is_uav + 6 * (lim.is_diff & self.wheel_rows)
        self._tilt = (bool(cfg.tilt_limit), *(float(g) for g in cfg.tilt_gains), float(cfg.tilt_max))

    def __call__(self, s: Sensing) -> tuple[np.ndarray, np.ndarray]:
        """Relative-degree-2 tilt limits per UAV axis, F u <= a (th_max - th) - b q, mirrored; for a
        diff-drive UGV its six drive rows (:meth:`hmas_mj.sim.platforms.DiffUgvGroup.drive_rows`).

        Returns (N, 6, 2) coefficients and (N, 6) right-hand sides (rows an agent does not use are neutral).
        """
        lim = self.lim
        wa, wb = s.drive_rows if self.wheel_rows and s.drive_rows is not None else self._no_drive
        return platform_rows(
            self._tilt_A, self._tilt_reach, lim.is_uav, self._tilt, s.theta, s.q, lim.is_diff, wa, wb,
            lim.u_max,
        )  # fmt: skip
