"""Backup manoeuvres of a diff-drive UGV simulated ahead on the unicycle, compiled with numba
(:class:`hmas_mj.control.backup_gate.BackupGate` uses them).

The state is x = (a_x, a_y, psi, v, w): axle midpoint [m], heading [rad], forward speed [m/s] and yaw rate
[rad/s]; the controlled point p = a + l e(psi) is what the barriers keep away from the obstacles. Each
backup policy asks for a forward and a yaw acceleration (v', w'); they are turned into the point
acceleration the inner loop realises, u = (v' - l w^2) e + (v w + l w') n, scaled down together where a
component passes the box |u|_inf <= u_b (as the inner loop scales its torques), turned back, and
integrated with the midpoint rule (substepped where the vehicle is fast: :data:`SUBSTEP_SHARE`).
Policies, by index:

* 0: stop: v -> 0 and w -> 0.
* 1: straight back: w -> 0 and v -> -v_esc.
* 2: hold on: w -> 0 at the forward speed it has (v' = 0; a reversing vehicle brakes, as in stop): a
  vehicle driving ahead of a following obstacle at least as fast needs it, no other policy keeps its
  speed (with it, "always" no longer holds the cut-in's ugv6 ahead of its intruder: mean formation
  error 6.2 -> 0.35 m). Holding on in reverse too let campaign seed 180 pass checks into the trap.
* 3 .. 2 + n_head: turn to the absolute heading 2 pi j / n_head (j = index - 3) and drive off forward at
  v_esc once facing it (v_esc cos of the heading error while within 90 deg of it, else 0: brake and pivot).

Every rate is a proportional law clipped to the policy's limits (gains in :data:`GAINS`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: (heading gain [1/s], yaw-rate gain [1/s], speed gain [1/s]) of the backup policies' laws
GAINS = (2.0, 5.0, 2.0)
#: the policies before the heading ones (stop, straight back, hold on)
FIXED_POLICIES = 3
STRAIGHT_BACK = 1
#: an integration step is at most this share of the heading dynamics' time constant l / |v|
SUBSTEP_SHARE = 0.2


@njit(cache=True, nogil=True)
def _policy_accel(
    k: int, psi: float, v: float, w: float, l: float, n_head: int, v_esc: float, a_b: float,
    alpha_b: float, w_b: float, u_b: float,
) -> tuple[float, float, float, float]:  # fmt: skip
    """Policy k's (v', w') at (psi, v, w) after the box on u, and that u (u_x, u_y)."""
    k_h, k_w, k_v = GAINS  # (numba freezes the global tuple at compile time)
    if k == 0:
        v_des, w_des = 0.0, 0.0
    elif k == 1:
        v_des, w_des = -v_esc, 0.0
    elif k == 2:
        v_des, w_des = max(v, 0.0), 0.0
    else:
        target = 2.0 * np.pi * (k - FIXED_POLICIES) / n_head
        err = (target - psi + np.pi) % (2.0 * np.pi) - np.pi
        w_des = min(max(k_h * err, -w_b), w_b)
        v_des = v_esc * max(np.cos(err), 0.0)
    vd = min(max(k_v * (v_des - v), -a_b), a_b)
    wd = min(max(k_w * (w_des - w), -alpha_b), alpha_b)
    c, s = np.cos(psi), np.sin(psi)
    ue, un = vd - l * w * w, v * w + l * wd
    ux, uy = ue * c - un * s, ue * s + un * c
    big = max(abs(ux), abs(uy))
    if big > u_b:
        ux, uy = ux * (u_b / big), uy * (u_b / big)
        ue, un = ux * c + uy * s, -ux * s + uy * c
        vd, wd = ue + l * w * w, (un - v * w) / l
    return vd, wd, ux, uy


