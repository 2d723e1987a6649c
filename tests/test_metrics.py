"""Metrics against hand-made trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_scenario
from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.sim.runner import RunResult, Trajectory
from hmas_mj.sim.scene import build_scene

AGENTS = [
    {"name": "a", "kind": "uav", "initial_position": [0.0, 10.0]},
    {"name": "b", "kind": "uav", "initial_position": [5.0, 10.0]},
    {"name": "c", "kind": "ugv", "initial_position": [0.0, 10.0]},
]
OBSTACLE = [
    {"name": "o", "layer": "ground", "radius": 1.0, "motion": {"kind": "static", "position": [0.0, 0.0]}}
]


def _result(
    positions: np.ndarray, references: np.ndarray, obstacle_xy: np.ndarray, agents: list = AGENTS
) -> RunResult:
    sc = make_scenario(agents, obstacles=OBSTACLE, run={"duration": 1.0, "eval_window": [0.5, 1.0]})
    scene = build_scene(sc)
    T = positions.shape[0]
    tr = Trajectory.allocate(T, 3, 1)
    tr.time[:] = np.arange(T) * sc.run.control_dt
    tr.positions[:, :, :2] = positions
    tr.references[:] = references
    tr.obstacle_positions[:, 0, :2] = obstacle_xy
    # Agent b's controller asks for -4 .. 2 (a ramp); its platform clips that to |u| <= 3.
    tr.u_qp[:, 1, 0] = np.linspace(-4.0, 2.0, T)
    tr.inputs[:] = np.clip(tr.u_qp, -3.0, 3.0)
    tr.steps = T
    return RunResult(scene=scene, trajectory=tr, completed=True, wall_time=0.5)


def test_formation_distances_and_violations() -> None:
    T = 100
    t = np.arange(T) * 0.01
    ref = np.zeros((T, 3, 2))
    pos = np.zeros((T, 3, 2))
    pos[:, 0] = [0.0, 10.0]
    pos[:, 1] = np.stack([10.0 - 9.0 * t, np.full(T, 10.0)], axis=1)  # b approaches a: 10 m -> 1.09 m
    pos[:, 2] = [0.0, 10.0]
    ref[:, :, :] = pos
    ref[:, 0, 0] -= 0.3  # agent a is 0.3 m off its reference all along; the others are exact
    obstacle = np.stack([np.zeros(T), 10.0 - 5.0 * t], axis=1)  # the ground obstacle comes up to ugv c
    m = compute_metrics(_result(pos, ref, obstacle))
    window = t >= 0.5 - 1e-9
    assert m["formation_rmse"] == pytest.approx(np.sqrt(0.3**2 / 3))
    assert m["formation_error_mean"] == pytest.approx(0.1)
    assert m["formation_rmse_per_agent"]["a"] == pytest.approx(0.3)
    assert m["min_distance_agents"] == pytest.approx(10.0 - 9.0 * t[-1])
    d_obs = 5.0 * t  # ugv c to obstacle centre
    assert m["min_distance_obstacle"] == pytest.approx(0.0)
    # Violations: steps where a-b < 2 - 0.01 m, or c-obstacle < D_co - 0.01 m.
    scene_d = build_scene(make_scenario(AGENTS, obstacles=OBSTACLE)).obstacle_safe_distances[2, 0]
    ab = 10.0 - 9.0 * t
    expected = np.count_nonzero((ab < 2.0 - 0.01) | (d_obs < scene_d - 0.01))
    assert m["safety_violations"] == expected
    assert m["worst_safety_margin"] == pytest.approx(min((ab - 2.0).min(), (d_obs - scene_d).min()))
    # Input figures read the unclipped output: b's 4 beyond its bound is seen, and counted.
    assert m["max_input"]["b"] == pytest.approx(4.0) and m["max_input"]["a"] == 0.0
    assert m["max_input_applied"]["b"] == pytest.approx(3.0)
    ramp = np.linspace(-4.0, 2.0, T)
    assert m["input_clipped_steps"] == {"a": 0, "b": int(np.count_nonzero(ramp < -3.0)), "c": 0}
    assert m["input_clipped_steps_total"] == int(np.count_nonzero(ramp < -3.0))
    slope = 6.0 / ((T - 1) * 0.01)  # du/dt of the ramp [1/s]
    assert m["input_rate_rms_per_agent"]["b"] == pytest.approx(slope / np.sqrt(2))  # one of 2 axes
    assert m["input_rate_rms_per_agent"]["a"] == 0.0
    assert m["input_rate_rms"] == pytest.approx(slope / np.sqrt(6))  # one of 3 agents x 2 axes moves
    assert m["real_time_factor"] == pytest.approx(2.0)
    assert window.sum() == 50


def test_obstacle_layer_decides_who_must_avoid_it() -> None:
    sc = make_scenario(AGENTS, obstacles=OBSTACLE, controller={"obstacle_margin": 2.0})
    scene = build_scene(sc)
    D = scene.obstacle_safe_distances
    assert np.isnan(D[0, 0]) and np.isnan(D[1, 0])  # a ground obstacle does not concern UAVs
    assert D[2, 0] == pytest.approx(1.0 + 2.0 + scene.agent_extents[2])
    # Same-layer pairs only, raised to the bodies' extents where those are larger.
    assert scene.safe_distances[0, 1] == pytest.approx(2.0) and np.isnan(scene.safe_distances[0, 2])


def test_metrics_taken_in_blocks_equal_one_pass(monkeypatch: pytest.MonkeyPatch) -> None:
    """Big teams' metrics are taken a block of steps (or agents) at a time (memory); block edges must not
    change a bit: the input rate's differences across an edge, the sums' order, every max, min and count,
    the headings unwrapped per agent."""
    from hmas_mj.analysis import blocks

    T = 100
    rng = np.random.default_rng(3)
    pos = np.cumsum(rng.normal(scale=0.3, size=(T, 3, 2)), axis=0) + [0.0, 10.0]
    ref = pos + rng.normal(scale=0.2, size=(T, 3, 2))
    obstacle = np.stack([np.zeros(T), 10.0 - 5.0 * np.arange(T) * 0.01], axis=1)
    two_ugvs = [AGENTS[0], {**AGENTS[1], "kind": "ugv"}, AGENTS[2]]  # two diff-drive headings to unwrap
    result = _result(pos, ref, obstacle, two_ugvs)
    result.trajectory.u_qp[:] = rng.normal(scale=3.0, size=(T, 3, 2))  # some clipped, rates everywhere
    result.trajectory.inputs[:] = np.clip(result.trajectory.u_qp, -3.0, 3.0)
    result.trajectory.attitudes[:] = rng.normal(scale=0.2, size=(T, 3, 2))
    # every agent turning, by more than pi a step now and then (the unwrap must see it)
    heading = np.cumsum(rng.normal(scale=1.5, size=(T, 3)), axis=0)
    tilt = rng.normal(scale=0.1, size=(T, 3, 2))
    result.trajectory.body_quaternions[:] = _quaternions(heading, tilt)
    one_pass = compute_metrics(result)
    assert blocks.blocks(T, 3) == [slice(0, T)]  # the default: one block at this size
    monkeypatch.setattr(blocks, "BLOCK_ELEMENTS", 7)  # blocks of 2 steps, or of one agent
    assert len(blocks.blocks(T, 3)) == 50
    blocked = compute_metrics(result)
    assert blocked == one_pass
    req = one_pass["requirements"]
    assert req["yaw_rate_reached"] > np.pi / 0.01 * 0.5 and req["tilt_reached"] > 0.3  # not None, not 0
    # precondition, not the feature: the data clips and collides, so the counts compared above are not zeros
    assert one_pass["input_clipped_steps_total"] > 0 and one_pass["safety_violations"] > 0


def _quaternions(yaw: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z): a heading ``yaw`` [rad] after small rotations ``tilt``."""
    half = np.concatenate([tilt, yaw[..., None]], axis=-1) / 2
    c, s = np.cos(half), np.sin(half)
    cx, cy, cz, sx, sy, sz = c[..., 0], c[..., 1], c[..., 2], s[..., 0], s[..., 1], s[..., 2]
    return np.stack([cz * cy * cx + sz * sy * sx, cz * cy * sx - sz * sy * cx,
                     cz * sy * cx + sz * cy * sx, sz * cy * cx - cz * sy * sx], axis=-1)  # fmt: skip


