"""Heterogeneous teams (issue 17, item 2): per-agent physical keys reach the compiled MJCF, and what the
controller uses (F_i, input limits, the inner loops' parameters) is read back from it, per agent."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from conftest import make_scenario
from hmas_mj.errors import ScenarioError
from hmas_mj.sim.platforms import DiffUgvGroup, UavGroup
from hmas_mj.sim.rigid_uav import RigidUavGroup
from hmas_mj.sim.runner import Simulation

ARM0 = math.hypot(0.14, 0.18)  # [m] the model files' rotor distance
TEAM = [
    {"name": "a1", "kind": "uav", "initial_position": [0.0, 13.5]},
    {"name": "a2", "kind": "uav", "initial_position": [5.0, 13.5], "mass": 1.72, "arm_length": 0.26},
    {"name": "a3", "kind": "uav", "initial_position": [-5.0, 13.5], "mass": 0.93,
     "inertia": [0.03, 0.02, 0.05]},
    {"name": "g1", "kind": "ugv", "initial_position": [0.0, 8.0], "mass": 11.7, "wheel_radius": 0.11,
     "track": 0.38, "wheel_torque_limit": 3.0},
    {"name": "g2", "kind": "ugv", "initial_position": [5.0, 8.0]},
]  # fmt: skip


def _sim(plant: str = "planar") -> Simulation:
    return Simulation(make_scenario(TEAM, plant={"uav": plant}))


def _per_agent(sim: Simulation, attr: str) -> np.ndarray:
    out = np.zeros((sim.n_agents, 2)) if attr == "F" else np.zeros(sim.n_agents)
    for spec in sim.plant.platforms:
        out[spec.indices] = getattr(spec, attr)
    return out


def test_the_keys_reach_the_compiled_model() -> None:
    m = _sim().model
    mass = {n: m.body_subtreemass[m.body(f"{n}/").id] for n in ("a1", "a2", "a3", "g1", "g2")}
    assert mass["a2"] == pytest.approx(1.72) and mass["a3"] == pytest.approx(0.93)
    assert mass["g1"] == pytest.approx(11.7) and mass["g2"] == pytest.approx(9.0)
    np.testing.assert_allclose(m.body_inertia[m.body("a3/body").id], [0.03, 0.02, 0.05])
    # without inertia: the file's, times the mass ratio and the arm scale squared
    s = 0.26 / ARM0
    np.testing.assert_allclose(
        m.body_inertia[m.body("a2/body").id], np.array([0.0367, 0.0254, 0.0605]) * 1.72 / 1.325 * s**2
    )
    assert m.geom("g1/right_tyre").size[0] == pytest.approx(0.11)
    assert abs(m.body("g1/left_wheel").pos[1] - m.body("g1/right_wheel").pos[1]) == pytest.approx(0.38)
    assert m.actuator("g1/left_wheel_torque").ctrlrange[1] == pytest.approx(3.0)


def test_controller_f_and_limits_are_each_agents_compiled_model() -> None:
    sim = _sim()
    m = sim.model
    F = _per_agent(sim, "F")
    for i, n in enumerate(("a1", "a2", "a3")):
        gear = m.actuator(f"{n}/pitch_torque").gear[0]
        dofs = [m.jnt_dofadr[m.joint(f"{n}/{j}").id] for j in ("pitch", "roll")]
        np.testing.assert_array_equal(F[i], gear / m.dof_M0[dofs])
    assert len({tuple(f) for f in F[:3]}) == 3  # three airframes, three F
    # one design per airframe: each group's linear model (22) has its own agents' F in B
    for spec in sim.plant.platforms:
        if spec.kind == "uav":
            np.testing.assert_array_equal(np.diag(spec.model.B[-2:]), spec.F[0])
            assert (spec.F == spec.F[0]).all()
    # the diff-drive limit is half of both motors' straight-line acceleration: tau / (r (m + 2 I_w / r^2)),
    # with the wheels' I_w = m_w r^2 / 2 (m_w = 0.5 kg each)
    limits = _per_agent(sim, "input_limit")
    assert limits[3] == pytest.approx(3.0 / (0.11 * (11.7 + 0.5)), rel=1e-9)
    # (the model file's wheel inertia is m_w r^2 / 2 rounded: 0.002377)
    assert limits[4] == pytest.approx(2.5 / (0.0975 * (9.0 + 2 * 0.002377 / 0.0975**2)), rel=1e-9)
    assert limits[0] == limits[1] == limits[2] == 15.0


def test_rigid_airframes_read_their_own_rotor_geometry() -> None:
    sim = _sim("rigid")
    groups = [g for g in sim.groups if isinstance(g, RigidUavGroup)]
    assert sum(len(g) for g in groups) == 3 and len(groups) == 3
    for g in groups:
        name = g.names[0]
        arm = 0.26 if name == "a2" else ARM0
        s = arm / ARM0
        kml = 0.1214 * s
        a, b = 0.14 * s, 0.18 * s
        # the corner input unloads one rotor from m g / 4 to 0: L = m g / (k_m L (1/a + 1/b))
        assert g.rotor_capability()[0] == pytest.approx(g.mass[0] * g.g / (kml * (1 / a + 1 / b)), rel=1e-9)
        np.testing.assert_allclose(g.F[0], kml / g.inertia[0, [1, 0]])


def test_each_diff_ugv_follows_its_command_with_its_own_geometry() -> None:
    """Both vehicles of one group get the same excitation; the inner loop must use each one's wheel
    radius, track and mass (with the first vehicle's, the heavy one would miss by its mass ratio)."""
    sim = _sim()
    g = next(g for g in sim.groups if isinstance(g, DiffUgvGroup))
    dt = sim.dt
    t = np.arange(int(4.0 / dt)) * dt
    u = np.stack([0.5 * np.sin(1.1 * t) + 0.2, 0.4 * np.cos(0.8 * t)], axis=1)
    v = []
    for k, uk in enumerate(u):
        v.append(g.read(sim.data)[:, 2:4])
        g.command(sim.data, np.tile(uk, (len(g), 1)))
        sim._physics(type("Snap", (), {"k": k, "t": k * dt})())
    acc = np.diff(np.array(v), axis=0) / dt  # (T-1, 2 vehicles, 2)
    for j in range(len(g)):
        rel = np.sqrt(np.mean((acc[:, j] - u[:-1]) ** 2)) / np.sqrt(np.mean(u**2))
        assert rel < 0.10, (g.names[j], rel)


def test_the_bigger_wheels_carry_the_vehicle_at_their_height() -> None:
    sim = _sim()
    m, d = sim.model, sim.data
    for _ in range(500):
        mujoco.mj_step(m, d)
    z = d.xpos[m.body("g1/chassis").id, 2]
    assert z == pytest.approx(0.11, abs=3e-3)  # the axle at the new wheel radius, resting on the floor


@pytest.mark.parametrize(
    ("agent", "match"),
    [
        ({"kind": "uav", "wheel_radius": 0.1}, r"agents\[0\]\.wheel_radius: applies to a diff agent only"),
        ({"kind": "ugv", "inertia": [1, 1, 1]}, r"agents\[0\]\.inertia: applies to a uav agent only"),
        ({"kind": "ugv", "drive": "holonomic", "track": 0.3}, r"agents\[0\]\.track: applies to a diff"),
    ],
)
def test_a_key_for_another_vehicle_is_refused(agent: dict, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        make_scenario([{"name": "x", "initial_position": [0.0, 13.5], **agent}])


def test_a_diff_ugv_lighter_than_its_wheels_is_refused() -> None:
    sc = make_scenario([{"name": "x", "kind": "ugv", "initial_position": [0.0, 13.5], "mass": 0.5}])
    with pytest.raises(ScenarioError, match=r"agents\[0\]\.mass: 0.5 kg is not more than the wheels"):
        Simulation(sc)


def test_a_homogeneous_team_keeps_one_uav_group() -> None:
    plain = {k: v for k, v in TEAM[1].items() if k not in ("mass", "arm_length")}
    sim = Simulation(make_scenario([TEAM[0], plain]))
    assert sum(isinstance(g, UavGroup) for g in sim.groups) == 1
