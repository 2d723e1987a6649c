"""The physics phase in one compiled call: every substep's inner loops and MuJoCo's own step, no Python.

A control step runs ``substeps`` physics steps, and before each the platforms' inner loops write the
actuator controls (the UAV thrust, the diff-drive wheel loop: :mod:`hmas_mj.sim.inner_loops`). From
Python that is two numba calls and two MuJoCo calls per substep, each paying its argument conversion; for
the paper scenario they cost a third as much as the physics itself. Here one numba kernel loops over the
substeps and calls ``mj_step2`` and ``mj_step1`` of the MuJoCo library the Python bindings loaded, by
address, on the bindings' own ``mjModel`` and ``mjData`` (their ``_address``). The kernels it calls are
the same compiled functions and the calls come in the same order, so the run is bit for bit the one
the Python loop gives (``tests/test_physics.py`` checks it).

Used when every group has a compiled inner loop (planar UAVs, diff-drive and holonomic UGVs) and the
library is found with the bindings' version; otherwise (rigid UAVs, whose loop is numpy) the runner steps
in Python as before. MuJoCo's warnings are counted in ``mjData`` as usual and the runner checks them after
the phase. Its errors (a stack out of memory) could not be raised through the compiled code, so once a
run's arena use passes half the arena its substeps go through the bindings, which raise them.
"""

from __future__ import annotations

import ctypes
import glob
import os
from collections.abc import Sequence

import mujoco
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from hmas_mj.sim.inner_loops import all_finite, diff_drive_torques, uav_thrust
from hmas_mj.sim.packs import compiled, float_pack, int_pack
from hmas_mj.sim.platforms import SLIP_SPEED, DiffUgvGroup, PlatformGroup, UavGroup

__all__ = ["CompiledPhysics", "PythonPhysics", "mujoco_step_functions", "physics_phase"]


@intrinsic
def _call_model_data(typingctx, fn, m, d):  # type: ignore[no-untyped-def]
    """Call the C function at address ``fn`` as ``void fn(const mjModel*, mjData*)`` (pointers as
    integers: the same registers on the 64-bit ABIs MuJoCo ships for)."""
    sig = types.void(types.uintp, types.uintp, types.uintp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        address, model, data = args
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.IntType(64)])
        builder.call(builder.inttoptr(address, fnty.as_pointer()), [model, data])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, nogil=True)
def _substeps(
    step1: int, step2: int, m: int, d: int, n: int, qpos: np.ndarray, qvel: np.ndarray, xmat: np.ndarray,
    ctrl: np.ndarray, uav_angle_q: np.ndarray, uav_body: np.ndarray, uav_thrust_act: np.ndarray,
    uav_weight: np.ndarray, uav_thrust_max: np.ndarray, diff_start: np.ndarray, chassis: np.ndarray,
    twist: np.ndarray, wheel_dofs: np.ndarray, wheels: np.ndarray, u: np.ndarray, params: np.ndarray,
    limits: np.ndarray, slip_speed: float, torque: np.ndarray, counts: np.ndarray,
) -> bool:  # fmt: skip
    """``n`` times: the UAV thrust, each diff-drive group's wheel loop (its rows diff_start[j] to
    diff_start[j + 1]; counts[j] += whether traction control cut a torque, whether a pair was scaled),
    then ``mj_step2`` and ``mj_step1``. Returns whether every position and velocity is finite."""
    for _ in range(n):
        if uav_body.shape[0] > 0:
            uav_thrust(qpos, xmat, ctrl, uav_angle_q, uav_body, uav_thrust_act, uav_weight, uav_thrust_max)
        for j in range(diff_start.shape[0] - 1):
            a, b = diff_start[j], diff_start[j + 1]
            traction, saturated = diff_drive_torques(
                xmat, qvel, ctrl, chassis[a:b], twist[a:b], wheel_dofs[a:b], wheels[a:b], u[a:b],
                params[a:b], limits[a:b], slip_speed, torque[a:b],
            )  # fmt: skip
            counts[j, 0] += traction
            counts[j, 1] += saturated
        _call_model_data(step2, m, d)
        _call_model_data(step1, m, d)
    return all_finite(qpos, qvel)


