"""Physics fidelity: the MuJoCo plants against the linear models (22) and (30) they stand for."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from conftest import ROOT, make_scenario
from hmas_mj.control.dynamics import ugv_model, zoh
from hmas_mj.loading import load_scenario
from hmas_mj.sim.platforms import SLIP_SPEED
from hmas_mj.sim.runner import Simulation


def _sim(kind: str, drive: str | None = None) -> Simulation:
    agent = {"name": "a", "kind": kind, "initial_position": [0.0, 13.5]}
    if drive:
        agent["drive"] = drive
    return Simulation(make_scenario([agent], run={"duration": 10.0, "eval_window": [0.0, 10.0]}))


def _open_loop(sim: Simulation, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply one input per control step; returns states before each step and the final state."""
    g = sim.groups[0]
    states = []
    for k, u in enumerate(inputs):
        states.append(g.read(sim.data)[0])
        g.command(sim.data, u[None, :])
        sim._physics(type("Snap", (), {"k": k})())
    return np.array(states), g.read(sim.data)[0]


def test_uav_open_loop_matches_model_22_within_two_percent() -> None:
    sim = _sim("uav")
    dt = sim.dt
    t = np.arange(int(2.0 / dt)) * dt
    u = np.stack([0.02 * np.sin(2.0 * t) + 0.005, -0.015 * np.cos(1.5 * t)], axis=1)  # tilts < 0.2 rad
    states, final = _open_loop(sim, u)
    lin = sim.groups[0].linear_model()
    Ad, Bd = zoh(lin.A, lin.B, dt)
    x = states[0].copy()
    for uk in u:
        x = Ad @ x + Bd @ uk
    displacement = final[:2] - states[0][:2]
    model_displacement = x[:2] - states[0][:2]
    assert np.linalg.norm(model_displacement) > 0.05  # the excitation moves the vehicle
    rel = np.linalg.norm(displacement - model_displacement) / np.linalg.norm(model_displacement)
    assert rel < 0.02, f"UAV departs from (22) by {rel:.2%} of the displacement"


def test_uav_f_and_g_are_read_from_the_compiled_model() -> None:
    sim = _sim("uav")
    g = sim.groups[0]
    model = sim.model
    gear = model.actuator("a/pitch_torque").gear[0]
    assert g.F[0, 0] == pytest.approx(gear / 0.0254)
    assert g.F[0, 1] == pytest.approx(gear / 0.0367)
    assert g.g == pytest.approx(9.81)


def _excitation(t: np.ndarray) -> np.ndarray:
    return np.stack(
        [0.6 * np.sin(1.1 * t) + 0.3 * np.sin(2.7 * t + 1.0), 0.5 * np.cos(0.8 * t) - 0.25 * np.sin(3.1 * t)],
        axis=1,
    )


def diff_drive_fidelity(duration: float = 10.0) -> dict[str, float]:
    """RMS error of the look-ahead point's acceleration against the command, and the 2 s drift."""
    sim = _sim("ugv", "diff")
    dt = sim.dt
    t = np.arange(int(duration / dt)) * dt
    u = _excitation(t)
    states, final = _open_loop(sim, u)
    v = np.vstack([states[:, 2:4], final[None, 2:4]])
    acc = np.diff(v, axis=0) / dt  # mean acceleration over each control step
    rel_rms = float(np.sqrt(np.mean((acc - u) ** 2)) / np.sqrt(np.mean(u**2)))
    # Open-loop drift over the first 2 s against the double integrator (30) from the same state.
    lin = ugv_model()
    Ad, Bd = zoh(lin.A, lin.B, dt)
    n2 = int(2.0 / dt)
    x = states[0].copy()
    for uk in u[:n2]:
        x = Ad @ x + Bd @ uk
    drift = float(np.linalg.norm(states[n2, :2] - x[:2]))
    travel = float(np.linalg.norm(states[n2, :2] - states[0, :2]))
    return {
        "rel_rms": rel_rms,
        "drift_2s": drift,
        "travel_2s": travel,
        "saturated_substeps": sim.groups[0].saturated_substeps,
    }


