"""The read-state phase for the whole team in one compiled call.

:func:`hmas_mj.sim.platforms.sense` reads the team group by group and scatters each group's values into
the team's arrays by index: a few dozen small numpy operations, about 20 us a control step for six
agents. :class:`CompiledSensor` packs the same addresses once and copies the same values in one numba
kernel (the diff-drive unicycle states and drive rows through the same compiled functions), so the
:class:`hmas_mj.control.interface.Sensing` it returns is equal to ``sense``'s, element for element
(``tests/test_physics.py`` checks it along a run). It applies where every group is a planar UAV, a
diff-drive or a holonomic UGV; :func:`team_sensor` falls back to ``sense`` otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numba import njit

from hmas_mj.control.interface import Sensing
from hmas_mj.sim.inner_loops import diff_drive_rows, unicycle_states
from hmas_mj.sim.packs import compiled, float_pack, int_pack
from hmas_mj.sim.platforms import DiffUgvGroup, PlatformGroup, UavGroup, sense

__all__ = ["CompiledSensor", "PythonSensor", "team_sensor"]


@njit(cache=True, nogil=True)
def _sense(
    sensordata: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, xmat: np.ndarray, pos_adr: np.ndarray,
    vel_adr: np.ndarray, angle_q: np.ndarray, angle_v: np.ndarray, row: np.ndarray, x_at: np.ndarray,
    dim: np.ndarray, x_size: int, chassis: np.ndarray, twist: np.ndarray, diff_rows: np.ndarray,
    params: np.ndarray, limits: np.ndarray, rows_wanted: bool, yaw_rate_max: float, reverse_speed: float,
    unicycle_wanted: bool,
) -> tuple[np.ndarray, ...]:  # fmt: skip
    """Vehicle i (in group order) to scenario row ``row[i]``: its linear state (dim[i] values at x_at[i]
    of the flat state buffer: p, v and, for a UAV (dim 8), the tilts qpos[angle_q[i]] and rates
    qvel[angle_v[i]]), its output point's position, velocity, tilts and rates; then the diff-drive
    vehicles' unicycle states and drive rows (yaw gain 5, as ``sense``), to their rows ``diff_rows``.
    Returns (x, positions, velocities, theta, q, unicycle, drive A, drive b)."""
    n = row.shape[0]
    x = np.empty(x_size)
    positions = np.empty((n, 3))
    velocities = np.empty((n, 2))
    theta = np.zeros((n, 2))
    q = np.zeros((n, 2))
    for i in range(n):
        o, r = x_at[i], row[i]
        x[o], x[o + 1] = sensordata[pos_adr[i, 0]], sensordata[pos_adr[i, 1]]
        x[o + 2], x[o + 3] = sensordata[vel_adr[i, 0]], sensordata[vel_adr[i, 1]]
        positions[r, 0], positions[r, 1] = sensordata[pos_adr[i, 0]], sensordata[pos_adr[i, 1]]
        positions[r, 2] = sensordata[pos_adr[i, 2]]
        velocities[r, 0], velocities[r, 1] = x[o + 2], x[o + 3]
        if dim[i] == 8:
            x[o + 4], x[o + 5] = qpos[angle_q[i, 0]], qpos[angle_q[i, 1]]
            x[o + 6], x[o + 7] = qvel[angle_v[i, 0]], qvel[angle_v[i, 1]]
            theta[r, 0], theta[r, 1] = x[o + 4], x[o + 5]
            q[r, 0], q[r, 1] = x[o + 6], x[o + 7]
    uni = np.zeros((n if unicycle_wanted else 0, 3))
    if unicycle_wanted:
        unicycle_states(xmat, qvel, chassis, twist, uni, diff_rows)
    A = np.zeros((n if rows_wanted else 0, 6, 2))
    b = np.ones((n if rows_wanted else 0, 6))
    if rows_wanted:
        diff_drive_rows(xmat, qvel, chassis, twist, params, limits, yaw_rate_max, 5.0, reverse_speed, A, b,
                        diff_rows)  # fmt: skip
    return x, positions, velocities, theta, q, uni, A, b


class CompiledSensor:
    """:func:`hmas_mj.sim.platforms.sense` for one scene's ``MjData``, its addresses packed once."""

    def __init__(
        self,
        data: mujoco.MjData,
        groups: Sequence[PlatformGroup],
        yaw_rate_max: float | None,
        reverse_speed: float = 0.0,
        unicycle: bool = False,
    ):
        self._views = (data.sensordata, data.qpos, data.qvel, data.xmat)  # MjData keeps their memory
        self._spans: list[tuple[int, int, int, int]] = []  # per group: flat start, stop, rows, state dim
        at, dims, q_adr, v_adr = [], [], [], []
        offset = 0
        for g in groups:
            n, k = len(g), g.state_dim
            self._spans.append((offset, offset + n * k, n, k))
            at.append(offset + k * np.arange(n))
            dims.append(np.full(n, k))
            uav = isinstance(g, UavGroup)
            q_adr.append(g._angle_q if uav else np.full((n, 2), -1))
            v_adr.append(g._angle_v if uav else np.full((n, 2), -1))
            offset += n * k
        diff = [g for g in groups if isinstance(g, DiffUgvGroup)]
        self._unicycle = bool(unicycle and diff)
        self._rows = yaw_rate_max is not None
        self._packed = (
            int_pack([g._pos_adr for g in groups], 3),
            int_pack([g._vel_adr for g in groups], 3),
            int_pack(q_adr, 2),
            int_pack(v_adr, 2),
            int_pack([g.indices for g in groups], 1).ravel(),
            int_pack(at, 1).ravel(),
            int_pack(dims, 1).ravel(),
            offset,
            int_pack([g._chassis for g in diff], 1).ravel(),
            int_pack([g._twist for g in diff], 3),
            int_pack([g.indices for g in diff], 1).ravel(),
            float_pack([g._params for g in diff], 6),
            float_pack([g.torque_limit for g in diff], 2),
            self._rows,
            float(yaw_rate_max or 0.0),
            float(reverse_speed),
            self._unicycle,
        )

    def sense(self, obstacles: np.ndarray) -> tuple[Sensing, np.ndarray]:
        """This step's :class:`Sensing` and the (N, 3) output-point positions, as ``sense`` gives them."""
        x, positions, velocities, theta, q, uni, A, b = _sense(*self._views, *self._packed)
        states = [x[a:z].reshape(n, k) for a, z, n, k in self._spans]
        sensing = Sensing(
            states, positions[:, :2], velocities, theta, q, obstacles, (A, b) if self._rows else None,
            unicycle=uni if self._unicycle else None,
        )  # fmt: skip
        return sensing, positions


class PythonSensor:
    """:func:`hmas_mj.sim.platforms.sense` as it is, for groups the compiled sensor does not know."""

    def __init__(self, data: mujoco.MjData, groups: Sequence[PlatformGroup], *args: object):
        self._data, self._groups, self._args = data, tuple(groups), args

    def sense(self, obstacles: np.ndarray) -> tuple[Sensing, np.ndarray]:
        return sense(self._groups, self._data, obstacles, *self._args)  # type: ignore[arg-type]


def team_sensor(
    data: mujoco.MjData,
    groups: Sequence[PlatformGroup],
    yaw_rate_max: float | None,
    reverse_speed: float = 0.0,
    unicycle: bool = False,
) -> CompiledSensor | PythonSensor:
    """The compiled sensor where every group is a planar UAV, diff-drive or holonomic UGV, else ``sense``
    (arguments as :func:`hmas_mj.sim.platforms.sense`'s)."""
    if compiled(groups):
        return CompiledSensor(data, groups, yaw_rate_max, reverse_speed, unicycle)
    return PythonSensor(data, groups, yaw_rate_max, reverse_speed, unicycle)
