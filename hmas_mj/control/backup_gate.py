"""A gatekeeper for the diff-drive UGVs: the QP's input is applied only while some backup manoeuvre
from the state it leads to stays clear of every obstacle; otherwise the agent drives its backup.

Why: the QP's barrier rows look one control step ahead. A diff-drive UGV that brakes and reverses ahead
of a slow oblique obstacle can reach states from which no input keeps it safe (docs/physical_layer.md,
"Oblique slow obstacles"): its look-ahead point's heading dynamics are unstable in reverse and the
yaw-rate limit caps how far it can step aside. The gate looks a few seconds ahead instead, in the spirit
of the backup-set methods (Gurriet et al., ICCPS 2018; the gatekeeper of Agrawal and Panagou, 2023): every
control step, for each diff-drive UGV with an obstacle of its layer near enough to matter within the
horizon,

1. the unicycle is stepped one control step under the QP's input (:func:`predict_step`); with
   ``backup_gate = "reversing"`` the check goes on only while the vehicle reverses or brakes (its QP's
   input slows it down), or has been overridden and its QP's input has not passed since (driving forward,
   the point's heading dynamics are stable and the QP's one-step view is enough; the latch keeps a vehicle
   that a backup has just stopped from being handed back to the QP at v = 0);
2. every backup policy (:mod:`hmas_mj.control.backup_kernels`: stop, straight back, hold on at the
   present forward speed, turn to one of ``backup_headings`` headings and drive off at ``backup_speed``)
   is simulated from there for ``backup_horizon`` (and beyond, at its final velocity) against the
   obstacles' prediction at their present velocity and acceleration;
3. if one keeps a clearance of ``backup_margin`` beyond the required distance, the QP's input stands.
   Otherwise the backups are simulated from the current state and one replaces the QP's input for this
   step (an *override*): of the clear ones, those also clear of the same-layer neighbours'
   constant-velocity prediction (else the one that comes least close to them), the one whose first input
   departs least from the QP's. With none clear by the margin from here either, the QP's input still
   stands where the best backup from the state it leads to keeps :data:`GAIN_TO_STAND` (under imperfect
   sensing, at least the deciding obstacles' position margin eps_p) more clearance than the best from
   here (overriding it would take a better plan away; counted as ``qp_stood``);
   otherwise, with ``backup_dash_speed`` > 0 (4 m/s by default: docs/safety_campaign.md), the headings are
   simulated again at that speed (straight back excepted), and that set replaces the first where its
   clearest is clearer; then the clearest drives (ties, as when every backup keeps the clearance the
   vehicle has now, to the one leaning most the QP's way); where even that one comes inside the required
   distance the override is counted as ``no_clear_backup``. Handing the vehicle back to the QP there
   whatever its step does left campaign seeds 67 and 180 unsafe (docs/physical_layer.md, "The backup gate").

An override (or a softened QP) leaves the agent's pair neighbours holding the whole pair condition; with
``backup_resolve`` (on by default) they solve again with its input of this step known, then are checked
here themselves (:func:`hmas_mj.control.qp_controller.resolve_pairs`).

Only obstacles decide: they brake for nobody, while pairs of agents share their rows in the QP. With
``backup_pairs = "infeasible"`` the same-layer neighbours decide too for a vehicle whose QP was infeasible
this step (softened or failed: its pair rows were given up), at their constant-velocity prediction; off by
default, as it made swarm_256 under ``ipp`` worse (docs/physical_layer.md, "The backup gate"). An
override bypasses the QP for that agent and step (pair and platform rows included), so the counts go
to metrics.json (``qp.backup_gate``), and the agent's internal model does not integrate its error then
(the input is the backup's, not the regulator's). The backups plan with what the platform delivers
(its ``input_limit``), not with the QP's box, which the ``barrier_limits = "scenario"`` ablation widens.
Feeding the backup to the QP as its reference instead, with or without the agent's obstacle rows, was
tried and left campaign seed 180 unsafe (docs/changelog.md, "Physical layer").
"""

from __future__ import annotations

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.backup_kernels import (
    FIXED_POLICIES,
    STRAIGHT_BACK,
    backup_input,
    backup_margins,
    near_table,
    predict_step,
    quick_checks,
)
from hmas_mj.control.interface import Sensing
from hmas_mj.control.platform import Plant
from hmas_mj.control.qp import QP_SOLVED

