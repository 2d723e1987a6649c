"""The ``qp`` controller: the CLF-ECBF quadratic program (44) per agent, solved with ProxSuite (see
:mod:`hmas_mj.control.qp`)::

    min  w1 |u - u_ref|^2 + w2 delta^2          (``filter``: u_ref = u_nom; ``paper``: u_ref = 0)
    s.t. 2 chi~^T P B u - delta <= -chi~^T (P A + A^T P + beta P) chi~ + 2 chi~^T P B U zeta^
                                   + 2 chi~^T P Pi eps                     (errata 11)
         -c_io^T u <= d_io (drift_io + K H_io)   for every agent/obstacle o in sensing range
         platform rows (UAV tilt, diff UGV wheels), |u|_inf <= u_max, delta >= 0

The pieces, one module each: the nominal tracker (:mod:`hmas_mj.control.tracker`), the barrier rows
(:mod:`hmas_mj.control.barrier_assembly`), the platform rows (:mod:`hmas_mj.control.platform_rows`) and
the head-on offset (:mod:`hmas_mj.control.head_on`); this class adds the CLF rows, the exact fast path,
the dispatch to the kept QP objects and the anti-windup of errata 13.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.active_set import answer_exactly, warm_up
from hmas_mj.control.backup_gate import BackupGate
from hmas_mj.control.barrier_assembly import BarrierAssembler
from hmas_mj.control.barriers import BarrierRows
from hmas_mj.control.head_on import HeadOnOffset
from hmas_mj.control.interface import ControlRecord, Sensing
from hmas_mj.control.limits import AgentLimits
from hmas_mj.control.platform import Plant
from hmas_mj.control.platform_rows import PlatformRows
from hmas_mj.control.qp import QP_SOLVED, AgentQp, QpLayout, reference_is_optimal
from hmas_mj.control.qp_kernels import clf_bounds, reference_feasible, smallest_per_agent, windup_freeze
from hmas_mj.control.tracker import NominalTracker
from hmas_mj.control.tracker_kernels import clf_rows_group
from hmas_mj.errors import NonFiniteError


class QpController:
    """The CLF-ECBF QP controller (44) with ProxSuite, one kept QP object per agent."""

    def __init__(self, scenario: Scenario, plant: Plant):
        self.sc = scenario
        self._names = scenario.agent_names  # (a property that builds the tuple: once, not per solve)
        self.cfg = c = scenario.controller
        self.groups = plant.platforms
        self.tracker = NominalTracker(scenario, list(plant.platforms))
        self.lim = lim = AgentLimits.of(scenario, plant)
        self.n = lim.n
        self.is_uav, self.is_diff, self.u_max = lim.is_uav, lim.is_diff, lim.u_max
        self.w1, self.w2 = c.weights
        self._u_lo, self._u_hi = -self.u_max[:, None], self.u_max[:, None].copy()
        # The observer's correction eps moves the target: errata 11's row asks u to cancel its effect
        # -2 chi~^T P Pi eps within the step; it is not matched to the input, so the row then demands
        # large, sign-flipping inputs (spikes at every mask edge). "iss" leaves it as a disturbance.
        self._cancel_eps = c.clf_observer_term == "cancel"
        self.dt = scenario.run.control_dt
        self.barriers = BarrierAssembler(scenario, plant, lim)
        self.platform_rows = PlatformRows(c, lim)
        self.wheel_rows = self.platform_rows.wheel_rows  # the run loop then senses the diff UGVs' drive rows
        self.head_on = HeadOnOffset(scenario, plant)
        self.layout = QpLayout(self.barriers.neighbours.capacity, self.platform_rows.count)
        self.qps = [AgentQp(int(r), c.qp_tolerance) for r in self.layout.capacity]
        self.timing: np.ndarray | None = None  # [row assembly, QP fill + solves] [s], when enabled
        self.active_set_solves = 0  # agent-steps answered by the exact active-set path
        self._compiled = not self.cfg.qp_active_sets  # the active-set kernel: compiled in the first step
        self.gate = BackupGate(scenario, plant) if c.backup_gate != "off" else None
        self._softened = np.zeros(self.n, dtype=bool)  # agents whose QP was not solved exactly last step

    # ---- the pieces, by their names -------------------------------------------------------------------

    @property
    def offset(self) -> np.ndarray:
        """(N, 2) this step's head-on target offsets [m]."""
        return self.head_on.offset

    @property
    def neighbours(self):  # noqa: ANN201 - NeighbourRows
        return self.barriers.neighbours

    def barrier_rows(self, s: Sensing) -> BarrierRows:
        """This step's ECBF rows (:meth:`BarrierAssembler.rows`)."""
        return self.barriers.rows(s)

    def tilt_rows(self, s: Sensing) -> tuple[np.ndarray, np.ndarray]:
        """This step's platform rows, (N, 6, 2) and (N, 6) (:class:`PlatformRows`)."""
        return self.platform_rows(s)

    def stats(self) -> dict[str, int]:
        """Counts for the metrics: ECBF rows entering range (psi_k < 0), dropped rows, active-set answers."""
        b = self.barriers
        dropped = b.neighbours.dropped
        return {
            "psi_checks": b.psi_checks,
            "psi_negative": b.psi_negative,
            "repoled": b.poles.repoled,
            "barrier_rows_dropped": dropped,
            "qp_active_set_solves": self.active_set_solves,
            **({} if self.gate is None else self.gate.stats()),
        }

    def enable_timing(self) -> np.ndarray:
        """Accumulate wall time [s] of row assembly (barrier and platform rows) and of the QP (fill and
        solves) into the returned array, every step from now on (for ``hmas-mj bench``)."""
        self.timing = np.zeros(2)
        return self.timing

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
        if not self._compiled:
            warm_up()
            self._compiled = True
        if self.head_on.watching:
            if references is None:
                references = zeta_hat[:, 0:2] + zeta_hat[:, 4:6]
            if ref_velocity is None:
                w_f = self.sc.formation.omega
                f = zeta_hat[:, 4:6]
                ref_velocity = zeta_hat[:, 2:4] + w_f * np.stack([f[:, 1], -f[:, 0]], axis=1)
            self.head_on.update(s, references, ref_velocity)
        # (a zero offset changes nothing: x - 0 = x)
        offset = self.offset if self.cfg.head_on and not self.head_on.quiet else None
        cancel = eps if self._cancel_eps else None
        fused = self.tracker.regulate_with_clf(s.states, zeta_hat, offset, cancel)
        if fused is not None:  # (one compiled call: the same two steps)
            u_nom, clf_a, clf_b = fused
        else:
            u_nom, chis = self.tracker.regulate(s.states, zeta_hat, offset)
            clf_a, clf_b = clf_rows(self.tracker, chis, cancel)
        t0 = time.perf_counter() if self.timing is not None else 0.0
        rows = self.barrier_rows(s)
        tilt_a, tilt_b = self.tilt_rows(s)
        if self.timing is not None:
            self.timing[0] += time.perf_counter() - t0
        # The paper objective has no nominal input (u_ref = 0); the head-on offset then acts through
        # chi~ in the CLF row alone.
        u_ref = u_nom if self.cfg.objective == "filter" else np.zeros((n, 2))

        u = u_ref.copy()
        rec = ControlRecord.start(u_nom, status=QP_SOLVED, offset=self.offset)
        rec.min_h_obstacle = np.empty(n)
        rec.min_h_obstacle.fill(np.inf)  # (np.full's Python wrapper costs more than the fill)
        if rows.agent.size:
            smallest_per_agent(rows.agent, rows.other, rows.h, n, rec.min_h, rec.min_h_obstacle)
        if self.cfg.qp_fast_path:
            # The exact fast path, checked on the raw rows first: the QP record is built only for
            # agents whose reference input breaks a row or a bound (the usual step has none).
            solve = ~fast_path_passes(self.u_max, u_ref, clf_a, clf_b, rows, tilt_a, tilt_b)
        else:
            solve = np.ones(n, dtype=bool)
        if np.count_nonzero(solve):
            self._solve(solve, u, rec, u_ref, clf_a, clf_b, rows, tilt_a, tilt_b)
        # an overridden agent's input is its backup's, not the regulator's: its internal model waits
        overridden = self.gate.apply(s, u, rec.status) if self.gate is not None else None
        if overridden is not None:
            unheld = np.count_nonzero(overridden) or np.count_nonzero(rec.status != QP_SOLVED)
            if self.cfg.backup_resolve and (unheld or np.count_nonzero(self.barriers.near)):
                pair = rows.other < n
                pairs = (rows.agent[pair].copy(), rows.other[pair].copy(), self.barriers.near)
                resolve_pairs(self, s, (u, rec, overridden), u_ref, (clf_a, clf_b), (tilt_a, tilt_b), pairs)
            self.barriers.overridden = overridden
        self._softened = rec.status != QP_SOLVED  # after any re-solve (its pair rows' shares next step)
        np.minimum(np.maximum(u, self._u_lo), self._u_hi, out=self.barriers.u_prev)  # (np.clip, cheaper)
        self._advance(s, u, rec, overridden)
        return u, rec

    def _unheld(self) -> np.ndarray:
        """(N,) the agents whose half of a pair's condition did not hold last step: overridden by the
        backup gate (their input bypassed their rows) or softened (their QP gave its rows up)."""
        return self.barriers.overridden | self._softened

    def _solve(
        self, solve: np.ndarray, u: np.ndarray, rec: ControlRecord, u_ref: np.ndarray, clf_a: np.ndarray,
        clf_b: np.ndarray, rows: BarrierRows, tilt_a: np.ndarray, tilt_b: np.ndarray,
    ) -> None:  # fmt: skip
        """Solve the QP of each agent in ``solve`` (the fast path could not settle them); fills u and rec."""
        check_finite(self._names, u_ref, clf_a, clf_b, rows, tilt_a, tilt_b)
        t0 = time.perf_counter() if self.timing is not None else 0.0
        agents = np.nonzero(solve)[0]  # the batch holds their QPs alone: row j is agent agents[j]
        batch = self.layout.fill(
            self.w1, self.w2, u_ref, clf_a, clf_b, rows.agent, rows.slot, rows.a, rows.b, tilt_a,
            tilt_b, self.u_max, self.barriers.u_prev, self.cfg.input_rate_weight,
            pair_shares(rows, self.n, self.cfg.fallback_pair_share, self._unheld()), agents,
        )  # fmt: skip
        left = np.ones(agents.size, dtype=bool)
        if self.cfg.qp_fast_path:
            left &= ~reference_is_optimal(batch, u_ref[agents])
        if self.cfg.qp_active_sets and np.count_nonzero(left):
            # exact where a small active set meets the KKT conditions; ProxSuite takes the rest
            self.active_set_solves += answer_exactly(batch, left, self.cfg.qp_active_sets, u, rec, agents)
        for j in np.nonzero(left)[0]:
            i = int(agents[j])
            res = self.qps[i].solve(batch, j, u_ref[i], fallback=self.cfg.fallback)
            u[i] = res.u
            rec.put(i, res)
        solve[agents] = left
        if self.timing is not None:
            self.timing[1] += time.perf_counter() - t0

    def _advance(self, s: Sensing, u: np.ndarray, rec: ControlRecord, overridden: np.ndarray | None) -> None:
        # Anti-windup (errata 13): no e^ into z while any of the agent's barrier rows binds, nor (our
        # addition) while its input sits on the box bound.
        if self.cfg.anti_windup:  # a UAV held at its tilt limit is saturated too
            c, lim = self.cfg, self.u_max
            tilt = (c.tilt_max, c.tilt_limit)
            if self.tracker.advance_frozen(u, lim, rec.active_rows, s.theta, self.is_uav, tilt, overridden):
                return  # (one compiled call: the same steps as below)
            freeze = windup_freeze(u, lim, rec.active_rows, s.theta, self.is_uav, c.tilt_max, c.tilt_limit)
            self.tracker.advance(freeze if overridden is None else freeze | overridden)
        else:
            self.tracker.advance()