def test_diff_drive_lookahead_point_follows_commanded_acceleration() -> None:
    f = diff_drive_fidelity()
    assert f["rel_rms"] < 0.10, f
    assert f["saturated_substeps"] == 0, f
    # The 2 s open-loop drift against (30) stays a small fraction of the distance travelled.
    assert f["drift_2s"] < 0.05 * f["travel_2s"], f


def test_holonomic_ugv_is_the_double_integrator_to_integration_accuracy() -> None:
    sim = _sim("ugv", "holonomic")
    dt, h = sim.dt, sim.model.opt.timestep
    t = np.arange(int(2.0 / dt)) * dt
    u = _excitation(t)
    states, final = _open_loop(sim, u)
    # MuJoCo's semi-implicit Euler: v += h u, then p += h v, at every physics step.
    p, v = states[0, :2].copy(), states[0, 2:].copy()
    for uk in u:
        for _ in range(sim.substeps):
            v = v + h * uk
            p = p + h * v
    assert np.allclose(final[:2], p, atol=1e-10) and np.allclose(final[2:], v, atol=1e-10)
    # And against the exact solution of (30): the Euler error bound h/2 * T * max|u|.
    lin = ugv_model()
    Ad, Bd = zoh(lin.A, lin.B, dt)
    x = states[0].copy()
    for uk in u:
        x = Ad @ x + Bd @ uk
    assert np.linalg.norm(final[:2] - x[:2]) <= 0.5 * h * 2.0 * np.abs(u).max() * np.sqrt(2)


def test_uav_altitude_thrust_holds_vertical_force_balance() -> None:
    """The thrust m g / (cos pitch cos roll) makes its vertical component exactly m g."""
    sim = _sim("uav")
    d, m = sim.data, sim.model
    g = sim.groups[0]
    d.qpos[m.joint("a/pitch").qposadr[0]] = 0.2
    d.qpos[m.joint("a/roll").qposadr[0]] = -0.15
    mujoco.mj_forward(m, d)
    g.substep(d)
    force = d.ctrl[[m.actuator("a/thrust_x").id, m.actuator("a/thrust_y").id]]
    z_axis = d.site_xmat[m.site("a/thrust").id].reshape(3, 3)[:, 2]
    # The slide forces are the horizontal part of one thrust T along body z whose vertical part is m g.
    thrust = force[0] / z_axis[0]
    assert force[1] == pytest.approx(thrust * z_axis[1], rel=1e-12)
    assert thrust * z_axis[2] == pytest.approx(g.mass[0] * 9.81, rel=1e-12)
    # Horizontal acceleration g tan(pitch) along x, as (22) linearises with G = diag(g, -g).
    assert force[0] / g.mass[0] == pytest.approx(9.81 * np.tan(0.2), rel=1e-12)
    mujoco.mj_forward(m, d)
    assert d.qacc[m.joint("a/x").dofadr[0]] == pytest.approx(9.81 * np.tan(0.2), rel=1e-9)


def test_uav_thrust_a_site_actuator_would_apply_gives_the_same_generalised_force() -> None:
    """The slide forces equal what a thrust actuator on the body's site produces through its Jacobian
    (J_site^T T z), on every dof, bit for bit: the cheaper transmission is the same physics."""
    sim = _sim("uav")
    d, m = sim.data, sim.model
    g = sim.groups[0]
    d.qpos[m.joint("a/pitch").qposadr[0]] = 0.3
    d.qpos[m.joint("a/roll").qposadr[0]] = 0.25
    mujoco.mj_forward(m, d)
    g.substep(d)
    mujoco.mj_forward(m, d)
    z_axis = d.site_xmat[m.site("a/thrust").id].reshape(3, 3)[:, 2]
    thrust = g.mass[0] * 9.81 / (np.cos(0.3) * np.cos(0.25))
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, m.site("a/thrust").id)
    thrust_dofs = np.zeros(m.nv)
    for name in ("thrust_x", "thrust_y"):
        a = m.actuator(f"a/{name}").id
        thrust_dofs[m.jnt_dofadr[m.actuator_trnid[a, 0]]] += d.actuator_force[a]
    np.testing.assert_array_equal(thrust_dofs, jacp.T @ (thrust * z_axis))


