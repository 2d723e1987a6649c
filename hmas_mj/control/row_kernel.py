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


def assemble_rows(cand, n, is_uav, motion, pair, gains, mode, give):  # noqa: ANN001, ANN201
    """The rows of the candidates, UAV agents' rows first (stable): returns their count nu and ``out``.

    Args (tuples, so that one call carries them):
        cand: (agent, other, entering), sorted by (agent, other); ``n`` agents, ``is_uav`` (N,).
        motion: (p, v) the agents' own (N, 2); (P_o, V_o, acc, jerk, snap) what each other body contributes
            (N + K, 2); (own_acc, own_jerk) a UAV's own acceleration and jerk (N, 2) (G theta, G q, with
            the disturbance estimates).
        pair: (D_ext, share_ext) (N, N + K), dist_add (N + K,) added to the distance, a_ext (N + K,)
            braking capability, GF (N, 2), speed_add (N + K,) [m/s] how much faster than its estimate
            each body may close in: the row takes its velocity that much more towards the agent, along
            the line of sight (V_o + speed_add n, n = dp / |dp|: the worst range rate of the confidence
            set; zero: the estimate as it is).
        gains: (K4 pair, K4 obstacle, K2 pair, K2 obstacle).
        mode: (ugv_mode, barrier buffer [m], braking gain, UAV tilt reach g tilt_max [m/s^2] per axis for
            the UAV pairs' headroom shares, 0: the fixed split of ``share_ext``).
        give: (busy (N,) int8 levels, whether the give-way rule acts, u_prev (N, 2)).

    Returns nu and ``out`` = (i, o, entering, a, b, h, H4, H2, yields, cone, dp, dv, acc_o, dist, share), one
    entry per row in the output order (H4 the first nu rows, H2 the rest); ``cone`` marks the UGV obstacle
    rows the caller fills with collision-cone rows (``ugv_mode`` cone).
    """
    out = row_buffers(cand[0].shape[0])
    nu = assemble_rows_into(cand, n, is_uav, motion, pair, gains, mode, give, out)[0]
    return nu, out


def row_buffers(m: int) -> tuple[np.ndarray, ...]:
    """Empty outputs for :func:`assemble_rows_into`, room for ``m`` rows."""
    i2, v2, v1 = np.empty(m, np.int64), np.empty((m, 2)), np.empty(m)
    flag = np.empty(m, np.bool_)
    return (i2, i2.copy(), flag, v2, v1, v1.copy(), np.empty((m, 4)), np.empty((m, 2)), flag.copy(),
            flag.copy(), v2.copy(), v2.copy(), v2.copy(), v1.copy(), v1.copy())  # fmt: skip


@njit(cache=True, nogil=True)
def assemble_rows_into(cand, n, is_uav, motion, pair, gains, mode, give, out):  # noqa: ANN001, ANN201
    """:func:`assemble_rows` into ``out`` (:func:`row_buffers` with room for every candidate; the rows
    are its first entries): returns (nu, rows marked ``cone``, rows ``entering``). Returning counts and no
    arrays spares numba boxing fifteen arrays per call (about 16 us a step in the paper scenario)."""
    nu = _fill_rows(0, 0, True, cand, n, is_uav, motion, pair, gains, mode, give, out)
    m = _fill_rows(nu, nu, False, cand, n, is_uav, motion, pair, gains, mode, give, out)
    cone, ent = out[9], out[2]
    n_cone = 0
    n_entering = 0
    for r in range(m):
        n_cone += cone[r]
        n_entering += ent[r]
    return nu, n_cone, n_entering


