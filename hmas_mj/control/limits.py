"""Per-agent arrays of what each platform can do, in scenario order: the one place the QP controller's
pieces (barrier rows, platform rows, the QP box) read the plant's limits from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.platform import Plant


@dataclass(frozen=True, eq=False)
class AgentLimits:
    """Attributes:
    is_uav, is_diff: (N,) masks of the UAVs and of the diff-drive UGVs.
    u_max: (N,) the |u|_inf bound the QP plans with: the platform's (the scenario's ``input_limit``,
        capped by what the platform can deliver), or the scenario's in the ``barrier_limits = "scenario"``
        ablation.
    F: (N, 2) UAV input gains on pitch and roll [rad/s^2 per unit input] (zero rows for UGVs).
    GF: (N, 2) G F, the input's gain on a UAV's position snap [m/s^4 per unit input].
    g_accel: gravity [m/s^2], the UAVs' tilt-to-acceleration gain.
    """

    is_uav: np.ndarray
    is_diff: np.ndarray
    u_max: np.ndarray
    F: np.ndarray
    GF: np.ndarray
    g_accel: float

    @property
    def n(self) -> int:
        return int(self.u_max.size)

    @classmethod
    def of(cls, scenario: Scenario, plant: Plant) -> AgentLimits:
        agents = scenario.agents
        n = len(agents)
        u_max = np.zeros(n)
        for g in plant.platforms:
            u_max[g.indices] = g.input_limit
        if scenario.controller.barrier_limits == "scenario":
            # The deliberately weakened ablation: the QP plans with the scenario's input_limit (the paper's
            # 15) where the platform can deliver less (a diff-drive UGV's 2.7); the platform still clips.
            u_max = np.array([a.input_limit for a in agents], dtype=float)
        # G F per UAV (diagonal); the UGVs' input enters their barriers directly.
        GF = np.zeros((n, 2))
        F = np.zeros((n, 2))
        is_diff = np.zeros(n, dtype=bool)
        for g in plant.platforms:
            if g.kind == "uav":
                F[g.indices] = g.F
                GF[g.indices] = g.F * np.array([g.g, -g.g])
            if g.drive == "diff":
                is_diff[g.indices] = True
        g_accel = next((g.g for g in plant.platforms if g.kind == "uav"), 9.81)
        return cls(np.array([a.kind == "uav" for a in agents]), is_diff, u_max, F, GF, g_accel)
