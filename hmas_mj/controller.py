"""Controllers: turn each agent's state and leader estimate into its input u_i.

Two controllers share one regulation core (:class:`NominalTracker`):

* ``nominal``: the output-regulation tracker, state feedback plus feedforward with an internal model, no
  QP and no barriers. With zeta^ = (eta^_i, f_i), chi = (x_i, z_i):

      e^_i = C x_i - C^zeta zeta^_i                                (15)
      u_i  = K (chi_i - Pi zeta^_i) + U zeta^_i, clipped to |u|_inf <= u_max
      z_i' = Phi_1 z_i + Phi_2 e^_i                                 (14), discretised exactly (ZOH)

* ``qp``: the CLF-ECBF quadratic program (44) per agent, solved with ProxSuite (see :mod:`hmas_mj.qp`):

      min  w1 |u - u_ref|^2 + w2 delta^2          (``filter``: u_ref = u_nom; ``paper``: u_ref = 0)
      s.t. 2 chi~^T P B u - delta <= -chi~^T (P A + A^T P + beta P) chi~ + 2 chi~^T P B U zeta^
                                     + 2 chi~^T P Pi eps                     (errata 11)
           -c_io^T u <= d_io (drift_io + K H_io)   for every agent/obstacle o in sensing range
           tilt rows (UAV), |u|_inf <= u_max, delta >= 0

  plus the three additions of errata 13 (anti-windup, tilt limit, softened-barrier fallback) and the
  head-on handling of errata 18, each a scenario setting (``[controller]``), on by default.

Under the platforms' real limits (issue 11, docs/physical_layer.md): UGV rows are braking-distance
barriers from a quarter of the limits (``ugv_barrier``, ``braking_share``; :func:`braking_rows`); a
diff-drive UGV's QP also holds its four wheel-torque rows and two yaw-rate rows (``wheel_torque_rows``,
``yaw_rate_max``), in the slots a UAV uses for its tilt rows; an agent within ``give_way_distance`` of an
obstacle's safe distance leaves its pair rows to free neighbours, which take the whole condition; and
``barrier_limits = "scenario"`` is the weakened ablation that plans with ``input_limit`` instead.

Head-on handling (errata 18). A squared-distance barrier pushes only along the line of sight, so an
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

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hmas_mj.agents import DiffUgvGroup, PlatformGroup, UavGroup
from hmas_mj.barriers import (
    PSI_POLE_FLOOR,
    PSI_POLE_MARGIN,
    BarrierRows,
    braking_rows,
    dot2,
    ecbf_gains,
    psi_functions,
    repeated_pole_gains,
    slowest_safe_pole,
    uav_rows,
    ugv_rows,
)
from hmas_mj.dynamics import RegulatorDesign, design_regulator, reference_matrices, zoh
from hmas_mj.errors import DesignError, NonFiniteError, ScenarioError
from hmas_mj.neighbours import NeighbourRows
from hmas_mj.plugins import load_plugin
from hmas_mj.qp import QP_FAILED, QP_FALLBACK, QP_SOLVED, AgentQp, QpLayout, QpResult, reference_is_optimal
from hmas_mj.scenario import Scenario
from hmas_mj.scene import Scene


def clf_rate_bound(d: RegulatorDesign) -> float:
    """lambda_min(Q + K^T R K) / lambda_max(P): the largest beta the LQR input meets without slack."""
    return float(np.linalg.eigvalsh(d.Q + d.K.T @ d.R @ d.K).min() / np.linalg.eigvalsh(d.P).max())


def _design_message(scenario: Scenario, group: PlatformGroup, why: str) -> str:
    """Which keys the failed regulator/LQR design of a platform group was built from, with their values."""
    c = scenario.controller
    keys = {
        "leader.omega": scenario.leader.omega,
        "formation.omega": scenario.formation.omega,
        "controller.lqr_state_weight": c.lqr_state_weight,
        "controller.lqr_input_weight": c.lqr_input_weight,
        "controller.clf_rate": c.clf_rate,
    }
    names = ", ".join(scenario.agents[i].name for i in group.indices)
    inputs = ", ".join(f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v:g}" for k, v in keys.items())
    return (
        f"{scenario.source}: the output-regulation design (regulator equations, LQR) has no finite solution "
        f"for {names}: {why}; it is built from {inputs}"
    )


def _finite(scenario: Scenario, group: PlatformGroup, **parts: np.ndarray | float) -> None:
    bad = [name for name, v in parts.items() if not np.all(np.isfinite(v))]
    if bad:
        raise DesignError(_design_message(scenario, group, f"{', '.join(bad)} not finite"))


@dataclass
class _GroupLaw:
    design: RegulatorDesign
    Ad: np.ndarray  # internal-model transition over one control step
    Bd: np.ndarray
    z: np.ndarray  # (n, n_z) internal-model states
    M_clf: np.ndarray  # P A + A^T P + beta P
    PB: np.ndarray  # P B_chi
    PPi: np.ndarray  # P Pi


class NominalTracker:
    """The output-regulation core for every agent group of a scene.

    :meth:`regulate` computes chi~ and u_nom for the step; :meth:`advance` then moves the internal models
    one control step (optionally frozen per agent: the anti-windup of errata 13).
    """

    def __init__(self, scenario: Scenario, groups: list[PlatformGroup]):
        A_zeta, C_zeta = reference_matrices(scenario.leader.omega, scenario.formation.omega)
        c = scenario.controller
        self.groups = groups
        self.laws: list[_GroupLaw] = []
        self.clf_rates: list[float] = []
        for g in groups:
            try:  # scipy's Sylvester and Riccati solvers raise ValueError or LinAlgError, or give NaN
                d = design_regulator(g.linear_model(), A_zeta, C_zeta, c.lqr_state_weight, c.lqr_input_weight)
                _finite(scenario, g, P=d.P, K=d.K, Pi=d.Pi, U=d.U)
                Ad, Bd = zoh(d.Phi1, d.Phi2, scenario.run.control_dt)
                beta = clf_rate_bound(d) * 0.9 if c.clf_rate == "auto" else c.clf_rate
                M = d.P @ d.A_chi + d.A_chi.T @ d.P + beta * d.P
                _finite(scenario, g, internal_model=Ad, clf_rate=beta, M=M)
            except (ValueError, np.linalg.LinAlgError) as e:
                raise DesignError(_design_message(scenario, g, str(e).rstrip("."))) from None
            self.clf_rates.append(beta)
            self.laws.append(_GroupLaw(d, Ad, Bd, np.zeros((len(g), d.n_z)), M, d.P @ d.B_chi, d.P @ d.Pi))
        self._e_hat: list[np.ndarray] = []
        self.error_clamp = c.error_clamp  # [m]; 0: off
        self.clamped = np.zeros(len(scenario.agents), dtype=bool)  # agents whose error was clamped this step

    def regulate(
        self, states: list[np.ndarray], zeta_hat: np.ndarray, offset: np.ndarray | None = None
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """u_nom (N, 2) and, per group, chi~ (n, n_chi) for this step.

        Args:
            states: per group, the (n, state_dim) linear states.
            zeta_hat: (N, 6) estimated reference states (eta^_i, f_i) in scenario order.
            offset: optional (N, 2) shift [m] of each agent's target position (head-on handling).
        """
        u = np.zeros((zeta_hat.shape[0], 2))
        self.clamped[:] = False
        chis: list[np.ndarray] = []
        self._e_hat = []
        for g, law, x in zip(self.groups, self.laws, states, strict=True):
            d = law.design
            zh = zeta_hat[g.indices]
            nx = d.n_x
            chi_tilde = np.hstack([x - zh @ d.Pi[:nx].T, law.z - zh @ d.Pi[nx:].T])
            e_hat = x @ d.model.C.T - zh @ d.C_zeta.T
            if offset is not None:
                chi_tilde[:, 0:2] -= offset[g.indices]
                e_hat = e_hat - offset[g.indices]
            if self.error_clamp > 0:
                # Clamp the position error the feedback sees: a saturated chain of four integrators (the
                # UAV under its tilt limit) cannot be stabilised globally by linear feedback, and after a
                # large displacement (an obstacle pushing an agent metres off) the LQR gain drove it into
                # a growing tilt-limit cycle. With the clamp a far agent approaches at a bounded speed.
                norm = np.sqrt(chi_tilde[:, 0] ** 2 + chi_tilde[:, 1] ** 2)
                over = norm > self.error_clamp
                if over.any():
                    chi_tilde[over, 0:2] *= (self.error_clamp / norm[over])[:, None]
                    self.clamped[g.indices[over]] = True
            u[g.indices] = chi_tilde @ d.K.T + zh @ d.U.T
            chis.append(chi_tilde)
            self._e_hat.append(e_hat)
        return u, chis

    def advance(self, freeze: np.ndarray | None = None) -> None:
        """Move every internal model one step with this step's e^; agents with freeze[i] keep z, and so do
        agents whose error was clamped this step (a large transient is not a steady error to integrate)."""
        for g, law, e_hat in zip(self.groups, self.laws, self._e_hat, strict=True):
            z_new = law.z @ law.Ad.T + e_hat @ law.Bd.T
            keep = self.clamped[g.indices]
            if freeze is not None:
                keep = keep | freeze[g.indices]
            z_new[keep] = law.z[keep]
            law.z = z_new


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

    @classmethod
    def start(cls, u_nominal: np.ndarray, status: int, offset: np.ndarray) -> ControlRecord:
        """A record for a step before any QP is solved: no slack, no rows, no solver time."""
        n = u_nominal.shape[0]
        return cls(
            u_nominal.copy(),
            np.full(n, status),
            np.zeros(n, int),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n, int),
            np.full(n, np.inf),
            np.zeros(n),
            offset.copy(),
        )

    def put(self, i: int, res: QpResult) -> None:
        """Enter agent i's solve."""
        self.status[i], self.iterations[i] = res.status, res.iterations
        self.slack[i], self.soft_slack[i] = res.slack, res.soft_slack
        self.active_rows[i], self.solve_time_us[i] = res.active_barriers, res.solver_us


