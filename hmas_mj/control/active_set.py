"""Exact solutions of the agents' small QPs by active-set enumeration, all agents at once.

Each agent's QP (:class:`hmas_mj.control.qp.QpBatch`) has three variables x = (u_1, u_2, delta), a
diagonal Hessian and unit-norm rows plus box bounds. A strictly convex QP has one optimum, and with three
variables at most three linearly independent constraints are active there. For a guessed active set W,
the equality-constrained problem has the closed form

    S lambda = -(b_W + A_W D g),   S = A_W D A_W^T,   x = -D (g + A_W^T lambda),   D = H^-1,

and x is the optimum exactly when every lambda >= 0 and every other row and bound holds (the KKT
conditions, sufficient for a convex QP). So a guess can only be confirmed, never wrongly accepted: an
agent whose optimum none of the guesses reaches (or whose QP is infeasible) goes on to ProxSuite, the
solver of record, as before.

The guesses: every single row, then pairs and triples from a small pool (the rows violated at the
unconstrained optimum and at the single-row solutions, most violated first). This covers the usual
case in the runs measured (one barrier or the CLF row binding, sometimes with a box bound or a platform
row), at a few dozen 3 x 3 solves per agent, vectorised over the agents. The answer is exact to rounding,
where ProxSuite's is within its tolerance (``controller.qp_tolerance``): the two differ by about that.
"""

from __future__ import annotations

import functools
from itertools import combinations

import numpy as np
from numba import njit

from hmas_mj.control.interface import ControlRecord
from hmas_mj.control.qp import QP_SOLVED, QpBatch, QpLayout, QpResult

POOL = 8  # rows per agent the pair and triple guesses are drawn from
KKT_TOL = 1e-9  # largest row violation and most negative multiplier accepted (unit-norm rows)
_SINGULAR = 1e-12  # |det S| below this (relative to the rows' scale, all unit): the guess is skipped

_COMBOS = {
    (p, s): np.array(list(combinations(range(p), s)), dtype=np.int64)
    for p in range(2, POOL + 1)
    for s in (2, 3)
    if s <= p
}


def constraint_rows(batch: QpBatch, agents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, M, 3) rows and (k, M) bounds of the chosen agents: their QP rows, then the box as rows
    (u_1 <= ub, -u_1 <= -lb, the same for u_2, -delta <= -lb_delta). Unused rows stay 0 <= 1."""
    C, u = batch.C[agents], batch.u[agents]
    k, R, _ = C.shape
    A = np.zeros((k, R + 5, 3))
    b = np.empty((k, R + 5))
    A[:, :R], b[:, :R] = C, u
    lb, ub = batch.lb[agents], batch.ub[agents]
    for j, var in enumerate((0, 0, 1, 1)):
        sign = 1.0 if j % 2 == 0 else -1.0
        A[:, R + j, var] = sign
        b[:, R + j] = ub[:, var] if sign > 0 else -lb[:, var]
    A[:, R + 4, 2] = -1.0
    b[:, R + 4] = -lb[:, 2]
    return A, b


def _equality_solutions(
    A_W: np.ndarray, b_W: np.ndarray, d: np.ndarray, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form solutions for stacked guesses of one size s (1, 2 or 3).

    Args:
        A_W: (..., s, 3) the guessed active rows; b_W: (..., s) their bounds.
        d: (3,) the inverse Hessian's diagonal; g: (..., 3) the linear terms (broadcast to A_W's lead).
    Returns:
        x (..., 3), lambda (..., s), and (...,) whether the guess's rows were independent.
    """
    AD = A_W * d
    S = np.einsum("...ik,...jk->...ij", AD, A_W)
    r = -(b_W + np.einsum("...ik,...k->...i", AD, g))
    s = A_W.shape[-2]
    if s == 1:
        det = S[..., 0, 0]
        ok = np.abs(det) > _SINGULAR
        lam = (r[..., 0] / np.where(ok, det, 1.0))[..., None]
    else:
        # Cramer's rule through the adjugate (s = 2 or 3): no LinAlgError from one singular guess.
        if s == 2:
            det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
            adj = np.stack(
                [np.stack([S[..., 1, 1], -S[..., 0, 1]], -1), np.stack([-S[..., 1, 0], S[..., 0, 0]], -1)], -2
            )
        else:
            c0, c1, c2 = S[..., :, 0], S[..., :, 1], S[..., :, 2]
            adj = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], -2)
            det = np.einsum("...i,...i->...", adj[..., 0, :], c0)
        ok = np.abs(det) > _SINGULAR
        lam = np.einsum("...ij,...j->...i", adj, r) / np.where(ok, det, 1.0)[..., None]
    x = -d * (g + np.einsum("...ik,...i->...k", A_W, lam))
    return x, lam, ok


