"""One agent's CLF-ECBF QP: assembled as a plain record, solved by a kept, warm-started ProxSuite object.

Decision variables x = (u_1, u_2, delta) [+ sigma in the fallback]:

    min  w1 |u - u_ref|^2 + w2 delta^2                     (+ w_soft sigma^2)
    s.t. clf_a^T u - delta <= clf_b                        CLF row (errata 11)
         a_r^T u <= b_r                                    barrier rows   (- sigma in the fallback)
         tilt rows                                         (- sigma in the fallback)
         -u_max <= u <= u_max, delta >= 0 (, sigma >= 0)   box bounds

Solver hygiene: every inequality row is scaled to unit norm before it reaches ProxSuite (a feasible but
badly scaled 3-variable problem has been seen reported PRIMAL_INFEASIBLE), the returned status is read
every solve, and a "solved" answer is checked against the rows it must satisfy.

Infeasibility (Assumption 4 fails): the fallback of errata 13 softens every barrier and tilt row by one
slack sigma >= 0 of weight 1e6 and solves again; the step is counted (``status = QP_FALLBACK``). If even
that fails, the reference input clipped to the box is applied and the step is marked ``QP_FAILED``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from proxsuite import proxqp

QP_SOLVED = 0
QP_FALLBACK = 1
QP_FAILED = 2
STATUS_NAMES = {QP_SOLVED: "solved", QP_FALLBACK: "fallback", QP_FAILED: "failed", -1: "no_qp"}

SOFT_WEIGHT = 1e6  # weight of the barrier-softening slack in the fallback
_BIG = 1e20  # "no bound" for ProxSuite
_ACCEPT = 1e-5  # largest row violation (unit-norm rows) accepted from a solve


@dataclass
class QpProblem:
    """A dense QP  min 1/2 x^T H x + g^T x  s.t.  C x <= u,  lb <= x <= ub  (rows unit-norm)."""

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    barrier_rows: slice  # which rows of C are barrier rows (for counting the binding ones)


@dataclass
class QpResult:
    u: np.ndarray
    status: int
    iterations: int
    slack: float
    soft_slack: float
    active_barriers: int
    x: np.ndarray


def assemble(
    w1: float,
    w2: float,
    u_ref: np.ndarray,
    clf_a: np.ndarray,
    clf_b: float,
    bar_a: np.ndarray,
    bar_b: np.ndarray,
    tilt_a: np.ndarray | None,
    tilt_b: np.ndarray | None,
    u_max: float,
    capacity: int,
    soften: bool = False,
) -> QpProblem:
    """Build the QP record (no solver involved). Unused rows up to ``capacity`` are neutral (0 <= 1)."""
    nx = 4 if soften else 3
    H = np.zeros((nx, nx))
    H[0, 0] = H[1, 1] = 2 * w1
    H[2, 2] = 2 * w2
    g = np.zeros(nx)
    g[:2] = -2 * w1 * u_ref
    if soften:
        H[3, 3] = 2 * SOFT_WEIGHT
    C = np.zeros((capacity, nx))
    rhs = np.ones(capacity)
    C[0, :2], C[0, 2], rhs[0] = clf_a, -1.0, clf_b
    m = len(bar_b)
    C[1 : 1 + m, :2], rhs[1 : 1 + m] = bar_a, bar_b
    end = 1 + m
    if tilt_a is not None:
        C[end : end + 4, :2], rhs[end : end + 4] = tilt_a, tilt_b
        end += 4
    if soften:
        C[1:end, 3] = -1.0
        C[1:end, 3][~np.any(C[1:end, :2] != 0, axis=1)] = 0.0  # neutral rows stay neutral
    norm = np.linalg.norm(C, axis=1)
    live = norm > 0
    C[live] /= norm[live, None]
    rhs[live] /= norm[live]
    rhs[~live] = 1.0
    lb = np.array([-u_max, -u_max, 0.0, 0.0][:nx])
    ub = np.array([u_max, u_max, _BIG, _BIG][:nx])
    return QpProblem(H, g, C, rhs, lb, ub, slice(1, 1 + m))


class _Solver:
    """A kept ProxSuite dense QP of fixed size, updated and warm-started every call."""

    def __init__(self, nx: int, rows: int, tolerance: float):
        self.nx, self.rows, self.tolerance = nx, rows, tolerance
        self.qp = self._new()
        self.lower = np.full(rows, -_BIG)
        self.started = False
        self.retries = 0

    def _new(self) -> proxqp.dense.QP:
        qp = proxqp.dense.QP(self.nx, 0, self.rows, True)
        s = qp.settings
        s.eps_abs = self.tolerance
        s.eps_rel = 0.0
        s.max_iter = 200
        s.verbose = False
        s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def solve(self, p: QpProblem) -> tuple[np.ndarray, bool, int, np.ndarray]:
        if not self.started:
            self.qp.init(p.H, p.g, None, None, p.C, self.lower, p.u, p.lb, p.ub)
            self.started = True
        else:
            self.qp.update(g=p.g, C=p.C, u=p.u, l_box=p.lb, u_box=p.ub, update_preconditioner=False)
        x, ok, iters, z = self._run(p)
        if not ok:
            # A warm start from another step's preconditioner can report a feasible problem infeasible:
            # retry once with a new object (fresh preconditioner, cold start) before calling it infeasible.
            self.retries += 1
            self.qp = self._new()
            self.qp.init(p.H, p.g, None, None, p.C, self.lower, p.u, p.lb, p.ub)
            x, ok, more, z = self._run(p)
            iters += more
        return x, ok, iters, z

    def _run(self, p: QpProblem) -> tuple[np.ndarray, bool, int, np.ndarray]:
        self.qp.solve()
        r = self.qp.results
        x = np.array(r.x)
        ok = r.info.status in _ACCEPTED
        if ok:  # check what "solved" claims: rows and box within tolerance
            viol = max(
                float(np.max(p.C @ x - p.u, initial=0.0)), float(np.max(p.lb - x)), float(np.max(x - p.ub))
            )
            ok = bool(np.all(np.isfinite(x))) and viol <= _ACCEPT
        return x, ok, int(r.info.iter), np.array(r.z)


_ACCEPTED = (
    proxqp.QPSolverOutput.PROXQP_SOLVED,
    proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED,  # accepted only if the check below passes
)


class AgentQp:
    """The QP objects of one agent: the main problem and its softened fallback, both kept alive."""

    def __init__(self, capacity: int, tolerance: float = 1e-6):
        self.capacity = capacity
        self.main = _Solver(3, capacity, tolerance)
        self.soft = _Solver(4, capacity, tolerance)

    def solve(
        self,
        w1: float,
        w2: float,
        u_ref: np.ndarray,
        clf_a: np.ndarray,
        clf_b: float,
        bar_a: np.ndarray,
        bar_b: np.ndarray,
        tilt_a: np.ndarray | None,
        tilt_b: np.ndarray | None,
        u_max: float,
        fallback: bool = True,
    ) -> QpResult:
        p = assemble(w1, w2, u_ref, clf_a, clf_b, bar_a, bar_b, tilt_a, tilt_b, u_max, self.capacity)
        x, ok, iters, z = self.main.solve(p)
        if ok:
            active = int(np.count_nonzero(z[p.barrier_rows] > 1e-8))
            return QpResult(x[:2], QP_SOLVED, iters, float(x[2]), 0.0, active, x)
        if fallback:
            ps = assemble(
                w1, w2, u_ref, clf_a, clf_b, bar_a, bar_b, tilt_a, tilt_b, u_max, self.capacity, soften=True
            )
            xs, ok_s, iters_s, zs = self.soft.solve(ps)
            if ok_s:
                u = np.clip(xs[:2], -u_max, u_max)
                violation = float(np.max(bar_a @ u - bar_b, initial=0.0))
                active = int(np.count_nonzero(zs[ps.barrier_rows] > 1e-8))
                return QpResult(u, QP_FALLBACK, iters + iters_s, float(xs[2]), violation, max(active, 1), xs)
        u = np.clip(u_ref, -u_max, u_max)
        violation = float(np.max(bar_a @ u - bar_b, initial=0.0))
        return QpResult(u, QP_FAILED, iters, 0.0, violation, 1, np.concatenate([u, [0.0]]))