def fast_path_passes(
    u_max: np.ndarray, u_ref: np.ndarray, clf_a: np.ndarray, clf_b: np.ndarray, rows: BarrierRows,
    tilt_a: np.ndarray, tilt_b: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """(N,) True where (u_ref, delta = 0) meets every row and the box bounds ``u_max`` (N,) (a cheap,
    conservative test; :func:`hmas_mj.control.qp_kernels.reference_feasible`).

    Each row's slack must be at least 1e-9 times its norm, a margin far above the 1e-12 of
    :func:`hmas_mj.control.qp.reference_is_optimal` on the scaled rows: an agent that passes here passes
    there; an agent near a row's edge goes on to the exact test.
    """
    return reference_feasible(u_ref, u_max, clf_a, clf_b, rows.agent, rows.a, rows.b, tilt_a, tilt_b)


def check_finite(
    names: Sequence[str], u_ref: np.ndarray, clf_a: np.ndarray, clf_b: np.ndarray, rows: BarrierRows,
    tilt_a: np.ndarray, tilt_b: np.ndarray,
) -> None:  # fmt: skip
    """Nothing non-finite reaches ProxSuite (it can loop forever on one): stop the run, naming the agents
    (``names``, by index) whose QP input is not finite."""
    for name, arr in (("the objective's input", u_ref), ("the CLF row", clf_a),
                      ("the CLF bound", clf_b), ("a barrier row", rows.a), ("a barrier bound", rows.b),
                      ("a platform row", tilt_a), ("a platform bound", tilt_b)):  # fmt: skip
        if not np.isfinite(arr).all():
            bad = np.nonzero(~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1))[0]
            who = rows.agent[bad] if arr is rows.a or arr is rows.b else bad
            agents = ", ".join(names[int(i)] for i in np.unique(who)[:4])
            raise NonFiniteError(f"{name} of the QP is not finite (agent {agents})")


