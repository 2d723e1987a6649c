"""The barrier rows of one step, every candidate row in one compiled loop.

:class:`hmas_mj.control.barrier_assembly.BarrierAssembler` describes what each row is (the relative motion
of agent i and body o, the give-way rule, the UAV and UGV formulas of :mod:`hmas_mj.control.barriers`);
written as numpy array operations that is about a hundred calls on arrays of a few rows per control step,
each about 1 us whatever its size. Here the same operations, in the same order, run once per row, so the
rows are bit for bit those of the numpy formulas (``tests/test_barriers.py`` checks them against
:func:`~hmas_mj.control.barriers.uav_rows`, :func:`~hmas_mj.control.barriers.ugv_rows` and
:func:`~hmas_mj.control.barriers.braking_rows`; every golden trajectory is unchanged).
"""

from __future__ import annotations

import numpy as np
from numba import njit

UGV_SQUARED, UGV_BRAKING_PAIRS, UGV_BRAKING, UGV_CONE = 0, 1, 2, 3  # controller.ugv_barrier
UGV_MODES = {
    "squared": UGV_SQUARED,
    "braking_pairs": UGV_BRAKING_PAIRS,
    "braking": UGV_BRAKING,
    "cone": UGV_CONE,
}


@njit(cache=True, nogil=True)
def assemble_rows(
    agent,
    other,
    entering,
    n,
    is_uav,  # candidates sorted by (agent, other); (N,) UAV or not
    p,
    v,
    P_o,
    V_o,
    acc_tab,
    jerk_tab,
    snap_tab,  # own (N, 2); the other bodies' tables (N + K, 2)
    own_acc,
    own_jerk,  # (N, 2) a UAV's own acceleration and jerk (G theta, G q, with the estimates)
    D_ext,
    share_ext,
    dist_add,
    a_ext,
    GF,  # (N, N + K) x 2, (N + K,), (N + K,), (N, 2)
    K4p,
    K4o,
    K2p,
    K2o,
    ugv_mode,
    buffer,
    gamma,
    busy,
    give_way,
    u_prev,  # (N,) agents busy evading (give way), last inputs (N, 2)
    i_out,
    o_out,
    ent_out,
    a,
    b,
    h,
    H4,
    H2,
    yields,
    cone,
    dp,
    dv,
    acc_o,
    dist,
    share,
):  # noqa: ANN001, ANN201 - numba signature
    """Fill the rows of the candidates, UAV agents' rows first (stable); returns their count nu.

    Every output has one entry per row in that order (H4 the first nu rows, H2 the rest); ``cone`` marks the
    UGV obstacle rows the caller fills with collision-cone rows (``ugv_mode`` cone).
    """
    m = agent.shape[0]
    r = 0
    nu = 0
    for uav_pass in (True, False):
        if not uav_pass:
            nu = r
        for c in range(m):
            i = agent[c]
            if is_uav[i] != uav_pass:
                continue
            o = other[c]
            i_out[r], o_out[r], ent_out[r] = i, o, entering[c]
            obs = o >= n
            dpx, dpy = p[i, 0] - P_o[o, 0], p[i, 1] - P_o[o, 1]
            dvx, dvy = v[i, 0] - V_o[o, 0], v[i, 1] - V_o[o, 1]
            D = D_ext[i, o] + dist_add[o]
            sh = share_ext[i, o]
            aox, aoy = acc_tab[o, 0], acc_tab[o, 1]
            jox, joy = jerk_tab[o, 0], jerk_tab[o, 1]
            sox, soy = snap_tab[o, 0], snap_tab[o, 1]
            y = False
            if give_way:
                oa = o if o < n else n - 1
                y = (not obs) and busy[i] and not busy[oa]
                if (not obs) and busy[oa] and not busy[i]:  # agent i takes the busy neighbour's share
                    sh = 1.0
                    if is_uav[o]:
                        sox, soy = GF[o, 0] * u_prev[o, 0], GF[o, 1] * u_prev[o, 1]
                    else:
                        aox, aoy = aox + u_prev[o, 0], aoy + u_prev[o, 1]
            yields[r], cone[r] = y, False
            dp[r, 0], dp[r, 1], dv[r, 0], dv[r, 1] = dpx, dpy, dvx, dvy
            acc_o[r, 0], acc_o[r, 1], dist[r], share[r] = aox, aoy, D, sh
            h0 = dpx * dpx + dpy * dpy - D * D
            h1 = 2 * (dpx * dvx + dpy * dvy)
            if uav_pass:  # relative degree 4 (barriers.uav_rows)
                ax, ay = own_acc[i, 0] - aox, own_acc[i, 1] - aoy
                jx, jy = own_jerk[i, 0] - jox, own_jerk[i, 1] - joy
                skx, sky = -sox, -soy
                h2 = 2 * (dvx * dvx + dvy * dvy) + 2 * (dpx * ax + dpy * ay)
                h3 = 6 * (dvx * ax + dvy * ay) + 2 * (dpx * jx + dpy * jy)
                drift = 6 * (ax * ax + ay * ay) + 8 * (dvx * jx + dvy * jy) + 2 * (dpx * skx + dpy * sky)
                K = K4o if obs else K4p
                H4[r, 0], H4[r, 1], H4[r, 2], H4[r, 3] = h0, h1, h2, h3
                a[r, 0], a[r, 1] = -2 * dpx * GF[i, 0], -2 * dpy * GF[i, 1]
                b[r] = sh * (drift + ((h0 * K[0] + h2 * K[2]) + (h1 * K[1] + h3 * K[3])))
            else:  # relative degree 2 (barriers.ugv_rows), then braking-distance rows where asked
                akx, aky = -aox, -aoy
                drift = 2 * (dvx * dvx + dvy * dvy) + 2 * (dpx * akx + dpy * aky)
                K = K2o if obs else K2p
                H2[r - nu, 0], H2[r - nu, 1] = h0, h1
                a[r, 0], a[r, 1] = -2 * dpx, -2 * dpy
                b[r] = sh * (drift + (h0 * K[0] + h1 * K[1]))
                if ugv_mode != 0 and (ugv_mode != 1 or not obs):
                    inner = D - buffer
                    if dpx * dpx + dpy * dpy > inner * inner:
                        if ugv_mode == 3 and obs:
                            cone[r] = True
                        else:
                            _braking(r, dpx, dpy, dvx, dvy, akx, aky, D, a_ext[i] + a_ext[o], gamma, sh, a, b)
            if y:  # the free neighbour holds this pair's whole condition
                a[r, 0], a[r, 1], b[r] = 0.0, 0.0, 1.0
            h[r] = h0
            r += 1
    return nu