class NominalController:
    """The ``nominal`` controller: the tracker alone (the "unfiltered" baseline)."""

    def __init__(self, scenario: Scenario, scene: Scene, groups: list[PlatformGroup]):
        self.tracker = NominalTracker(scenario, groups)
        self.n = len(scenario.agents)

    def compute(
        self, sense: Sensing, zeta_hat: np.ndarray, eps: np.ndarray
    ) -> tuple[np.ndarray, ControlRecord]:
        u, _ = self.tracker.regulate(sense.states, zeta_hat)
        self.tracker.advance()
        return u, ControlRecord.start(u, status=-1, offset=np.zeros((self.n, 2)))


@dataclass
class Sensing:
    """What the controllers measure this step (all from MuJoCo state or the obstacles' scripted motion).

    Attributes:
        states: per platform group, the (n, state_dim) linear states.
        p, v: (N, 2) every agent's output-point position [m] and velocity [m/s].
        theta, q: (N, 2) UAV tilt angles [rad] and rates [rad/s] (zero rows for UGVs).
        obstacles: (K, 5, 2) obstacle position and its first four time derivatives.
        drive_rows: the diff-drive UGVs' wheel-torque and yaw-rate limits as rows on u (zero rows for other
            agents), when ``controller.wheel_torque_rows`` is on (:meth:`hmas_mj.agents.DiffUgvGroup.drive_rows`).
    """

    states: list[np.ndarray]
    p: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    obstacles: np.ndarray
    drive_rows: tuple[np.ndarray, np.ndarray] | None = None  # (N, 6, 2), (N, 6) diff UGV drive rows