def resolve_pairs(
    ctrl: QpController, s: Sensing, step: tuple[np.ndarray, ControlRecord, np.ndarray], u_ref: np.ndarray,
    clf: tuple[np.ndarray, np.ndarray], tilt: tuple[np.ndarray, np.ndarray],
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:  # fmt: skip
    """``controller.backup_resolve``: agents whose pair neighbour's input of this step differs from what
    their first solve assumed solve again, in the order the give-way rule hands the pair conditions down
    (:func:`hmas_mj.control.barrier_assembly.busy_agents`), each stage with the inputs of the
    stage before it as known, then go through the gate themselves (only they: the others' decisions stand):

    1. the neighbours of an agent the gate overrode this step, or whose QP was softened or failed (its half
       of the pair condition did not hold), take the whole pair condition with its input of this step;
    2. then the free neighbours of an agent busy with an obstacle (``give_way_distance``), which hold their
       pair's whole condition, take the busy agent's input as it now stands (not last step's).

    An agent whose input a stage takes as known is not solved again in it: solved again it would move on an
    input its neighbours did not see (falsifier run 240: softened ugv2, solved again, yielded its pair row
    to busy ugv6, which had just solved with ugv2's first input, and drove into it). ``step``: this step's
    (u, record, overridden), updated in place; ``pairs``: the (agent, other agent) of this step's pair rows
    and the agents busy with an obstacle (N,).
    Campaign seed 146 (stage 1): ugv2's QP was softened for 1.5 s while ugv4, solving with ugv2's share but
    not its acceleration, was driven into it; falsifier run 158 (stage 2): ugv2 held the pair with busy
    ugv6's last input while ugv6's input jumped (docs/safety_campaign.md)."""
    u, rec, overridden = step
    b = ctrl.barriers
    u_prev = b.u_prev.copy()
    pa, po, busy = pairs
    for stage in (1, 2):
        unheld = overridden | (rec.status != QP_SOLVED)
        known = unheld if stage == 1 else unheld | busy
        hit = np.zeros(ctrl.n, dtype=bool)
        hit[pa[known[po]]] = True
        hit &= ~known
        if not np.count_nonzero(hit):
            continue
        b.overridden = unheld  # (their rows give the neighbours the whole condition, their input as known)
        b.u_prev[known] = np.clip(u[known], ctrl._u_lo[known], ctrl._u_hi[known])
        rows = b.rows_again(s, hit)  # (the rows of the agents solved again alone)
        u[hit] = u_ref[hit]
        rec.status[hit], rec.slack[hit], rec.soft_slack[hit], rec.active_rows[hit] = QP_SOLVED, 0.0, 0.0, 0
        solve = hit.copy()
        if ctrl.cfg.qp_fast_path:
            solve &= ~fast_path_passes(ctrl.u_max, u_ref, *clf, rows, *tilt)
        if np.count_nonzero(solve):
            ctrl._solve(solve, u, rec, u_ref, *clf, rows, *tilt)
        overridden |= ctrl.gate.apply(s, u, rec.status, only=hit)
        b.u_prev[:] = u_prev


def clf_rows(
    tracker: NominalTracker, chis: list[np.ndarray], eps: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """CLF rows per group: c^T u - delta <= rhs; (N, 2) c and (N,) rhs. ``eps`` (N, 6): the observer's
    corrections the row cancels (``controller.clf_observer_term = "cancel"``), None: left out."""
    n = tracker.clamped.size
    clf_a, clf_b = np.zeros((n, 2)), np.zeros(n)
    cancel = eps is not None
    for law, chi in zip(tracker.laws, chis, strict=True):
        eps_g = eps[law.idx] if cancel else _NO_EPS
        if law.compiled:  # compiled, bit for bit the numpy formula below (tracker_kernels)
            clf_rows_group(law.idx, chi, law.PB, law.M_clf, law.PPi, law.u_ff, eps_g, cancel, clf_a, clf_b)
            continue
        cvec = 2 * chi @ law.PB  # (n, 2)
        clf_b[law.idx] = clf_bounds(chi, law.M_clf, cvec, law.u_ff, law.PPi, eps_g, cancel)
        clf_a[law.idx] = cvec
    return clf_a, clf_b


_NO_EPS = np.zeros((0, 6))


def pair_shares(
    rows: BarrierRows, n_agents: int, share: float, overridden: np.ndarray | None = None
) -> np.ndarray | None:
    """(m,) each barrier row's share of the fallback's slack: ``share`` for an agent pair's row, 1 for an
    obstacle's (obstacles brake for nobody, while the pair's other agent holds its own half of the row);
    None where every row gives alike. A pair whose other agent did not hold its half last step
    (``overridden``: the backup gate overrode it, so its input bypassed its rows, or its own QP was
    softened or failed, so it gave its rows up) gets 1: this row is all that holds the pair apart
    (campaign seed 40: 0.97 m inside with the gate; under 0.1 m / 50 ms sensing both UGVs softened for
    2 s, each letting its pair row give first, and came 0.30 m inside)."""
    if share == 1.0:
        return None
    pair = rows.other < n_agents
    if overridden is not None and np.count_nonzero(overridden):
        pair[pair] &= ~overridden[rows.other[pair]]
    return np.where(pair, share, 1.0)