#: backup accelerations as shares of the platform's box bound: forward / backward, and the box itself
SPEED_ACCEL_SHARE = 0.5
BOX_SHARE = 0.8
#: yaw acceleration of the backups [rad/s^2]; their yaw rate: this share of ``yaw_rate_max`` (or of
#: DEFAULT_YAW_RATE [rad/s] where the QP has no yaw-rate limit)
YAW_ACCEL = 4.0
YAW_RATE_SHARE = 0.9
DEFAULT_YAW_RATE = 1.5
#: [m] where no backup is clear by the margin, the QP's input stands only if the best backup from where it
#: leads keeps this much more clearance than the best from here: "no worse" alone let an adversarial
#: input ride the edge while the plant's departures from the one-step prediction piled up
#: (tests/test_backup_gate.py: 185 agent-steps with no backup left, 8e-5 m inside)
GAIN_TO_STAND = 1e-3


def gain_to_stand(s: Sensing, near: np.ndarray) -> float:
    """[m] how much clearance the QP's step must gain on the clearest backup to stand: GAIN_TO_STAND,
    or under imperfect sensing the largest position margin eps_p of the obstacles that decide (``near``).
    A gain smaller than the estimate's own uncertainty flips with the next measurement (campaign seed 146
    with 0.1 m noise: the QP's chattering input stood for 0.4 s on gains of millimetres, and ugv2 came
    0.36 m inside a 4.95 m/s obstacle's distance). Also how close to the clearest backup the one driven
    last step may stay and go on driving (``BackupGate._pick``)."""
    if s.obstacle_inflation is None or not np.count_nonzero(near):
        return GAIN_TO_STAND
    return max(GAIN_TO_STAND, float(s.obstacle_inflation[near].max()))


def backup_discs(
    s: Sensing, i: int, near: np.ndarray, D: np.ndarray, D_pairs: np.ndarray, mate_reach: float,
    strained: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int] | None:  # fmt: skip
    """The moving discs agent i's backups must clear: positions, velocities, accelerations (zero for
    the neighbours) and distances [m] of the ``near`` obstacles (its row of :func:`near_obstacles`,
    distances ``D``), then of the same-layer neighbours within ``mate_reach`` [m] of their distances
    ``D_pairs`` (agent i's row, NaN: another layer); their growth rates [m/s] (the velocity margins of
    ``sensing.robust``, zero without); and how many of them decide (the obstacles', or, for a
    ``strained`` agent, every one). None: nothing near that decides."""
    obs_p, obs_v = s.obstacles[:, 0], s.obstacles[:, 1]
    if not np.count_nonzero(near) and not strained:
        return None
    mates = np.isfinite(D_pairs) & (np.hypot(*(s.p - s.p[i]).T) - D_pairs < mate_reach)
    if strained and not np.count_nonzero(near) and not np.count_nonzero(mates):
        return None
    op = np.concatenate([obs_p[near], s.p[mates]])
    ov = np.concatenate([obs_v[near], s.v[mates]])
    oa = np.concatenate([s.obstacles[near, 2], np.zeros((int(mates.sum()), 2))])
    dist = np.concatenate([D[near], D_pairs[mates]])
    no_obs, no_mates = np.zeros(int(near.sum())), np.zeros(int(mates.sum()))
    obs_grow = no_obs if s.obstacle_speed_margin is None else s.obstacle_speed_margin[near]
    mate_grow = no_mates if s.neighbour_speed_margin is None else s.neighbour_speed_margin[mates]
    grow = np.concatenate([obs_grow, mate_grow])
    return op, ov, oa, dist, grow, dist.size if strained else int(near.sum())


def near_obstacles(
    s: Sensing, agents: np.ndarray, D: np.ndarray, reach: np.ndarray, horizon: float
) -> tuple[np.ndarray, np.ndarray]:
    """(M, K) the obstacles near enough to matter within the ``horizon`` [s] for each diff-drive UGV of
    ``agents`` (their gap less than ``reach`` (K,) [m] plus the vehicle's own speed times the horizon),
    and (M, K) the distances [m] they must keep (``D`` (M, K), inflated under imperfect sensing)."""
    D = D if s.obstacle_inflation is None else D + s.obstacle_inflation
    near = np.empty(D.shape, dtype=bool)
    # (compiled: np.isfinite(D) & (hypot(p_i - o_k) - D < reach + |v_i| horizon), element for element)
    near_table(s.p, agents, s.obstacles, D, reach, s.unicycle[:, 1], horizon, near)
    return near, D