@njit(cache=True, nogil=True)
def _fill_rows(r, nu, uav_pass, cand, n, is_uav, motion, pair, gains, mode, give, out):  # noqa: ANN001, ANN202
    """The rows of the candidates whose agent is (``uav_pass``) or is not a UAV, from row r on; returns the
    next row. (The tuples are unpacked once here, not per row: numba counts references on every array
    it unpacks, and per row that cost more than the row's arithmetic.)"""
    p, v, P_o, V_o, acc_tab, jerk_tab, snap_tab, own_acc, own_jerk = motion
    D_ext, share_ext, dist_add, a_ext, GF, speed_add = pair
    busy, give_way, u_prev = give
    i_out, o_out, ent_out, a, b, h, H4, H2, yields, cone, dp, dv, acc_o, dist, share = out
    agent, other, entering_c = cand
    for c in range(agent.shape[0]):
        i, o, entering = agent[c], other[c], entering_c[c]
        if is_uav[i] != uav_pass:
            continue
        i_out[r], o_out[r], ent_out[r] = i, o, entering
        obs = o >= n
        dpx, dpy = p[i, 0] - P_o[o, 0], p[i, 1] - P_o[o, 1]
        dvx, dvy = v[i, 0] - V_o[o, 0], v[i, 1] - V_o[o, 1]
        e_v = speed_add[o]
        if e_v > 0.0:  # (skipped at zero, so that exact sensing keeps its rows bit for bit)
            d_los = np.sqrt(dpx * dpx + dpy * dpy)
            if d_los > 1e-9:
                dvx, dvy = dvx - e_v * dpx / d_los, dvy - e_v * dpy / d_los
        D = D_ext[i, o] + dist_add[o]
        sh = share_ext[i, o]
        aox, aoy = acc_tab[o, 0], acc_tab[o, 1]
        sox, soy = snap_tab[o, 0], snap_tab[o, 1]
        reach = mode[3]
        if reach > 0 and (not obs) and is_uav[i] and is_uav[o]:
            sh = _headroom_share(dpx, dpy, acc_tab[i, 0], acc_tab[i, 1], aox, aoy, reach)
        y = False
        if give_way:
            oa = o if o < n else n - 1
            # (levels: 0 free, 1 busy with an obstacle, 2 overridden by the backup gate; the more bound of
            # the two hands its share to the other)
            y = (not obs) and busy[i] > busy[oa]
            if (not obs) and busy[oa] > busy[i]:  # agent i takes the busier neighbour's share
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
        if is_uav[i]:  # relative degree 4 (barriers.uav_rows)
            ax, ay = own_acc[i, 0] - aox, own_acc[i, 1] - aoy
            jx, jy = own_jerk[i, 0] - jerk_tab[o, 0], own_jerk[i, 1] - jerk_tab[o, 1]
            skx, sky = -sox, -soy
            h2 = 2 * (dvx * dvx + dvy * dvy) + 2 * (dpx * ax + dpy * ay)
            h3 = 6 * (dvx * ax + dvy * ay) + 2 * (dpx * jx + dpy * jy)
            drift = 6 * (ax * ax + ay * ay) + 8 * (dvx * jx + dvy * jy) + 2 * (dpx * skx + dpy * sky)
            K = gains[1] if obs else gains[0]
            H4[r, 0], H4[r, 1], H4[r, 2], H4[r, 3] = h0, h1, h2, h3
            a[r, 0], a[r, 1] = -2 * dpx * GF[i, 0], -2 * dpy * GF[i, 1]
            b[r] = sh * (drift + ((h0 * K[0] + h2 * K[2]) + (h1 * K[1] + h3 * K[3])))
        else:  # relative degree 2 (barriers.ugv_rows), then braking-distance rows where asked
            akx, aky = -aox, -aoy
            drift = 2 * (dvx * dvx + dvy * dvy) + 2 * (dpx * akx + dpy * aky)
            K = gains[3] if obs else gains[2]
            H2[r - nu, 0], H2[r - nu, 1] = h0, h1
            a[r, 0], a[r, 1] = -2 * dpx, -2 * dpy
            b[r] = sh * (drift + (h0 * K[0] + h1 * K[1]))
            ugv_mode, buffer, gamma = mode[0], mode[1], mode[2]
            if ugv_mode != UGV_SQUARED and (ugv_mode != UGV_BRAKING_PAIRS or not obs):
                inner = D - buffer
                if dpx * dpx + dpy * dpy > inner * inner:
                    if ugv_mode == UGV_CONE and obs:
                        cone[r] = True
                    else:
                        _braking(r, dpx, dpy, dvx, dvy, akx, aky, D, a_ext[i] + a_ext[o], gamma, sh, a, b)
        if y:  # the free neighbour holds this pair's whole condition
            a[r, 0], a[r, 1], b[r] = 0.0, 0.0, 1.0
        h[r] = h0
        r += 1
    return r


@njit(cache=True, nogil=True)
def _headroom_share(dpx, dpy, aix, aiy, aox, aoy, reach):  # noqa: ANN001, ANN202
    """Agent i's share of a UAV pair's condition in proportion to the acceleration each of the two has
    left along its way out (i along n = dp / |dp|, o along -n) before its tilt box: g tilt_max (|n_x| +
    |n_y|) less what it already accelerates that way (its broadcast acceleration). Both agents compute
    the same two numbers, so their shares add to one."""
    d = np.sqrt(dpx * dpx + dpy * dpy)
    if d < 1e-9:
        return 0.5
    nx, ny = dpx / d, dpy / d
    top = reach * (abs(nx) + abs(ny))
    floor = 0.05 * top
    hi = top - (aix * nx + aiy * ny)
    ho = top + (aox * nx + aoy * ny)
    hi = floor if hi < floor else hi
    ho = floor if ho < floor else ho
    return hi / (hi + ho)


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


