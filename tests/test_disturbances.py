"""Disturbances (issue 17, item 4): wind on the UAVs and the tyre-floor friction, each against a closed
form or MuJoCo's own quantities, and each shown to act (a key silently ignored would fail here)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_scenario
from hmas_mj.config.scenario import DisturbanceConfig
from hmas_mj.sim.disturbances import Wind
from hmas_mj.sim.runner import Simulation

UAV = {"name": "a", "kind": "uav", "initial_position": [0.0, 13.5]}
UGV = {"name": "g", "kind": "ugv", "initial_position": [0.0, 13.5], "initial_heading": 0.0}


def _coast(sim: Simulation, seconds: float, u: np.ndarray) -> None:
    g = sim.groups[0]
    for k in range(round(seconds / sim.dt)):
        g.command(sim.data, u)
        sim._physics(type("Snap", (), {"k": k, "t": k * sim.dt})())


@pytest.mark.parametrize("plant", [{"uav": "planar"}, {"uav": "rigid", "drag": 0.0}])
def test_steady_wind_accelerates_a_level_uav_by_f_over_m(plant: dict) -> None:
    sim = Simulation(make_scenario([UAV], plant=plant, disturbances={"wind_force": [0.6, -0.3]}))
    g = sim.groups[0]
    p0 = g.read(sim.data)[0, :2].copy()
    _coast(sim, 1.0, np.zeros((1, 2)))  # no tilt: only the wind moves it horizontally
    moved = g.read(sim.data)[0, :2] - p0
    np.testing.assert_allclose(moved, 0.5 * np.array([0.6, -0.3]) / g.mass[0] * 1.0**2, rtol=0.01)


def test_no_wind_leaves_the_bodies_alone() -> None:
    sim = Simulation(make_scenario([UAV]))
    assert not sim.wind.active
    _coast(sim, 0.2, np.zeros((1, 2)))
    assert not sim.data.xfrc_applied.any()


def _field(seed: int, **cfg: float) -> Wind:
    sim = Simulation(make_scenario([UAV]))
    return Wind(DisturbanceConfig(**cfg), sim.model, ["a"], np.random.default_rng(seed))


def test_gusts_have_the_configured_rms_and_come_from_the_seed() -> None:
    wind = _field(1, gust_force=0.4, gust_modes=64)
    rng = np.random.default_rng(0)
    p = rng.uniform(-500, 500, (4000, 2))
    f = np.array([wind.force(p[i : i + 1], t)[0] for i, t in enumerate(rng.uniform(0, 1000, 4000))])
    np.testing.assert_allclose(np.sqrt(np.mean(f**2, axis=0)), [0.4, 0.4], rtol=0.2)
    np.testing.assert_array_equal(
        _field(1, gust_force=0.4).force(p[:5], 3.0), _field(1, gust_force=0.4).force(p[:5], 3.0)
    )
    assert not np.allclose(
        _field(2, gust_force=0.4).force(p[:5], 3.0), _field(1, gust_force=0.4).force(p[:5], 3.0)
    )


def test_gusts_are_correlated_nearby_and_not_far_away() -> None:
    wind = _field(3, gust_force=0.4, gust_length=20.0)
    t = np.linspace(0, 600, 3000)

    def track(p: list[float]) -> np.ndarray:
        return np.array([wind.force(np.array([p]), tk)[0, 0] for tk in t])

    a, near, far = track([0.0, 0.0]), track([0.5, 0.0]), track([400.0, 300.0])
    assert np.corrcoef(a, near)[0, 1] > 0.95
    assert abs(np.corrcoef(a, far)[0, 1]) < 0.5


def _drive(friction: float | None, limit: bool = True) -> tuple[float, int, float]:
    cfg = {} if friction is None else {"floor_friction": friction}
    sim = Simulation(make_scenario([UGV], disturbances=cfg))
    g = sim.groups[0]
    if not limit:  # command past what the tyres grip, as the platform did before it knew the grip
        g.input_limit = g.motor_capability.copy()
    v0 = g.read(sim.data)[0, 2]
    _coast(sim, 0.5, np.array([[2.5, 0.0]]))  # hard straight acceleration, within the 2.7 m/s^2 motors
    return (g.read(sim.data)[0, 2] - v0) / 0.5, g.traction_substeps, float(g.input_limit[0])


def test_floor_friction_sets_the_tyre_contact_and_limits_the_grip() -> None:
    sim = Simulation(make_scenario([UGV], disturbances={"floor_friction": 0.15}))
    m = sim.model
    assert m.geom_friction[m.geom("floor").id, 0] == 0.15
    assert m.geom_friction[m.geom("g/left_tyre").id, 0] == 0.15
    assert m.geom_friction[m.geom("g/caster_ball").id, 0] == 0.0  # the caster stays frictionless
    grip, cuts, _ = _drive(None)
    assert grip == pytest.approx(2.5, rel=0.05)  # on the default floor the vehicle follows the command
    # commanded past the grip (the driven wheels carry most of the weight: at most mu g = 1.5 m/s^2)
    # the wheels slip and the traction control acts
    slip, slip_cuts, _ = _drive(0.15, limit=False)
    assert slip < 1.2 and slip_cuts > 10 * max(cuts, 1)
    # the platform commands no more than half of that (the input limit: its share for any direction), which
    # the tyres deliver without slipping
    # (the load itself is checked against MuJoCo's contact forces in tests/test_envelope.py)
    held, held_cuts, limit = _drive(0.15)
    assert limit < 0.5 * slip + 0.1 and limit < 0.25 * 2.7
    assert held == pytest.approx(limit, rel=0.15) and held_cuts < slip_cuts / 10


def _observed(rate: bool, force: callable, seconds: float = 3.0) -> tuple[np.ndarray, np.ndarray, float]:  # noqa: ANN001
    """A hovering UAV (tracker off: the leader pins it) under a wind force(t); the barrier assembly's
    disturbance estimate and its rate after ``seconds``, and the UAV's mass."""
    obstacle = {
        "name": "o",
        "layer": "air",
        "radius": 1.0,
        "motion": {"kind": "static", "position": [15.0, 13.5]},
    }
    sc = make_scenario(
        [UAV], obstacles=[obstacle], controller={"disturbance_rate": rate}, run={"duration": seconds,
        "eval_window": [0.0, seconds]},
    )  # fmt: skip
    sim = Simulation(sc)
    sim.add_hook("before_physics", lambda s, snap: setattr(s.wind, "steady", force(snap.t)))
    sim.wind.active = True
    sim.run()
    b = sim.controller.barriers.dob
    return b.d_hat[0], b.dd_hat[0], float(sim.groups[0].mass[0])


