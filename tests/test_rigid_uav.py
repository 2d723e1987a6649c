"""The rigid UAV plant (plant.uav = "rigid"): its state read-out, rotor mixing, hold loops and keys, each
against an oracle (MuJoCo's own forces, finite differences, closed forms)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from conftest import make_scenario
from hmas_mj.config.scenario import PlantConfig
from hmas_mj.errors import ScenarioError
from hmas_mj.sim.rigid_uav import RigidUavGroup
from hmas_mj.sim.runner import Simulation


def _sim(duration: float = 4.0, **plant: object) -> Simulation:
    agent = {"name": "a", "kind": "uav", "initial_position": [0.0, 13.5]}
    return Simulation(
        make_scenario(
            [agent],
            run={"duration": duration, "eval_window": [0.0, duration]},
            plant={"uav": "rigid", **plant},
        )
    )


def _pose(theta_x: float, theta_y: float, psi: float) -> np.ndarray:
    """Quaternion of R_y(theta_x) R_x(theta_y) R_z(psi) (the planar hinges' order, then a yaw)."""
    out = np.zeros(4)
    qy, qx, qz, tmp = (np.zeros(4) for _ in range(4))
    mujoco.mju_axisAngle2Quat(qy, [0, 1, 0], theta_x)
    mujoco.mju_axisAngle2Quat(qx, [1, 0, 0], theta_y)
    mujoco.mju_axisAngle2Quat(qz, [0, 0, 1], psi)
    mujoco.mju_mulQuat(tmp, qy, qx)
    mujoco.mju_mulQuat(out, tmp, qz)
    return out


def _free(sim: Simulation) -> tuple[int, int]:
    g = sim.groups[0]
    assert isinstance(g, RigidUavGroup)
    return int(g._qadr[0]), int(g._lin[0, 0])


def test_the_paper_tilt_angles_are_read_whatever_the_yaw() -> None:
    sim = _sim()
    qa, _ = _free(sim)
    for tx, ty, psi in [(0.2, -0.1, 0.0), (-0.3, 0.25, 1.2), (0.1, 0.3, -2.5)]:
        sim.data.qpos[qa + 3 : qa + 7] = _pose(tx, ty, psi)
        mujoco.mj_forward(sim.model, sim.data)
        x = sim.groups[0].read(sim.data)[0]
        np.testing.assert_allclose(x[4:6], [tx, ty], atol=1e-12)


def test_tilt_rates_match_finite_differences_of_the_tilt() -> None:
    sim = _sim()
    qa, va = _free(sim)
    m, d = sim.model, sim.data
    d.qpos[qa + 3 : qa + 7] = _pose(0.15, -0.2, 0.7)
    d.qvel[va + 3 : va + 6] = [0.4, -0.3, 0.5]  # body-frame angular velocity
    mujoco.mj_forward(m, d)
    rates = sim.groups[0].read(d)[0, 6:8]
    h = 1e-6
    angles = []
    for sign in (1, -1):
        q = d.qpos.copy()
        mujoco.mj_integratePos(m, q, d.qvel, sign * h)
        d2 = mujoco.MjData(m)
        d2.qpos[:] = q
        mujoco.mj_forward(m, d2)
        angles.append(sim.groups[0].read(d2)[0, 4:6])
    np.testing.assert_allclose(rates, (angles[0] - angles[1]) / (2 * h), rtol=1e-6, atol=1e-8)


def test_rotor_mix_gives_the_wanted_thrust_and_torque_in_mujocos_own_forces() -> None:
    sim = _sim(motor_lag=0.0, drag=0.0)
    g = sim.groups[0]
    _, va = _free(sim)
    m, d = sim.model, sim.data
    u = np.array([[3.0, -2.0]])  # inside the rotors' box (8.43)
    g.command(d, u)
    g.substep(d)
    mujoco.mj_forward(m, d)
    # Level, at rest: the wanted world angular acceleration is (F^y u^y, F^x u^x, 0) and the thrust m g.
    tau = g.inertia[0] * np.array([g.F[0, 1] * u[0, 1], g.F[0, 0] * u[0, 0], 0.0])
    force = d.qfrc_actuator[va : va + 3]
    torque = d.qfrc_actuator[va + 3 : va + 6]  # a free joint's rotational dofs are in the body frame
    np.testing.assert_allclose(force, [0.0, 0.0, g.mass[0] * g.g], atol=1e-9)
    np.testing.assert_allclose(torque, tau, atol=1e-9)
    assert np.abs(torque[:2]).min() > 0.1  # the check is not of zeros


def test_rotor_capability_is_the_closed_form_of_the_x2_geometry() -> None:
    g = _sim().groups[0]
    # Symmetric rotors at (+-a, +-b): a corner input takes k_m L L (1/a + 1/b) / 4 from the rotor that both
    # torques unload, which has m g / 4 at hover: L = m g / (k_m L (1/a + 1/b)).
    a, b, kml = 0.14, 0.18, 0.1214
    expected = g.mass[0] * g.g / (kml * (1 / a + 1 / b))
    assert g.rotor_capability()[0] == pytest.approx(expected, rel=1e-12)
    assert g.input_limit[0] == pytest.approx(expected)  # below the scenario's 15


def test_f_is_read_from_the_compiled_model() -> None:
    sim = _sim()
    g = sim.groups[0]
    kml = sim.model.numeric("a/torque_per_input").data[0]
    np.testing.assert_allclose(g.F[0], [kml / 0.0254, kml / 0.0367])


def _tilted_flight(sim: Simulation, seconds: float) -> np.ndarray:
    g = sim.groups[0]
    heights = []
    for k in range(int(seconds / sim.dt)):
        x = g.read(sim.data)[0]
        # hold theta^x at 0.3 rad with a PD on the tilt (the controller's job, done by hand here)
        u = np.array([[(-60.0 * (x[4] - 0.3) - 15.0 * x[6]) / g.F[0, 0], -15.0 * x[7] / g.F[0, 1]]])
        g.command(sim.data, u)
        sim._physics(type("Snap", (), {"k": k, "t": k * sim.dt})())
        heights.append(g.altitudes(sim.data)[0])
    assert g.read(sim.data)[0, 4] == pytest.approx(0.3, abs=0.02)
    return np.array(heights)


def test_altitude_hold_keeps_a_tilted_vehicle_up_and_without_it_it_sinks() -> None:
    alt = 20.0
    held = _tilted_flight(_sim(), 2.0)
    sinking = _tilted_flight(_sim(altitude_hold=False), 2.0)
    assert np.abs(held - alt).max() < 0.02
    # T = m g tilted by 0.3 rad leaves m g (1 - cos 0.3) unbalanced: about 0.44 m/s^2 down, 0.9 m in 2 s
    assert alt - sinking[-1] > 0.5


def test_yaw_hold_returns_the_heading_to_zero() -> None:
    sim = _sim(drag=0.0)
    qa, _ = _free(sim)
    sim.data.qpos[qa + 3 : qa + 7] = _pose(0.0, 0.0, 0.5)
    mujoco.mj_forward(sim.model, sim.data)
    g = sim.groups[0]
    for k in range(300):
        g.command(sim.data, np.zeros((1, 2)))
        sim._physics(type("Snap", (), {"k": k, "t": k * sim.dt})())
    R = sim.data.xmat[g._body[0]].reshape(3, 3)
    assert abs(math.atan2(R[1, 0], R[0, 0])) < 0.01


def test_motor_lag_is_mujocos_first_order_filter() -> None:
    tau = 0.05
    sim = _sim(motor_lag=tau)
    g, d = sim.groups[0], sim.data
    rotor = g._rotors[0, 0]
    start = float(d.act[sim.model.actuator_actadr[rotor]])
    assert start == pytest.approx(g.mass[0] * g.g / 4)  # starts at hover
    d.ctrl[rotor] = start + 1.0
    for _ in range(round(tau / sim.model.opt.timestep)):
        mujoco.mj_step(sim.model, d)
        d.ctrl[rotor] = start + 1.0
    # filterexact integrates act' = (ctrl - act) / tau exactly over each step
    assert d.act[sim.model.actuator_actadr[rotor]] - start == pytest.approx(1 - math.exp(-1), abs=1e-9)
    # without a lag the thrust is the command at once
    sim0 = _sim(motor_lag=0.0)
    assert sim0.model.actuator_dyntype[sim0.groups[0]._rotors[0, 0]] == mujoco.mjtDyn.mjDYN_NONE


def test_drag_decelerates_a_coasting_body_exponentially() -> None:
    c = 0.5
    sim = _sim(drag=c, motor_lag=0.0)
    g, d = sim.groups[0], sim.data
    _, va = _free(sim)
    d.qvel[va] = 2.0
    for k in range(100):  # 1 s level, no input
        g.command(d, np.zeros((1, 2)))
        sim._physics(type("Snap", (), {"k": k, "t": k * sim.dt})())
    assert d.qvel[va] == pytest.approx(2.0 * math.exp(-c / g.mass[0] * 1.0), rel=2e-3)


def test_rigid_only_keys_are_refused_on_the_planar_plant() -> None:
    agent = {"name": "a", "kind": "uav", "initial_position": [0.0, 13.5]}
    with pytest.raises(ScenarioError, match=r"plant\.drag: acts on the rigid UAV only"):
        make_scenario([agent], plant={"drag": 0.3})
    assert make_scenario([agent]).plant == PlantConfig()


def test_rigid_paper_team_tracks_and_holds_altitude_in_closed_loop() -> None:
    from conftest import PAPER
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario

    sc = load_scenario(PAPER, ['plant.uav="rigid"', "run.duration=8.0", "run.eval_window=[0.0, 8.0]"])
    m = compute_metrics(Simulation(sc).run())
    assert m["uav_plant"] == "rigid"
    assert 0 < m["altitude_error_max"] < 0.01
    assert m["safety_violations"] == 0