@njit(cache=True, nogil=True)
def backup_margins(
    x0: np.ndarray, l: float, obst_p: np.ndarray, obst_v: np.ndarray, obst_a: np.ndarray, dist: np.ndarray,
    grow: np.ndarray, n_primary: int, t0: float, n_head: int, v_esc: float, a_b: float, alpha_b: float,
    w_b: float, u_b: float,
    dt: float, steps: int, out: np.ndarray, first: int = 0, clear_at: float = np.inf,
) -> int:  # fmt: skip
    """The smallest clearance |p - o_j(t)| - dist_j [m] over ``steps`` steps of ``dt`` [s] and after,
    per policy, into ``out`` (FIXED_POLICIES + n_head, 2): column 0 over the first ``n_primary`` discs
    (the obstacles), column 1 over the rest (neighbours; inf without). The discs move at constant
    acceleration over the horizon: o_j(t) = obst_p[j] + obst_v[j] t + obst_a[j] t^2 / 2, with t = t0 at
    x0 (a state predicted ahead of the discs' sample has t0 > 0), and disc j's distance grows by grow[j] t
    [m/s] over the horizon (held after it): with ``sensing.robust`` the velocity margin eps_v, so that the
    clearance holds for every disc velocity within eps_v of its estimate. A straight line at constant
    speed (every shipped obstacle) is exact, a circle of radius r at rate w is off by about
    r w^3 t^3 / 6 (0.85 m after 4 s at r = 10 m, w = 0.2 rad/s, against 3.2 m at constant velocity).
    Beyond the horizon the point and the discs keep their final velocities (the policies have settled by
    then), so a disc still closing in at the end counts with its closest approach: a backup that only
    postpones the encounter past the horizon is not clear (without this, the gate lets a vehicle chatter
    between the QP's input and ever-later backups while the encounter comes nearer).

    With a finite ``clear_at`` [m] it only asks whether some policy is clear by that much: policies are
    tried from index ``first`` on (round), each abandoned once below it, and the first clear one's index
    is returned (the rest of ``out`` left at -inf); -1 if none. Otherwise every policy is simulated in
    full and -1 returned.
    """
    n_obs = obst_p.shape[0]
    n_pol = out.shape[0]
    early = clear_at < np.inf
    out[:] = -np.inf
    for kk in range(n_pol):
        k = (first + kk) % n_pol
        ax, ay, psi, v, w = x0[0], x0[1], x0[2], x0[3], x0[4]
        m, m2 = np.inf, np.inf
        for step in range(steps + 1):
            t = t0 + step * dt
            c, s = np.cos(psi), np.sin(psi)
            px, py = ax + l * c, ay + l * s
            last = step == steps
            for j in range(n_obs):
                # (in this order, so that a zero acceleration leaves the constant-velocity bits as they were)
                rx = px - obst_p[j, 0] - obst_v[j, 0] * t - 0.5 * obst_a[j, 0] * t * t
                ry = py - obst_p[j, 1] - obst_v[j, 1] * t - 0.5 * obst_a[j, 1] * t * t
                if last:  # beyond the horizon, both keep their final velocities: the closest approach
                    vx = v * c - l * w * s - (obst_v[j, 0] + obst_a[j, 0] * t)
                    vy = v * s + l * w * c - (obst_v[j, 1] + obst_a[j, 1] * t)
                    closing = rx * vx + ry * vy
                    if closing < 0.0:
                        tau = -closing / (vx * vx + vy * vy)
                        rx, ry = rx + vx * tau, ry + vy * tau
                d = np.hypot(rx, ry) - dist[j]
                if grow[j] > 0.0:  # (skipped at zero: exact sensing keeps its margins bit for bit)
                    d -= grow[j] * t
                if j < n_primary:
                    m = min(m, d)
                else:
                    m2 = min(m2, d)
            if last or (early and m < clear_at):
                break
            # The point's heading dynamics run at rate |v| / l (unstable in reverse): substeps keep each
            # step within SUBSTEP_SHARE of that time constant.
            n_sub = 1 + int(dt * abs(v) / (SUBSTEP_SHARE * l))
            h = dt / n_sub
            for _ in range(n_sub):  # the midpoint rule (second order), the policy evaluated at both points
                vd, wd, _, _ = _policy_accel(k, psi, v, w, l, n_head, v_esc, a_b, alpha_b, w_b, u_b)
                pm, vm, wm = psi + 0.5 * h * w, v + 0.5 * h * vd, w + 0.5 * h * wd
                vd, wd, _, _ = _policy_accel(k, pm, vm, wm, l, n_head, v_esc, a_b, alpha_b, w_b, u_b)
                ax += vm * np.cos(pm) * h
                ay += vm * np.sin(pm) * h
                psi += wm * h
                v += vd * h
                w += wd * h
        out[k, 0], out[k, 1] = m, m2
        if early and m >= clear_at:
            return k
    return -1


@njit(cache=True, nogil=True)
def backup_input(
    k: int, x0: np.ndarray, l: float, n_head: int, v_esc: float, a_b: float, alpha_b: float, w_b: float,
    u_b: float,
) -> tuple[float, float]:  # fmt: skip
    """Policy k's point acceleration u [m/s^2] at x0 (its first step in :func:`backup_margins`)."""
    _, _, ux, uy = _policy_accel(k, x0[2], x0[3], x0[4], l, n_head, v_esc, a_b, alpha_b, w_b, u_b)
    return ux, uy


@njit(cache=True, nogil=True)
def predict_step(x0: np.ndarray, l: float, ux: float, uy: float, dt: float, out: np.ndarray) -> None:
    """The unicycle one step of ``dt`` [s] ahead under the point acceleration (ux, uy), into ``out`` (5,):
    the inner loop's v' = u.e + l w^2, w' = (u.n - v w) / l, explicit Euler."""
    ax, ay, psi, v, w = x0[0], x0[1], x0[2], x0[3], x0[4]
    c, s = np.cos(psi), np.sin(psi)
    vd = ux * c + uy * s + l * w * w
    wd = (-ux * s + uy * c - v * w) / l
    out[0], out[1] = ax + v * c * dt, ay + v * s * dt
    out[2], out[3], out[4] = psi + w * dt, v + vd * dt, w + wd * dt