def test_the_disturbance_observer_measures_the_wind_and_its_rate() -> None:
    d, dd, m = _observed(False, lambda t: np.array([0.3, -0.2]), seconds=6.0)
    np.testing.assert_allclose(d, np.array([0.3, -0.2]) / m, atol=1e-3)  # steady wind, settled: F / m
    assert not dd.any()  # disturbance_rate off: the rate stays out of the rows
    ramp = 0.4  # [N/s]
    _, dd, m = _observed(True, lambda t: np.array([0.3 + ramp * t, -0.2]))
    np.testing.assert_allclose(dd, [ramp / m, 0.0], rtol=0.05, atol=2e-3)


def test_the_observer_follows_gusts_where_the_scenario_declares_them() -> None:
    """``disturbance_observer`` / ``disturbance_rate = "auto"`` (the defaults): 0.1 s and no rate term in
    still air or a steady wind, 0.05 s with the rate where ``[disturbances]`` has gusts; a value given is
    kept whatever the wind."""
    from hmas_mj.control.barrier_assembly import disturbance_settings

    def settings(controller: dict, **dist: object) -> tuple[float, bool]:
        return disturbance_settings(make_scenario([UAV], controller=controller, disturbances=dist))

    assert settings({}) == (0.1, False)
    assert settings({}, wind_force=[0.5, 0.0]) == (0.1, False)
    assert settings({}, gust_force=0.5) == (0.05, True)
    assert settings({"disturbance_rate": False, "disturbance_observer": 0.2}, gust_force=0.5) == (0.2, False)
    assert settings({"disturbance_rate": True}) == (0.1, True)