def _diff_group_after(steps: int):  # noqa: ANN202
    """The crossing scenario's diff-drive group and MjData after ``steps`` control steps."""
    from hmas_mj.sim.platforms import DiffUgvGroup
    from hmas_mj.sim.runner import Simulation

    sim = Simulation(load_scenario(ROOT / "scenarios" / "obstacle_low_speed_crossing.toml"))
    for _ in range(steps):
        sim.step()
    return next(g for g in sim.groups if isinstance(g, DiffUgvGroup)), sim.data


def _heading_and_speeds(g, d: mujoco.MjData) -> tuple[np.ndarray, ...]:  # noqa: ANN001
    """(cos psi, sin psi, forward speed v [m/s], yaw rate w [rad/s]) per vehicle of the diff-drive group g:
    the heading from the chassis rotation matrix's first column, the twist from qvel."""
    xm = d.xmat[g._chassis]
    norm = np.hypot(xm[:, 0], xm[:, 3])
    c, s = xm[:, 0] / norm, xm[:, 3] / norm
    qv = d.qvel[g._twist]
    return c, s, qv[:, 0] * c + qv[:, 1] * s, qv[:, 2]


def _reference_wheel_torques(g, d: mujoco.MjData) -> tuple[np.ndarray, bool, bool]:  # noqa: ANN001
    """The inner loop of DiffUgvGroup's docstring in numpy, one array operation per equation: the oracle
    for the compiled loop (torques, traction cut, saturation)."""
    c, s, v, w = _heading_and_speeds(g, d)
    ue = g.u[:, 0] * c + g.u[:, 1] * s
    un = g.u[:, 1] * c - g.u[:, 0] * s
    l, b, k = g.lookahead, g.half_track, 0.5 * g.wheel_radius
    f_sum = g.M_eff * (ue + l * w * w) - g.md * w * w
    f_diff = (g.J_eff * ((un - v * w) / l) + g.md * v * w) / b
    torque = np.stack([k * (f_sum + f_diff), k * (f_sum - f_diff)], axis=1)
    slip = g.wheel_radius[:, None] * d.qvel[g._wheel_dofs] - np.stack([v + b * w, v - b * w], axis=1)
    driving = (np.abs(slip) > SLIP_SPEED) & (slip * torque > 0)
    torque[driving] *= SLIP_SPEED / np.abs(slip[driving])
    scale = np.max(np.abs(torque) / g.torque_limit, axis=1)
    torque[scale > 1.0] /= scale[scale > 1.0, None]
    return torque, bool(driving.any()), bool((scale > 1.0).any())


def test_compiled_diff_drive_inner_loop_equals_its_equations_in_numpy() -> None:
    """The compiled inner loop gives the numpy formulation's torques and counters bit for bit, on random
    states and inputs (some with spinning wheels, some saturating), and writes them to ctrl."""
    g, d = _diff_group_after(100)
    rng = np.random.default_rng(1)
    qvel = d.qvel.copy()
    hits = np.zeros(2, int)
    for trial in range(200):
        d.qvel[:] = qvel + rng.normal(scale=0.5, size=qvel.shape) * (trial % 3)
        g.u = rng.normal(scale=3.0, size=g.u.shape)
        want, traction, saturated = _reference_wheel_torques(g, d)
        before = np.array([g.traction_substeps, g.saturated_substeps])
        g.substep(d)
        assert np.array_equal(d.ctrl[g._wheels], want)
        assert np.array_equal(g._torque, want)
        counted = np.array([g.traction_substeps, g.saturated_substeps]) - before
        assert np.array_equal(counted, [traction, saturated])
        hits += counted
    assert hits.min() > 0  # both traction control and saturation were exercised


