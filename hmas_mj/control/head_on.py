"""Head-on handling (errata 18). A squared-distance barrier pushes only along the line of sight, so an
obstacle aimed straight at an agent pushes it back into its neighbours. The handling acts only in such a
line-of-sight deadlock: the obstacle moves against the agent's reference velocity (within
``head_on_angle`` of exactly head-on) or stands nearly still (under a tenth of the reference speed) in the
agent's path; crossings and cut-ins from the side are left to the barriers. While an obstacle is on a course
whose predicted miss distance from the agent's *reference* is under the safe distance plus
``head_on_margin``, with the closest approach at most ``head_on_horizon`` ahead, the agent's regulation
target is shifted sideways by an offset o_i: toward the side the obstacle will miss on (counter-clockwise
of the relative velocity for an exact head-on course), by what the miss distance lacks, at most
``head_on_max``. o_i follows that target through a critically damped second-order filter of rate
``head_on_rate`` and returns to zero when the threat has passed. The barrier rows are unchanged, so the
offset only steers; safety still comes from the barriers.
"""

from __future__ import annotations

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.barriers import dot2
from hmas_mj.control.interface import Sensing
from hmas_mj.control.platform import Plant


class HeadOnOffset:
    """Each agent's target offset o_i (N, 2) [m] and its rate [m/s], advanced once per control step."""

    def __init__(self, scenario: Scenario, plant: Plant):
        self.cfg = c = scenario.controller
        self.dt = scenario.run.control_dt
        self.n = n = plant.n_agents
        Do = plant.obstacle_safe_distances + c.barrier_buffer
        oi, ok = np.nonzero(np.isfinite(Do))
        self.obs_i, self.obs_k, self.obs_D = oi, ok, Do[oi, ok]  # (agent, obstacle) pairs that share a layer
        self.offset = np.zeros((n, 2))
        self.offset_rate = np.zeros((n, 2))
        self._head_on_cos = float(np.cos(np.radians(c.head_on_angle)))
        self.quiet = True  # every offset and rate exactly zero
        self._watch = bool(c.head_on and oi.size)  # obstacles share a layer with some agent

    @property
    def watching(self) -> bool:
        """Whether :meth:`update` can change anything this step (obstacles to watch, an offset to settle)."""
        return self._watch or not self.quiet

    def update(self, s: Sensing, references: np.ndarray, ref_velocity: np.ndarray) -> None:
        c = self.cfg
        target = np.zeros((self.n, 2))
        if c.head_on and self.obs_i.size:
            i, k, D = self.obs_i, self.obs_k, self.obs_D
            ob = s.obstacles[k]
            dp = references[i] - ob[:, 0]
            dv = ref_velocity[i] - ob[:, 1]
            vv = dot2(dv, dv)
            pv = dot2(dp, dv)
            threat = (pv < 0) & (vv > 1e-12) & (dot2(dp, dp) <= c.sensing_radius**2)
            if np.count_nonzero(threat):
                t_star = -pv / np.maximum(vv, 1e-12)
                miss = dp + dv * t_star[:, None]
                miss_d = np.sqrt(dot2(miss, miss))
                need = D + c.head_on_margin - miss_d
                threat &= (need > 0) & (t_star <= c.head_on_horizon)
                # Only a line-of-sight deadlock: the obstacle comes against the agent's own motion (within
                # head_on_angle of head-on), or stands (nearly) still in its path. A crossing or a cut-in
                # from the side turns the line of sight by itself, and the barrier alone resolves it.
                v_ref, v_ob = ref_velocity[i], ob[:, 1]
                s_ref, s_ob = np.sqrt(dot2(v_ref, v_ref)), np.sqrt(dot2(v_ob, v_ob))
                against = -dot2(v_ref, v_ob) >= self._head_on_cos * s_ref * s_ob
                threat &= against | (s_ob <= 0.1 * s_ref)
            if np.count_nonzero(threat):
                side = np.where(
                    (miss_d > 1e-3)[:, None],
                    miss / np.maximum(miss_d, 1e-12)[:, None],
                    np.stack([-dv[:, 1], dv[:, 0]], axis=1) / np.sqrt(np.maximum(vv, 1e-12))[:, None],
                )
                shift = np.minimum(need, c.head_on_max)[:, None] * side
                np.add.at(target, i[threat], shift[threat])
            if np.count_nonzero(target):
                norm = np.linalg.norm(target, axis=1, keepdims=True)
                target *= np.minimum(1.0, c.head_on_max / np.maximum(norm, 1e-12))
        if not np.count_nonzero(target):
            if np.abs(self.offset).max() < 1e-9 and np.abs(self.offset_rate).max() < 1e-9:
                self.offset[:] = 0.0  # settled: snap to rest so the quiet case costs nothing
                self.offset_rate[:] = 0.0
                self.quiet = True
                return
        self.quiet = False
        w = c.head_on_rate
        # Critically damped filter o'' = w^2 (o* - o) - 2 w o', semi-implicit Euler.
        self.offset_rate += self.dt * (w * w * (target - self.offset) - 2 * w * self.offset_rate)
        self.offset += self.dt * self.offset_rate