def test_requirements_name_every_relaxed_one_and_what_was_reached() -> None:
    """metrics.json's ``requirements``: the required distances are the scene's; each requirement relaxed
    from the defaults gets a line (none for the defaults); the largest tilt reached is the pitch and roll
    hinges' largest |angle| in MuJoCo's recorded qpos."""
    from hmas_mj.analysis.requirements import relaxed
    from hmas_mj.sim.runner import Simulation

    assert relaxed(make_scenario()) == []
    loose = make_scenario(
        controller={
            "obstacle_margin": 0.0,
            "tilt_limit": False,
            "safe_distance_agents": 1.0,
            "backup_gate": "off",
        },
        sensing={"noise_std": 0.1, "range": 0.5, "robust": False},
    )
    lines = relaxed(loose)
    for want in ("controller.obstacle_margin 0 < default 2.5", "controller.tilt_limit false (default true)",
                 "controller.safe_distance_agents 1 < default 2", "controller.backup_gate 'off' (default 'always')",
                 "sensing.robust false (default true)", "sensing.range 0.5 < controller.sensing_radius 25"):  # fmt: skip
        assert any(line.startswith(want) for line in lines), (want, lines)
    assert len(lines) == 6
    uavs = [{"name": "a", "kind": "uav", "initial_position": [2.0, 13.5]},
            {"name": "b", "kind": "uav", "initial_position": [-2.0, 12.0]}]  # fmt: skip
    sc = make_scenario(uavs, controller={"tilt_limit": False})
    result = Simulation(sc).run()
    m = compute_metrics(result)
    req = m["requirements"]
    assert req["distances"]["uav_uav"] == [sc.controller.safe_distance_agents] * 2
    assert req["distances"]["ugv_ugv"] is None and req["relaxed"] == [
        "controller.tilt_limit false (default true)"
    ]
    model = result.scene.model
    adr = [model.jnt_qposadr[model.joint(f"{n}/{j}").id] for n in ("a", "b") for j in ("pitch", "roll")]
    qpos = result.trajectory.arrays()["qpos"][:, adr]
    assert (
        req["tilt_reached"] == pytest.approx(float(np.abs(qpos).max()), rel=1e-6)
        and req["tilt_reached"] > 0.05
    )