class QpController:
    """The CLF-ECBF QP controller (44) with ProxSuite, one kept QP object per agent."""

    def __init__(self, scenario: Scenario, scene: Scene, groups: list[PlatformGroup]):
        self.sc = scenario
        self.cfg = c = scenario.controller
        self.tracker = NominalTracker(scenario, groups)
        self.groups = groups
        agents = scenario.agents
        self.n = n = len(agents)
        self.is_uav = np.array([a.kind == "uav" for a in agents])
        self.u_max = np.zeros(n)  # effective limits: the scenario's, capped by what a platform can do
        for g in groups:
            self.u_max[g.indices] = g.input_limit
        if c.barrier_limits == "scenario":
            # The deliberately weakened ablation: the QP plans with the scenario's input_limit (the paper's
            # 15) where the platform can deliver less (a diff-drive UGV's 2.7); the platform still clips.
            self.u_max = np.array([a.input_limit for a in scenario.agents], dtype=float)
        self.w1, self.w2 = c.weights
        # The observer's correction eps moves the target: errata 11's row asks u to cancel its effect
        # -2 chi~^T P Pi eps within the step; it is not matched to the input, so the row then demands
        # large, sign-flipping inputs (spikes at every mask edge). "iss" leaves it as a disturbance.
        self._cancel_eps = c.clf_observer_term == "cancel"
        self.dt = scenario.run.control_dt
        # G F per UAV (diagonal); the UGVs' input enters their barriers directly.
        self.GF = np.zeros((n, 2))
        self.F = np.zeros((n, 2))
        for g in groups:
            if isinstance(g, UavGroup):
                self.F[g.indices] = g.F
                self.GF[g.indices] = g.F * np.array([g.g, -g.g])
        self.g_accel = next((g.g for g in groups if isinstance(g, UavGroup)), 9.81)
        # Tilt rows: +-F_axis on u_axis (static), and the most |F u| can reach.
        self._tilt_A = np.zeros((n, 6, 2))  # a UAV's 4 tilt rows (the diff UGVs' 6 drive rows come per step)
        for axis in range(2):
            self._tilt_A[:, 2 * axis, axis] = self.F[:, axis]
            self._tilt_A[:, 2 * axis + 1, axis] = -self.F[:, axis]
        self._tilt_reach = np.abs(self._tilt_A).sum(axis=2) * self.u_max[:, None]
        # Barrier rows: same-layer agents (i != j) and concerning obstacles within the sensing radius,
        # found each step by a spatial query; each body keeps its row slot while in range. "Other"
        # bodies index an extended table: agents 0..N-1, then obstacles N..N+K-1.
        # The rows keep a small buffer beyond the required distances: the barrier holds h >= 0 in
        # continuous time, and the input held over a control step lets it dip ~1 cm under the boundary.
        D = scene.safe_distances + c.barrier_buffer
        Do = scene.obstacle_safe_distances + c.barrier_buffer
        oi, ok = np.nonzero(np.isfinite(Do))
        self.obs_i, self.obs_k, self.obs_D = oi, ok, Do[oi, ok]
        self._D_ext = np.concatenate([D, Do], axis=1)  # (N, N + K) safe distance of each (agent, body)
        # d_ij = u_i_max / (u_i_max + u_j_max) splits a pair's condition (26)-(27); 1 for an obstacle.
        self._share = np.concatenate(
            [self.u_max[:, None] / (self.u_max[:, None] + self.u_max[None, :]), np.ones(Do.shape)], axis=1
        )
        self.neighbours = NeighbourRows(D, Do, c.sensing_radius, c.max_barrier_rows)
        # What the braking-distance barriers assume each agent can brake with [m/s^2 for UGVs]: its box
        # bound (see barrier_limits above). Obstacles do not brake for anyone.
        self._a_ext = np.concatenate([c.braking_share * self.u_max, np.zeros(Do.shape[1])])
        self._Do = Do
        self._u_prev = np.zeros((n, 2))  # last step's inputs: a busy neighbour's acceleration
        self._uav_pole = np.full((n, n + Do.shape[1]), np.nan)  # per-row UAV poles (ecbf_poles_from_psi)
        self._K4 = (ecbf_gains(c.ecbf_poles_uav), ecbf_gains(c.ecbf_poles_uav_obstacle))
        self._K2 = (ecbf_gains(c.ecbf_poles_ugv), ecbf_gains(c.ecbf_poles_ugv_obstacle))
        self._P4 = (np.asarray(c.ecbf_poles_uav, float), np.asarray(c.ecbf_poles_uav_obstacle, float))
        self._P2 = (np.asarray(c.ecbf_poles_ugv, float), np.asarray(c.ecbf_poles_ugv_obstacle, float))
        self.psi_checks = 0  # rows that came into sensing range
        self.psi_negative = 0  # ... with some psi_k < 0 there (the barrier may then be violated)
        self.is_diff = np.zeros(n, dtype=bool)
        for g in groups:
            if isinstance(g, DiffUgvGroup):
                self.is_diff[g.indices] = True
        self.wheel_rows = c.wheel_torque_rows and c.barrier_limits == "platform" and bool(self.is_diff.any())
        self.layout = QpLayout(
            self.neighbours.capacity, 4 * self.is_uav + 6 * (self.is_diff & self.wheel_rows)
        )
        self.qps = [AgentQp(int(r), c.qp_tolerance) for r in self.layout.capacity]
        self.offset = np.zeros((n, 2))
        self.offset_rate = np.zeros((n, 2))
        self._head_on_cos = float(np.cos(np.radians(c.head_on_angle)))

    # ---- per-step pieces ----------------------------------------------------------------------------

    def barrier_rows(self, s: Sensing) -> BarrierRows:
        """This step's ECBF rows: every same-layer agent and concerning obstacle in sensing range."""
        n = self.n
        G = np.array([self.g_accel, -self.g_accel])
        ob = s.obstacles
        cand = self.neighbours.query(s.p, ob[:, 0])
        # UAV rows first, then UGV rows (each block has its own formulas); (agent, other) order within.
        uav_row = self.is_uav[cand.agent]
        order = np.argsort(~uav_row, kind="stable")
        i, o, entering = cand.agent[order], cand.other[order], cand.entering[order]
        nu = int(uav_row.sum())
        is_obs = o >= n
        # The extended body table: what each "other" contributes to the relative motion. A neighbour
        # UAV's acceleration and jerk are G theta_j, G q_j; its input is its own share, so its snap is
        # left out, as is a neighbour UGV's acceleration. Obstacles contribute their scripted motion.
        P = np.concatenate([s.p, ob[:, 0]])
        V = np.concatenate([s.v, ob[:, 1]])
        acc = np.concatenate([G * s.theta, ob[:, 2]])
        jerk = np.concatenate([G * s.q, ob[:, 3]])
        snap = np.concatenate([np.zeros((n, 2)), ob[:, 4]])
        dp = P[i] - P[o]
        dv = V[i] - V[o]
        dist = self._D_ext[i, o]
        share = self._share[i, o]
        # Give way (our addition): an agent close to an obstacle's safe distance is busy evading it; each
        # free neighbour then takes the whole pair condition, with the busy agent's last input as known
        # acceleration, and the busy agent leaves the pair to it (the fixed split would ask the busy agent
        # for a share it has no input left for: two UGVs squeezed by an obstacle in swarm_64).
        acc_o, jerk_o, snap_o = acc[o], jerk[o], snap[o]  # per row: what the other body contributes
        yields = None
        if self.cfg.give_way_distance > 0 and ob.shape[0]:
            gap = np.linalg.norm(s.p[:, None] - ob[None, :, 0], axis=2) - self._Do
            busy = np.any(gap < self.cfg.give_way_distance, axis=1)
            if busy.any():
                o_agent = np.minimum(o, n - 1)
                takes = ~is_obs & busy[o_agent] & ~busy[i]
                yields = ~is_obs & busy[i] & ~busy[o_agent]
                if takes.any():
                    share = np.where(takes, 1.0, share)
                    t_rows = np.nonzero(takes)[0]
                    j = o[t_rows]
                    ugv_j = ~self.is_uav[j]
                    acc_o = acc_o.copy()
                    snap_o = snap_o.copy()
                    acc_o[t_rows[ugv_j]] += self._u_prev[j[ugv_j]]
                    snap_o[t_rows[~ugv_j]] = self.GF[j[~ugv_j]] * self._u_prev[j[~ugv_j]]
        a = np.empty((i.size, 2))
        b = np.empty(i.size)
        h = np.empty(i.size)
        H4 = H2 = None
        if nu:
            iu, ou = i[:nu], o[:nu]
            K4 = np.where(is_obs[:nu, None], self._K4[1], self._K4[0])
            a[:nu], b[:nu], H4 = uav_rows(
                dp[:nu],
                dv[:nu],
                G * s.theta[iu] - acc_o[:nu],
                G * s.q[iu] - jerk_o[:nu],
                -snap_o[:nu],
                self.GF[iu],
                dist[:nu],
                K4,
                share[:nu],
            )
            h[:nu] = H4[:, 0]
            if self.cfg.ecbf_poles_from_psi:
                # Per-row poles, chosen when the row comes into range: the slowest repeated pole that keeps
                # every psi_k >= 0 there (errata 17), times a margin, at most the configured one.
                # Slow poles brake early and gently, within the tilt limit, where fixed fast ones let the
                # agent coast and then ask for more snap than the tilt rows allow.
                poles = self._uav_pole[iu, ou]
                new = entering[:nu] | np.isnan(poles)
                if new.any():
                    p_cfg = np.where(is_obs[:nu][new], self._P4[1][0], self._P4[0][0])
                    p_min = slowest_safe_pole(H4[new])
                    # faster than configured only where psi itself asks for it
                    poles[new] = np.maximum(np.clip(PSI_POLE_MARGIN * p_min, PSI_POLE_FLOOR, p_cfg), 1.05 * p_min)
                    self._uav_pole[iu[new], ou[new]] = poles[new]
                K_row = repeated_pole_gains(poles, 4)
                b[:nu] += share[:nu] * np.einsum("ij,ij->i", K_row - K4, H4)
        if i.size > nu:
            K2 = np.where(is_obs[nu:, None], self._K2[1], self._K2[0])
            a[nu:], b[nu:], H2 = ugv_rows(dp[nu:], dv[nu:], -acc_o[nu:], dist[nu:], K2, share[nu:])
            h[nu:] = H2[:, 0]
            if self.cfg.ugv_barrier != "squared":
                # braking-distance rows for UGV pairs ("braking_pairs") or for every UGV row ("braking")
                sel = np.arange(nu, i.size)
                if self.cfg.ugv_barrier == "braking_pairs":
                    sel = sel[~is_obs[sel]]
                # h_b is defined outside the safe distance only; a pair already inside the required
                # distance itself (not only its buffer) keeps the ECBF row, which pushes it out (h_b would
                # only ask it to stop closing).
                inner = dist[sel] - self.cfg.barrier_buffer
                sel = sel[dot2(dp[sel], dp[sel]) > inner * inner]
                if sel.size:
                    ig, og = i[sel], o[sel]
                    a[sel], b[sel], _ = braking_rows(
                        dp[sel], dv[sel], -acc_o[sel], dist[sel], self._a_ext[ig] + self._a_ext[og],
                        self.cfg.braking_gain, share[sel],
                    )  # fmt: skip
        if yields is not None and yields.any():
            a[yields], b[yields] = 0.0, 1.0  # the free neighbour holds this pair's whole condition
        # Errata 17: the ECBF keeps h >= 0 only from states where every psi_k >= 0. Check each row
        # when it comes into sensing range (rare, so the hot path pays one comparison).
        for r in np.nonzero(entering)[0]:
            if r < nu:
                H_row, poles = H4[r], self._P4[int(is_obs[r])]
            else:
                H_row, poles = H2[r - nu], self._P2[int(is_obs[r])]
            self.psi_checks += 1
            self.psi_negative += int(np.any(psi_functions(H_row[None], poles)[0] < 0))
        keep, slot = self.neighbours.assign(i, o, h)
        if not keep.all():
            i, o, a, b, h = i[keep], o[keep], a[keep], b[keep], h[keep]
        return BarrierRows(i, o, a, b, h, slot)

    def tilt_rows(self, s: Sensing) -> tuple[np.ndarray, np.ndarray]:
        """Platform rows: relative-degree-2 tilt limits per UAV axis (errata 13), F u <= a (th_max - th) - b q,
        mirrored; for a diff-drive UGV its six drive rows, wheel torques and yaw rate (``wheel_torque_rows``).

        Returns (N, 6, 2) coefficients and (N, 6) right-hand sides (rows an agent does not use are neutral).
        """
        c = self.cfg
        A = self._tilt_A
        reach = self._tilt_reach
        rhs = np.ones((self.n, 6))
        live = np.zeros((self.n, 6), dtype=bool)
        if c.tilt_limit:
            a_gain, b_gain = c.tilt_gains
            th, q = s.theta, s.q
            rhs[:, 0:4:2] = a_gain * (c.tilt_max - th) - b_gain * q  # F u <= ...   (axes x, y)
            rhs[:, 1:4:2] = a_gain * (c.tilt_max + th) + b_gain * q  # -F u <= ...
            live[:, :4] |= self.is_uav[:, None]
        if self.wheel_rows and s.drive_rows is not None:
            # The diff-drive UGVs' wheel torques (their rows replace the zero tilt rows of a UGV).
            wa, wb = s.drive_rows
            A = np.where(self.is_diff[:, None, None], wa, A)
            reach = np.where(self.is_diff[:, None], np.abs(wa).sum(axis=2) * self.u_max[:, None], reach)
            rhs = np.where(self.is_diff[:, None], wb, rhs)
            live |= self.is_diff[:, None]
        # A row that even the largest input cannot reach is neutral: drop it (cheaper, same solution).
        idle = (reach <= rhs) | ~live
        return np.where(idle[:, :, None], 0.0, A), np.where(idle, 1.0, rhs)

    def update_offset(self, s: Sensing, references: np.ndarray, ref_velocity: np.ndarray) -> None:
        """Advance the head-on offsets o_i one step toward their targets (see the module docstring)."""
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
            if threat.any():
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
            if threat.any():
                side = np.where(
                    (miss_d > 1e-3)[:, None],
                    miss / np.maximum(miss_d, 1e-12)[:, None],
                    np.stack([-dv[:, 1], dv[:, 0]], axis=1) / np.sqrt(np.maximum(vv, 1e-12))[:, None],
                )
                shift = np.minimum(need, c.head_on_max)[:, None] * side
                np.add.at(target, i[threat], shift[threat])
            if target.any():
                norm = np.linalg.norm(target, axis=1, keepdims=True)
                target *= np.minimum(1.0, c.head_on_max / np.maximum(norm, 1e-12))
        if not target.any():
            if np.abs(self.offset).max() < 1e-9 and np.abs(self.offset_rate).max() < 1e-9:
                self.offset[:] = 0.0  # settled: snap to rest so the quiet case costs nothing
                self.offset_rate[:] = 0.0
                return
        w = c.head_on_rate
        # Critically damped filter o'' = w^2 (o* - o) - 2 w o', semi-implicit Euler.
        self.offset_rate += self.dt * (w * w * (target - self.offset) - 2 * w * self.offset_rate)
        self.offset += self.dt * self.offset_rate

    def _reference_feasible(
        self,
        u_ref: np.ndarray,
        clf_a: np.ndarray,
        clf_b: np.ndarray,
        rows: BarrierRows,
        tilt_a: np.ndarray,
        tilt_b: np.ndarray,
    ) -> np.ndarray:
        """(N,) True where (u_ref, delta = 0) meets every row and bound (a cheap, conservative test).

        Each row's slack must be at least 1e-9 times its norm, a margin far above the 1e-12 of
        :func:`hmas_mj.qp.reference_is_optimal` on the scaled rows: an agent that passes here passes
        there; an agent near a row's edge goes on to the exact test.
        """
        ok = np.all(np.abs(u_ref) <= self.u_max[:, None], axis=1)
        ok &= dot2(clf_a, u_ref) - clf_b <= -1e-9 * np.sqrt(dot2(clf_a, clf_a) + 1.0)
        if rows.agent.size:
            slack = rows.b - dot2(rows.a, u_ref[rows.agent])
            bad = slack < 1e-9 * np.sqrt(dot2(rows.a, rows.a))
            ok[rows.agent[bad]] = False
        t_slack = tilt_b - np.einsum("nrk,nk->nr", tilt_a, u_ref)
        ok &= np.all(t_slack >= 1e-9 * np.linalg.norm(tilt_a, axis=2), axis=1)
        return ok

    # ---- the step -------------------------------------------------------------------------------------

    def compute(
        self,
        s: Sensing,
        zeta_hat: np.ndarray,
        eps: np.ndarray,
        references: np.ndarray | None = None,
        ref_velocity: np.ndarray | None = None,
    ) -> tuple[np.ndarray, ControlRecord]:
        """Inputs (N, 2) and the step's record.

        Args:
            s: this step's measurements.
            zeta_hat: (N, 6) estimated reference states (eta^_i, f_i).
            eps: (N, 6) zeta^' - A^zeta zeta^ (the observer's own correction; zero with the true leader).
            references, ref_velocity: (N, 2) each agent's estimated reference position and velocity,
                used by the head-on handling (defaults: from zeta_hat).
        """
        n = self.n
        if references is None:
            references = zeta_hat[:, 0:2] + zeta_hat[:, 4:6]
        if ref_velocity is None:
            w_f = self.sc.formation.omega
            f = zeta_hat[:, 4:6]
            ref_velocity = zeta_hat[:, 2:4] + w_f * np.stack([f[:, 1], -f[:, 0]], axis=1)
        self.update_offset(s, references, ref_velocity)
        offset = self.offset if self.cfg.head_on else None
        u_nom, chis = self.tracker.regulate(s.states, zeta_hat, offset)

        # CLF rows (vectorised per group): c^T u - delta <= rhs.
        clf_a = np.zeros((n, 2))
        clf_b = np.zeros(n)
        for g, law, chi in zip(self.groups, self.tracker.laws, chis, strict=True):
            d = law.design
            zh = zeta_hat[g.indices]
            cvec = 2 * chi @ law.PB  # (n, 2)
            rhs = -np.einsum("ij,jk,ik->i", chi, law.M_clf, chi) + np.einsum("ij,ij->i", cvec, zh @ d.U.T)
            if self._cancel_eps:
                rhs += 2 * np.einsum("ij,jk,ik->i", chi, law.PPi, eps[g.indices])
            clf_a[g.indices] = cvec
            clf_b[g.indices] = rhs

        rows = self.barrier_rows(s)
        tilt_a, tilt_b = self.tilt_rows(s)
        # The paper objective has no nominal input (u_ref = 0); the head-on offset then acts through
        # chi~ in the CLF row alone.
        u_ref = u_nom if self.cfg.objective == "filter" else np.zeros((n, 2))

        u = u_ref.copy()
        rec = ControlRecord.start(u_nom, status=QP_SOLVED, offset=self.offset)
        if rows.agent.size:
            np.minimum.at(rec.min_h, rows.agent, rows.h)
        if self.cfg.qp_fast_path:
            # The exact fast path, checked on the raw rows first: the QP record is built only for
            # agents whose reference input breaks a row or a bound (the usual step has none).
            solve = ~self._reference_feasible(u_ref, clf_a, clf_b, rows, tilt_a, tilt_b)
        else:
            solve = np.ones(n, dtype=bool)
        if solve.any():
            # Nothing non-finite reaches ProxSuite (it can loop forever on one): stop the run, naming it.
            for name, arr in (("the objective's input", u_ref), ("the CLF row", clf_a),
                              ("the CLF bound", clf_b), ("a barrier row", rows.a), ("a barrier bound", rows.b),
                              ("a platform row", tilt_a), ("a platform bound", tilt_b)):  # fmt: skip
                if not np.isfinite(arr).all():
                    bad = np.nonzero(~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1))[0]
                    who = rows.agent[bad] if arr is rows.a or arr is rows.b else bad
                    names = ", ".join(self.sc.agent_names[int(i)] for i in np.unique(who)[:4])
                    raise NonFiniteError(f"{name} of the QP is not finite (agent {names})")
            batch = self.layout.fill(
                self.w1, self.w2, u_ref, clf_a, clf_b, rows.agent, rows.slot, rows.a, rows.b, tilt_a,
                tilt_b, self.u_max,
            )  # fmt: skip
            if self.cfg.qp_fast_path:
                solve &= ~reference_is_optimal(batch, u_ref)
            for i in np.nonzero(solve)[0]:
                res = self.qps[i].solve(batch, i, u_ref[i], fallback=self.cfg.fallback)
                u[i] = res.u
                rec.put(i, res)
        np.clip(u, -self.u_max[:, None], self.u_max[:, None], out=self._u_prev)
        # Anti-windup (errata 13): no e^ into z while any of the agent's barrier rows binds, nor (our
        # addition) while its input sits on the box bound.
        if self.cfg.anti_windup:
            at_bound = np.any(np.abs(u) >= self.u_max[:, None] * (1 - 1e-6), axis=1)
            if self.cfg.tilt_limit:  # a UAV held at its tilt limit is saturated too
                at_bound |= np.any(np.abs(s.theta) >= 0.95 * self.cfg.tilt_max, axis=1) & self.is_uav
            self.tracker.advance((rec.active_rows > 0) | at_bound)
        else:
            self.tracker.advance()
        return u, rec