@njit(cache=True, nogil=True)
def _braking(r, dpx, dpy, dvx, dvy, akx, aky, D, accel, gamma, sh, a, b):  # noqa: ANN001, ANN202
    """Row r as a braking-distance row (barriers.braking_rows); h stays the squared-distance value."""
    d = np.sqrt(dpx * dpx + dpy * dpy)
    d_floor = 1e-9 if d < 1e-9 else d  # (as np.maximum: NaN stays NaN)
    nx, ny = dpx / d_floor, dpy / d_floor
    s = nx * dvx + ny * dvy
    gap = d - D
    gap = 1e-6 if gap < 1e-6 else gap
    root = np.sqrt(2 * accel * gap)
    known = accel * s / root + (dvx * dvx + dvy * dvy - s * s) / d_floor + (nx * akx + ny * aky)
    a[r, 0], a[r, 1] = -nx, -ny
    b[r] = sh * (known + gamma * (root + s))


@njit(cache=True, nogil=True)
def pole_rows(i, o, uav_pole, exps, combs, K4p, K4o, n, share, H4, b):  # noqa: ANN001, ANN201
    """The per-row UAV poles (errata 17): b += share (K_row - K) H for the first rows, K_row the gains of
    (s + p)^4 at the row's pole p = uav_pole[i, o], k_j = C(4, j) p^(4 - j) (``exps`` 4, 3, 2, 1 and
    ``combs`` 1, 4, 6, 4 passed in, so the powers are libm's pow as in numpy, not multiplications)."""
    for r in range(H4.shape[0]):
        pole = uav_pole[i[r], o[r]]
        K = K4o if o[r] >= n else K4p
        t = 0.0
        dk = np.empty(4)
        for j in range(4):
            dk[j] = combs[j] * pole ** exps[j] - K[j]
        t = (dk[0] * H4[r, 0] + dk[2] * H4[r, 2]) + (dk[1] * H4[r, 1] + dk[3] * H4[r, 3])
        b[r] += share[r] * t
