"""hmas_mj.env: a scenario as a dm_env environment, checked with dm_env's own test mixin."""

from __future__ import annotations

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils

from conftest import PAPER
from hmas_mj.env import FormationEnv, make
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

SHORT = ["run.duration=0.2", "run.eval_window=[0.0,0.2]", "output.rrd=false"]  # 20 control steps


class FormationEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self) -> FormationEnv:
        return make(PAPER, SHORT)

    def make_action_sequence(self):  # noqa: ANN201 - long enough to end an episode (20 steps) and start again
        for _ in range(45):
            yield self.make_action()


def test_actions_replay_a_run_bit_for_bit() -> None:
    """Fed the QP controller's own outputs, the environment moves the team exactly as the run did: the
    action replaces the controller phase and nothing else."""
    over = ["run.duration=2", "run.eval_window=[0.0,2.0]", "output.rrd=false"]
    tr = Simulation(load_scenario(PAPER, over)).run().trajectory.arrays()
    env = make(PAPER, over)
    ts = env.reset()
    for k in range(tr["u_qp"].shape[0]):
        ts = env.step({n: tr["u_qp"][k, i] for i, n in enumerate(env.names)})
    assert ts.last()
    mine = env._sim.trajectory.arrays()
    assert np.array_equal(mine["positions"], tr["positions"]) and np.array_equal(mine["inputs"], tr["inputs"])
    # and the observation is the state after the last step, as the trajectory's reference rule gives it
    ref = ts.observation["uav1"]["reference"]
    assert np.allclose(ref, env._sim.eta[:2] + env._sim.f[0], atol=0)


def test_the_reward_is_minus_the_squared_formation_error_and_optional() -> None:
    """Against an oracle apart from the env's code: the output points where MuJoCo puts their sites
    (``site_xpos``: a UAV's centre, a UGV's look-ahead point) and the references in closed form, the
    leader (b sin(w t), b cos(w t)) plus f_i = b^f (sin(w^f t + theta_i), cos(w^f t + theta_i)) of the
    paper scenario (b = 10 m, b^f = 3.5 m, w = w^f = 0.07 rad/s, phases 0, 0, 2 pi / 3, ...)."""
    env = make(PAPER, SHORT)
    env.reset()
    ts = env.step({n: np.zeros(2) for n in env.names})
    sim = env._sim
    t, w = sim.data.time, 0.07
    sites = [sim.model.site(f"{n}/center" if n.startswith("uav") else f"{n}/lookahead").id for n in env.names]
    p = sim.data.site_xpos[sites, :2]
    theta = np.repeat([0.0, 2 * np.pi / 3, 4 * np.pi / 3], 2)
    ref = 10.0 * np.array([np.sin(w * t), np.cos(w * t)]) + 3.5 * np.stack(
        [np.sin(w * t + theta), np.cos(w * t + theta)], axis=1
    )
    assert t == pytest.approx(0.01) and np.abs(p - ref).max() > 0.1  # a step in, the team is off its targets
    assert ts.reward == pytest.approx(-np.sum((p - ref) ** 2), rel=1e-9)
    quiet = make(PAPER, SHORT, reward=None)
    quiet.reset()
    assert quiet.step({n: np.zeros(2) for n in quiet.names}).reward == 0.0
    with pytest.raises(ValueError, match="reward: expected one of"):
        make(PAPER, SHORT, reward="speed")


def test_reset_with_a_seed_reseeds_the_run_and_keeps_it() -> None:
    """``reset(seed=N)`` is the run with ``run.seed = N`` (here the observer's initial errors differ), the
    same seed gives the same episode bit for bit, and later plain resets keep it."""
    env = make(PAPER, SHORT)
    zero = {n: np.zeros(2) for n in env.names}

    def first_estimates(ts: object) -> np.ndarray:
        return np.array([o["leader_estimate"] for o in ts.observation.values()])

    a = first_estimates(env.reset(seed=1))
    b = first_estimates(env.reset(seed=2))
    assert not np.array_equal(a, b)
    again = first_estimates(env.reset(seed=1))
    np.testing.assert_array_equal(a, again)
    assert env.scenario.run.seed == 1
    np.testing.assert_array_equal(first_estimates(env.reset()), a)  # the seed stays
    # the same as the scenario run with that seed from the file
    other = make(PAPER, [*SHORT, "run.seed=1"])
    np.testing.assert_array_equal(first_estimates(other.reset()), a)
    assert env.step(zero).reward == other.step(zero).reward
    from hmas_mj.env import FormationEnv
    from hmas_mj.loading import load_scenario

    built = FormationEnv(load_scenario(PAPER, SHORT))  # from a Scenario object: run.seed replaced
    np.testing.assert_array_equal(first_estimates(built.reset(seed=1)), a)
    with pytest.raises(ValueError, match="seed: expected a whole number"):
        env.reset(seed=-1)