class Controller(Protocol):
    """What the run loop asks of a controller (the built-in ones, or a plug-in named by its import path in
    ``controller.kind = "package.module:Name"``).

    It is built once per run as ``Name(scenario, scene, groups)`` and asked every control step for every
    agent's input. ``compute`` gets the step's :class:`Sensing` (positions, velocities, tilts, obstacle
    motion, drive rows), the estimated reference state zeta^ = (eta^_i, f_i) per agent (N, 6) and the
    observer's correction eps (N, 6); it returns the (N, 2) inputs in each platform's units (a UAV's
    normalised torques, a UGV's point acceleration [m/s^2]; the platforms clip them to their limits) and
    a :class:`ControlRecord` (:meth:`ControlRecord.start` gives one for a controller without a QP).
    """

    def compute(
        self, sense: Sensing, zeta_hat: np.ndarray, eps: np.ndarray
    ) -> tuple[np.ndarray, ControlRecord]: ...


def make_controller(scenario: Scenario, scene: Scene, groups: list[PlatformGroup]) -> Controller:
    """The controller named by ``controller.kind``: ``qp``, ``nominal`` or a plug-in's import path."""
    kind = scenario.controller.kind
    if kind == "nominal":
        return NominalController(scenario, scene, groups)
    if kind == "qp":
        return QpController(scenario, scene, groups)
    cls = load_plugin(kind, "controller.kind", scenario.source)
    ctrl = cls(scenario, scene, groups)
    if not callable(getattr(ctrl, "compute", None)):
        raise ScenarioError(
            f"{scenario.source}: controller.kind: {kind} has no compute(sense, zeta_hat, eps)"
        )
    return ctrl


__all__ = [
    "QP_FAILED",
    "QP_FALLBACK",
    "QP_SOLVED",
    "ControlRecord",
    "Controller",
    "NominalController",
    "NominalTracker",
    "QpController",
    "Sensing",
    "make_controller",
]