def test_compiled_unicycle_states_equal_their_numpy_formula() -> None:
    """The diff-drive vehicles' heading, forward speed and yaw rate (what the backup gate reads): the
    compiled loop gives atan2(R_10, R_00), v_x cos psi + v_y sin psi and the yaw rate of the free joint bit
    for bit, on the scene's vehicles at random headings and twists. The heading is libm's atan2, as the
    compiled loop calls it (numpy's vectorised arctan2 differs from it by an ulp on AVX-512 machines)."""
    g, d = _diff_group_after(100)
    rng = np.random.default_rng(2)
    seen = []
    for _ in range(50):
        d.qvel[:] = rng.normal(scale=2.0, size=d.qvel.shape)
        d.qpos[g._qadr[:, None] + np.arange(3, 7)] = rng.normal(size=(len(g), 4))  # random chassis quats
        mujoco.mj_kinematics(g.model, d)
        heading = d.xmat[g._chassis][:, [0, 3]]
        psi = np.array([math.atan2(y, x) for x, y in heading])
        twist = d.qvel[g._twist]
        want = np.stack([psi, twist[:, 0] * np.cos(psi) + twist[:, 1] * np.sin(psi), twist[:, 2]], axis=1)
        assert np.array_equal(g.unicycle(d), want)
        seen.append(psi)
    assert np.ptp(seen) > 5.0  # headings all round the circle


