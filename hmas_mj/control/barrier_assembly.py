"""Each step's ECBF rows for every agent: same-layer agents (i != j) and concerning obstacles within the
sensing radius, found by a spatial query (:class:`hmas_mj.control.neighbours.NeighbourRows`); each body
keeps its row slot while in range. "Other" bodies index an extended table: agents 0..N-1, then obstacles
N..N+K-1.

The rows keep a small buffer beyond the required distances (``controller.barrier_buffer``): the barrier
holds h >= 0 in continuous time, and the input held over a control step lets it dip ~1 cm under the
boundary. UAV rows are the relative-degree-4 rows (:func:`hmas_mj.control.barriers.uav_rows`), optionally
with per-row poles from psi (errata 17); UGV rows are squared-distance rows or braking-distance rows
(``controller.ugv_barrier``); UAV pairs share their condition by the acceleration each has left before
its tilt box (``controller.uav_pair_share``); an agent busy evading an obstacle gives its pair rows to
free neighbours (``controller.give_way_distance``).
"""

from __future__ import annotations

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.barriers import (
    PSI_POLE_FLOOR,
    PSI_POLE_MARGIN,
    BarrierRows,
    cone_rows,
    dot2,
    ecbf_gains,
    psi_functions,
    repole_rows,
    slowest_safe_pole,
)
from hmas_mj.control.interface import Sensing
from hmas_mj.control.limits import AgentLimits
from hmas_mj.control.neighbours import Candidates, NeighbourRows
from hmas_mj.control.platform import Plant
from hmas_mj.control.row_kernel import (
    UGV_MODES,
    assemble_rows_into,
    broadcast_tables,
    disturbance_step,
    near_obstacles_any,
    pole_rows,
    row_buffers,
    usual_rows,
)

_EXPS = np.array([4.0, 3.0, 2.0, 1.0])  # (s + p)^4's gains k_j = C(4, j) p^(4 - j), j = 0..3
_COMBS = np.array([1.0, 4.0, 6.0, 4.0])


#: [s] the disturbance observer's time constant without gusts, and with them (``"auto"``): measured on the
#: Table III crossing and cut-in with 0.5 N wind and 0.5 N gusts (docs/plants.md), 0.1 s left 17 unsafe steps
#: with the rate term and 0.05 s none; without gusts 0.1 s is what the campaign and swarms were measured with
OBSERVER_TAU, GUST_OBSERVER_TAU = 0.1, 0.05


