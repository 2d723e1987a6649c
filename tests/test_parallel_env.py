"""The PettingZoo parallel adapter (hmas_mj/parallel_env.py), checked with PettingZoo's own API test, and
the neighbour and obstacle observations it shares with the dm_env, against MuJoCo's own quantities."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo", reason="the pettingzoo extra is part of the test install")
from pettingzoo.test import parallel_api_test  # noqa: E402

from conftest import ROOT  # noqa: E402
from hmas_mj.env import make  # noqa: E402
from hmas_mj.parallel_env import parallel_env  # noqa: E402

CROSSING = ROOT / "scenarios" / "obstacle_low_speed_crossing.toml"
SHORT = ["run.duration=1", "run.eval_window=[0.0,1.0]", "output.rrd=false"]


def test_pettingzoos_own_parallel_api_test_passes() -> None:
    parallel_api_test(parallel_env(CROSSING, SHORT), num_cycles=150)


def test_the_agents_rewards_add_up_to_the_dm_env_team_reward_and_the_episode_ends() -> None:
    par, team = parallel_env(CROSSING, SHORT), make(CROSSING, SHORT)
    par.reset(seed=2)
    team.reset(seed=2)
    for n in par.possible_agents:
        par.action_space(n).seed(0)
    steps = 0
    while par.agents:
        acts = {n: 0.3 * par.action_space(n).sample() for n in par.agents}
        _, rewards, terms, truncs, _ = par.step(acts)
        ts = team.step(acts)
        assert sum(rewards.values()) == pytest.approx(ts.reward, rel=1e-12)
        steps += 1
    assert steps == 100 and all(truncs.values()) and not any(terms.values())
    with pytest.raises(RuntimeError, match="call reset"):
        par.step({})


def test_neighbour_and_obstacle_observations_are_what_mujoco_holds() -> None:
    """(p_j - p_i, v_j - v_i) from the sites MuJoCo places (site_xpos) and, for the obstacle, its mocap body."""
    env = make(CROSSING, SHORT)
    env.reset()
    for _ in range(5):
        ts = env.step({n: np.full(2, 0.5) for n in env.names})
    sim = env._sim
    sites = [sim.model.site(f"{n}/center" if n.startswith("uav") else f"{n}/lookahead").id for n in env.names]
    p = sim.data.site_xpos[sites, :2]
    obstacle = sim.data.mocap_pos[sim.scene.obstacle_mocap][:, :2]
    for i, name in enumerate(env.names):
        o = ts.observation[name]
        others = [j for j in range(len(env.names)) if j != i]
        assert np.allclose(o["neighbours"][:, :2], p[others] - p[i], atol=1e-9)
        assert np.allclose(o["obstacles"][:, :2], obstacle - p[i], atol=1e-9)
    # velocities: finite differences of the same sites over one more step
    before = p.copy()
    ts = env.step({n: np.full(2, 0.5) for n in env.names})
    p1 = sim.data.site_xpos[sites, :2]
    v_fd = (p1 - before) / sim.scenario.run.control_dt
    rel = ts.observation["ugv2"]["neighbours"][:, 2:]
    i = env.names.index("ugv2")
    others = [j for j in range(len(env.names)) if j != i]
    assert np.allclose(rel, v_fd[others] - v_fd[i], atol=0.05)  # one-step difference of a smooth motion
    assert env.observation_spec()["ugv2"]["obstacles"].shape == (1, 4)