def test_drive_rows_are_the_inner_loops_wheel_torques_and_yaw_rate() -> None:
    """The diff-drive rows on u are exact: A u + (limit - b) is the torque the inner loop commands (no
    traction cut, no saturation), and the yaw rows are w' <= gain (w_max - w) with w' = (n.u - v w) / l."""
    g, d = _diff_group_after(50)
    rng = np.random.default_rng(2)
    limit = g.torque_limit.copy()
    for _ in range(20):
        d.qvel[g._twist] = rng.normal(scale=0.8, size=(len(g), 3))
        c, s, v, w = _heading_and_speeds(g, d)
        # wheels rolling with the ground: traction control stays out of it
        d.qvel[g._wheel_dofs] = (
            np.stack([v + g.half_track * w, v - g.half_track * w], 1) / g.wheel_radius[:, None]
        )
        A, b = g.drive_rows(d, yaw_rate_max=1.5, yaw_gain=5.0)
        u = rng.normal(scale=2.0, size=(len(g), 2))
        g.u = u.copy()
        g.torque_limit = limit * 1e6  # no saturation: see the unclipped torques
        g.substep(d)
        g.torque_limit = limit
        tau = g._torque.copy()
        right = np.einsum("nk,nk->n", A[:, 0], u) - (b[:, 0] - limit[:, 0])
        left = np.einsum("nk,nk->n", A[:, 2], u) - (b[:, 2] - limit[:, 1])
        np.testing.assert_allclose(tau[:, 0], right, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(tau[:, 1], left, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(
            np.einsum("nk,nk->n", A[:, 1], u) - b[:, 1], -tau[:, 0] - limit[:, 0], atol=1e-10
        )
        w_dot = (np.einsum("nk,nk->n", A[:, 4], u) - v * w) / g.lookahead
        np.testing.assert_allclose(
            np.einsum("nk,nk->n", A[:, 4], u) - b[:, 4], g.lookahead * (w_dot - 5.0 * (1.5 - w)), atol=1e-10
        )


def test_yaw_rows_tighten_in_reverse_only() -> None:
    """With ``reverse_speed`` v_r the yaw-rate rows hold w_max / (1 + |v| / v_r) while the vehicle reverses
    (v < 0): w' <= gain (w_lim - w), w' = (n.u - v w) / l; going forward they are the plain rows."""
    g, d = _diff_group_after(50)
    rng = np.random.default_rng(5)
    signs = set()
    for _ in range(10):
        d.qvel[g._twist] = rng.normal(scale=0.8, size=(len(g), 3))
        _, _, v, w = _heading_and_speeds(g, d)
        A0, b0 = g.drive_rows(d, yaw_rate_max=1.5, yaw_gain=5.0)
        A1, b1 = g.drive_rows(d, yaw_rate_max=1.5, yaw_gain=5.0, reverse_speed=0.2)
        np.testing.assert_array_equal(A1, A0)
        np.testing.assert_array_equal(b1[:, :4], b0[:, :4])  # the torque rows do not change
        w_lim = np.where(v < 0, 1.5 / (1 + np.abs(v) / 0.2), 1.5)
        l = g.lookahead
        np.testing.assert_allclose(b1[:, 4], l * 5.0 * (w_lim - w) + v * w, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b1[:, 5], l * 5.0 * (w_lim + w) - v * w, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(b1[v >= 0, 4:], b0[v >= 0, 4:])
        signs.update(np.sign(v).tolist())
    assert {-1.0, 1.0} <= signs  # both directions were drawn


def _python_physics(sim: Simulation) -> Simulation:
    from hmas_mj.sim.physics_step import PythonPhysics

    sim.physics = PythonPhysics(sim.model, sim.data, sim.groups)
    return sim


@pytest.mark.parametrize(
    ("scenario", "sets"),
    [
        ("paper_formation.toml", ["controller.kind=nominal"]),  # hard turns: traction control acts
        ("heterogeneous_team.toml", []),  # two UAV airframes (two groups), three diff-drive vehicles
        ("obstacle_medium_speed_cutin.toml", ["agents.1.drive=holonomic"]),  # holonomic UGVs beside
    ],
)
def test_compiled_physics_phase_is_the_python_loop_bit_for_bit(scenario: str, sets: list[str]) -> None:
    """One compiled call per control step (inner loops + MuJoCo's mj_step2/mj_step1 by address) gives the
    run the Python loop over the same kernels and the bindings' calls gives, to the last bit."""
    window = ["run.duration=3.0", "run.eval_window=[0.0, 3.0]"]
    sc = load_scenario(ROOT / "scenarios" / scenario, [*sets, *window])
    fast, slow = Simulation(sc), _python_physics(Simulation(sc))
    from hmas_mj.sim.physics_step import CompiledPhysics

    assert isinstance(fast.physics, CompiledPhysics)
    a, b = fast.run(), slow.run()
    assert a.completed and b.completed
    ta, tb = a.trajectory.arrays(), b.trajectory.arrays()
    for name in ta:
        if name != "controller_time_us":  # a wall-clock timing
            np.testing.assert_array_equal(ta[name], tb[name], err_msg=name)
    np.testing.assert_array_equal(fast.data.qvel, slow.data.qvel)
    counters = [k for k in a.extra if k.endswith("_substeps")]
    assert counters and all(a.extra[k] == b.extra[k] for k in counters)
    if scenario == "paper_formation.toml":
        assert a.extra["ugv_traction_control_substeps"] > 0  # the counters are carried out of the kernel


def test_rigid_uavs_step_from_python() -> None:
    """A group whose inner loop is numpy (the rigid UAV) keeps the Python loop."""
    sets = ["plant.uav=rigid", "run.duration=0.1", "run.eval_window=[0.0, 0.1]"]
    sc = load_scenario(ROOT / "scenarios/paper_formation.toml", sets)
    from hmas_mj.sim.physics_step import PythonPhysics

    sim = Simulation(sc)
    assert isinstance(sim.physics, PythonPhysics) and sim.run().completed


@pytest.mark.parametrize(
    ("scenario", "sets"),
    [
        ("paper_formation.toml", ["controller.wheel_torque_rows=true", "sensing.noise_std=0.05"]),
        ("heterogeneous_team.toml", ["controller.backup_gate=off"]),
        ("obstacle_medium_speed_cutin.toml",
         ["agents.1.drive=holonomic", "controller.wheel_torque_rows=false"]),  # fmt: skip
    ],
)
def test_compiled_sensor_equals_sense_along_a_run(scenario: str, sets: list[str]) -> None:
    """The team read in one kernel is ``sense``'s reading, array for array, at every step of a run (drive
    rows and unicycle states where asked for, none where not)."""
    from hmas_mj.sim.team_sensing import CompiledSensor, PythonSensor

    window = ["run.duration=1.0", "run.eval_window=[0.0, 1.0]"]
    sc = load_scenario(ROOT / "scenarios" / scenario, [*sets, *window])
    sim = Simulation(sc)
    assert isinstance(sim.sensor, CompiledSensor)
    reference = PythonSensor(sim.data, sim.groups, *_sense_args(sim))
    seen = {"rows": False, "unicycle": False}
    checked = 0

    def compare(loop: Simulation, snap: object) -> None:
        nonlocal checked
        (a, pa), (b, pb) = loop.sensor.sense(loop._obstacles), reference.sense(loop._obstacles)
        np.testing.assert_array_equal(pa, pb)
        assert len(a.states) == len(b.states)
        for xa, xb in zip(a.states, b.states, strict=True):
            assert xa.flags.c_contiguous
            np.testing.assert_array_equal(xa, xb)
        for name in ("p", "v", "theta", "q", "unicycle"):
            va, vb = getattr(a, name), getattr(b, name)
            assert (va is None) == (vb is None), name
            if va is not None:
                np.testing.assert_array_equal(va, vb, err_msg=name)
        seen["rows"] |= a.drive_rows is not None
        seen["unicycle"] |= a.unicycle is not None
        assert (a.drive_rows is None) == (b.drive_rows is None)
        if a.drive_rows is not None:
            for ra, rb in zip(a.drive_rows, b.drive_rows, strict=True):
                np.testing.assert_array_equal(ra, rb)
        checked += 1

    sim.add_hook("before_read_state", compare)
    assert sim.run().completed and checked == sim.k
    if scenario == "paper_formation.toml":
        assert seen == {"rows": True, "unicycle": True}  # both optional parts were compared


def _sense_args(sim: Simulation) -> tuple[object, ...]:
    c = sim.scenario.controller
    wants = bool(getattr(sim.controller, "wheel_rows", False))
    gate = getattr(sim.controller, "gate", None) is not None
    return (c.yaw_rate_max if wants else None, c.yaw_rate_reverse_speed, gate)


def test_a_run_near_its_arena_goes_on_through_the_bindings_unchanged() -> None:
    """Past half the arena the compiled phase hands the substeps to the bindings (which raise MuJoCo's
    errors); the run is the same, bit for bit, and the traction counters keep counting."""
    from hmas_mj.sim.physics_step import CompiledPhysics

    sets = ["controller.kind=nominal", "run.duration=3.0", "run.eval_window=[0.0, 3.0]"]
    sc = load_scenario(ROOT / "scenarios/paper_formation.toml", sets)
    plain, switched = Simulation(sc), Simulation(sc)
    assert isinstance(switched.physics, CompiledPhysics)
    calls = []
    python_step = switched.physics._python.step

    def counted(n: int) -> bool:
        calls.append(n)
        return python_step(n)

    switched.physics._python.step = counted  # type: ignore[method-assign]
    for _ in range(150):
        switched.step()
    switched.physics._arena_limit = -1.0  # as if the arena were past half
    a, b = plain.run(), switched.run()
    assert len(calls) == 150 and b.completed
    ta, tb = a.trajectory.arrays(), b.trajectory.arrays()
    for name in ta:
        if name != "controller_time_us":
            np.testing.assert_array_equal(ta[name], tb[name], err_msg=name)
    assert a.extra["ugv_traction_control_substeps"] == b.extra["ugv_traction_control_substeps"] > 0


def test_compiled_command_is_the_numpy_clip_hold_and_scatter() -> None:
    from hmas_mj.sim.physics_step import _command

    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(1, 12))
        limit = rng.uniform(0.1, 3.0, n)
        u = rng.normal(0, 3.0, (n, 2))
        u[rng.random((n, 2)) < 0.1] = np.nan  # a NaN stays NaN (np.maximum and np.minimum keep it)
        u[rng.random((n, 2)) < 0.1] = np.inf
        rows = rng.permutation(n).astype(np.int64)
        act = rng.choice(40, size=min(2 * n, 40), replace=False).astype(np.int64)
        src = rng.choice(2 * n, size=act.size, replace=False).astype(np.int64)
        want_u = np.minimum(np.maximum(u, -limit[:, None]), limit[:, None])
        want_held = want_u[rows]
        want_ctrl = rng.normal(size=40)
        ctrl = want_ctrl.copy()
        want_ctrl[act] = want_held.ravel()[src]
        held = np.zeros((n, 2))
        _command(u, limit, rows, held, ctrl, act, src)
        for got, want in ((u, want_u), (held, want_held), (ctrl, want_ctrl)):
            assert np.array_equal(got, want, equal_nan=True)
