"""The QP controller's per-agent checks and platform rows, compiled: one loop over the agents instead of a
few dozen numpy calls on arrays of a few elements per control step (about 1 us each whatever their size).

Each function is the numpy formula in its docstring, evaluated in the same order (2-term dot products
left to right, as numpy's einsum and norm do for two elements), so the results are bit for bit those of
the numpy formulation (every golden trajectory is unchanged; ``tests/test_controller.py`` checks these
against the numpy formulas).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def reference_feasible(u, u_max, clf_a, clf_b, agent, a, b, tilt_a, tilt_b):  # noqa: ANN001, ANN201
    """(N,) True where (u, delta = 0) meets every row and bound with a margin:

    |u|_inf <= u_max;  clf_a.u - clf_b <= -1e-9 sqrt(|clf_a|^2 + 1);  b - a.u >= 1e-9 |a| for each barrier
    row of the agent;  tilt_b - tilt_a u >= 1e-9 |tilt_a| for each of its six platform rows.
    (A NaN anywhere fails the test, as the comparisons do in numpy.)
    """
    n = u.shape[0]
    ok = np.empty(n, np.bool_)
    for i in range(n):
        u0, u1 = u[i, 0], u[i, 1]
        good = abs(u0) <= u_max[i] and abs(u1) <= u_max[i]
        ca0, ca1 = clf_a[i, 0], clf_a[i, 1]
        if not (ca0 * u0 + ca1 * u1 - clf_b[i] <= -1e-9 * np.sqrt(ca0 * ca0 + ca1 * ca1 + 1.0)):
            good = False
        for r in range(tilt_a.shape[1]):
            t0, t1 = tilt_a[i, r, 0], tilt_a[i, r, 1]
            if not (tilt_b[i, r] - (t0 * u0 + t1 * u1) >= 1e-9 * np.sqrt(t0 * t0 + t1 * t1)):
                good = False
        ok[i] = good
    for r in range(agent.shape[0]):
        i = agent[r]
        a0, a1 = a[r, 0], a[r, 1]
        if b[r] - (a0 * u[i, 0] + a1 * u[i, 1]) < 1e-9 * np.sqrt(a0 * a0 + a1 * a1):
            ok[i] = False
    return ok


@njit(cache=True, nogil=True)
def platform_rows(tilt_A, tilt_reach, is_uav, tilt, th, q, is_diff, wa, wb, u_max):  # noqa: ANN001, ANN201
    """(N, 6, 2) coefficients and (N, 6) right-hand sides of every agent's platform rows
    (:class:`hmas_mj.control.platform_rows.PlatformRows`):

    UAV tilt rows (``tilt`` = (on, a gain, b gain, tilt max)): F u <= a (th_max - th) - b q and
    -F u <= a (th_max + th) + b q per axis, rows 0-3 (coefficients ``tilt_A``); a diff-drive UGV's six drive
    rows ``wa``, ``wb`` where ``is_diff`` (an empty ``wa``: none). A row that even the largest input cannot
    reach (|A| u_max summed over the axes at most its right-hand side) or that the agent does not use is
    neutral: zero coefficients, right-hand side 1.
    """
    n = tilt_A.shape[0]
    on, a_gain, b_gain, th_max = tilt
    A, rhs = np.zeros((n, 6, 2)), np.ones((n, 6))
    drive = wa.shape[0] > 0
    for i in range(n):
        for r in range(6):
            live = False
            c0, c1, reach, bound = tilt_A[i, r, 0], tilt_A[i, r, 1], tilt_reach[i, r], 1.0
            if on and r < 4:
                ax = r // 2
                if r % 2 == 0:
                    bound = a_gain * (th_max - th[i, ax]) - b_gain * q[i, ax]
                else:
                    bound = a_gain * (th_max + th[i, ax]) + b_gain * q[i, ax]
                live = is_uav[i]
            if drive and is_diff[i]:
                c0, c1, bound = wa[i, r, 0], wa[i, r, 1], wb[i, r]
                reach = (abs(c0) + abs(c1)) * u_max[i]
                live = True
            if live and not (reach <= bound):
                A[i, r, 0], A[i, r, 1], rhs[i, r] = c0, c1, bound
    return A, rhs


@njit(cache=True, nogil=True)
def windup_freeze(u, u_max, active_rows, theta, is_uav, tilt_max, tilt_limit):  # noqa: ANN001, ANN201
    """(N,) agents whose internal model holds still this step (errata 13, anti-windup): a binding barrier
    row, an input on its box bound (|u_k| >= u_max (1 - 1e-6)) or, with the tilt limit, a UAV at 0.95 of
    its tilt limit."""
    n = u.shape[0]
    out = np.empty(n, np.bool_)
    lim_tilt = 0.95 * tilt_max
    for i in range(n):
        bound = u_max[i] * (1 - 1e-6)
        f = active_rows[i] > 0 or abs(u[i, 0]) >= bound or abs(u[i, 1]) >= bound
        if tilt_limit and is_uav[i] and (abs(theta[i, 0]) >= lim_tilt or abs(theta[i, 1]) >= lim_tilt):
            f = True
        out[i] = f
    return out


@njit(cache=True, nogil=True)
def clf_bounds(chi, M, cvec, w, PPi, eps, cancel):  # noqa: ANN001, ANN201
    """(n,) the CLF rows' right-hand sides -chi~^T M chi~ + cvec.w (+ 2 chi~^T P Pi eps with ``cancel``),
    summed as numpy's einsum("ij,jk,ik->i") sums: term by term (chi_j M_jk) chi_k, j outer, k inner."""
    n = chi.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = clf_bound_row(chi, i, M, cvec[i, 0], cvec[i, 1], w[i, 0], w[i, 1], PPi, eps, cancel)
    return out