def dashes_clearer(
    x: np.ndarray, l: float, discs: tuple, dash_args: tuple, steps: tuple[float, int], out: np.ndarray,
    scratch: np.ndarray,
) -> bool:  # fmt: skip
    """Whether the headings at the dash speed (``dash_args``: n_head, speed, limits) clear the ``discs``
    (:func:`backup_discs`) better than the clearest backup in ``out``, from state x; if so their margins
    replace ``out``. Where none at backup_speed is clear, a set of their own (the falsifier's 4.6 m/s
    obstacle turning 3.35 s out onto ugv6: every 1.5 m/s backup came 1 m inside). Straight back stays out
    of it: backing fast was the trap of campaign seed 180."""
    op, ov, oa, dist, grow, k_obs = discs
    backup_margins(x, l, op, ov, oa, dist, grow, k_obs, 0.0, *dash_args, *steps, scratch)
    scratch[STRAIGHT_BACK, :] = -np.inf
    if scratch[:, 0].max() <= out[:, 0].max():
        return False
    out[:] = scratch
    return True


class BackupGate:
    """Holds the settings and counters of the diff-drive UGVs' backup check (module docstring)."""

    def __init__(self, scenario: Scenario, plant: Plant):
        c = scenario.controller
        self.dt = scenario.run.control_dt
        self.horizon = c.backup_horizon
        self.margin = c.backup_margin
        self.speed = c.backup_speed
        self.dash_speed = c.backup_dash_speed
        self.n_head = c.backup_headings
        self.reversing_only = c.backup_gate == "reversing"
        self.pairs_decide = c.backup_pairs == "infeasible"
        self.steps = max(1, int(round(self.horizon / c.backup_step)))
        self.step = self.horizon / self.steps
        diff = [g for g in plant.platforms if g.drive == "diff"]
        self.agents = np.concatenate([g.indices for g in diff]) if diff else np.zeros(0, int)
        self.lookahead = np.concatenate([g.lookahead for g in diff]) if diff else np.zeros(0)
        # what the platform delivers, not the QP's box (the `barrier_limits = "scenario"` ablation plans
        # with more): a backup the vehicle cannot drive proves nothing
        limit = np.concatenate([np.broadcast_to(g.input_limit, len(g)) for g in diff] or [np.zeros(0)])
        self.u_box = BOX_SHARE * limit
        self.accel = SPEED_ACCEL_SHARE * limit
        w_max = c.yaw_rate_max if c.yaw_rate_max > 0 else DEFAULT_YAW_RATE
        self.yaw_rate = YAW_RATE_SHARE * w_max
        self.D = plant.obstacle_safe_distances[self.agents]  # (M, K), NaN: another layer
        self.D_pairs = plant.safe_distances  # (N, N), NaN: another layer or the diagonal
        self._out = np.empty((FIXED_POLICIES + self.n_head, 2))  # from the current state (``_pick`` reads it)
        self._out_qp = np.empty_like(self._out)  # from where the QP's input leads
        self._out_dash = np.empty_like(self._out)  # from the current state at the dash speed
        self._zero_grow = np.zeros(plant.obstacle_safe_distances.shape[1])
        self._x = np.empty(5)
        self._x1 = np.empty(5)
        self._watch = np.zeros(self.agents.size, dtype=bool)  # "reversing": still watched after reversing
        self._last = np.zeros(self.agents.size, dtype=np.int64)  # each vehicle's last clear backup
        self._drove = np.full(self.agents.size, -1, dtype=np.int64)  # the backup driven with none clear
        self._drove_dash = np.zeros(self.agents.size, dtype=bool)  # ... of the dash-speed set
        self.overrides = 0  # agent-steps whose QP input the backup replaced
        self.checks = 0  # agent-steps checked
        self.no_backup = 0  # overrides where every backup came inside the distance (the clearest drove)
        self.qp_stood = 0  # agent-steps with no backup clear by the margin where the QP's step gained on them

    def stats(self) -> dict[str, int]:
        """The counters for the run's metrics."""
        return {
            "backup_checks": self.checks,
            "backup_overrides": self.overrides,
            "backup_none": self.no_backup,
            "backup_qp_stood": self.qp_stood,
        }

    def apply(
        self, s: Sensing, u: np.ndarray, status: np.ndarray | None = None, only: np.ndarray | None = None
    ) -> np.ndarray:
        """Check (and where needed replace) each diff-drive UGV's input in u (N, 2), in place; returns the
        (N,) mask of the agents overridden this step. ``status`` (N,): this step's QP status per agent;
        with ``backup_pairs = "infeasible"`` the neighbours of those not solved (fallback or failed) decide
        too. ``only`` (N,): check these agents alone (``controller.backup_resolve``'s second pass)."""
        over = np.zeros(u.shape[0], dtype=bool)
        if not self.agents.size or s.unicycle is None:
            return over
        strained = None
        if self.pairs_decide and status is not None:
            strained = status[self.agents] != QP_SOLVED
        if not s.obstacles.shape[0] and (strained is None or not np.count_nonzero(strained)):
            return over
        obs_v = s.obstacles[:, 1]
        reach = (np.hypot(obs_v[:, 0], obs_v[:, 1]) + self.speed + 1.0) * self.horizon
        near, D = near_obstacles(s, self.agents, self.D, reach, self.horizon)
        tight = np.zeros(self.agents.size, bool) if strained is None else strained
        if only is not None:  # (N,) mask: check these agents alone
            near, tight = near & only[self.agents][:, None], tight & only[self.agents]
        # The usual step, compiled: the obstacles alone decide whether the QP's input passes.
        quick = np.nonzero(near.any(axis=1) & ~tight)[0]
        policy = (self.accel, YAW_ACCEL, self.yaw_rate, self.u_box, self.n_head, self.speed, self.step,
                  self.steps, self.margin, self.reversing_only)  # fmt: skip
        grow = self._zero_grow if s.obstacle_speed_margin is None else s.obstacle_speed_margin
        checks, failed = quick_checks(
            quick, self.agents, s.p, s.unicycle, u, self.lookahead, near, s.obstacles, D, grow, self.dt,
            self._watch, self._last, policy, self._out,
        )  # fmt: skip
        self.checks += checks
        if np.count_nonzero(self._drove >= 0):  # handed back to the QP (passed, not tight): no backup goes on
            kept = tight.copy()
            kept[failed] = True
            self._drove[~kept] = -1
        for m in np.union1d(failed, np.nonzero(tight)[0]):
            self._decide(s, u, over, int(m), near[m], D[m], bool(tight[m]))
        return over

    def _decide(
        self, s: Sensing, u: np.ndarray, over: np.ndarray, m: int, near: np.ndarray, D: np.ndarray,
        tight: bool,
    ) -> None:  # fmt: skip
        """Vehicle m (an index into ``agents``) past the quick check: no backup clear of its obstacles from
        where the QP's input leads (or, ``tight``, its neighbours decide too and it is checked here).
        ``near``, ``D``: its row of :meth:`_near`."""
        i = int(self.agents[m])
        discs = backup_discs(s, i, near, D, self.D_pairs[i], 2 * self.speed * self.horizon, tight)
        if discs is None:
            return
        op, ov, oa, dist, grow, k_obs = discs
        l = float(self.lookahead[m])
        psi, v, w = s.unicycle[i]
        x = self._x
        x[0], x[1] = s.p[i, 0] - l * np.cos(psi), s.p[i, 1] - l * np.sin(psi)
        x[2], x[3], x[4] = psi, v, w
        predict_step(x, l, float(u[i, 0]), float(u[i, 1]), self.dt, self._x1)
        forward = v >= 0.0 and self._x1[3] >= v  # driving forward, not braking
        limits = (float(self.accel[m]), YAW_ACCEL, self.yaw_rate, float(self.u_box[m]))
        args = (self.n_head, self.speed, *limits)
        out, steps, x1 = self._out, (self.step, self.steps), self._x1
        if tight:
            if self.reversing_only and forward and not self._watch[m]:
                return
            self.checks += 1
            # (the policy that passed last time is tried first; the search stops at a clear one)
            first, need = self._last[m], self.margin
            k = backup_margins(x1, l, op, ov, oa, dist, grow, k_obs, self.dt, *args, *steps, out, first, need)
            if k >= 0:
                self._last[m] = k
                self._watch[m] = not forward
                self._drove[m] = -1
                return
        backup_margins(x, l, op, ov, oa, dist, grow, k_obs, 0.0, *args, *steps, out)
        best_now = out[:, 0].max()
        gain = gain_to_stand(s, near)
        if best_now < self.margin:
            # None is clear by the margin from here either: the QP's input stands if its step gains on
            # the clearest backup, as overriding it would take a better plan away (campaign seeds 151
            # and 153: a forward evasion of a fast obstacle the backups cannot certify).
            out_qp = self._out_qp
            backup_margins(x1, l, op, ov, oa, dist, grow, k_obs, self.dt, *args, *steps, out_qp)
            if out_qp[:, 0].max() >= best_now + gain:
                self._watch[m] = True
                self._drove[m] = -1
                self.qp_stood += 1
                return
        dash = False
        if best_now < self.margin and self.dash_speed > self.speed:
            dash_args = (self.n_head, self.dash_speed, *limits)
            dash = dashes_clearer(x, l, discs, dash_args, steps, out, self._out_dash)
            if dash:
                args = dash_args
        if dash != self._drove_dash[m]:  # a backup of the other set is no backup to go on with
            self._drove[m] = -1
        self._drove_dash[m] = dash
        # under imperfect sensing, the backup driven last step with none clear goes on unless another
        # is clearer by more than a measurement can move (``_pick``)
        hold = gain if np.count_nonzero(grow) else None
        u[i] = self._pick(x, l, u[i], args, m, hold)
        over[i] = True
        self._watch[m] = True  # watched until the QP's own input passes again
        self.overrides += 1

    def _pick(self, x: np.ndarray, l: float, u_qp: np.ndarray, args: tuple, m: int,
              hold: float | None = None) -> np.ndarray:  # fmt: skip
        """The overriding input for vehicle m, from the margins of every backup from the current state x
        in ``_out``. ``hold`` [m] (imperfect sensing): where none is clear, the backup driven last step
        with none clear goes on while its clearance is within ``hold`` of the clearest."""
        out = self._out
        clear = out[:, 0] >= self.margin
        if not clear.any() and hold is not None:
            # Under noise the clearances, each guaranteed over the velocity set, differ between backups by
            # less than the next measurement moves them, and the clearest flips: campaign seeds 164 and
            # 125 with 0.1 m / 50 ms sensing alternated between holding on and turning away every few
            # steps, drove neither, and came 0.64 / 0.03 m inside.
            best = out[:, 0].max()
            k = int(self._drove[m])
            if k < 0 or out[k, 0] < best - hold:
                k = int(np.argmax(out[:, 0]))
            self._drove[m] = k
            self.no_backup += int(best < 0.0)
            return backup_input(k, x, l, *args)
        self._drove[m] = -1
        if not clear.any():
            # None is clear by the margin: the clearest drives. Handing the vehicle back to the QP here
            # (in a state its one-step rows were not planned for) took campaign seed 67 (4 m/s obstacles)
            # 3 m inside, where following the clearest backup ends 0.01 m inside; the one nearest the QP's
            # input among those that keep the distance rides the edge (an adversarial QP took the point
            # 2e-4 m inside in tests/test_backup_gate.py).
            # Ties (every backup that never comes closer than the vehicle is now, when it is within the
            # margin already) go to the one whose first input leans most the QP's way (largest u . u_qp):
            # else the stop policy, first, or nearest a small QP input, would hold a vehicle there that
            # the QP drives away.
            best = out[:, 0].max()
            self.no_backup += int(best < 0.0)  # every backup comes inside the distance
            tied = np.nonzero(out[:, 0] == best)[0]
            firsts = np.array([backup_input(int(k), x, l, *args) for k in tied])
            return firsts[int(np.argmax(firsts @ u_qp))]
        # clear of the neighbours too where one is, else the one that comes least close to them
        both = clear & (out[:, 1] >= 0.0)
        if both.any():
            pick = np.nonzero(both)[0]
        else:
            pick = np.array([int(np.argmax(np.where(clear, out[:, 1], -np.inf)))])
        firsts = np.array([backup_input(int(k), x, l, *args) for k in pick])
        return firsts[np.argmin(((firsts - u_qp) ** 2).sum(axis=1))]