@njit(cache=True, nogil=True)
def in_range(p, obstacles, pair_i, pair_o, obs_i, obs_k, r2, n, seen, prev):  # noqa: ANN001, ANN201
    """The candidate rows of :meth:`hmas_mj.control.neighbours.NeighbourRows.query`: the pairs (both
    directions, agent indices) and the (agent, obstacle k) rows with |p_i - p_o|^2 <= r2, sorted by
    (agent, other) (obstacles as n + k), and whether each was out of range at the previous query (``seen``
    (N, N + K) marks the previous query's rows, ``prev`` = (agents, others) of them; both updated here).
    Returns (agent, other, entering)."""
    m_max = pair_i.shape[0] + obs_i.shape[0]
    width = seen.shape[1]
    keys = np.empty(m_max, np.int64)
    m = 0
    for c in range(pair_i.shape[0]):
        i, j = pair_i[c], pair_o[c]
        dx, dy = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
        if dx * dx + dy * dy <= r2:
            keys[m] = i * width + j
            m += 1
    for c in range(obs_i.shape[0]):
        i, k = obs_i[c], obs_k[c]
        dx, dy = p[i, 0] - obstacles[k, 0], p[i, 1] - obstacles[k, 1]
        if dx * dx + dy * dy <= r2:
            keys[m] = i * width + n + k
            m += 1
    keys = np.sort(keys[:m])
    agent, other = keys // width, keys % width
    entering = np.empty(m, np.bool_)
    for r in range(m):
        entering[r] = not seen[agent[r], other[r]]
    prev_a, prev_o = prev
    for r in range(prev_a.shape[0]):
        seen[prev_a[r], prev_o[r]] = False
    for r in range(m):
        seen[agent[r], other[r]] = True
    return agent, other, entering


@njit(cache=True, nogil=True)
def unchanged_slots(agent, other, prev_agent, prev_other, slot, capacity):  # noqa: ANN001, ANN201
    """The usual step of :meth:`hmas_mj.control.neighbours.NeighbourRows.assign`: when no agent has more
    rows than slots and the rows are those of the previous step, their slots (else None)."""
    m = agent.shape[0]
    if m != prev_agent.shape[0]:
        return None
    counts = np.zeros(capacity.shape[0], np.int64)
    out = np.empty(m, np.int64)
    for r in range(m):
        if agent[r] != prev_agent[r] or other[r] != prev_other[r]:
            return None
        counts[agent[r]] += 1
        if counts[agent[r]] > capacity[agent[r]]:
            return None
        out[r] = slot[agent[r], other[r]]
    return out


@njit(cache=True, nogil=True)
def disturbance_step(v, theta, prev_v, prev_theta, G, is_ugv, gain, dt, rate, d_hat, dd_hat):  # noqa: ANN001, ANN201
    """One step of :class:`hmas_mj.control.barrier_assembly.DisturbanceObserver`, in place:
    raw = (v - v0) / dt - 0.5 G (theta + theta0) (zero for UGVs), d^ += gain (raw - d^), and with ``rate``
    dd^ += gain ((d^_new - d^_old) / dt - dd^)."""
    for i in range(v.shape[0]):
        for k in range(2):
            raw = (
                0.0
                if is_ugv[i]
                else (v[i, k] - prev_v[i, k]) / dt - 0.5 * G[k] * (theta[i, k] + prev_theta[i, k])
            )
            old = d_hat[i, k]
            d_hat[i, k] += gain * (raw - d_hat[i, k])
            if rate:
                dd_hat[i, k] += gain * ((d_hat[i, k] - old) / dt - dd_hat[i, k])


@njit(cache=True, nogil=True)
def broadcast_tables(p, v, theta, q, G, d_hat, dd_hat, dob, obstacles, tables):  # noqa: ANN001, ANN201
    """A UAV's own acceleration G theta (+ d^) and jerk G q (+ dd^) (N, 2) each, and the five (N + K, 2)
    tables of what each other body contributes (``tables`` = P, V, acc, jerk, snap, filled in place):
    agents broadcast their own state (their snap left out), obstacles (K, 5, 2) their scripted motion.
    ``dob`` = (observer on, its rate on)."""
    n = p.shape[0]
    P, V, acc, jerk, snap = tables
    on, rate = dob
    own_acc, own_jerk = np.empty((n, 2)), np.empty((n, 2))
    for i in range(n):
        for k in range(2):
            a = G[k] * theta[i, k]
            j = G[k] * q[i, k]
            if on:
                a = a + d_hat[i, k]
            if rate:
                j = j + dd_hat[i, k]
            own_acc[i, k], own_jerk[i, k] = a, j
            P[i, k], V[i, k], acc[i, k], jerk[i, k], snap[i, k] = p[i, k], v[i, k], a, j, 0.0
    for c in range(obstacles.shape[0]):
        for k in range(2):
            P[n + c, k], V[n + c, k] = obstacles[c, 0, k], obstacles[c, 1, k]
            acc[n + c, k], jerk[n + c, k], snap[n + c, k] = (
                obstacles[c, 2, k],
                obstacles[c, 3, k],
                obstacles[c, 4, k],
            )
    return own_acc, own_jerk


