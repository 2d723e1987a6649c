"""The agents' CLF-ECBF QPs: assembled together as arrays, solved by kept ProxSuite objects.

Decision variables per agent x = (u_1, u_2, delta) [+ sigma in the fallback]:

    min  w1 |u - u_ref|^2 + w2 delta^2                     (+ w_soft sigma^2)
    s.t. (clf_a^T u - clf_b) / |clf_a| <= delta            CLF row (errata 11), row 0, delta in input units
         a_r^T u <= b_r                                    barrier rows   (- sigma in the fallback)
         platform rows (UAV tilt, diff UGV wheels)         (- sigma in the fallback)
         -u_max <= u <= u_max, delta >= 0 (, sigma >= 0)   box bounds

Every agent has a fixed row capacity (CLF + its possible barrier rows + its platform rows); rows that
are not in use this step are neutral (0 <= 1), so the ProxSuite objects are never re-allocated.

Solver hygiene: every inequality row is scaled to unit norm before it reaches ProxSuite (a feasible but
badly scaled 3-variable problem has been seen reported PRIMAL_INFEASIBLE), the returned status is read
every solve, and a "solved" answer is checked against the rows it must satisfy. Each solve starts cold
(``NO_INITIAL_GUESS``) on the kept object: with ProxSuite 0.8's ``WARM_START_WITH_PREVIOUS_RESULT`` a
box-constrained problem after ``update()`` was reported solved about 0.3% inside an active box bound
(a UGV at 2.690 of its 2.699 m/s^2), which also hid the saturation from the anti-windup; cold starts
reach the bound and cost 4-8 iterations instead of 2-4, about the same time. The softened fallback
(below) keeps the warm start: from a cold start ProxSuite failed it far more often (swarm_64: 639 of 791
infeasible steps left with no solution, even at 2000 iterations, against 2 of 272 warm), and a bound
missed by 0.3% matters less than no answer on that emergency path. A solve can still
report a feasible problem infeasible; such a solve is retried once on a fresh object. A problem with a
row that no point of the box can meet (:func:`out_of_reach`) is not sent to ProxSuite at all.

Exact fast path: when the objective's unconstrained minimiser (u_ref, delta = 0) already satisfies every
row and bound, it is the QP's solution (all multipliers zero), and ProxSuite is not called. With the
``filter`` objective that is the usual step away from obstacles; ``qp_fast_path = false`` turns it off.
The agents the fast path leaves go to the exact active-set path first (:mod:`hmas_mj.control.active_set`,
``qp_active_sets``): a closed-form answer for a guessed active set of up to three rows, kept only where
the KKT conditions hold; ProxSuite solves the rest.

Infeasibility (Assumption 4 fails): the fallback of errata 13 softens every barrier and tilt row by one
slack sigma >= 0 of weight 1e6 and solves again; the step is counted (``QP_FALLBACK``). If even that fails,
the evasive :func:`backup_input` is applied (the box corner that best clears the agent's worst barrier row,
or the clipped reference input if that is better) and the step is marked ``QP_FAILED``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from proxsuite import proxqp

QP_SOLVED = 0
QP_FALLBACK = 1
QP_FAILED = 2

SOFT_WEIGHT = 1e6  # weight of the barrier-softening slack in the fallback
_BIG = 1e20  # "no bound" for ProxSuite
_ACCEPT = 1e-5  # largest row violation (unit-norm rows) accepted from a solve


@dataclass
class QpBatch:
    """The QPs of all N agents: min 1/2 x^T H x + g_i^T x, C_i x <= u_i, lb_i <= x <= ub_i.

    Attributes:
        H: (3, 3) shared Hessian.
        g: (N, 3) linear terms.
        C: (N, R, 3) unit-norm rows (row 0 the CLF row; unused rows zero).
        u: (N, R) right-hand sides (1 for unused rows).
        lb, ub: (N, 3) box bounds.
        barrier: (N, R) which rows are barrier rows in use.
        capacity: (N,) rows each agent's solver has (rows beyond are always unused).
        raw_a, raw_b: (N, R, 2), (N, R) the rows before scaling (for the fallback and reports).
        soft_share: (N, R) how much of the fallback's slack sigma each row takes per unit (1; an agent
            pair's row ``controller.fallback_pair_share``); None: 1 everywhere.
    """

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    barrier: np.ndarray
    capacity: np.ndarray
    raw_a: np.ndarray
    raw_b: np.ndarray
    soft_share: np.ndarray | None = None


class QpLayout:
    """Where each row of each agent's QP lives; the sizes are fixed for a scene, so solvers are reused.

    Row 0 is the CLF row; rows 1..capacity_i hold the agent's barrier rows (their slots, given each step:
    a body keeps its slot while it stays in range, see :mod:`hmas_mj.control.neighbours`); then, for an
    agent with platform rows (a UAV's four tilt rows, a diff-drive UGV's four wheel-torque and two yaw-rate
    rows), those. A slot with no row this step is neutral (0 <= 1).
    """

    def __init__(self, barrier_capacity: np.ndarray, platform_rows: np.ndarray):
        """
        Args:
            barrier_capacity: (N,) barrier slots per agent.
            platform_rows: (N,) platform rows per agent (0, 4 for a UAV's tilt rows, 6 for a diff-drive
                UGV's wheel-torque and yaw-rate rows); a bool array means 4 where True.
        """
        pr = np.asarray(platform_rows)
        pr = pr.astype(int) * 4 if pr.dtype == bool else pr.astype(int)
        n = pr.size
        self.barrier_capacity = np.asarray(barrier_capacity, dtype=int)
        self.capacity = 1 + self.barrier_capacity + pr
        R = int(self.capacity.max())
        # agents with platform rows, grouped by their count: (agents, their row slots, count)
        self.platform = [
            (idx, (1 + self.barrier_capacity[idx])[:, None] + np.arange(c), int(c))
            for c in np.unique(pr[pr > 0])
            for idx in [np.nonzero(pr == c)[0]]
        ]
        self.shape = (n, R)

    def fill(
        self,
        w1: float,
        w2: float,
        u_ref: np.ndarray,
        clf_a: np.ndarray,
        clf_b: np.ndarray,
        row_agent: np.ndarray,
        row_slot: np.ndarray,
        row_a: np.ndarray,
        row_b: np.ndarray,
        tilt_a: np.ndarray,
        tilt_b: np.ndarray,
        u_max: np.ndarray,
        u_prev: np.ndarray | None = None,
        rate_weight: float = 0.0,
        row_share: np.ndarray | None = None,
        agents: np.ndarray | None = None,
    ) -> QpBatch:
        """Build every agent's QP record (no solver involved), or those of ``agents`` alone.

        Args:
            u_ref: (N, 2) the objective's target input (u_nom for ``filter``, 0 for ``paper``).
            clf_a, clf_b: (N, 2), (N,) the CLF rows clf_a^T u - delta <= clf_b.
            row_agent, row_slot: (m,) each barrier row's agent and its slot (0-based, < its capacity).
            row_a, row_b: (m, 2), (m,) the barrier rows a^T u <= b.
            tilt_a, tilt_b: (N, P, 2), (N, P) platform rows (tilt for UAVs, wheel torques and yaw rate for
                diff UGVs; an agent uses its first ``platform_rows`` of them).
            u_max: (N,) box bounds on u.
            u_prev, rate_weight: the last step's inputs and rho of rho |u - u_prev|^2 added to the
                objective (``controller.input_rate_weight``; 0: none).
            row_share: (m,) each barrier row's share of the fallback's slack (None: 1 for every row).
            agents: (k,) ascending: the batch holds their QPs only, row j agent ``agents[j]``'s, bit
                for bit its row of the whole team's batch (:meth:`_only`); None: every agent.
        """
        n, R = self.shape
        capacity, platform = self.capacity, self.platform
        if agents is not None:  # (each agent's record is its own arithmetic)
            per_agent = (u_ref, clf_a, clf_b, tilt_a, tilt_b, u_max, u_prev)
            per_row, row_agent, platform = self._only(agents, row_agent, (row_slot, row_a, row_b, row_share))
            u_ref, clf_a, clf_b, tilt_a, tilt_b, u_max, u_prev = (
                x if x is None else x[agents] for x in per_agent
            )
            (row_slot, row_a, row_b, row_share), n, capacity = per_row, agents.size, capacity[agents]
        A, b = np.zeros((n, R, 3)), np.ones((n, R))
        # The CLF row is scaled to a unit gradient in u before the slack enters, so delta is in input
        # units whatever the size of chi~: with the raw row (|2 chi~^T P B| reaching 1e2 and more) the
        # QP's conditioning is ~1e7 and ProxSuite stalls on feasible problems.
        clf_norm = np.sqrt(clf_a[:, 0] ** 2 + clf_a[:, 1] ** 2)
        scale = np.where(clf_norm > 1e-12, clf_norm, 1.0)
        A[:, 0, 0] = clf_a[:, 0] / scale
        A[:, 0, 1] = clf_a[:, 1] / scale
        A[:, 0, 2] = -1.0
        b[:, 0] = clf_b / scale
        A[row_agent, row_slot + 1, :2] = row_a
        b[row_agent, row_slot + 1] = row_b
        barrier = np.zeros((n, R), dtype=bool)
        barrier[row_agent, row_slot + 1] = True
        for idx, slots, c in platform:
            A[idx[:, None], slots, :2] = tilt_a[idx, :c]
            b[idx[:, None], slots] = tilt_b[idx, :c]
        raw_a, raw_b = A[:, :, :2].copy(), b.copy()
        norm = np.sqrt(np.einsum("nrk,nrk->nr", A, A))
        live = norm > 0
        safe = np.where(live, norm, 1.0)
        A /= safe[:, :, None]
        b = np.where(live, b / safe, 1.0)
        H = np.diag([2 * (w1 + rate_weight), 2 * (w1 + rate_weight), 2 * w2])
        g = np.zeros((n, 3))
        g[:, :2] = -2 * w1 * u_ref
        if rate_weight > 0 and u_prev is not None:
            g[:, :2] -= 2 * rate_weight * u_prev
        lb, ub = np.zeros((n, 3)), np.full((n, 3), _BIG)
        lb[:, 0] = lb[:, 1] = -u_max
        ub[:, 0] = ub[:, 1] = u_max
        share = None
        if row_share is not None:
            share = np.ones((n, R))
            share[row_agent, row_slot + 1] = row_share
        return QpBatch(H, g, A, b, lb, ub, barrier, capacity, raw_a, raw_b, share)

    def _only(
        self, agents: np.ndarray, row_agent: np.ndarray, per_row: tuple[np.ndarray | None, ...]
    ) -> tuple[tuple[np.ndarray | None, ...], np.ndarray, list[tuple[np.ndarray, np.ndarray, int]]]:
        """The rows of ``agents`` (ascending) alone: each per-row array at those rows, each row's batch index
        (its agent's position in ``agents``) and the platform groups in batch indices."""
        pos = np.full(self.shape[0], -1)
        pos[agents] = np.arange(agents.size)
        mine = pos[row_agent] >= 0
        rows = tuple(x if x is None else x[mine] for x in per_row)
        platform = [(pos[idx[m]], slots[m], c) for idx, slots, c in self.platform for m in [pos[idx] >= 0]]
        return rows, pos[row_agent[mine]], platform


def reference_is_optimal(batch: QpBatch, u_ref: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """(N,) True where (u_ref, delta = 0) satisfies every row and bound, and so solves the QP exactly."""
    in_box = np.all(np.abs(u_ref) <= batch.ub[:, :2], axis=1)
    rows = np.einsum("nrk,nk->nr", batch.C[:, :, :2], u_ref) - batch.u
    return in_box & np.all(rows <= tol, axis=1)


def out_of_reach(C: np.ndarray, u: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> bool:
    """True if some row ``C_r x <= u_r`` is missed by more than :data:`_ACCEPT` everywhere in the box
    ``lb - _ACCEPT <= x <= ub + _ACCEPT``: then no answer of any solver passes :class:`_Solver`'s check
    (rows and box within :data:`_ACCEPT`), and the problem is infeasible without solving it.

    The row's least value over the box is exact (each term at the bound its coefficient's sign picks);
    the margin of 1e-9 of the terms' size keeps rounding in ``C @ x`` from refusing a problem the check
    could pass. ProxSuite needs its whole budget to say as much (a row 1e35 out of reach, from an obstacle
    orbiting at 1e9 rad/s: 6000 inner iterations, 0.18 s a solve; a UAV pushed by 1e9 N of wind: 3300).
    """
    lo, hi = lb - _ACCEPT, ub + _ACCEPT
    low, high = C * lo, C * hi
    least = np.minimum(low, high).sum(axis=1)
    size = np.maximum(np.abs(low), np.abs(high)).sum(axis=1) + np.abs(u)
    return bool(np.any(least - u > _ACCEPT + 1e-9 * size))


class _Solver:
    """A kept ProxSuite dense QP of fixed size, updated every call; solved from a cold start, or from the
    previous answer with ``warm`` (see the module docstring for which and why)."""

    def __init__(self, nx: int, rows: int, tolerance: float, warm: bool = False):
        self.nx, self.rows, self.tolerance, self.warm = nx, rows, tolerance, warm
        self.qp = self._new()
        self.lower = np.full(rows, -_BIG)
        self.started = False
        self.retries = 0
        self.out_of_reach = 0  # problems refused before ProxSuite (:func:`out_of_reach`)
        self.last_us = 0.0

    def _new(self) -> proxqp.dense.QP:
        qp = proxqp.dense.QP(self.nx, 0, self.rows, True)
        s = qp.settings
        s.eps_abs = self.tolerance
        s.eps_rel = 0.0
        s.max_iter = 200
        s.verbose = False
        s.initial_guess = (
            proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            if self.warm
            else proxqp.InitialGuess.NO_INITIAL_GUESS
        )
        return qp

    def solve(
        self, H: np.ndarray, g: np.ndarray, C: np.ndarray, u: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> tuple[np.ndarray, bool, int, np.ndarray]:
        t0 = time.perf_counter()
        if out_of_reach(C, u, lb, ub):
            # No answer can pass the check in _run: skip the solve and its retry, and leave the fresh
            # object set up with this problem that they leave (a cold solve next starts as after them;
            # the warm fallback starts from zeros instead of a refused answer), with no iterations spent.
            self.out_of_reach += 1
            self.qp = self._new()
            self.qp.init(H, g, None, None, C, self.lower, u, lb, ub)
            self.started = True
            self.last_us = (time.perf_counter() - t0) * 1e6
            return np.zeros(self.nx), False, 0, np.zeros(self.rows + self.nx)
        if not self.started:
            self.qp.init(H, g, None, None, C, self.lower, u, lb, ub)
            self.started = True
        else:
            self.qp.update(g=g, C=C, u=u, l_box=lb, u_box=ub, update_preconditioner=False)
        x, ok, iters, z = self._run(C, u, lb, ub)
        if not ok:
            # A solve with another step's preconditioner can report a feasible problem infeasible:
            # retry once with a new object (fresh preconditioner, cold start) before calling it infeasible.
            self.retries += 1
            self.qp = self._new()
            self.qp.init(H, g, None, None, C, self.lower, u, lb, ub)
            x, ok, more, z = self._run(C, u, lb, ub)
            iters += more
        self.last_us = (time.perf_counter() - t0) * 1e6
        return x, ok, iters, z

    def _run(
        self, C: np.ndarray, u: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> tuple[np.ndarray, bool, int, np.ndarray]:
        self.qp.solve()
        r = self.qp.results
        x = r.x.copy()
        ok = r.info.status in _ACCEPTED
        if ok:  # check what "solved" claims: rows and box within tolerance
            viol = max((C @ x - u).max(), (lb - x).max(), (x - ub).max())
            ok = bool(np.isfinite(viol)) and viol <= _ACCEPT
        return x, ok, int(r.info.iter), r.z.copy()


_ACCEPTED = (
    proxqp.QPSolverOutput.PROXQP_SOLVED,
    proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED,  # accepted only if the check passes
)


@dataclass
class SoftenedQp:
    """Errata 13's fallback for one agent: x = (u_1, u_2, delta, sigma), every barrier and tilt row
    softened by sigma >= 0 of weight :data:`SOFT_WEIGHT` (the CLF row keeps its own slack delta)."""

    H: np.ndarray  # (4, 4)
    g: np.ndarray  # (4,)
    C: np.ndarray  # (rows, 4) unit rows (neutral rows 0 <= 1)
    u: np.ndarray  # (rows,)
    lb: np.ndarray  # (4,)
    ub: np.ndarray  # (4,) (_BIG for "no bound")
    rows: np.ndarray  # (rows,) bool: the softened rows


def softened_problem(batch: QpBatch, i: int, r: int) -> SoftenedQp:
    """The fallback QP of agent i: the main problem's unit-norm rows, CLF [c, -1, 0], softened [a, 0, -1].

    sigma enters rows already scaled to a unit gradient in u, so it is in input units and every row
    gives alike per unit of it (as the CLF row does per unit of delta). Softened in raw units instead, a
    row gave 1 / |a| per unit: a UAV pair's fourth-order row (|a| about 200) then needed sigma ~ 1e2 to
    give 0.5, and ProxSuite ran out of iterations (campaign seed 21: 49 steps with no answer).
    """
    C, u = batch.C[i, :r], batch.u[i, :r]
    soft_rows = np.any(batch.raw_a[i, :r] != 0, axis=1)
    soft_rows[0] = False  # the CLF row keeps its own slack delta
    Cs = np.zeros((r, 4))
    Cs[:, :3] = C
    Cs[soft_rows, 3] = -1.0 if batch.soft_share is None else -batch.soft_share[i, :r][soft_rows]
    us = u.copy()
    norm = np.linalg.norm(Cs[soft_rows], axis=1)
    Cs[soft_rows] /= norm[:, None]
    us[soft_rows] /= norm
    Hs = np.zeros((4, 4))
    Hs[:3, :3] = batch.H
    Hs[3, 3] = 2 * SOFT_WEIGHT
    gs = np.append(batch.g[i], 0.0)
    return SoftenedQp(Hs, gs, Cs, us, np.append(batch.lb[i], 0.0), np.append(batch.ub[i], _BIG), soft_rows)


@dataclass
class QpResult:
    u: np.ndarray
    status: int
    iterations: int
    slack: float
    soft_slack: float
    active_barriers: int
    solver_us: float = 0.0  # time inside ProxSuite (update + solve) [us]


def backup_input(a: np.ndarray, b: np.ndarray, u_ref: np.ndarray, u_max: float) -> np.ndarray:
    """The input applied when no QP gives an answer: evasive, not the reference.

    Candidates are the reference input clipped to the box and, per barrier row a^T u <= b, the box
    corner -u_max sign(a) that moves the agent hardest out of that row's way; the candidate whose worst
    row slack (b - a^T u) / |a| is largest wins. A clipped reference that meets every row (or no rows at
    all) is kept.
    """
    ref = np.clip(u_ref, -u_max, u_max)
    if a.shape[0] == 0:
        return ref
    norm = np.sqrt(a[:, 0] ** 2 + a[:, 1] ** 2)
    live = norm > 0
    if not live.any():
        return ref
    a, b, norm = a[live], b[live], norm[live]
    if np.all(a @ ref <= b):
        return ref  # the solver failed, not the rows: the reference already clears them all
    cand = np.vstack([ref[None], -u_max * np.sign(a)])
    worst = ((b[None, :] - cand @ a.T) / norm[None, :]).min(axis=1)
    return cand[int(np.argmax(worst))].copy()


class AgentQp:
    """The QP objects of one agent: the main problem and its softened fallback, both kept alive."""

    def __init__(self, capacity: int, tolerance: float = 1e-6):
        self.capacity = capacity
        self.main = _Solver(3, capacity, tolerance)
        self.soft = _Solver(4, capacity, tolerance, warm=True)  # the fallback: see the module docstring

    def solve(self, batch: QpBatch, i: int, u_ref: np.ndarray, fallback: bool = True) -> QpResult:
        """Solve agent i's QP of the batch (and its fallback if that is infeasible)."""
        r = self.capacity
        C, u, lb, ub = batch.C[i, :r], batch.u[i, :r], batch.lb[i], batch.ub[i]
        x, ok, iters, z = self.main.solve(batch.H, batch.g[i], C, u, lb, ub)
        spent = self.main.last_us
        bar = batch.barrier[i, :r]
        if ok:
            active = int(np.count_nonzero(z[:r][bar] > 1e-8))  # z also holds the box duals
            return QpResult(x[:2], QP_SOLVED, iters, float(x[2]), 0.0, active, spent)
        soft = softened_problem(batch, i, r)
        raw_a, raw_b, soft_rows = batch.raw_a[i, :r], batch.raw_b[i, :r], soft.rows
        u_max = ub[0]
        if fallback:
            xs, ok_s, iters_s, zs = self.soft.solve(soft.H, soft.g, soft.C, soft.u, soft.lb, soft.ub)
            spent += self.soft.last_us
            if ok_s:
                uu = np.clip(xs[:2], -u_max, u_max)
                violation = float(np.max(raw_a[soft_rows] @ uu - raw_b[soft_rows], initial=0.0))
                active = max(int(np.count_nonzero(zs[:r][bar] > 1e-8)), 1)
                return QpResult(uu, QP_FALLBACK, iters + iters_s, float(xs[2]), violation, active, spent)
        uu = backup_input(raw_a[bar], raw_b[bar], u_ref, u_max)
        violation = float(np.max(raw_a[soft_rows] @ uu - raw_b[soft_rows], initial=0.0))
        return QpResult(uu, QP_FAILED, iters, 0.0, violation, 1, spent)