class PythonPhysics:
    """The physics phase from Python, for groups without a compiled inner loop (rigid UAVs)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, groups: Sequence[PlatformGroup]):
        self._model, self._data, self._groups = model, data, tuple(groups)

    def command(self, u: np.ndarray) -> None:
        """Each group's :meth:`PlatformGroup.command` on its agents' rows of u (N, 2), clipped in place."""
        for g in self._groups:
            u[g.indices] = g.command(self._data, u[g.indices])

    def step(self, n: int) -> bool:
        """``n`` times each group's ``substep``, ``mj_step2`` and ``mj_step1``; whether every position and
        velocity is finite."""
        m, d = self._model, self._data
        for _ in range(n):
            for g in self._groups:
                g.substep(d)
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
        return bool(all_finite(d.qpos, d.qvel))


def physics_phase(
    model: mujoco.MjModel, data: mujoco.MjData, groups: Sequence[PlatformGroup]
) -> CompiledPhysics | PythonPhysics:
    """The compiled phase where it applies (:meth:`CompiledPhysics.for_groups`), else the Python one."""
    phase = CompiledPhysics.for_groups(model, data, groups)
    return phase if phase is not None else PythonPhysics(model, data, groups)


def mujoco_step_functions() -> tuple[int, int] | None:
    """The addresses of ``mj_step1`` and ``mj_step2`` in the MuJoCo library the bindings loaded (the
    file beside the ``mujoco`` package), or None where it is not found or reports another version."""
    here = os.path.dirname(mujoco.__file__)
    mapped = _mapped_files()
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(glob.glob(os.path.join(here, pattern))):
            if mapped is not None and os.path.realpath(path) not in mapped:
                continue  # (Linux: only the copy the bindings loaded, so that dlopen hands back theirs)
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            lib.mj_versionString.restype = ctypes.c_char_p
            if lib.mj_versionString().decode() != mujoco.mj_versionString():
                continue
            return tuple(
                ctypes.cast(getattr(lib, f), ctypes.c_void_p).value for f in ("mj_step1", "mj_step2")
            )
    return None


def _mapped_files() -> set[str] | None:
    """The files mapped into this process (Linux's /proc/self/maps), or None where that is not known."""
    try:
        with open("/proc/self/maps") as f:
            return {os.path.realpath(line.split()[-1]) for line in f if "/" in line}
    except OSError:
        return None


ARENA_SHARE = 0.5  # arena use beyond which the substeps go through the bindings (:class:`CompiledPhysics`)

_STEP_FUNCTIONS: tuple[int, int] | None | bool = False  # looked up once per process


def _step_functions() -> tuple[int, int] | None:
    global _STEP_FUNCTIONS
    if _STEP_FUNCTIONS is False:
        _STEP_FUNCTIONS = mujoco_step_functions()
    return _STEP_FUNCTIONS  # type: ignore[return-value]


@njit(cache=True, nogil=True)
def _command(
    u: np.ndarray, limit: np.ndarray, rows: np.ndarray, held: np.ndarray, ctrl: np.ndarray, act: np.ndarray,
    src: np.ndarray,
) -> None:  # fmt: skip
    """:meth:`CompiledPhysics.command` in one call: u clipped in place as ``np.minimum(np.maximum(u, -lim),
    lim)`` computes it (a NaN stays NaN), ``held[j] = u[rows[j]]``, ``ctrl[act[m]] = held.ravel()[src[m]]``."""
    for i in range(u.shape[0]):
        lo, hi = -limit[i], limit[i]
        for k in range(u.shape[1]):
            x = u[i, k]
            x = lo if x < lo else x  # (np.maximum: x where x >= lo or x is NaN)
            u[i, k] = hi if x > hi else x
    for j in range(rows.shape[0]):
        for k in range(u.shape[1]):
            held[j, k] = u[rows[j], k]
    flat = held.ravel()
    for m in range(act.shape[0]):
        ctrl[act[m]] = flat[src[m]]


class CompiledPhysics:
    """The physics phase of one scene's ``MjData``: the team's inner-loop arrays packed once, and the
    substeps run by :func:`_substeps`. Build it with :meth:`for_groups` (None where it does not apply)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        groups: Sequence[PlatformGroup],
        fns: tuple[int, int],
    ):
        self._model, self._data = model, data  # kept alive: the kernel holds their addresses
        self._m, self._d = int(model._address), int(data._address)
        self._step1, self._step2 = fns
        # MjData's arrays keep their memory for its lifetime: views taken once
        self._views = (data.qpos, data.qvel, data.xmat, data.ctrl)
        uav = [g for g in groups if isinstance(g, UavGroup)]
        self._diff = diff = [g for g in groups if isinstance(g, DiffUgvGroup)]
        self._uav = (
            int_pack([g._angle_q for g in uav], 2),
            int_pack([g._body for g in uav], 1).ravel(),
            int_pack([g._thrust for g in uav], 2),
            float_pack([g._weight for g in uav], 1).ravel(),
            float_pack([g.thrust_max for g in uav], 1).ravel(),
        )
        # The held inputs in group order: each group's ``u`` is a view of its block, the diff-drive block
        # is the wheel loops' command (make_groups puts the diff-drive vehicles in one group).
        self._rows = np.concatenate([g.indices for g in groups]).astype(np.int64)  # group order -> agent
        self._held = np.zeros((self._rows.size, 2))
        at, act, src = 0, [], []
        for g in groups:
            n = len(g)
            g.u = self._held[at : at + n]
            if isinstance(g, DiffUgvGroup):
                self._u = g.u
            else:  # the actuators the held input drives directly: UAV torques, holonomic slide forces
                ids = g._torque if isinstance(g, UavGroup) else g._force
                act.append(np.asarray(ids).ravel())
                src.append(2 * at + np.arange(2 * n))
            at += n
        if not diff:
            self._u = self._held[:0]
        self._act = np.concatenate(act).astype(np.int64) if act else np.zeros(0, np.int64)
        self._src = np.concatenate(src).astype(np.int64) if src else np.zeros(0, np.int64)
        limit = np.zeros(self._rows.size)
        for g in groups:
            limit[g.indices] = g.input_limit
        self._limit = limit[:, None]  # (N, 1) |u|_inf bound per agent, scenario order
        self._limit_flat = np.ascontiguousarray(limit)
        self._start = np.cumsum([0] + [len(g) for g in diff]).astype(np.int64)
        self._drive = (
            int_pack([g._chassis for g in diff], 1).ravel(),
            int_pack([g._twist for g in diff], 3),
            int_pack([g._wheel_dofs for g in diff], 2),
            int_pack([g._wheels for g in diff], 2),
            self._u,
            float_pack([g._params for g in diff], 6),
            float_pack([g.torque_limit for g in diff], 2),
            float(SLIP_SPEED),
            np.zeros((int(self._start[-1]), 2)),
        )
        self._counts = np.zeros((len(diff), 2), dtype=np.int64)
        # MuJoCo reports a full stack with mju_error, which the bindings raise as an exception; through the
        # compiled call it could not be raised, so a run whose arena use passes this share of the arena
        # goes on through the bindings (the same arithmetic: the run does not change)
        self._arena_limit = ARENA_SHARE * model.narena
        self._python = PythonPhysics(model, data, groups)

    @classmethod
    def for_groups(
        cls, model: mujoco.MjModel, data: mujoco.MjData, groups: Sequence[PlatformGroup]
    ) -> CompiledPhysics | None:
        """The compiled phase, or None where a group's inner loop is not compiled (rigid UAVs) or the
        MuJoCo library cannot be called directly."""
        if not compiled(groups):
            return None
        if sum(isinstance(g, DiffUgvGroup) for g in groups) > 1:
            return None  # (make_groups makes one; the pack holds one block)
        fns = _step_functions()
        return None if fns is None else cls(model, data, groups, fns)

    def command(self, u: np.ndarray) -> None:
        """The actuators phase for the whole team: u (N, 2) clipped to each agent's limit in place (as
        :meth:`PlatformGroup.command` clips, element for element), held for the coming control step (each
        group's ``u``) and written to the actuators it drives directly."""
        _command(u, self._limit_flat, self._rows, self._held, self._views[3], self._act, self._src)

    def step(self, n: int) -> bool:
        """``n`` substeps (inner loops, ``mj_step2``, ``mj_step1``); whether the state stayed finite. The
        diff-drive groups' commands are their ``u`` as held now; their counters are updated."""
        if self._data.maxuse_arena > self._arena_limit:
            return self._python.step(n)
        counts = self._counts
        counts[:] = 0
        finite = _substeps(
            self._step1, self._step2, self._m, self._d, n, *self._views, *self._uav, self._start,
            *self._drive, counts,
        )  # fmt: skip
        for j, g in enumerate(self._diff):
            g.traction_substeps += int(counts[j, 0])
            g.saturated_substeps += int(counts[j, 1])
        return bool(finite)
