"""Scripted obstacle motions: positions against closed forms, velocities against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from hmas_mj.config.scenario import MotionConfig
from hmas_mj.sim.obstacles import motion_state

MOTIONS = {
    "static": MotionConfig(kind="static", position=(3.0, -2.0)),
    "line": MotionConfig(kind="line", start=(-30.0, 5.0), velocity=(0.8, -0.1)),
    "circle": MotionConfig(kind="circle", center=(1.0, 2.0), radius=15.0, omega=0.2, phase=0.5),
    "waypoints": MotionConfig(kind="waypoints", points=((0.0, 0.0), (10.0, 0.0), (10.0, 5.0)), speed=2.0),
    "loop": MotionConfig(kind="waypoints", points=((0.0, 0.0), (4.0, 0.0), (4.0, 3.0)), speed=1.0, loop=True),
}


def test_closed_forms() -> None:
    assert motion_state(MOTIONS["static"], 12.0)[0] == pytest.approx([3.0, -2.0])
    assert motion_state(MOTIONS["line"], 10.0)[0] == pytest.approx([-22.0, 4.0])
    p, v, a = motion_state(MOTIONS["circle"], 3.0)
    ang = 0.2 * 3.0 + 0.5
    assert p == pytest.approx([1 + 15 * np.cos(ang), 2 + 15 * np.sin(ang)])
    assert a == pytest.approx(-(0.2**2) * (p - np.array([1.0, 2.0])))
    assert motion_state(MOTIONS["waypoints"], 6.0)[0] == pytest.approx([10.0, 2.0])  # 12 m along
    p, v, _ = motion_state(MOTIONS["waypoints"], 100.0)  # stopped at the last point
    assert p == pytest.approx([10.0, 5.0]) and v == pytest.approx([0.0, 0.0])
    # Loop of perimeter 12 m: at t = 13 s it is 1 m along the first segment again.
    assert motion_state(MOTIONS["loop"], 13.0)[0] == pytest.approx([1.0, 0.0])
    # On the closing segment (3,4,5 triangle): at t = 9.5 s, 2.5 m from (4, 3) toward (0, 0).
    assert motion_state(MOTIONS["loop"], 9.5)[0] == pytest.approx([2.0, 1.5])


@pytest.mark.parametrize("name", list(MOTIONS))
def test_velocity_and_acceleration_match_finite_differences(name: str) -> None:
    m = MOTIONS[name]
    h = 1e-5
    for t in (0.7, 2.3, 4.1, 11.9):
        p_minus, v_minus, _ = motion_state(m, t - h)
        p_plus, v_plus, _ = motion_state(m, t + h)
        _, v, a = motion_state(m, t)
        assert (p_plus - p_minus) / (2 * h) == pytest.approx(v, abs=1e-6)
        assert (v_plus - v_minus) / (2 * h) == pytest.approx(a, abs=1e-5)


def test_the_team_motions_are_each_obstacles_derivatives_bit_for_bit() -> None:
    """ObstacleMotions (the lines and static obstacles as one array operation each, the runner's) gives
    obstacle_derivatives' array exactly, for every kind mixed in one list, at random times."""
    from hmas_mj.config.scenario import ObstacleConfig
    from hmas_mj.sim.obstacles import ObstacleMotions, obstacle_derivatives

    rng = np.random.default_rng(5)
    starts, velocities = rng.normal(scale=30, size=(3, 2)), rng.normal(size=(3, 2))
    lines = [
        MotionConfig(kind="line", start=tuple(s), velocity=tuple(v))
        for s, v in zip(starts, velocities, strict=True)
    ]
    mixed = ("circle", "static", "loop", "waypoints")
    motions = [lines[0], MOTIONS[mixed[0]], MOTIONS[mixed[1]], lines[1], MOTIONS[mixed[2]], MOTIONS[mixed[3]]]
    motions.append(lines[2])
    for radius, omega, phase in rng.uniform((1.0, -0.5, -3.0), (20.0, 0.5, 3.0), (3, 3)):
        center = tuple(rng.normal(size=2))
        motions.append(MotionConfig(kind="circle", center=center, radius=radius, omega=omega, phase=phase))
    obstacles = [
        ObstacleConfig(name=f"o{j}", layer="both", radius=1.0, motion=m) for j, m in enumerate(motions)
    ]
    team = ObstacleMotions(obstacles)
    for t in rng.uniform(0.0, 120.0, 50):
        got, want = team.at(float(t)), obstacle_derivatives(obstacles, float(t))
        assert got.shape == want.shape == (10, 5, 2) and np.array_equal(got, want)
    assert ObstacleMotions([]).at(1.0).shape == (0, 5, 2)
