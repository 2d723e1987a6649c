"""The nominal tracker's per-group products, compiled: chi~, e^, U zeta^, u_nom, the CLF rows and the
internal models' step (:class:`hmas_mj.control.tracker.NominalTracker`) in one loop over a group's agents.

Written with numpy they are about twenty matrix products and copies of a few elements per group and control
step, each about 1-3 us whatever its size. numpy hands those products to OpenBLAS, whose gemm kernel for
these shapes sums each entry as one chain of fused multiply-adds, k ascending from 0
(acc = fma(a_ik, b_kj, acc)). :func:`fma` is LLVM's correctly rounded fused multiply-add, so the products
here are bit for bit numpy's for every group of two or more agents (``tests/test_controller.py`` checks
it against the numpy formulas on random inputs; every golden trajectory is unchanged). A one-agent group
is a vector-matrix product in numpy, which OpenBLAS sums another way (partial sums in four lanes): the
tracker keeps numpy's formula for those (``_GroupLaw.compiled`` in :mod:`hmas_mj.control.tracker`).

The bit-identity is with the OpenBLAS that numpy ships on x86-64 with AVX2 (measured with numpy 2.4); on
a CPU where OpenBLAS picks another kernel the numpy products change and these do not, so the goldens
(recorded on such a CPU) would differ in the last bits either way.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from hmas_mj.control.qp_kernels import clamp_row, clf_bound_row, windup_freeze


@intrinsic
def fma(typingctx, a, b, c):  # noqa: ANN001, ANN201, ARG001
    """a * b + c rounded once (LLVM's ``llvm.fma.f64``), for float64 arguments."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.fma(*args)

    return sig, codegen


@njit(cache=True, nogil=True)
def _dot_rows(a, i, b, j, k):  # noqa: ANN001, ANN202
    """sum_t a[i, t] b[j, t] over t < k, as OpenBLAS's gemm sums (a @ b.T)[i, j]."""
    acc = 0.0
    for t in range(k):
        acc = fma(a[i, t], b[j, t], acc)
    return acc


@njit(cache=True, nogil=True)
def regulate_group(idx, x, zeta_hat, z, mats, offset, clamp, chi, e_hat, u_ff, u, clamped):  # noqa: ANN001, ANN201
    """One group's part of :meth:`hmas_mj.control.tracker.NominalTracker.regulate`, into the buffers:

    chi~ = [x - zeta^ Pi_x^T, z - zeta^ Pi_z^T] (minus ``offset`` on its position entries), e^ = x C^T -
    zeta^ C_zeta^T - offset, chi~'s position error clamped to norm ``clamp`` [m] (0: off; ``clamped``[i]
    set where it was), U zeta^ into ``u_ff`` and u[i] = chi~ K^T + U zeta^.

    Args:
        idx: (n,) the group's agents in scenario order; x (n, n_x), z (n, n_z) their states; zeta_hat (N, 6).
        mats: (Pi (n_chi, 6), C (2, n_x), C_zeta (2, 6), U (2, 6), K (2, n_chi)), as the design stores them.
        offset: (N, 2) target offsets [m], or (0, 2) for none.
        chi, e_hat, u_ff: the group's (n, n_chi), (n, 2), (n, 2) outputs; u, clamped: (N, 2), (N,).
    """
    Pi, C, Cz, U, K = mats
    n, nx = x.shape
    nz = z.shape[1]
    nc = nx + nz
    m_zeta = zeta_hat.shape[1]
    shifted = offset.shape[0] > 0
    for r in range(n):
        i = idx[r]
        for c in range(nx):
            chi[r, c] = x[r, c] - _dot_rows(zeta_hat, i, Pi, c, m_zeta)
        for c in range(nz):
            chi[r, nx + c] = z[r, c] - _dot_rows(zeta_hat, i, Pi, nx + c, m_zeta)
        for c in range(2):
            e_hat[r, c] = _dot_rows(x, r, C, c, nx) - _dot_rows(zeta_hat, i, Cz, c, m_zeta)
        if shifted:
            for c in range(2):
                chi[r, c] -= offset[i, c]
                e_hat[r, c] = e_hat[r, c] - offset[i, c]
        if clamp > 0 and clamp_row(chi, r, clamp):
            clamped[i] = True
        for c in range(2):
            u_ff[r, c] = _dot_rows(zeta_hat, i, U, c, m_zeta)
            u[i, c] = _dot_rows(chi, r, K, c, nc) + u_ff[r, c]


@njit(cache=True, nogil=True)
def clf_rows_group(idx, chi, PB, M, PPi, u_ff, eps, cancel, clf_a, clf_b):  # noqa: ANN001, ANN201
    """One group's CLF rows into (N, 2) ``clf_a`` and (N,) ``clf_b``: c = 2 chi~ P B (numpy's (2 chi~) @ PB)
    and :func:`hmas_mj.control.qp_kernels.clf_bound_row`'s right-hand side; ``eps`` (n, 6)
    the group's observer corrections, used with ``cancel``."""
    n, nc = chi.shape
    for r in range(n):
        i = idx[r]
        for c in range(2):
            acc = 0.0
            for t in range(nc):
                acc = fma(2 * chi[r, t], PB[t, c], acc)
            clf_a[i, c] = acc
        clf_b[i] = clf_bound_row(
            chi, r, M, clf_a[i, 0], clf_a[i, 1], u_ff[r, 0], u_ff[r, 1], PPi, eps, cancel
        )


@njit(cache=True, nogil=True)
def advance_group(z, e_hat, Ad, Bd, keep):  # noqa: ANN001, ANN201
    """The internal models' step in place: z <- z Ad^T + e^ Bd^T for the rows not in ``keep`` (n,)."""
    n, nz = z.shape
    row = np.empty(nz)
    for r in range(n):
        if keep[r]:
            continue
        for c in range(nz):
            row[c] = _dot_rows(z, r, Ad, c, nz) + _dot_rows(e_hat, r, Bd, c, e_hat.shape[1])
        for c in range(nz):
            z[r, c] = row[c]


@njit(cache=True, nogil=True)
def regulate_team(states, laws, zeta_hat, offset, clamp, eps, cancel, u, clamped, clf_a, clf_b):  # noqa: ANN001, ANN201
    """:func:`regulate_group` and then :func:`clf_rows_group` for every group in order, in one call:
    ``states[g]`` the g-th group's (n, n_x) states and ``laws[g]`` = (idx, z, mats, chi, e_hat, u_ff, PB,
    M, PPi) its law (every group's the same types); ``eps`` (N, 6) the team's corrections (their rows
    taken per group, as the Python loop does) used with ``cancel``, else any (0, 6). ``clamped`` is
    cleared first; u (N, 2), clf_a (N, 2) and clf_b (N,) are filled for every group's agents."""
    clamped[:] = False
    for g in range(len(laws)):
        idx, z, mats, chi, e_hat, u_ff, PB, M, PPi = laws[g]
        regulate_group(idx, states[g], zeta_hat, z, mats, offset, clamp, chi, e_hat, u_ff, u, clamped)
        eps_g = eps[idx] if cancel else eps
        clf_rows_group(idx, chi, PB, M, PPi, u_ff, eps_g, cancel, clf_a, clf_b)


@njit(cache=True, nogil=True)
def freeze_and_advance(u, u_max, active_rows, theta, is_uav, tilt, overridden, clamped, laws):  # noqa: ANN001, ANN201
    """The anti-windup step in one call: :func:`hmas_mj.control.qp_kernels.windup_freeze` (``tilt`` =
    (tilt max, tilt limit on)), or'ed with ``overridden`` (N,) where it is not empty and with ``clamped``,
    then :func:`advance_group` for every group's ``laws[g]`` = (idx, z, e_hat, Ad, Bd), its frozen rows
    kept (what :meth:`hmas_mj.control.tracker.NominalTracker.advance` does with that freeze)."""
    freeze = windup_freeze(u, u_max, active_rows, theta, is_uav, tilt[0], tilt[1])
    if overridden.shape[0]:
        freeze = freeze | overridden
    hold = clamped | freeze
    for g in range(len(laws)):
        idx, z, e_hat, Ad, Bd = laws[g]
        advance_group(z, e_hat, Ad, Bd, hold[idx])
