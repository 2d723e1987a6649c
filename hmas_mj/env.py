"""A scenario as a :class:`dm_env.Environment`, for learning-based controllers and dm_control users.

One ``step(action)`` is one control step of the scenario's run loop with the controller phase replaced by
the action: every other phase (the comms layer and the distributed observer, the platforms' actuation and
clipping, MuJoCo's physics, the recording) runs as in ``hmas-mj run``. An episode is the scenario's
duration; ``reset()`` starts the run again from its initial state (same seed, same initial estimates);
``reset(seed=N)`` starts it with ``run.seed = N`` (the observer's initial errors, sensing noise, packet
loss, gusts; from a scenario file, its ``[encounters]`` are drawn again as ``--set run.seed=N`` would), and
later resets keep that seed.

Specs (per agent, keyed by agent name):

- action: ``BoundedArray((2,), float64, -limit, limit)``: a UAV's normalised torques (u^x, u^y), a UGV's
  point acceleration [m/s^2]; the limit is what the platform applies (a diff-drive UGV's 2.7 m/s^2, not
  the scenario's 15). Values beyond it are clipped by the platform, as for any controller.
- observation: ``state`` the platform's linear state (a UAV's (p, v, theta, theta') (8,), a UGV's (p, v)
  (4,), [m], [m/s], [rad], [rad/s]); ``reference`` (2,) its formation target eta_p + f_i [m], true (the
  task); ``leader_estimate`` (4,) its distributed observer's eta^_i (what the paper's controller uses);
  ``neighbours`` (N - 1, 4) every other agent, in the scenario's order, as (p_j - p_i, v_j - v_i) [m, m/s]
  of the output points (both layers: a UAV flies above the UGVs, so only same-layer rows are a collision
  risk); ``obstacles`` (K, 4) every obstacle as (p_o - p_i, v_o - v_i) [m, m/s] in the plane. Both are the
  truth after the step (what exact sensing gives; ``[sensing]`` noise and latency act on the controller
  phase this environment replaces).
- reward (``reward="formation"``, the default): minus the sum over agents of the squared distance [m^2]
  from output point to reference after the step; ``reward=None``: always 0. Discount 1; an episode that
  ends because the state became non-finite ends with discount 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import dm_env
import numpy as np
from dm_env import specs

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.controller import ControlRecord, Sensing
from hmas_mj.errors import NonFiniteError
from hmas_mj.loading import load_scenario
from hmas_mj.sim.obstacles import obstacle_derivatives
from hmas_mj.sim.runner import Simulation
from hmas_mj.sim.scene import build_scene
from hmas_mj.sim.trajectory import StepSnapshot

REWARDS = ("formation", None)


class _ActionController:
    """Stands in for the controller: returns the action the environment was given for this step."""

    def __init__(self, n: int) -> None:
        self.action = np.zeros((n, 2))

    def compute(
        self, sense: Sensing, zeta_hat: np.ndarray, eps: np.ndarray
    ) -> tuple[np.ndarray, ControlRecord]:
        u = self.action.copy()
        return u, ControlRecord.start(u, status=-1, offset=np.zeros_like(u))


class FormationEnv(dm_env.Environment):
    """The scenario ``scenario`` (a :class:`Scenario`, or a file with ``overrides``) as an environment."""

    def __init__(
        self,
        scenario: Scenario | str | Path,
        overrides: Sequence[str] = (),
        reward: str | None = "formation",
    ) -> None:
        if reward not in REWARDS:
            raise ValueError(f"reward: expected one of {REWARDS}, got {reward!r}")
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)
        self._source = None if isinstance(scenario, Scenario) else (scenario, tuple(overrides))
        self.reward_kind = reward
        self._scene = build_scene(self.scenario)  # compiled once; every reset gets fresh MjData
        self.names = list(self.scenario.agent_names)
        self._sim: Simulation | None = None
        self._done = True
        sim = self._new_sim()
        self._limits = sim.effective_input_limits()
        self._state_dims = {
            self.names[i]: int(x.shape[1])
            for g, x in zip(sim.groups, self._states(sim), strict=True)
            for i in g.indices
        }

    # ---- dm_env.Environment ------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> dm_env.TimeStep:
        """A new episode from the initial state; ``seed``: with ``run.seed`` set to it (module docstring)."""
        if seed is not None:
            self._reseed(seed)
        self._sim = self._new_sim()
        self._done = False
        return dm_env.restart(self._observation())

    def step(self, action: dict[str, np.ndarray]) -> dm_env.TimeStep:
        if self._done or self._sim is None:
            return self.reset()
        sim = self._sim
        self._ctrl.action = np.array([np.asarray(action[n], dtype=float).reshape(2) for n in self.names])
        try:
            sim.step()
        except NonFiniteError:
            self._done = True
            lost = -np.inf if self.reward_kind else 0.0
            return dm_env.termination(reward=lost, observation=self._observation())
        obs, reward = self._observation(), self._reward()
        if sim.k >= self.scenario.run.n_steps:
            self._done = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self) -> dict[str, dict[str, specs.Array]]:
        return {
            n: {
                "state": specs.Array((self._state_dims[n],), np.float64, name=f"{n}/state"),
                "reference": specs.Array((2,), np.float64, name=f"{n}/reference"),
                "leader_estimate": specs.Array((4,), np.float64, name=f"{n}/leader_estimate"),
                "neighbours": specs.Array((len(self.names) - 1, 4), np.float64, name=f"{n}/neighbours"),
                "obstacles": specs.Array((len(self.scenario.obstacles), 4), np.float64, name=f"{n}/obstacles"),
            }
            for n in self.names
        }

    def action_spec(self) -> dict[str, specs.BoundedArray]:
        return {
            n: specs.BoundedArray((2,), np.float64, -self._limits[i], self._limits[i], name=n)
            for i, n in enumerate(self.names)
        }

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, name="reward")

    # ---- internals ---------------------------------------------------------------------------------

    def _reseed(self, seed: int) -> None:
        import dataclasses

        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: expected a whole number >= 0, got {seed!r}")
        if self._source is not None:  # from the file, as `--set run.seed=N` gives it
            path, overrides = self._source
            scenario = load_scenario(path, [*overrides, f"run.seed={int(seed)}"])
        else:
            run = dataclasses.replace(self.scenario.run, seed=int(seed))
            scenario = dataclasses.replace(self.scenario, run=run)
        if scenario.obstacles != self.scenario.obstacles:  # a new draw of encounters: its own scene
            self._scene = build_scene(scenario)
        self.scenario = scenario

    def _new_sim(self) -> Simulation:
        sim = Simulation(self.scenario, scene=self._scene)
        self._ctrl = _ActionController(len(self.names))
        sim.controller = self._ctrl
        self._estimates = np.broadcast_to(sim.eta, (len(self.names), 4)).copy()
        if hasattr(sim.observer, "eta_hat"):
            self._estimates = np.array(sim.observer.eta_hat, dtype=float)
        sim.add_hook("after_observe", self._keep_estimates)
        return sim

    def _keep_estimates(self, sim: Simulation, snap: StepSnapshot) -> None:
        self._estimates = np.array(snap.estimates, dtype=float)

    @staticmethod
    def _states(sim: Simulation) -> list[np.ndarray]:
        return [g.read(sim.data) for g in sim.groups]

    def _references(self) -> np.ndarray:
        sim = self._sim
        assert sim is not None
        return sim.eta[:2] + sim.f

    def _observation(self) -> dict[str, dict[str, np.ndarray]]:
        sim = self._sim
        assert sim is not None
        out: dict[str, dict[str, np.ndarray]] = {}
        refs = self._references()
        n = len(self.names)
        pv = np.empty((n, 4))  # every agent's output point (p, v) in the plane
        for g in sim.groups:
            pv[g.indices, :2] = g.positions(sim.data)[:, :2]
            pv[g.indices, 2:] = g.velocities(sim.data)[:, :2]
        obs = np.zeros((len(self.scenario.obstacles), 4))  # (K, 4) (p, v) of the obstacles now
        if obs.shape[0]:
            moving = obstacle_derivatives(self.scenario.obstacles, sim.k * self.scenario.run.control_dt)
            obs[:, :2], obs[:, 2:] = moving[:, 0], moving[:, 1]
        others = ~np.eye(n, dtype=bool)
        for g, x in zip(sim.groups, self._states(sim), strict=True):
            for row, i in enumerate(g.indices):
                out[self.names[i]] = {
                    "state": np.array(x[row], dtype=np.float64),
                    "reference": np.array(refs[i], dtype=np.float64),
                    "leader_estimate": np.array(self._estimates[i], dtype=np.float64),
                    "neighbours": pv[others[i]] - pv[i],
                    "obstacles": obs - pv[i],
                }
        return out

    def _reward(self) -> float:
        if self.reward_kind is None:
            return 0.0
        sim = self._sim
        assert sim is not None
        p = np.empty((len(self.names), 2))
        for g in sim.groups:
            p[g.indices] = g.positions(sim.data)[:, :2]
        return float(-np.sum((p - self._references()) ** 2))


def make(path: str | Path, overrides: Sequence[str] = (), **kwargs: Any) -> FormationEnv:
    """``FormationEnv(path, overrides, **kwargs)``: the usual entry point."""
    return FormationEnv(path, overrides, **kwargs)
