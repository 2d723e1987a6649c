"""Imperfect obstacle sensing (issue 17, item 3): the Kalman filter against closed forms and a synthetic
track, and the barrier inflation it feeds the rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from conftest import make_scenario
from hmas_mj.config.scenario import SensingConfig
from hmas_mj.errors import ScenarioError
from hmas_mj.sim.obstacle_sensing import UNSEEN, ObstacleFilter, kinematic_model
from hmas_mj.sim.runner import Simulation


@pytest.mark.parametrize("order", [2, 3])
def test_discretisation_is_van_loans(order: int) -> None:
    dt, q = 0.05, 0.7
    A = np.diag(np.ones(order - 1), 1)
    G = np.zeros((order, 1))
    G[-1] = 1.0
    M = np.block([[-A, G @ G.T * q], [np.zeros((order, order)), A.T]]) * dt
    E = expm(M)
    F_ref = E[order:, order:].T
    Q_ref = F_ref @ E[:order, order:]
    F, Q = kinematic_model(order, dt, q)
    np.testing.assert_allclose(F, F_ref, atol=1e-14)
    np.testing.assert_allclose(Q, Q_ref, rtol=1e-10, atol=1e-16)


def _track(cfg: SensingConfig, motion, seconds: float = 20.0, dt: float = 0.01):  # noqa: ANN001, ANN202
    f = ObstacleFilter(cfg, 1, dt, np.random.default_rng(4))
    t = np.arange(round(seconds / dt)) * dt
    out = []
    for tk in t:
        p, v = motion(tk)
        est, grow = f.step(p[None], np.zeros((1, 2)))
        out.append((p, v, est[0, 0], est[0, 1], f.sigma[0], grow[0]))
    return t, out


def test_filter_converges_on_a_straight_track_with_noise_and_latency() -> None:
    cfg = SensingConfig(noise_std=0.1, latency=0.05, filter="cv", process_noise=1.0)
    t, out = _track(cfg, lambda tk: (np.array([2.0 * tk - 5.0, 0.5 * tk]), np.array([2.0, 0.5])))
    late = t > 10.0
    pos_err = np.array([o[2] - o[0] for o in out])[late]
    vel_err = np.array([o[3] - o[1] for o in out])[late]
    sigma = np.array([o[4] for o in out])[late]
    assert np.sqrt(np.mean(pos_err**2)) < 0.06  # under the 0.1 m measurement noise, after the 50 ms lag
    assert np.sqrt(np.mean(vel_err**2)) < 0.3
    # the covariance is honest: about 95% of the per-axis errors within 2 sigma
    inside = np.mean(np.abs(pos_err) <= 2 * sigma[:, None])
    assert 0.85 < inside <= 1.0
    assert np.allclose([o[5] for o in out][-1], 2.0 * out[-1][4])  # inflation = margin_sigmas * sigma


def test_constant_acceleration_filter_follows_a_circle() -> None:
    cfg = SensingConfig(noise_std=0.1, latency=0.05, filter="ca", process_noise=2.0)
    w, r = 0.5, 6.0
    t, out = _track(cfg, lambda tk: (r * np.array([np.cos(w * tk), np.sin(w * tk)]),
                                      r * w * np.array([-np.sin(w * tk), np.cos(w * tk)])))  # fmt: skip
    err = np.linalg.norm(np.array([o[2] - o[0] for o in out])[t > 10.0], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.08


def test_an_obstacle_out_of_range_is_unseen_until_measured() -> None:
    f = ObstacleFilter(SensingConfig(noise_std=0.1, range=10.0), 2, 0.01, np.random.default_rng(0))
    truth = np.array([[5.0, 0.0], [50.0, 0.0]])
    est, grow = f.step(truth, np.zeros((1, 2)))
    assert abs(est[0, 0, 0] - 5.0) < 0.5 and est[1, 0, 0] == UNSEEN and grow[1] == 0.0
    est, _ = f.step(np.array([[5.0, 0.0], [9.0, 0.0]]), np.zeros((1, 2)))
    assert abs(est[1, 0, 0] - 9.0) < 0.5  # now in range: a track starts


def test_latency_must_be_whole_control_steps() -> None:
    with pytest.raises(ScenarioError, match=r"sensing\.latency: 0\.015 s is not a whole number"):
        ObstacleFilter(SensingConfig(latency=0.015), 1, 0.01, np.random.default_rng(0))


def test_the_barrier_grows_by_the_inflation_the_filter_reports() -> None:
    """Same seed, same estimate: the UAV's obstacle row h = |dp|^2 - D^2 differs by exactly
    (D + k sigma)^2 - D^2 between margin_sigmas = 0 and 3."""
    uav = {"name": "a", "kind": "uav", "initial_position": [0.0, 13.5]}
    obstacle = {
        "name": "o",
        "layer": "air",
        "radius": 1.0,
        "motion": {"kind": "static", "position": [8.0, 13.5]},
    }

    def step(k: float) -> tuple[float, float, float]:
        sc = make_scenario(
            [uav],
            obstacles=[obstacle],
            # (robust off: its velocity margin would move the agent differently under k = 0 and 3)
            sensing={"noise_std": 0.1, "margin_sigmas": k, "robust": False},
            run={"duration": 1.0, "eval_window": [0.0, 1.0]},
        )
        sim = Simulation(sc)
        for _ in range(20):
            sim.step()
        D = sim.scene.obstacle_safe_distances[0, 0] + sc.controller.barrier_buffer
        return float(sim.trajectory.barrier_min_h[19, 0]), float(sim.obstacle_filter.sigma[0]), D

    h0, sigma, D = step(0.0)
    h3, sigma3, _ = step(3.0)
    assert sigma == sigma3 > 0
    assert h0 - h3 == pytest.approx((D + 3 * sigma) ** 2 - D**2, rel=1e-9)


def test_an_agent_is_measured_by_the_others_only() -> None:
    """neighbours = "measured": within range of another agent a track starts; a lone agent (only itself
    within range) is never measured."""
    cfg = SensingConfig(noise_std=0.1, range=5.0, neighbours="measured")
    f = ObstacleFilter(cfg, 3, 0.01, np.random.default_rng(0), of_agents=True)
    agents = np.array([[0.0, 0.0], [3.0, 0.0], [20.0, 0.0]])
    for _ in range(10):
        est, _ = f.step(agents, agents)
    assert f.started.tolist() == [True, True, False]
    assert np.all(est[2, 0] == UNSEEN)
    assert np.all(np.abs(est[:2, 0] - agents[:2]) < 0.5)


def test_measured_neighbours_feed_the_pair_rows() -> None:
    """Each UAV's pair row is h = |p_i - p^_j|^2 - (D + k sigma_j)^2 with the track's estimate p^_j and its
    sigma, and its own exact position p_i; with the neighbours broadcast it is |p_i - p_j|^2 - D^2."""
    uavs = [
        {"name": "a", "kind": "uav", "initial_position": [0.0, 0.0]},
        {"name": "b", "kind": "uav", "initial_position": [4.0, 0.0]},
    ]
    k_sigma = 2.0
    sc = make_scenario(
        uavs,
        sensing={"noise_std": 0.3, "latency": 0.05, "neighbours": "measured", "margin_sigmas": k_sigma},
        run={"duration": 1.0, "eval_window": [0.0, 1.0]},
    )
    sim = Simulation(sc)
    D = sim.scene.safe_distances[0, 1] + sc.controller.barrier_buffer
    assert sim.neighbour_filter is not None
    gaps = []
    for k in range(30):
        sim.step()
        est, sigma = sim.neighbour_filter.estimate, sim.neighbour_filter.sigma
        p = sim.trajectory.positions[k, :, :2]
        for i, j in ((0, 1), (1, 0)):
            if sim.neighbour_filter.started[j]:
                expect = np.sum((p[i] - est[j, 0]) ** 2) - (D + k_sigma * sigma[j]) ** 2
                assert sim.trajectory.barrier_min_h[k, i] == pytest.approx(expect, rel=1e-9)
                gaps.append(abs(expect - (np.sum((p[i] - p[j]) ** 2) - D**2)))
            else:  # the first measurement has not arrived (latency): no track, no row
                assert sim.trajectory.barrier_min_h[k, i] == np.inf
    assert len(gaps) >= 40
    assert max(gaps) > 0.1  # the estimate differs from the truth enough that using the truth would fail


def test_broadcast_neighbours_are_not_filtered() -> None:
    sc = make_scenario(
        [
            {"name": "a", "kind": "uav", "initial_position": [0.0, 0.0]},
            {"name": "b", "kind": "uav", "initial_position": [4.0, 0.0]},
        ],
        sensing={"noise_std": 0.3},
    )
    assert Simulation(sc).neighbour_filter is None


def test_a_neighbour_not_measured_gives_no_row() -> None:
    """Two UAVs 10 m apart, within the 25 m sensing radius but beyond sensing.range = 5 m: measured, neither
    has a track of the other, so neither gets a pair row (h = inf); broadcast, both do."""
    uavs = [
        {"name": "a", "kind": "uav", "initial_position": [0.0, 0.0]},
        {"name": "b", "kind": "uav", "initial_position": [10.0, 0.0]},
    ]

    def min_h(neighbours: str) -> np.ndarray:
        sc = make_scenario(
            uavs,
            sensing={"noise_std": 0.1, "range": 5.0, "neighbours": neighbours},
            run={"duration": 1.0, "eval_window": [0.0, 1.0]},
        )
        sim = Simulation(sc)
        for _ in range(5):
            sim.step()
        return sim.trajectory.barrier_min_h[:5]

    assert np.all(np.isinf(min_h("measured")))
    assert np.all(np.isfinite(min_h("broadcast")))


def test_measured_neighbours_with_exact_sensing_are_said_to_be_broadcast() -> None:
    from hmas_mj.loading import load_scenario

    paper = Path(__file__).resolve().parent.parent / "scenarios" / "paper_formation.toml"
    sc = load_scenario(paper, ['sensing.neighbours="measured"'])
    assert any("used as broadcast" in n for n in sc.notes)
    assert Simulation(sc).neighbour_filter is None
    assert not load_scenario(paper, ['sensing.neighbours="measured"', "sensing.noise_std=0.1"]).notes
    # the filter's own keys do nothing without imperfect sensing either, and loading says which
    sc = load_scenario(paper, ["sensing.accel_bound=2.0", "sensing.robust=false"])
    assert any(n.startswith("sensing.robust, sensing.accel_bound set with exact sensing") for n in sc.notes)
    assert not load_scenario(paper, ["sensing.accel_bound=2.0", "sensing.latency=0.05"]).notes


def test_margins_are_k_sigma_plus_what_the_acceleration_bound_adds_over_the_latency() -> None:
    """eps_p = k sigma_p + 0.5 a_max L^2 and eps_v = k sigma_v + a_max L, with the predicted covariance's
    sigmas (checked against the filter's own P propagated over the latency)."""
    cfg = SensingConfig(noise_std=0.1, latency=0.05, margin_sigmas=2.5, accel_bound=3.0)
    f = ObstacleFilter(cfg, 1, 0.01, np.random.default_rng(1))
    for k in range(300):
        est, grow = f.step(np.array([[0.01 * k, 2.0]]), np.zeros((1, 2)))
    P = f.F_ahead @ f.P[0] @ f.F_ahead.T + f.Q_ahead
    assert grow[0] == pytest.approx(2.5 * np.sqrt(P[0, 0]) + 0.5 * 3.0 * 0.05**2, rel=1e-12)
    assert f.speed_margin[0] == pytest.approx(2.5 * np.sqrt(P[1, 1]) + 3.0 * 0.05, rel=1e-12)
    off = ObstacleFilter(SensingConfig(noise_std=0.1, robust=False), 1, 0.01, np.random.default_rng(1))
    off.step(np.array([[0.0, 2.0]]), np.zeros((1, 2)))
    assert not off.speed_margin.any()  # robust off: the velocity is taken as estimated


def test_a_coasting_track_is_dropped_at_its_sigma_cap() -> None:
    """A body measured, then out of range for good: its track coasts, its sigma grows, and once sigma_p
    passes coast_sigma_max it is dropped (reported unseen, no inflation) instead of growing without
    bound; measured again, a new track starts."""
    cfg = SensingConfig(noise_std=0.1, range=10.0, coast_sigma_max=0.5)
    f = ObstacleFilter(cfg, 1, 0.01, np.random.default_rng(0))
    grows, unseen = [], []
    for k in range(1500):
        x = 5.0 if k < 100 else 30.0  # in range for 1 s, then beyond it
        est, grow = f.step(np.array([[x, 0.0]]), np.zeros((1, 2)))
        grows.append(grow[0])
        unseen.append(est[0, 0, 0] == UNSEEN)
    assert f.dropped == 1 and unseen[-1] and grows[-1] == 0.0
    assert max(grows) <= 2.0 * 0.5 + 1e-12  # k sigma never passes k * the cap
    first = unseen.index(True)
    assert first > 110  # it coasted a while first
    est, _ = f.step(np.array([[5.0, 0.0]]), np.zeros((1, 2)))
    assert abs(est[0, 0, 0] - 5.0) < 0.5  # back in range: a new track
    # without the cap (the default 1 m is far off here: 1e9) the same track coasts on, its inflation growing
    f = ObstacleFilter(SensingConfig(noise_std=0.1, range=10.0, coast_sigma_max=1e9), 1, 0.01,
                       np.random.default_rng(0))  # fmt: skip
    for k in range(1500):
        _, grow = f.step(np.array([[5.0 if k < 100 else 30.0, 0.0]]), np.zeros((1, 2)))
    assert grow[0] > 5.0 and f.dropped == 0
