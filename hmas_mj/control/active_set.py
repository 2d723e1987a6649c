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

from itertools import combinations

import numpy as np

from hmas_mj.control.interface import ControlRecord
from hmas_mj.control.qp import QP_SOLVED, QpBatch, QpResult

POOL = 8  # rows per agent the pair and triple guesses are drawn from
KKT_TOL = 1e-9  # largest row violation and most negative multiplier accepted (unit-norm rows)
_SINGULAR = 1e-12  # |det S| below this (relative to the rows' scale, all unit): the guess is skipped

_COMBOS = {
    (p, s): np.array(list(combinations(range(p), s))) for p in range(2, POOL + 1) for s in (2, 3) if s <= p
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
    batch: QpBatch, solve: np.ndarray, max_active: int, u: np.ndarray, rec: ControlRecord
) -> int:
    """Settle the agents of ``solve`` whose optimum an active set of at most ``max_active`` rows gives:
    their inputs into ``u`` (N, 2) and their records into ``rec`` (no ProxSuite iterations, no solver
    time), and they are cleared from ``solve``. Returns how many were settled."""
    idx = np.nonzero(solve)[0]
    done, x, active = solve_active_sets(batch, idx, max_active)
    for j in np.nonzero(done)[0]:
        i = int(idx[j])
        u[i] = x[j, :2]
        rec.put(i, QpResult(x[j, :2], QP_SOLVED, 0, float(x[j, 2]), 0.0, int(active[j])))
    solve[idx[done]] = False
    return int(done.sum())
