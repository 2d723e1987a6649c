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
from numba import njit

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
        # (agent, obstacle) pairs that share a layer (contiguous: one compiled signature for the kernel)
        self.obs_i, self.obs_k, self.obs_D = np.ascontiguousarray(oi), np.ascontiguousarray(ok), Do[oi, ok]
        self.offset = np.zeros((n, 2))
        self.offset_rate = np.zeros((n, 2))
        self._head_on_cos = float(np.cos(np.radians(c.head_on_angle)))
        self.quiet = True  # every offset and rate exactly zero
        self._target = np.zeros((n, 2))  # the kernel's scratch: this step's target offset [m]
        self._watch = bool(c.head_on and oi.size)  # obstacles share a layer with some agent

    @property
    def watching(self) -> bool:
        """Whether :meth:`update` can change anything this step (obstacles to watch, an offset to settle)."""
        return self._watch or not self.quiet

    def update(self, s: Sensing, references: np.ndarray, ref_velocity: np.ndarray) -> None:
        """Advance o_i one control step toward this step's target (:func:`head_on_step`: one compiled call,
        bit for bit :meth:`update_numpy`). ``references``, ``ref_velocity``: (N, 2) each agent's
        estimated reference position [m] and velocity [m/s]."""
        c = self.cfg
        self.quiet = head_on_step(
            references, ref_velocity, s.obstacles, self.obs_i, self.obs_k, self.obs_D,
            (c.sensing_radius**2, c.head_on_margin, c.head_on_horizon, self._head_on_cos, c.head_on_max,
             c.head_on_rate, self.dt), bool(c.head_on), self._target, self.offset, self.offset_rate,
        )  # fmt: skip

    def update_numpy(self, s: Sensing, references: np.ndarray, ref_velocity: np.ndarray) -> None:
        """:meth:`update` as numpy array operations (the formula the kernel follows)."""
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


@njit(cache=True, nogil=True)
def _np_max(a: float, b: float) -> float:
    """``np.maximum`` of two floats (a NaN wins)."""
    return a if (a >= b or a != a) else b


@njit(cache=True, nogil=True)
def _np_min(a: float, b: float) -> float:
    """``np.minimum`` of two floats (a NaN wins)."""
    return a if (a <= b or a != a) else b


@njit(cache=True, nogil=True)
def head_on_step(references, ref_velocity, obstacles, obs_i, obs_k, obs_D, params, on, target, offset, rate):  # noqa: ANN001, ANN201, E501
    """:meth:`HeadOnOffset.update_numpy` in one loop over the (agent, obstacle) pairs, the same arithmetic
    in the same order (``target``: (N, 2) scratch); offset and rate in place. Returns whether both are
    now exactly zero (quiet). ``params``: (sensing radius^2 [m^2], margin [m], horizon [s], cos of the
    head-on angle, largest offset [m], filter rate [1/s], control step [s])."""
    r2, margin, horizon, cos_a, o_max, w, dt = params
    n = target.shape[0]
    target[:] = 0.0
    nonzero = False
    if on and obs_i.shape[0] > 0:
        for j in range(obs_i.shape[0]):
            i, k = obs_i[j], obs_k[j]
            dp0, dp1 = references[i, 0] - obstacles[k, 0, 0], references[i, 1] - obstacles[k, 0, 1]
            dv0, dv1 = ref_velocity[i, 0] - obstacles[k, 1, 0], ref_velocity[i, 1] - obstacles[k, 1, 1]
            vv = dv0 * dv0 + dv1 * dv1
            pv = dp0 * dv0 + dp1 * dv1
            if not (pv < 0 and vv > 1e-12 and dp0 * dp0 + dp1 * dp1 <= r2):
                continue
            t_star = -pv / vv  # (np.maximum(vv, 1e-12) is vv here: vv > 1e-12)
            m0, m1 = dp0 + dv0 * t_star, dp1 + dv1 * t_star
            miss_d = np.sqrt(m0 * m0 + m1 * m1)
            need = obs_D[j] + margin - miss_d
            if not (need > 0 and t_star <= horizon):
                continue
            vr0, vr1 = ref_velocity[i, 0], ref_velocity[i, 1]
            vo0, vo1 = obstacles[k, 1, 0], obstacles[k, 1, 1]
            s_ref, s_ob = np.sqrt(vr0 * vr0 + vr1 * vr1), np.sqrt(vo0 * vo0 + vo1 * vo1)
            against = -(vr0 * vo0 + vr1 * vo1) >= cos_a * s_ref * s_ob
            if not (against or s_ob <= 0.1 * s_ref):
                continue
            if miss_d > 1e-3:
                side0, side1 = m0 / miss_d, m1 / miss_d
            else:
                d = np.sqrt(vv)
                side0, side1 = -dv1 / d, dv0 / d
            lim = min(need, o_max)  # (need > 0 here: no NaN)
            target[i, 0] += lim * side0
            target[i, 1] += lim * side1
        for i in range(n):
            if target[i, 0] != 0 or target[i, 1] != 0:
                nonzero = True
        if nonzero:
            for i in range(n):
                norm = np.sqrt(target[i, 0] * target[i, 0] + target[i, 1] * target[i, 1])
                scale = _np_min(1.0, o_max / _np_max(norm, 1e-12))
                target[i, 0] *= scale
                target[i, 1] *= scale
    if not nonzero:
        settled = True
        for i in range(n):
            for c in range(2):
                if not (abs(offset[i, c]) < 1e-9 and abs(rate[i, c]) < 1e-9):
                    settled = False
        if settled:
            offset[:] = 0.0
            rate[:] = 0.0
            return True
    ww, w2 = w * w, 2 * w
    for i in range(n):
        for c in range(2):
            rate[i, c] += dt * (ww * (target[i, c] - offset[i, c]) - w2 * rate[i, c])
            offset[i, c] += dt * rate[i, c]
    return False