@njit(cache=True, nogil=True)
def usual_rows(sensed, dob, query, tables, assemble, slots):  # noqa: ANN001, ANN201
    """The usual step of :meth:`hmas_mj.control.barrier_assembly.BarrierAssembler.rows` in one call
    (neighbours broadcasting their state, every pair checked without a tree): the disturbance observer's
    step, the range query, the other bodies' tables, every row and the rows' slots when nobody came or
    went, as the Python calls give them one after the other (the same functions, in the same order).

    Args (tuples, so that one call carries them):
        sensed: (p, v, theta, q (N, 2), obstacles (K, 5, 2)).
        dob: (on, rate, gain, dt, G (2,), is_ugv (N,), started, prev_v, prev_theta, d_hat, dd_hat): the
            observer (:class:`~hmas_mj.control.barrier_assembly.DisturbanceObserver`), its last inputs
            copied in place.
        query: (pair_i, pair_o, obs_i, obs_k, r2, seen, previous (agent, other)) of
            :func:`in_range`.
        tables: the five (N + K, 2) tables of :func:`broadcast_tables`, filled in place.
        assemble: (is_uav, pair, gains, mode, give, out) as :func:`assemble_rows_into` takes them (``out``
            with room for every candidate).
        slots: (prev_agent, prev_other, slot, capacity) of :func:`unchanged_slots`.

    Returns (agent, other, entering) of the query, (nu, n_cone, n_entering) of the rows, and the slots
    (empty where :func:`unchanged_slots` found a change: the caller assigns them) and whether they hold.
    """
    p, v, theta, q, obstacles = sensed
    on, rate, gain, dt, G, is_ugv, started, prev_v, prev_theta, d_hat, dd_hat = dob
    if on:
        if started:
            disturbance_step(v, theta, prev_v, prev_theta, G, is_ugv, gain, dt, rate, d_hat, dd_hat)
        prev_v[:, :] = v
        prev_theta[:, :] = theta
    pair_i, pair_o, obs_i, obs_k, r2, seen, previous = query
    n = p.shape[0]
    agent, other, entering = in_range(p, obstacles[:, 0], pair_i, pair_o, obs_i, obs_k, r2, n, seen, previous)
    own_acc, own_jerk = broadcast_tables(p, v, theta, q, G, d_hat, dd_hat, (on, rate), obstacles, tables)
    is_uav, pair, gains, mode, give, out = assemble
    P, V, acc, jerk, snap = tables
    nu, n_cone, n_entering = assemble_rows_into(
        (agent, other, entering), n, is_uav, (p, v, P, V, acc, jerk, snap, own_acc, own_jerk), pair, gains,
        mode, give, out,
    )  # fmt: skip
    m = agent.shape[0]
    prev_agent, prev_other, slot, capacity = slots
    found = unchanged_slots(out[0][:m], out[1][:m], prev_agent, prev_other, slot, capacity)
    if found is None:
        return agent, other, entering, nu, n_cone, n_entering, np.zeros(0, np.int64), False
    return agent, other, entering, nu, n_cone, n_entering, found, True


@njit(cache=True, nogil=True)
def near_obstacles_any(p, obstacles, D, within, out):  # noqa: ANN001, ANN201
    """out[i] = whether some obstacle k comes within ``within`` [m] of agent i's required distance D[i, k]:
    ``np.any(np.linalg.norm(p[:, None] - obstacles[None, :, 0], axis=2) - D < within, axis=1)`` with the
    norm's arithmetic (the two squares rounded, added, the root taken); a NaN distance never counts."""
    for i in range(p.shape[0]):
        hit = False
        for k in range(obstacles.shape[0]):
            dx, dy = p[i, 0] - obstacles[k, 0, 0], p[i, 1] - obstacles[k, 0, 1]
            if np.sqrt(dx * dx + dy * dy) - D[i, k] < within:
                hit = True
                break
        out[i] = hit
