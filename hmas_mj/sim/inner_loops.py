"""The platforms' low-level loops that run at every physics step, compiled with numba.

They run five times per control step for every vehicle (the UAV thrust, the diff-drive UGV's
feedback-linearising wheel loop). Written as numpy array operations they cost about 1 us per call on
arrays of two or three elements, a few hundred calls per control step; compiled, one call per group and
substep does the whole group in a loop over vehicles. The arithmetic is the same operations in the same
order as the documented equations (:class:`hmas_mj.sim.platforms.DiffUgvGroup`,
:class:`hmas_mj.sim.platforms.UavGroup`), without fused multiply-adds (numba does not contract them
unless ``fastmath`` is asked for), so results are bit for bit those of the numpy formulation
(``tests/test_physics.py`` checks it against the reference written in numpy).

Every array is read and written in place: MuJoCo's ``MjData`` fields are numpy views on its memory.

:func:`hmas_mj.sim.physics_step._substeps` calls these kernels from its own compiled loop. numba's cache
checks only the file of the function it compiled, so after an edit here delete ``hmas_mj/sim/__pycache__``
(``tests/test_physics.py`` compares the compiled phase with the Python one and fails on a stale cache).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def uav_thrust(
    qpos: np.ndarray, xmat: np.ndarray, ctrl: np.ndarray, angle_q: np.ndarray, body: np.ndarray,
    thrust_act: np.ndarray, weight: np.ndarray, thrust_max: np.ndarray,
) -> None:  # fmt: skip
    """The collective thrust T = m g / (cos pitch cos roll), at most the rotor total, written to ctrl as
    its horizontal components T z_x, T z_y, z the body axis (column 3 of ``xmat``, current after
    ``mj_step1``). ``angle_q`` (n, 2) qpos addresses of pitch and roll, ``body`` (n,) body ids,
    ``thrust_act`` (n, 2) the slide motors, ``weight`` m g [N] and ``thrust_max`` [N] per UAV."""
    for i in range(body.shape[0]):
        t = weight[i] / (np.cos(qpos[angle_q[i, 0]]) * np.cos(qpos[angle_q[i, 1]]))
        if t > thrust_max[i]:
            t = thrust_max[i]
        ctrl[thrust_act[i, 0]] = xmat[body[i], 2] * t
        ctrl[thrust_act[i, 1]] = xmat[body[i], 5] * t


@njit(cache=True, nogil=True)
def diff_drive_torques(
    xmat: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, chassis: np.ndarray, twist: np.ndarray,
    wheel_dofs: np.ndarray, wheels: np.ndarray, u: np.ndarray, params: np.ndarray, limits: np.ndarray,
    slip_speed: float, torque: np.ndarray,
) -> tuple[bool, bool]:  # fmt: skip
    """The diff-drive inner loop for every vehicle of a group: wheel torques that give the look-ahead
    point the commanded acceleration u (n, 2), with traction control and saturation scaling, written to
    ``torque`` (n, 2) and to ctrl.

    ``chassis`` (n,) body ids (the heading is the first column of their rotation matrix), ``twist`` (n, 3)
    the free joint's dof addresses of vx, vy and the yaw rate, ``wheel_dofs`` and ``wheels`` (n, 2) the
    right and left wheels' dofs and motors, ``params`` (n, 6) the vehicle's (l, M_eff, m d, J_eff, b, r)
    and ``limits`` (n, 2) the motors' torque limits [N m]. Returns whether any wheel's torque was cut by
    traction control and whether any vehicle's pair was scaled to its limits.
    """
    traction = False
    saturated = False
    for i in range(chassis.shape[0]):
        l, M, md, J, b, r = params[i, 0], params[i, 1], params[i, 2], params[i, 3], params[i, 4], params[i, 5]
        k = 0.5 * r
        cx, sx = xmat[chassis[i], 0], xmat[chassis[i], 3]
        nrm = np.hypot(cx, sx)
        c, s = cx / nrm, sx / nrm
        w = qvel[twist[i, 2]]
        v = qvel[twist[i, 0]] * c + qvel[twist[i, 1]] * s
        ue = u[i, 0] * c + u[i, 1] * s
        un = u[i, 1] * c - u[i, 0] * s
        v_dot = ue + l * w * w
        w_dot = (un - v * w) / l
        f_sum = M * v_dot - md * w * w
        f_diff = (J * w_dot + md * v * w) / b
        tr, tl = k * (f_sum + f_diff), k * (f_sum - f_diff)
        # traction control: a wheel whose rim runs ahead of the ground under it, in its torque's direction
        slip_r = r * qvel[wheel_dofs[i, 0]] - (v + b * w)
        slip_l = r * qvel[wheel_dofs[i, 1]] - (v - b * w)
        if abs(slip_r) > slip_speed and slip_r * tr > 0:
            traction = True
            tr *= slip_speed / abs(slip_r)
        if abs(slip_l) > slip_speed and slip_l * tl > 0:
            traction = True
            tl *= slip_speed / abs(slip_l)
        # both torques scaled together, so the direction of the point's acceleration survives
        scale = max(abs(tr) / limits[i, 0], abs(tl) / limits[i, 1])
        if scale > 1.0:
            saturated = True
            tr, tl = tr / scale, tl / scale
        torque[i, 0], torque[i, 1] = tr, tl
        ctrl[wheels[i, 0]], ctrl[wheels[i, 1]] = tr, tl
    return traction, saturated


@njit(cache=True, nogil=True)
def diff_drive_rows(
    xmat: np.ndarray, qvel: np.ndarray, chassis: np.ndarray, twist: np.ndarray, params: np.ndarray,
    limits: np.ndarray, yaw_rate_max: float, yaw_gain: float, reverse_speed: float, A: np.ndarray,
    b: np.ndarray, rows: np.ndarray,
) -> None:  # fmt: skip
    """The diff-drive inner loop's limits as rows A u <= b on the commanded point acceleration, written to
    ``A`` (n, 6, 2) and ``b`` (n, 6) (:meth:`hmas_mj.sim.platforms.DiffUgvGroup.drive_rows` has the
    equations). Rows 0-3: the wheel torques tau_R,L = k (M e +- J / (l b) n)^T u + k (M l w^2 - m d w^2
    +- (m d - J / l) v w / b) within +-limits, k = r / 2; rows 4-5: the yaw-rate limit, in reverse
    (v < 0) yaw_rate_max / (1 - v / reverse_speed) where ``reverse_speed`` > 0 (zero ``yaw_rate_max``: left
    as they are, neutral). Vehicle i's rows go to A[rows[i]], b[rows[i]] (the scene's agent order, or a
    group's own). Arguments as for :func:`diff_drive_torques`."""
    for i in range(chassis.shape[0]):
        o = rows[i]
        l, M, md = params[i, 0], params[i, 1], params[i, 2]
        J, bt, r = params[i, 3], params[i, 4], params[i, 5]
        cx, sx = xmat[chassis[i], 0], xmat[chassis[i], 3]
        nrm = np.hypot(cx, sx)
        c, s = cx / nrm, sx / nrm
        w = qvel[twist[i, 2]]
        v = qvel[twist[i, 0]] * c + qvel[twist[i, 1]] * s
        k = 0.5 * r
        common_x, common_y = k * (M * c), k * (M * s)
        kt = k * (J / (l * bt))
        turn_x, turn_y = kt * -s, kt * c
        base = k * (M * l * w * w - md * w * w)
        cross = k * (md - J / l) * v * w / bt
        px, py = common_x + turn_x, common_y + turn_y
        mx, my = common_x - turn_x, common_y - turn_y
        A[o, 0, 0], A[o, 0, 1], A[o, 1, 0], A[o, 1, 1] = px, py, -px, -py
        A[o, 2, 0], A[o, 2, 1], A[o, 3, 0], A[o, 3, 1] = mx, my, -mx, -my
        lim_r, lim_l = limits[i, 0], limits[i, 1]
        b[o, 0] = lim_r - base - cross
        b[o, 1] = lim_r + base + cross
        b[o, 2] = lim_l - base + cross
        b[o, 3] = lim_l + base - cross
        if yaw_rate_max > 0:
            w_max = yaw_rate_max
            if reverse_speed > 0 and v < 0:  # the heading is unstable in reverse: turn the slower, the faster
                w_max = yaw_rate_max / (1.0 - v / reverse_speed)
            A[o, 4, 0], A[o, 4, 1], A[o, 5, 0], A[o, 5, 1] = -s, c, s, -c
            b[o, 4] = l * yaw_gain * (w_max - w) + v * w
            b[o, 5] = l * yaw_gain * (w_max + w) - v * w


