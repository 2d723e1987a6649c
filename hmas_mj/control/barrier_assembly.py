"""Each step's ECBF rows for every agent: same-layer agents (i != j) and concerning obstacles within the
sensing radius, found by a spatial query (:class:`hmas_mj.control.neighbours.NeighbourRows`); each body
keeps its row slot while in range. "Other" bodies index an extended table: agents 0..N-1, then obstacles
N..N+K-1.

The rows keep a small buffer beyond the required distances (``controller.barrier_buffer``): the barrier
holds h >= 0 in continuous time, and the input held over a control step lets it dip ~1 cm under the
boundary. UAV rows are the relative-degree-4 rows (:func:`hmas_mj.control.barriers.uav_rows`), optionally
with per-row poles from psi (errata 17); UGV rows are squared-distance rows or braking-distance rows
(``controller.ugv_barrier``); an agent busy evading an obstacle gives its pair rows to free neighbours
(``controller.give_way_distance``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.barriers import (
    PSI_POLE_FLOOR,
    PSI_POLE_MARGIN,
    BarrierRows,
    braking_rows,
    cone_rows,
    dot2,
    ecbf_gains,
    psi_functions,
    repeated_pole_gains,
    slowest_safe_pole,
    uav_rows,
    ugv_rows,
)
from hmas_mj.control.interface import Sensing
from hmas_mj.control.limits import AgentLimits
from hmas_mj.control.neighbours import Candidates, NeighbourRows
from hmas_mj.control.platform import Plant


@dataclass
class _Pairs:
    """Per candidate row (agent i, other body o): relative motion and what the other body contributes."""

    dp: np.ndarray  # (R, 2) p_i - p_o [m]
    dv: np.ndarray  # (R, 2) v_i - v_o [m/s]
    dist: np.ndarray  # (R,) required distance plus buffer [m]
    share: np.ndarray  # (R,) agent i's share of the pair condition
    acc_o: np.ndarray  # (R, 2) the other body's acceleration, jerk and snap the row treats as known
    jerk_o: np.ndarray
    snap_o: np.ndarray
    is_obs: np.ndarray  # (R,) the other body is an obstacle
    yields: np.ndarray | None = None  # (R,) rows agent i leaves to a free neighbour (give way)


class DisturbanceObserver:
    """The UAVs' unmodelled acceleration (drag, wind, the rigid plant's own loops): a first-order filter
    (time constant ``tau`` [s], ``controller.disturbance_observer``; 0: off) of dv/dt - G theta over the
    last step, UAVs only, which the UAV rows add to G theta; with ``rate`` (``controller.disturbance_rate``)
    its rate, filtered the same way, is added to their jerk G q (otherwise the derivatives count as zero)."""

    def __init__(self, tau: float, rate: bool, dt: float, G: np.ndarray, is_uav: np.ndarray):
        self.on, self.rate = tau > 0, rate and tau > 0
        self._gain, self._dt, self._G, self._ugv = dt / (tau + dt), dt, G, ~is_uav
        self.d_hat = np.zeros((is_uav.size, 2))  # [m/s^2]
        self.dd_hat = np.zeros((is_uav.size, 2))  # [m/s^3]
        self._prev: tuple[np.ndarray, np.ndarray] | None = None

    def update(self, s: Sensing) -> None:
        if self._prev is not None:
            v0, th0 = self._prev
            raw = (s.v - v0) / self._dt - 0.5 * self._G * (s.theta + th0)
            raw[self._ugv] = 0.0
            old = self.d_hat.copy() if self.rate else None
            self.d_hat += self._gain * (raw - self.d_hat)
            if old is not None:
                self.dd_hat += self._gain * ((self.d_hat - old) / self._dt - self.dd_hat)
        self._prev = (s.v.copy(), s.theta.copy())

    def acceleration(self, model: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The UAVs' acceleration for the rows: model (22)'s G theta, plus the estimate when on."""
        return model + self.d_hat[rows] if self.on else model

    def jerk(self, model: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Their jerk: G q, plus the estimate's rate with ``rate``."""
        return model + self.dd_hat[rows] if self.rate else model


class BarrierAssembler:
    """Builds :class:`hmas_mj.control.barriers.BarrierRows` for one step; keeps the row slots, the per-row
    UAV poles and the count of rows that entered range with some psi_k < 0 (errata 17)."""

    def __init__(self, scenario: Scenario, plant: Plant, lim: AgentLimits):
        self.cfg = c = scenario.controller
        self.lim = lim
        n = lim.n
        self.n = n
        D = plant.safe_distances + c.barrier_buffer
        Do = plant.obstacle_safe_distances + c.barrier_buffer
        self._D_ext = np.concatenate([D, Do], axis=1)  # (N, N + K) safe distance of each (agent, body)
        # d_ij = u_i_max / (u_i_max + u_j_max) splits a pair's condition (26)-(27); 1 for an obstacle.
        u_max = lim.u_max
        pair_share = u_max[:, None] / (u_max[:, None] + u_max[None, :])
        self._share = np.concatenate([pair_share, np.ones(Do.shape)], axis=1)
        self.neighbours = NeighbourRows(D, Do, c.sensing_radius, c.max_barrier_rows)
        # What the braking-distance barriers assume each agent can brake with [m/s^2 for UGVs]: its box
        # bound (see barrier_limits). Obstacles do not brake for anyone.
        self._a_ext = np.concatenate([c.braking_share * u_max, np.zeros(Do.shape[1])])
        self._Do = Do
        self._cone_T = c.cone_horizon if c.cone_horizon > 0 else np.inf  # cone rows' horizon [s] (0: none)
        self._G = np.array([lim.g_accel, -lim.g_accel])
        self.u_prev = np.zeros((n, 2))  # last step's inputs: a busy neighbour's acceleration
        self.dob = DisturbanceObserver(c.disturbance_observer, c.disturbance_rate, scenario.run.control_dt,
                                       self._G, lim.is_uav)  # fmt: skip
        self._uav_pole = np.full((n, n + Do.shape[1]), np.nan)  # per-row UAV poles (ecbf_poles_from_psi)
        self._K4 = (ecbf_gains(c.ecbf_poles_uav), ecbf_gains(c.ecbf_poles_uav_obstacle))
        self._K2 = (ecbf_gains(c.ecbf_poles_ugv), ecbf_gains(c.ecbf_poles_ugv_obstacle))
        self._P4 = (np.asarray(c.ecbf_poles_uav, float), np.asarray(c.ecbf_poles_uav_obstacle, float))
        self._P2 = (np.asarray(c.ecbf_poles_ugv, float), np.asarray(c.ecbf_poles_ugv_obstacle, float))
        self.psi_checks = 0  # rows that came into sensing range
        self.psi_negative = 0  # ... with some psi_k < 0 there (the barrier may then be violated)

    def rows(self, s: Sensing) -> BarrierRows:
        """This step's ECBF rows: every same-layer agent and concerning obstacle in sensing range."""
        if self.dob.on:
            self.dob.update(s)
        cand = self.neighbours.query(s.p, s.obstacles[:, 0])
        if s.neighbours is not None:  # measured neighbours: rows only for tracks within the sensing radius
            cand = tracked(cand, s, self.n, self.neighbours.radius)
        # UAV rows first, then UGV rows (each block has its own formulas); (agent, other) order within.
        uav_row = self.lim.is_uav[cand.agent]
        order = np.argsort(~uav_row, kind="stable")
        i, o, entering = cand.agent[order], cand.other[order], cand.entering[order]
        nu = int(uav_row.sum())
        pr = self._pairs(s, i, o)
        a = np.empty((i.size, 2))
        b = np.empty(i.size)
        h = np.empty(i.size)
        H4 = self._uav_block(s, i[:nu], o[:nu], entering[:nu], pr, a, b, h) if nu else None
        H2 = self._ugv_block(i, o, nu, pr, a, b, h) if i.size > nu else None
        if pr.yields is not None and pr.yields.any():
            a[pr.yields], b[pr.yields] = 0.0, 1.0  # the free neighbour holds this pair's whole condition
        self._check_entering(entering, nu, pr.is_obs, H4, H2)
        keep, slot = self.neighbours.assign(i, o, h)
        if not keep.all():
            i, o, a, b, h = i[keep], o[keep], a[keep], b[keep], h[keep]
        return BarrierRows(i, o, a, b, h, slot)

    def _pairs(self, s: Sensing, i: np.ndarray, o: np.ndarray) -> _Pairs:
        # The extended body table: what each "other" contributes to the relative motion. A neighbour
        # UAV's acceleration and jerk are G theta_j, G q_j; its input is its own share, so its snap is
        # left out, as is a neighbour UGV's acceleration. Obstacles contribute their scripted motion.
        n, G, ob = self.n, self._G, s.obstacles
        nb = s.neighbours
        if nb is None:  # neighbours broadcast their own state
            P = np.concatenate([s.p, ob[:, 0]])
            V = np.concatenate([s.v, ob[:, 1]])
            acc = np.concatenate([self.dob.acceleration(G * s.theta), ob[:, 2]])
            jerk = np.concatenate([self.dob.jerk(G * s.q), ob[:, 3]])
            P_o, V_o = P, V
        else:  # neighbours measured (sensing.neighbours): the others' tracks; a UAV's acceleration from
            # the track ("ca", else zero), its jerk unknown (zero); an agent's own state stays exact
            P, V = s.p, s.v
            P_o = np.concatenate([nb[:, 0], ob[:, 0]])
            V_o = np.concatenate([nb[:, 1], ob[:, 1]])
            acc = np.concatenate([np.where(self.lim.is_uav[:, None], nb[:, 2], 0.0), ob[:, 2]])
            jerk = np.concatenate([np.zeros((n, 2)), ob[:, 3]])
        snap = np.concatenate([np.zeros((n, 2)), ob[:, 4]])
        dist = self._D_ext[i, o]
        if s.obstacle_inflation is not None:  # imperfect sensing: the estimate's uncertainty widens it
            dist = dist + np.concatenate([np.zeros(n), s.obstacle_inflation])[o]
        if s.neighbour_inflation is not None:
            dist = dist + np.concatenate([s.neighbour_inflation, np.zeros(ob.shape[0])])[o]
        pr = _Pairs(P[i] - P_o[o], V[i] - V_o[o], dist, self._share[i, o], acc[o], jerk[o], snap[o], o >= n)
        if self.cfg.give_way_distance > 0 and ob.shape[0]:
            self._give_way(s, i, o, pr)
        return pr

    def _give_way(self, s: Sensing, i: np.ndarray, o: np.ndarray, pr: _Pairs) -> None:
        # Give way (our addition): an agent close to an obstacle's safe distance is busy evading it; each
        # free neighbour then takes the whole pair condition, with the busy agent's last input as known
        # acceleration, and the busy agent leaves the pair to it (the fixed split would ask the busy agent
        # for a share it has no input left for: two UGVs squeezed by an obstacle in swarm_64).
        gap = np.linalg.norm(s.p[:, None] - s.obstacles[None, :, 0], axis=2) - self._Do
        busy = np.any(gap < self.cfg.give_way_distance, axis=1)
        if not busy.any():
            return
        o_agent = np.minimum(o, self.n - 1)
        takes = ~pr.is_obs & busy[o_agent] & ~busy[i]
        pr.yields = ~pr.is_obs & busy[i] & ~busy[o_agent]
        if takes.any():
            pr.share = np.where(takes, 1.0, pr.share)
            t_rows = np.nonzero(takes)[0]
            j = o[t_rows]
            ugv_j = ~self.lim.is_uav[j]
            pr.acc_o[t_rows[ugv_j]] += self.u_prev[j[ugv_j]]
            pr.snap_o[t_rows[~ugv_j]] = self.lim.GF[j[~ugv_j]] * self.u_prev[j[~ugv_j]]

    def _uav_block(
        self, s: Sensing, iu: np.ndarray, ou: np.ndarray, entering: np.ndarray, pr: _Pairs,
        a: np.ndarray, b: np.ndarray, h: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        """Fill the first len(iu) rows (UAV agents); returns their (R, 5) h and derivatives."""
        nu = iu.size
        G = self._G
        is_obs = pr.is_obs[:nu]
        K4 = np.where(is_obs[:, None], self._K4[1], self._K4[0])
        a[:nu], b[:nu], H4 = uav_rows(
            pr.dp[:nu],
            pr.dv[:nu],
            self.dob.acceleration(G * s.theta[iu], iu) - pr.acc_o[:nu],
            self.dob.jerk(G * s.q[iu], iu) - pr.jerk_o[:nu],
            -pr.snap_o[:nu],
            self.lim.GF[iu],
            pr.dist[:nu],
            K4,
            pr.share[:nu],
        )
        h[:nu] = H4[:, 0]
        if self.cfg.ecbf_poles_from_psi:
            # Per-row poles, chosen when the row comes into range: the slowest repeated pole that keeps
            # every psi_k >= 0 there (errata 17), times a margin, at most the configured one.
            # Slow poles brake early and gently, within the tilt limit, where fixed fast ones let the
            # agent coast and then ask for more snap than the tilt rows allow.
            poles = self._uav_pole[iu, ou]
            new = entering | np.isnan(poles)
            if new.any():
                p_cfg = np.where(is_obs[new], self._P4[1][0], self._P4[0][0])
                p_min = slowest_safe_pole(H4[new])
                # faster than configured only where psi itself asks for it
                poles[new] = np.maximum(np.clip(PSI_POLE_MARGIN * p_min, PSI_POLE_FLOOR, p_cfg), 1.05 * p_min)
                self._uav_pole[iu[new], ou[new]] = poles[new]
            K_row = repeated_pole_gains(poles, 4)
            b[:nu] += pr.share[:nu] * np.einsum("ij,ij->i", K_row - K4, H4)
        return H4

    def _ugv_block(
        self, i: np.ndarray, o: np.ndarray, nu: int, pr: _Pairs, a: np.ndarray, b: np.ndarray, h: np.ndarray
    ) -> np.ndarray:
        """Fill rows nu.. (UGV agents); returns their (R, 3) h and derivatives."""
        c = self.cfg
        is_obs = pr.is_obs
        K2 = np.where(is_obs[nu:, None], self._K2[1], self._K2[0])
        a[nu:], b[nu:], H2 = ugv_rows(pr.dp[nu:], pr.dv[nu:], -pr.acc_o[nu:], pr.dist[nu:], K2, pr.share[nu:])
        h[nu:] = H2[:, 0]
        if c.ugv_barrier != "squared":
            # braking-distance rows for UGV pairs ("braking_pairs") or for every UGV row ("braking")
            sel = np.arange(nu, i.size)
            if c.ugv_barrier == "braking_pairs":
                sel = sel[~is_obs[sel]]
            # h_b is defined outside the safe distance only; a pair already inside the required
            # distance itself (not only its buffer) keeps the ECBF row, which pushes it out (h_b would
            # only ask it to stop closing).
            inner = pr.dist[sel] - c.barrier_buffer
            sel = sel[dot2(pr.dp[sel], pr.dp[sel]) > inner * inner]
            if c.ugv_barrier == "cone":
                # obstacles: collision-cone rows (steer the relative velocity out of the cone); pairs
                # keep the braking-distance rows
                cone = sel[is_obs[sel]]
                sel = sel[~is_obs[sel]]
                if cone.size:
                    a[cone], b[cone], _ = cone_rows(
                        pr.dp[cone], pr.dv[cone], -pr.acc_o[cone], pr.dist[cone], c.braking_gain,
                        pr.share[cone], self._cone_T,
                    )  # fmt: skip
            if sel.size:
                ig, og = i[sel], o[sel]
                a[sel], b[sel], _ = braking_rows(
                    pr.dp[sel], pr.dv[sel], -pr.acc_o[sel], pr.dist[sel], self._a_ext[ig] + self._a_ext[og],
                    c.braking_gain, pr.share[sel],
                )  # fmt: skip
        return H2

    def _check_entering(
        self, entering: np.ndarray, nu: int, is_obs: np.ndarray, H4: np.ndarray | None, H2: np.ndarray | None
    ) -> None:
        # Errata 17: the ECBF keeps h >= 0 only from states where every psi_k >= 0. Check each row
        # when it comes into sensing range (rare, so the hot path pays one comparison).
        for r in np.nonzero(entering)[0]:
            if r < nu:
                H_row, poles = H4[r], self._P4[int(is_obs[r])]
            else:
                H_row, poles = H2[r - nu], self._P2[int(is_obs[r])]
            self.psi_checks += 1
            self.psi_negative += int(np.any(psi_functions(H_row[None], poles)[0] < 0))


def tracked(cand: Candidates, s: Sensing, n: int, radius: float) -> Candidates:
    """The candidates whose other agent's track (not its true position) lies within the sensing ``radius``
    [m] of the agent (``sensing.neighbours = "measured"``): a neighbour not measured yet gives no row."""
    pair = cand.other < n
    if not pair.any():
        return cand
    d = s.p[cand.agent[pair]] - s.neighbours[cand.other[pair], 0]
    keep = np.ones(cand.agent.size, dtype=bool)
    keep[pair] = dot2(d, d) <= radius**2
    if keep.all():
        return cand
    return Candidates(cand.agent[keep], cand.other[keep], cand.entering[keep])