def _violations(A: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(k, c, M) every row's violation A x - b at each guess's point x (k, c, 3)."""
    return np.einsum("kmj,kcj->kcm", A, x) - b[:, None, :]


def _kkt(viol: np.ndarray, lam: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(k, c) whether each guess's point is the optimum: multipliers >= 0 and every row held."""
    return ok & np.all(lam >= -KKT_TOL, axis=-1) & np.all(viol <= KKT_TOL, axis=-1)


def solve_active_sets(
    batch: QpBatch, agents: np.ndarray, max_active: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve the QPs of ``agents`` exactly where a guessed active set of at most ``max_active`` rows
    meets the KKT conditions.

    Returns:
        solved (k,) bool; x (k, 3) the optimum where solved (zeros elsewhere); active (k,) the number of
        barrier rows with a positive multiplier (as ProxSuite's answers are counted).
    """
    agents = np.asarray(agents, dtype=int)
    k = agents.size
    x_out = np.zeros((k, 3))
    solved = np.zeros(k, dtype=bool)
    active = np.zeros(k, dtype=int)
    if k == 0 or max_active < 1:
        return solved, x_out, active
    A, b = constraint_rows(batch, agents)
    M = A.shape[1]
    R = batch.C.shape[1]
    barrier = np.zeros((k, M), dtype=bool)
    barrier[:, :R] = batch.barrier[agents]
    d = 1.0 / np.diag(batch.H)
    g = batch.g[agents]
    x0 = -d * g  # the unconstrained optimum
    live = np.any(A != 0, axis=2)

    def accept(take: np.ndarray, x: np.ndarray, lam: np.ndarray, rows: np.ndarray) -> None:
        # take: (k, c) valid guesses; the first valid guess of each unsolved agent is its answer.
        take = take & ~solved[:, None]
        hit = take.any(axis=1)
        if not hit.any():
            return
        first = np.argmax(take, axis=1)
        h = np.nonzero(hit)[0]
        c = first[h]
        x_out[h] = x[h, c]
        lam_h, rows_h = lam[h, c], rows[h, c]
        active[h] = np.sum((lam_h > 1e-8) & barrier[h[:, None], rows_h], axis=1)
        solved[h] = True

    # singles: every live row
    single = np.broadcast_to(np.arange(M), (k, M))[..., None]  # (k, M, 1)
    xs, lam1, ok1 = _equality_solutions(A[:, :, None, :], b[:, :, None], d, g[:, None, :])
    ok1 &= live
    viol_s = _violations(A, b, xs)  # also seeds the pool below
    accept(_kkt(viol_s, lam1, ok1), xs, lam1, single)
    if max_active < 2 or solved.all():
        return solved, x_out, active

    # the pool: rows violated at x0 or at a single-row solution, most violated first
    viol0 = np.einsum("kmj,kj->km", A, x0) - b
    seeded = ok1 & (viol0 > KKT_TOL)  # singles that answer a violated row
    worst = np.maximum(viol0, np.max(np.where(seeded[:, :, None], viol_s, -np.inf), axis=1))
    worst = np.where(live, worst, -np.inf)
    p = min(POOL, M)
    pool = np.argsort(-worst, axis=1, kind="stable")[:, :p]  # (k, p)
    for size in (2, 3):
        if max_active < size or solved.all() or size > p:
            break
        combos = _COMBOS[p, size]
        rows = pool[:, combos]  # (k, c, size)
        kk = np.arange(k)[:, None, None]
        A_W, b_W = A[kk, rows], b[kk, rows]
        x, lam, ok = _equality_solutions(A_W, b_W, d, g[:, None, :])
        ok &= np.all(live[kk, rows], axis=-1)
        accept(_kkt(_violations(A, b, x), lam, ok), x, lam, rows)
    return solved, x_out, active


def answer_exactly(
    batch: QpBatch, solve: np.ndarray, max_active: int, u: np.ndarray, rec: ControlRecord,
    agents: np.ndarray | None = None,
) -> int:  # fmt: skip
    """Settle the batch rows of ``solve`` whose optimum an active set of at most ``max_active`` rows
    gives: their inputs into ``u`` (N, 2) and their records into ``rec`` (no ProxSuite iterations, no
    solver time), and they are cleared from ``solve``. ``agents``: the agent of each batch row (None:
    row i is agent i). Returns how many were settled."""
    idx = np.nonzero(solve)[0]
    solver = solve_active_sets_compiled if einsum_order() is not None else solve_active_sets
    done, x, active = solver(batch, idx, max_active)
    for j in np.nonzero(done)[0]:
        i = int(idx[j]) if agents is None else int(agents[idx[j]])
        u[i] = x[j, :2]
        rec.put(i, QpResult(x[j, :2], QP_SOLVED, 0, float(x[j, 2]), 0.0, int(active[j])))
    solve[idx[done]] = False
    return int(done.sum())


# ---- the same, compiled ------------------------------------------------------------------------------------
# One loop per agent, bit for bit what solve_active_sets gives (tests/test_active_set.py compares them on
# random batches): each agent's guesses in the same order, the first that meets the KKT test kept. numpy's
# einsum sums a contraction over a contiguous last axis of three terms in an order that depends on the SIMD
# level it dispatches to: (p0 + p2) + p1 with AVX-512 (its 8-lane vector folded in halves), (p0 + p1) + p2
# where the lanes are folded in order; one over another axis or over strided views term by term; always
# from +0.0. einsum_order() asks numpy which at the first call; the kernels sum in that order, and form
# and subtract np.cross's products as numpy does. Where numpy answers otherwise, the numpy path runs.


@functools.cache
def einsum_order() -> str | None:
    """How numpy's einsum sums the three terms of the contractions :func:`solve_active_sets` uses here:
    ``"pairwise"`` ((p0 + p2) + p1 over a contiguous last axis) or ``"sequential"``, term by term over
    strided views and leading axes in both; None: some other order, which the kernel does not mirror."""
    big = np.array([1e16, 1.0, -1e16])  # the three orders give 1, 0 and 0 (p0 + (p1 + p2))
    contiguous = float(np.einsum("...ik,...jk->...ij", big[None, None], np.ones((1, 1, 3)))[0, 0, 0])
    dot = float(np.einsum("...i,...i->...", big[None], np.ones((1, 3)))[0])
    square = np.zeros((1, 3, 3))
    square[0, :, 0] = big
    strided = float(np.einsum("...i,...i->...", np.ones((1, 3)), square[..., :, 0])[0])  # (a column)
    leading = float(np.einsum("...ik,...i->...k", square, np.ones((1, 3)))[0, 0])  # (rows of 3, as A_W)
    if contiguous != dot or strided != 0.0 or leading != 0.0:
        return None
    return {1.0: "pairwise", 0.0: "sequential"}.get(contiguous)


def solve_active_sets_compiled(
    batch: QpBatch, agents: np.ndarray, max_active: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`solve_active_sets`, compiled: the same (solved, x, active), bit for bit."""
    agents = np.asarray(agents, dtype=np.int64)
    k = agents.size
    if k == 0 or max_active < 1:
        return np.zeros(k, dtype=bool), np.zeros((k, 3)), np.zeros(k, dtype=int)
    return _active_sets(*_kernel_args(batch, agents, max_active))


def _kernel_args(batch: QpBatch, agents: np.ndarray, max_active: int) -> tuple:
    """The kernel's arguments for ``agents`` (int64) of the batch."""
    order = einsum_order()
    if order is None:
        raise RuntimeError("numpy's einsum sums in an order the compiled active-set path does not mirror")
    p = min(POOL, batch.C.shape[1] + 5)  # (the box alone gives 5 rows: p >= 5)
    d = 1.0 / np.diag(batch.H)
    return (batch.C, batch.u, batch.lb, batch.ub, batch.barrier, batch.g, d, agents, max_active,
            _COMBOS[p, 2], _COMBOS[p, 3], order == "pairwise")  # fmt: skip


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel with the controller's argument types, so that a
    fresh install compiles it in a run's first step, which the run reports as the one-time compile, and
    not at its first QP solve, mid-run."""
    if einsum_order() is None:
        return
    # one agent's QP built as the controller builds its batch (QpLayout.fill), so the types are its own
    z = np.zeros
    batch = QpLayout(np.array([0]), np.array([0])).fill(
        1.0, 1.0, z((1, 2)), z((1, 2)), np.ones(1), z(0, int), z(0, int), z((0, 2)), z(0), z((1, 0, 2)),
        z((1, 0)), np.ones(1),
    )  # fmt: skip
    _active_sets(*_kernel_args(batch, np.zeros(1, np.int64), 1))


@njit(cache=True, nogil=True)
def _dot3(a, b, pairwise):  # noqa: ANN001, ANN202 - numpy einsum's order over a contiguous last axis of 3
    # (its accumulators start at +0.0, so a sum of -0.0 products is +0.0: the leading 0.0 + does that)
    if pairwise:
        return 0.0 + ((a[0] * b[0] + a[2] * b[2]) + a[1] * b[1])
    return 0.0 + ((a[0] * b[0] + a[1] * b[1]) + a[2] * b[2])


@njit(cache=True, nogil=True)
def _agent_rows(C, u, lb, ub, i, A, b):  # noqa: ANN001, ANN202
    """Agent i's rows then the box as rows, into A (M, 3), b (M,) (:func:`constraint_rows`)."""
    R = C.shape[1]
    A[:] = 0.0
    for r in range(R):
        for j in range(3):
            A[r, j] = C[i, r, j]
        b[r] = u[i, r]
    A[R, 0], b[R] = 1.0, ub[i, 0]
    A[R + 1, 0], b[R + 1] = -1.0, -lb[i, 0]
    A[R + 2, 1], b[R + 2] = 1.0, ub[i, 1]
    A[R + 3, 1], b[R + 3] = -1.0, -lb[i, 1]
    A[R + 4, 2], b[R + 4] = -1.0, -lb[i, 2]


@njit(cache=True, nogil=True)
def _holds(A, b, x, lam, s, ok, pw):  # noqa: ANN001, ANN202
    """The KKT test of one guess (:func:`_kkt`): independent rows, multipliers >= 0, every row held."""
    if not ok:
        return False
    for j in range(s):
        if not lam[j] >= -KKT_TOL:
            return False
    for m in range(A.shape[0]):
        if not _dot3(A[m], x, pw) - b[m] <= KKT_TOL:
            return False
    return True


@njit(cache=True, nogil=True)
def _guess(A, b, d, g, rows, s, x, lam, pw):  # noqa: ANN001, ANN202
    """:func:`_equality_solutions` for one guess of ``s`` rows: x (3,) and lam (s,) in place; whether the
    rows were independent."""
    AD = np.empty((3, 3))
    S = np.empty((3, 3))
    r = np.empty(3)
    for i in range(s):
        for k in range(3):
            AD[i, k] = A[rows[i], k] * d[k]
    for i in range(s):
        for j in range(s):
            S[i, j] = _dot3(AD[i], A[rows[j]], pw)
        r[i] = -(b[rows[i]] + _dot3(AD[i], g, pw))
    if s == 1:
        det = S[0, 0]
        ok = abs(det) > _SINGULAR
        lam[0] = r[0] / (det if ok else 1.0)
    elif s == 2:
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        ok = abs(det) > _SINGULAR
        den = det if ok else 1.0
        lam[0] = (S[1, 1] * r[0] + -S[0, 1] * r[1]) / den
        lam[1] = (-S[1, 0] * r[0] + S[0, 0] * r[1]) / den
    else:
        adj = np.empty((3, 3))
        for row, (a, c) in enumerate(((1, 2), (2, 0), (0, 1))):  # cross(c_a, c_c), c_j = S[:, j]
            adj[row, 0] = S[1, a] * S[2, c] - S[2, a] * S[1, c]
            adj[row, 1] = S[2, a] * S[0, c] - S[0, a] * S[2, c]
            adj[row, 2] = S[0, a] * S[1, c] - S[1, a] * S[0, c]
        # (einsum over strided views, adj[..., 0, :] and S[..., :, 0]: term by term, not pairwise)
        det = 0.0 + ((adj[0, 0] * S[0, 0] + adj[0, 1] * S[1, 0]) + adj[0, 2] * S[2, 0])
        ok = abs(det) > _SINGULAR
        den = det if ok else 1.0
        for i in range(3):
            lam[i] = _dot3(adj[i], r, pw) / den
    for k in range(3):
        acc = 0.0  # (einsum over a leading axis: term by term onto +0.0)
        for i in range(s):
            acc = acc + A[rows[i], k] * lam[i]
        x[k] = -d[k] * (g[k] + acc)
    return ok


@njit(cache=True, nogil=True)
def _active_sets(C, u, lb, ub, barrier, g_all, d, agents, max_active, pairs, triples, pw):  # noqa: ANN001, ANN202
    k = agents.size
    R = C.shape[1]
    M = R + 5
    solved = np.zeros(k, dtype=np.bool_)
    x_out = np.zeros((k, 3))
    active = np.zeros(k, dtype=np.int64)
    A, b = np.empty((M, 3)), np.empty(M)
    live = np.empty(M, dtype=np.bool_)
    ok1 = np.empty(M, dtype=np.bool_)
    xs = np.empty((M, 3))
    lam1 = np.empty(M)
    worst, viol0 = np.empty(M), np.empty(M)
    x, lam = np.empty(3), np.empty(3)
    one = np.zeros(1, dtype=np.int64)
    x0 = np.empty(3)
    p = min(POOL, M)
    for a in range(k):
        i = agents[a]
        g = g_all[i]
        _agent_rows(C, u, lb, ub, i, A, b)
        for m in range(M):
            live[m] = A[m, 0] != 0.0 or A[m, 1] != 0.0 or A[m, 2] != 0.0
        # singles: every live row, in order
        for m in range(M):
            one[0] = m
            ok1[m] = _guess(A, b, d, g, one, 1, xs[m], lam[:1], pw) and live[m]
            lam1[m] = lam[0]
            if not solved[a] and _holds(A, b, xs[m], lam1[m : m + 1], 1, ok1[m], pw):
                solved[a] = True
                x_out[a] = xs[m]
                active[a] = 1 if lam1[m] > 1e-8 and m < R and barrier[i, m] else 0
        if solved[a] or max_active < 2:
            continue
        # the pool: rows violated at x0 or at a single-row solution, most violated first
        for j in range(3):
            x0[j] = -d[j] * g[j]
        for m in range(M):
            viol0[m] = _dot3(A[m], x0, pw) - b[m]
            worst[m] = viol0[m]
        for j in range(M):  # a single that answers a violated row: its point's violations count too
            if ok1[j] and viol0[j] > KKT_TOL:
                for m in range(M):
                    v = _dot3(A[m], xs[j], pw) - b[m]
                    if v > worst[m] or v != v:  # (np.max and np.maximum keep a NaN)
                        worst[m] = v
        for m in range(M):
            if not live[m]:
                worst[m] = -np.inf
        pool = np.argsort(-worst, kind="mergesort")[:p]
        for size in (2, 3):
            if max_active < size or size > p or solved[a]:
                break
            combos = pairs if size == 2 else triples
            rows = np.empty(size, dtype=np.int64)
            for c in range(combos.shape[0]):
                allive = True
                for j in range(size):
                    rows[j] = pool[combos[c, j]]
                    allive = allive and live[rows[j]]
                ok = _guess(A, b, d, g, rows, size, x, lam, pw) and allive
                if _holds(A, b, x, lam, size, ok, pw):
                    solved[a] = True
                    x_out[a] = x
                    n_act = 0
                    for j in range(size):
                        if lam[j] > 1e-8 and rows[j] < R and barrier[i, rows[j]]:
                            n_act += 1
                    active[a] = n_act
                    break
    return solved, x_out, active