@njit(cache=True, nogil=True, parallel=True)
def quick_checks(  # noqa: ANN201
    cands, agents, p, unicycle, u, lookahead, near, obstacles, D, grow, dt, watched, last, policy, out  # noqa: ANN001
):  # fmt: skip
    """The gate's usual step for the vehicles ``cands`` (indices into ``agents``), in one call: predict
    each one step under its QP input u (:func:`predict_step`, from the axle midpoint behind its point p
    at ``lookahead``; with ``reversing_only``, the last entry of ``policy``, a vehicle driving forward
    that is not ``watched`` is skipped), and ask
    :func:`backup_margins` whether some backup is clear by the margin from there against its ``near``
    obstacles (M, K) at the distances ``D`` (M, K), growing by ``grow`` (K,) [m/s] over the horizon,
    trying its ``last`` clear policy first. A clear one
    is stored in ``last`` and ``watched`` updated, as the gate does; returns (vehicles checked, those
    with none clear, in the order of ``cands``: the gate takes them on in Python).

    The vehicles are checked in parallel (numba's ``prange``, as many threads as numba is given: one in
    the workers of :class:`hmas_mj.workers.WorkerPool`): each one's check reads and writes its own
    entries alone, with scratch of its own, so the answers are those of the loop one vehicle at a time.

    ``policy`` = (accel (M,), yaw accel, yaw rate, u_box (M,), n_head, v_esc, step, steps, margin,
    reversing_only); ``out`` (FIXED_POLICIES + n_head, 2): the shape of each check's scratch (not written).
    """
    accel, yaw_accel, yaw_rate, u_box, n_head, v_esc, step, steps, margin, reversing_only = policy
    k_all = obstacles.shape[0]
    n_c = cands.shape[0]
    verdict = np.zeros(n_c, np.int8)  # 0: skipped, 1: a backup is clear, 2: none is
    for c in prange(n_c):
        m = cands[c]
        i = agents[m]
        l = lookahead[m]
        x, x1 = np.empty(5), np.empty(5)
        psi, v, w = unicycle[i, 0], unicycle[i, 1], unicycle[i, 2]
        x[0], x[1] = p[i, 0] - l * np.cos(psi), p[i, 1] - l * np.sin(psi)
        x[2], x[3], x[4] = psi, v, w
        predict_step(x, l, u[i, 0], u[i, 1], dt, x1)
        forward = v >= 0.0 and x1[3] >= v  # driving forward, not braking
        if reversing_only and forward and not watched[m]:
            continue
        op, ov, oa = np.empty((k_all, 2)), np.empty((k_all, 2)), np.empty((k_all, 2))
        dist, gr, scratch = np.empty(k_all), np.empty(k_all), np.empty(out.shape)
        nd = 0
        for k in range(k_all):
            if near[m, k]:
                for a in range(2):
                    op[nd, a], ov[nd, a] = obstacles[k, 0, a], obstacles[k, 1, a]
                    oa[nd, a] = obstacles[k, 2, a]
                dist[nd], gr[nd] = D[m, k], grow[k]
                nd += 1
        kk = backup_margins(
            x1, l, op[:nd], ov[:nd], oa[:nd], dist[:nd], gr[:nd], nd, dt, n_head, v_esc, accel[m], yaw_accel,
            yaw_rate, u_box[m], step, steps, scratch, last[m], margin,
        )  # fmt: skip
        if kk >= 0:
            last[m] = kk
            watched[m] = not forward
            verdict[c] = 1
        else:
            verdict[c] = 2
    checks = 0
    n_failed = 0
    for c in range(n_c):
        checks += verdict[c] > 0
        n_failed += verdict[c] == 2
    failed = np.empty(n_failed, np.int64)
    j = 0
    for c in range(n_c):
        if verdict[c] == 2:
            failed[j] = cands[c]
            j += 1
    return checks, failed


@njit(cache=True, nogil=True)
def near_table(p, agents, obstacles, D, reach, speed, horizon, out):  # noqa: ANN001, ANN201
    """out[m, k] = D[m, k] finite and hypot(p[agents[m]] - obstacle k) - D[m, k] < reach[k] + |speed[i]|
    horizon: :func:`hmas_mj.control.backup_gate.near_obstacles`' numpy formula, element for element."""
    for m in range(agents.shape[0]):
        i = agents[m]
        for k in range(obstacles.shape[0]):
            gap = np.hypot(p[i, 0] - obstacles[k, 0, 0], p[i, 1] - obstacles[k, 0, 1]) - D[m, k]
            out[m, k] = np.isfinite(D[m, k]) and gap < reach[k] + abs(speed[i]) * horizon