def disturbance_settings(scenario: Scenario) -> tuple[float, bool]:
    """The UAV rows' disturbance observer: its time constant [s] and whether its rate enters the rows'
    jerk, with ``controller.disturbance_observer`` / ``disturbance_rate = "auto"`` resolved against the
    scenario's ``[disturbances]``: where it declares gusts (``gust_force > 0``) a gust changes while a UAV
    flies through it, so its rate matters to the relative-degree-4 rows (docs/plants.md: 224 unsafe steps
    on the crossing from the gusts alone without it) and the observer must follow it (0.05 s); without
    gusts the steady wind and model error it measures change slowly, and the rate term only adds noise."""
    c, gusts = scenario.controller, scenario.disturbances.gust_force > 0
    tau = c.disturbance_observer
    if tau == "auto":
        tau = GUST_OBSERVER_TAU if gusts else OBSERVER_TAU
    rate = gusts if c.disturbance_rate == "auto" else bool(c.disturbance_rate)
    return float(tau), rate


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
        self.started = False  # whether the last step's velocities and tilts are kept
        self.prev_v, self.prev_theta = np.zeros((is_uav.size, 2)), np.zeros((is_uav.size, 2))

    def update(self, s: Sensing) -> None:
        if self.started:
            disturbance_step(
                s.v, s.theta, self.prev_v, self.prev_theta, self._G, self._ugv, self._gain, self._dt,
                self.rate, self.d_hat, self.dd_hat,
            )  # fmt: skip
        self.prev_v[:], self.prev_theta[:] = s.v, s.theta
        self.started = True

    def settings(self) -> tuple:
        """Its state and settings as :func:`hmas_mj.control.row_kernel.usual_rows` takes them (which
        steps it in place; the caller sets ``started`` after)."""
        return (self.on, self.rate, self._gain, self._dt, self._G, self._ugv, self.started, self.prev_v,
                self.prev_theta, self.d_hat, self.dd_hat)  # fmt: skip

    def acceleration(self, model: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The UAVs' acceleration for the rows: model (22)'s G theta, plus the estimate when on."""
        return model + self.d_hat[rows] if self.on else model

    def jerk(self, model: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Their jerk: G q, plus the estimate's rate with ``rate``."""
        return model + self.dd_hat[rows] if self.rate else model


class UavRowPoles:
    """The UAV rows' poles where they differ from the configured ones: per row, chosen from psi when it
    comes into range (``controller.ecbf_poles_from_psi``), or faster for the obstacle rows whose psi_k are
    negative this step (``controller.ecbf_repole = "obstacles"``)."""

    def __init__(self, n: int, k: int, K4: tuple[np.ndarray, np.ndarray], P4: tuple[np.ndarray, np.ndarray]):
        self.n, self._K4, self._P4 = n, K4, P4
        self.pole = np.full((n, n + k), np.nan)  # per-row UAV poles [1/s] (ecbf_poles_from_psi)
        self.repoled = 0  # UAV obstacle row-steps given a faster pole (controller.ecbf_repole)

    def from_psi(
        self, iu: np.ndarray, ou: np.ndarray, entering: np.ndarray, share: np.ndarray, H4: np.ndarray,
        b: np.ndarray,
    ) -> None:  # fmt: skip
        """Per-row poles, chosen when the row comes into range: the slowest repeated pole that keeps every
        psi_k >= 0 there (errata 17), times a margin, at most the configured one. Slow poles brake early and
        gently, within the tilt limit, where fixed fast ones let the agent coast and then ask for more snap
        than the tilt rows allow. b (the UAV rows' bounds) moves to the row's gains, in place."""
        poles = self.pole[iu, ou]
        new = entering | np.isnan(poles)
        if np.count_nonzero(new):
            is_obs = ou[new] >= self.n
            p_cfg = np.where(is_obs, self._P4[1][0], self._P4[0][0])
            p_min = slowest_safe_pole(H4[new])
            # faster than configured only where psi itself asks for it
            poles[new] = np.maximum(np.clip(PSI_POLE_MARGIN * p_min, PSI_POLE_FLOOR, p_cfg), 1.05 * p_min)
            self.pole[iu[new], ou[new]] = poles[new]
        pole_rows(iu, ou, self.pole, _EXPS, _COMBS, self._K4[0], self._K4[1], self.n, share, H4, b)

    def repole_obstacles(self, ou: np.ndarray, share: np.ndarray, H4: np.ndarray, b: np.ndarray) -> None:
        """The UAV obstacle rows whose psi_k are negative at the configured poles this step get a faster
        one (:func:`hmas_mj.control.barriers.repole_rows`)."""
        obs = np.nonzero(ou >= self.n)[0]
        self.repoled += repole_rows(H4, share, b, obs, self._P4[1], self._K4[1])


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
        self.dob = DisturbanceObserver(*disturbance_settings(scenario), scenario.run.control_dt, self._G,
                                       lim.is_uav)  # fmt: skip
        self._K4 = (ecbf_gains(c.ecbf_poles_uav), ecbf_gains(c.ecbf_poles_uav_obstacle))
        self._K2 = (ecbf_gains(c.ecbf_poles_ugv), ecbf_gains(c.ecbf_poles_ugv_obstacle))
        self._P4 = (np.asarray(c.ecbf_poles_uav, float), np.asarray(c.ecbf_poles_uav_obstacle, float))
        self._P2 = (np.asarray(c.ecbf_poles_ugv, float), np.asarray(c.ecbf_poles_ugv_obstacle, float))
        self.poles = UavRowPoles(n, Do.shape[1], self._K4, self._P4)
        self._ugv_mode = UGV_MODES[c.ugv_barrier]
        # UAV pairs' shares from the acceleration each has left (``controller.uav_pair_share``)
        self._reach = lim.g_accel * c.tilt_max if c.uav_pair_share == "headroom" else 0.0
        k = Do.shape[1]
        self._tab = tuple(np.zeros((n + k, 2)) for _ in range(5))  # the other bodies' motion (_tables)
        self._zero_add = np.zeros(n + k)
        self._idle = np.zeros(n, dtype=np.int8)
        self._no_one = np.zeros(n, dtype=bool)  # (never written: `near` without obstacles or give-way)
        self._out = row_buffers(16)  # the row kernel's outputs, grown to the most rows a step had
        # agents whose input the backup gate replaced last step: they heed no pair row (set by the QP
        # controller)
        self.overridden = np.zeros(n, dtype=bool)
        self.near = np.zeros(n, dtype=bool)  # agents busy with an obstacle at the last assembly (busy_agents)
        self.psi_checks = 0  # rows that came into sensing range
        self.psi_negative = 0  # ... with some psi_k < 0 there (the barrier may then be violated)

    def rows(self, s: Sensing) -> BarrierRows:
        """This step's ECBF rows: every same-layer agent and concerning obstacle in sensing range (views
        of buffers the next call overwrites: copy what must outlive the step)."""
        if s.neighbours is None and self.neighbours.untreed:
            return self._usual_rows(s)
        if self.dob.on:
            self.dob.update(s)
        cand = self.neighbours.query(s.p, s.obstacles[:, 0])
        if s.neighbours is not None:  # measured neighbours: rows only for tracks within the sensing radius
            cand = tracked(cand, s, self.n, self.neighbours.radius)
        self._cand = cand
        return self._assemble(s, cand)

    def rows_again(self, s: Sensing, agents: np.ndarray | None = None) -> BarrierRows:
        """This step's rows built again from the same bodies in range, with ``u_prev`` and ``overridden``
        as they are now (the backup gate's inputs of this step); nothing counted twice.

        ``agents`` (N,) bool: these agents' rows alone, each bit for bit its row of the whole team's (each
        row is its own arithmetic, in the slot it took this step); the whole team's if a row was dropped
        for want of slots this step (which rows an agent keeps then depends on all of them)."""
        c, repoled = self._cand, self.poles.repoled
        full = agents is None or self.neighbours.prev_agent.size != c.agent.size
        mine = np.ones(c.agent.size, dtype=bool) if full else agents[c.agent]
        cand = Candidates(c.agent[mine], c.other[mine], np.zeros(int(mine.sum()), dtype=c.entering.dtype))
        rows = self._assemble(s, cand, reslot=full)
        self.poles.repoled = repoled
        return rows

    def _usual_rows(self, s: Sensing) -> BarrierRows:
        """:meth:`rows` in one compiled call (:func:`hmas_mj.control.row_kernel.usual_rows`) where the
        neighbours broadcast their state and no layer needs a tree: the same functions in the same order,
        bit for bit the rows the calls one by one give."""
        nb, dob = self.neighbours, self.dob
        buf = self._buffers(nb.most_candidates)
        agent, other, entering, nu, n_cone, n_entering, slots, held = usual_rows(
            (s.p, s.v, s.theta, s.q, s.obstacles), dob.settings(), nb.query_args(), self._tab,
            self._assemble_args(s, buf), nb.slot_args(),
        )  # fmt: skip
        dob.started = dob.on
        nb.queried(agent, other)
        self._cand = Candidates(agent, other, entering)
        return self._finish(buf, agent.size, nu, n_cone, n_entering, True, slots if held else None)

    def _assemble_args(self, s: Sensing, buf: tuple[np.ndarray, ...]) -> tuple:
        """What :func:`hmas_mj.control.row_kernel.assemble_rows_into` takes after the candidates and the
        motion tables, for this step."""
        c, n = self.cfg, self.n
        busy, self.near = busy_agents(
            s.p, s.obstacles, self._Do, c.give_way_distance, self.overridden, self._idle, self._no_one
        )
        # (N + K,) each other body's addition to the required distance [m] (its estimate's uncertainty under
        # imperfect sensing) and to its closing speed [m/s] (``sensing.robust``: the worst velocity of the
        # estimate's confidence set along the line of sight); zero with exact sensing
        dist_add = per_body(self._zero_add, n, s.neighbour_inflation, s.obstacle_inflation)
        speed_add = per_body(self._zero_add, n, s.neighbour_speed_margin, s.obstacle_speed_margin)
        return (
            self.lim.is_uav, (self._D_ext, self._share, dist_add, self._a_ext, self.lim.GF, speed_add),
            self._K4 + self._K2, (self._ugv_mode, c.barrier_buffer, c.braking_gain, self._reach),
            (busy, bool(np.count_nonzero(busy)), self.u_prev), buf,
        )  # fmt: skip

    def _assemble(self, s: Sensing, cand: Candidates, reslot: bool = True) -> BarrierRows:
        m, n = cand.agent.size, self.n
        own_acc, own_jerk, tables = self._tables(s)
        # UAV rows first, then UGV rows (each block has its own formulas); (agent, other) order within.
        buf = self._buffers(m)
        is_uav, pair, gains, mode, give, _ = self._assemble_args(s, buf)
        nu, n_cone, n_entering = assemble_rows_into(
            (cand.agent, cand.other, cand.entering), n, is_uav, (s.p, s.v, *tables, own_acc, own_jerk),
            pair, gains, mode, give, buf,
        )  # fmt: skip
        return self._finish(buf, m, nu, n_cone, n_entering, reslot)

    def _finish(
        self, buf: tuple[np.ndarray, ...], m: int, nu: int, n_cone: int, n_entering: int, reslot: bool,
        slots: np.ndarray | None = None,
    ) -> BarrierRows:  # fmt: skip
        """The rows in ``buf`` (``m`` of them, ``nu`` UAV rows first) with the poles, cone rows and psi
        counts the settings ask for, and their slots (``slots``: found already, the usual step)."""
        n, c = self.n, self.cfg
        i, o, a, b, h = buf[0][:m], buf[1][:m], buf[3][:m], buf[4][:m], buf[5][:m]
        H4, H2, share = buf[6][:nu], buf[7][: m - nu], buf[14]
        if nu and c.ecbf_poles_from_psi:
            self.poles.from_psi(i[:nu], o[:nu], buf[2][:nu], share[:nu], H4, b[:nu])
        elif nu and c.ecbf_repole == "obstacles":
            self.poles.repole_obstacles(o[:nu], share[:nu], H4, b[:nu])
        if n_cone:  # collision-cone rows for the UGVs' obstacles (pairs keep the braking rows)
            cone = buf[9][:m]
            dp, dv, acc_o, dist = (x[:m][cone] for x in buf[10:14])
            a[cone], b[cone], _ = cone_rows(
                dp, dv, -acc_o, dist, c.braking_gain, share[:m][cone], self._cone_T
            )  # fmt: skip
        if n_entering:
            checks, negative = count_entering(buf[2][:m], nu, o >= n, H4, H2, (self._P4, self._P2))
            self.psi_checks += checks
            self.psi_negative += negative
        if not reslot:  # (rows_again: every row kept its slot this step)
            return BarrierRows(i, o, a, b, h, self.neighbours.slot[i, o].astype(int))
        if slots is not None:  # (the usual step: nobody came or went)
            return BarrierRows(i, o, a, b, h, slots)
        keep, slot = self.neighbours.assign(i, o, h)
        if np.count_nonzero(keep) != keep.size:
            i, o, a, b, h = i[keep], o[keep], a[keep], b[keep], h[keep]
        return BarrierRows(i, o, a, b, h, slot)

    def _buffers(self, m: int) -> tuple[np.ndarray, ...]:
        """The row kernel's outputs, with room for ``m`` rows (grown by doubling, kept between steps)."""
        if self._out[0].shape[0] < m:
            self._out = row_buffers(max(m, 2 * self._out[0].shape[0]))
        return self._out

    def _tables(self, s: Sensing) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """A UAV's own acceleration and jerk (N, 2), and what each other body contributes to the relative
        motion, (N + K, 2) each: position, velocity, acceleration, jerk, snap (agents 0..N-1, then obstacles).

        A neighbour UAV's acceleration and jerk are G theta_j, G q_j; its input is its own share, so its snap
        is left out, as is a neighbour UGV's acceleration. Obstacles contribute their scripted motion.
        """
        n, ob, t = self.n, s.obstacles, self._tab
        nb = s.neighbours
        if nb is None:  # neighbours broadcast their own state
            dob = self.dob
            own_acc, own_jerk = broadcast_tables(
                s.p, s.v, s.theta, s.q, self._G, dob.d_hat, dob.dd_hat, (dob.on, dob.rate), ob, t
            )
            return own_acc, own_jerk, t
        # measured (sensing.neighbours): the others' tracks; a UAV's acceleration from the track ("ca",
        # else zero), its jerk unknown (zero); an agent's own state stays exact
        own_acc, own_jerk = self.dob.acceleration(self._G * s.theta), self.dob.jerk(self._G * s.q)
        P, V, acc, jerk, snap = t
        P[n:], V[n:], acc[n:], jerk[n:], snap[n:] = ob[:, 0], ob[:, 1], ob[:, 2], ob[:, 3], ob[:, 4]
        P[:n], V[:n] = nb[:, 0], nb[:, 1]
        acc[:n] = np.where(self.lim.is_uav[:, None], nb[:, 2], 0.0)
        jerk[:n], snap[:n] = 0.0, 0.0
        return own_acc, own_jerk, t


def busy_agents(
    p: np.ndarray, obstacles: np.ndarray, Do: np.ndarray, give_way: float, overridden: np.ndarray,
    idle: np.ndarray, no_one: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(N,) int8: 1 for agents close to an obstacle's safe distance ``Do`` (N, K) [m] plus ``give_way``
    [m] (``controller.give_way_distance``), 2 for agents the backup gate overrode last step
    (``overridden``), 0 for the rest; and (N,) bool, the first of them (``idle`` and ``no_one``: kept
    zero arrays for the step without either).

    Give way (our addition): an agent busy evading an obstacle leaves its pair rows to free neighbours;
    each free neighbour takes the whole pair condition, with the busy agent's input as known
    acceleration (a neighbour UGV) or snap (a UAV, G F u): last step's, or this step's where the pair
    re-solve runs (``controller.backup_resolve``, :func:`hmas_mj.control.qp_controller.resolve_pairs`).
    The fixed split would ask the busy agent for a share it has no input left for (two UGVs squeezed
    by an obstacle in swarm_64). An overridden agent drives its backup whatever its rows say, so its
    neighbours, busy or not, take its share (campaign seed 40: ugv2 on its backup ran into ugv6, which
    held only half of the pair condition).
    """
    over = np.count_nonzero(overridden)
    if not (give_way > 0 and obstacles.shape[0]):
        return (idle if not over else overridden.astype(np.int8) * 2), no_one
    near = np.empty(p.shape[0], dtype=bool)
    near_obstacles_any(p, obstacles, Do, give_way, near)
    busy = near.astype(np.int8)
    if over:
        busy[overridden] = 2
    return busy, near


def per_body(
    zeros: np.ndarray, n: int, agents: np.ndarray | None, obstacles: np.ndarray | None
) -> np.ndarray:
    """(N + K,) the n agents' values, then the obstacles', zero where None (``zeros`` itself if both are)."""
    if agents is None and obstacles is None:
        return zeros
    add = np.zeros(zeros.size)
    if agents is not None:
        add[:n] = agents
    if obstacles is not None:
        add[n:] = obstacles
    return add


def tracked(cand: Candidates, s: Sensing, n: int, radius: float) -> Candidates:
    """The candidates whose other agent's track (not its true position) lies within the sensing ``radius``
    [m] of the agent (``sensing.neighbours = "measured"``): a neighbour not measured yet gives no row."""
    pair = cand.other < n
    if not np.count_nonzero(pair):
        return cand
    d = s.p[cand.agent[pair]] - s.neighbours[cand.other[pair], 0]
    keep = np.ones(cand.agent.size, dtype=bool)
    keep[pair] = dot2(d, d) <= radius**2
    if np.count_nonzero(keep) == keep.size:
        return cand
    return Candidates(cand.agent[keep], cand.other[keep], cand.entering[keep])


def count_entering(
    entering: np.ndarray, nu: int, is_obs: np.ndarray, H4: np.ndarray | None, H2: np.ndarray | None,
    poles: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
) -> tuple[int, int]:  # fmt: skip
    """Errata 17: the ECBF keeps h >= 0 only from states where every psi_k >= 0. Each row that came into
    sensing range this step (``entering``) is checked there, the rows of one kind and pole set at once (at
    256 agents dozens enter per step); ``poles``: the UAV and UGV (pair, obstacle) poles. Returns (rows
    checked, rows with some psi_k < 0)."""
    rows = np.nonzero(entering)[0]
    negative = 0
    uav = rows < nu
    for H, picked, pk in ((H4, rows[uav], poles[0]), (H2, rows[~uav], poles[1])):
        for kind in (0, 1):  # pair rows, obstacle rows
            sel = picked[is_obs[picked] == bool(kind)]
            if sel.size:
                H_sel = H[sel if H is H4 else sel - nu]
                negative += int(np.any(psi_functions(H_sel, pk[kind]) < 0, axis=1).sum())
    return rows.size, negative