@njit(cache=True, nogil=True)
def read_point_states(
    sensordata: np.ndarray, pos_adr: np.ndarray, vel_adr: np.ndarray, out: np.ndarray
) -> None:
    """(p, v) of each output point into ``out`` (n, >= 4): x, y of the position and velocity sensors
    (``pos_adr``, ``vel_adr`` (n, 3) sensordata addresses)."""
    for i in range(pos_adr.shape[0]):
        out[i, 0], out[i, 1] = sensordata[pos_adr[i, 0]], sensordata[pos_adr[i, 1]]
        out[i, 2], out[i, 3] = sensordata[vel_adr[i, 0]], sensordata[vel_adr[i, 1]]


@njit(cache=True, nogil=True)
def read_tilts(
    qpos: np.ndarray, qvel: np.ndarray, angle_q: np.ndarray, angle_v: np.ndarray, out: np.ndarray
) -> None:
    """A planar UAV's (pitch, roll) angles and rates into columns 4-7 of ``out`` (n, 8)."""
    for i in range(angle_q.shape[0]):
        out[i, 4], out[i, 5] = qpos[angle_q[i, 0]], qpos[angle_q[i, 1]]
        out[i, 6], out[i, 7] = qvel[angle_v[i, 0]], qvel[angle_v[i, 1]]


@njit(cache=True, nogil=True)
def all_finite(qpos: np.ndarray, qvel: np.ndarray) -> bool:
    """Whether every position and velocity is finite."""
    for x in qpos:
        if not np.isfinite(x):
            return False
    for x in qvel:
        if not np.isfinite(x):
            return False
    return True


@njit(cache=True, nogil=True)
def unicycle_states(
    xmat: np.ndarray, qvel: np.ndarray, chassis: np.ndarray, twist: np.ndarray, out: np.ndarray,
    rows: np.ndarray,
) -> None:  # fmt: skip
    """Each diff-drive vehicle's heading psi = atan2(R_10, R_00) [rad], forward speed v_x cos psi +
    v_y sin psi [m/s] and yaw rate [rad/s], written to out[rows[i]] (3,); ``chassis`` (n,) body ids,
    ``twist`` (n, 3) the free joint's dof addresses of vx, vy and the yaw rate. The same libm calls and
    operations as the numpy form."""
    for i in range(chassis.shape[0]):
        o = rows[i]
        psi = np.arctan2(xmat[chassis[i], 3], xmat[chassis[i], 0])
        out[o, 0] = psi
        out[o, 1] = qvel[twist[i, 0]] * np.cos(psi) + qvel[twist[i, 1]] * np.sin(psi)
        out[o, 2] = qvel[twist[i, 2]]
