"""A scenario as a PettingZoo ``ParallelEnv``: every agent acts at once, each control step.

The same episode as :class:`hmas_mj.env.FormationEnv` (one ``step`` is one control step of the run loop
with the controller phase replaced by the actions; every other phase as in ``hmas-mj run``), in
PettingZoo's parallel API: per-agent Gymnasium spaces (the dm_env specs as ``Box`` spaces: the action
bounded by the platform's applied limit, the observation a ``Dict`` of ``state``, ``reference``,
``leader_estimate``, ``neighbours`` and ``obstacles``), per-agent rewards (minus the agent's own squared
formation error [m^2]; their sum is FormationEnv's team reward), and the agents leave ``agents`` when the
episode ends (truncated at the scenario's duration; terminated, with reward -inf, if the physics state
goes non-finite). ``reset(seed=N)`` is FormationEnv's (``run.seed = N``). Needs the ``pettingzoo`` extra:
``pip install "hmas-mj[pettingzoo]"``; ``tests/test_parallel_env.py`` runs PettingZoo's own
``parallel_api_test`` on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as e:  # pragma: no cover - the extra is part of the test install
    raise ImportError('hmas_mj.parallel_env needs PettingZoo: pip install "hmas-mj[pettingzoo]"') from e

from hmas_mj.config.scenario import Scenario
from hmas_mj.env import FormationEnv


class FormationParallelEnv(ParallelEnv):
    """The scenario ``scenario`` (a :class:`Scenario`, or a file with ``overrides``) as a ParallelEnv."""

    metadata = {"name": "hmas_mj_formation_v0", "render_modes": []}

    def __init__(self, scenario: Scenario | str | Path, overrides: Sequence[str] = ()) -> None:
        self._env = FormationEnv(scenario, overrides, reward=None)
        self.possible_agents = list(self._env.names)
        self.agents: list[str] = []
        self.render_mode = None
        lim = self._env.action_spec()
        self._action_spaces = {
            n: spaces.Box(np.full(2, lim[n].minimum), np.full(2, lim[n].maximum), (2,), np.float64)
            for n in self.possible_agents
        }
        obs = self._env.observation_spec()
        self._observation_spaces = {
            n: spaces.Dict({k: spaces.Box(-np.inf, np.inf, s.shape, np.float64) for k, s in obs[n].items()})
            for n in self.possible_agents
        }

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        ts = self._env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return ts.observation, {n: {} for n in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        missing = [n for n in self.agents if n not in actions]
        if missing:
            raise ValueError(f"step(): no action for {', '.join(missing)}")
        ts = self._env.step(actions)
        obs = ts.observation
        if ts.last() and ts.discount == 0.0:  # the physics state went non-finite
            rewards = {n: -np.inf for n in self.agents}
            terminated, truncated = True, False
        else:
            rewards = self._rewards(obs)
            terminated, truncated = False, ts.last()
        terms = {n: terminated for n in self.agents}
        truncs = {n: truncated for n in self.agents}
        infos = {n: {} for n in self.agents}
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    @staticmethod
    def _rewards(obs: dict[str, dict[str, np.ndarray]]) -> dict[str, float]:
        """Minus each agent's squared distance [m^2] from its output point to its reference."""
        return {n: -float(np.sum((o["state"][:2] - o["reference"]) ** 2)) for n, o in obs.items()}


def parallel_env(path: str | Path, overrides: Sequence[str] = ()) -> FormationParallelEnv:
    """``FormationParallelEnv(path, overrides)``: PettingZoo's usual entry point name."""
    return FormationParallelEnv(path, overrides)