@njit(cache=True, nogil=True, inline="always")
def clf_bound_row(chi, r, M, c0, c1, w0, w1, PPi, eps, cancel):  # noqa: ANN001, ANN201
    """Row r of :func:`clf_bounds`, with cvec[r] = (c0, c1) and w[r] = (w0, w1)."""
    m = chi.shape[1]
    acc = 0.0
    for j in range(m):
        for k in range(m):
            acc += chi[r, j] * M[j, k] * chi[r, k]
    rhs = -acc + (c0 * w0 + c1 * w1)
    if cancel:
        acc = 0.0
        for j in range(m):
            for k in range(eps.shape[1]):
                acc += chi[r, j] * PPi[j, k] * eps[r, k]
        rhs += 2 * acc
    return rhs


@njit(cache=True, nogil=True)
def clamp_errors(chi, clamp):  # noqa: ANN001, ANN201
    """Scale each row's position error chi~[:, 0:2] to norm at most ``clamp`` [m], in place; (n,) where
    it was scaled."""
    n = chi.shape[0]
    over = np.zeros(n, np.bool_)
    for i in range(n):
        over[i] = clamp_row(chi, i, clamp)
    return over


@njit(cache=True, nogil=True, inline="always")
def clamp_row(chi, r, clamp):  # noqa: ANN001, ANN201
    """Row r of :func:`clamp_errors`, in place; whether it was scaled."""
    norm = np.sqrt(chi[r, 0] ** 2 + chi[r, 1] ** 2)
    if norm > clamp:
        f = clamp / norm
        chi[r, 0] *= f
        chi[r, 1] *= f
        return True
    return False


@njit(cache=True, nogil=True)
def smallest_per_agent(agent, other, h, n_agents, out, out_obstacle):  # noqa: ANN001, ANN201
    """out[i] = min(out[i], smallest h of agent i's rows), in place (numpy's minimum.at); out_obstacle[i]
    the same over its obstacle rows alone (other >= n_agents), in the same pass."""
    for r in range(agent.shape[0]):
        i = agent[r]
        if h[r] < out[i] or np.isnan(h[r]):
            out[i] = h[r]
        if other[r] >= n_agents and (h[r] < out_obstacle[i] or np.isnan(h[r])):
            out_obstacle[i] = h[r]
