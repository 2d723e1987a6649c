"""Disturbances (``[disturbances]``, off by default; docs/plants.md): wind on the UAVs, floor friction.

Wind is a force field [N] on every UAV's body, steady plus gusts:

    F(p, t) = F_steady + sum_k a_k sin(kappa_k . p - omega_k t + phi_k)

with ``gust_modes`` plane waves drawn once from the run's seed: directions kappa_k / |kappa_k| uniform,
wavelengths around ``gust_length``, periods around ``gust_period``, force directions a_k / |a_k|
uniform, and amplitudes scaled so the gust part's RMS per axis is ``gust_force``. Nearby UAVs feel
correlated gusts, distant ones independent ones; the field is evaluated at each UAV's position once per
control step and held over its physics steps (``xfrc_applied``, a world-frame force at the body's centre
of mass, on either UAV plant). Floor friction (``floor_friction``) is the tyre-floor sliding friction,
set on both geoms when the scene is composed (MuJoCo takes the larger of the two), which sets how much
the diff-drive UGVs' tyres can grip before they slip.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from hmas_mj.config.scenario import DisturbanceConfig, Scenario


class Wind:
    """The seeded wind force field on a scene's UAVs."""

    def __init__(
        self,
        cfg: DisturbanceConfig,
        model: mujoco.MjModel,
        uav_names: Sequence[str],
        rng: np.random.Generator,
    ):
        self.steady = np.asarray(cfg.wind_force, float)
        self.bodies = np.array([model.body(f"{n}/body").id for n in uav_names], dtype=int)
        m = cfg.gust_modes if cfg.gust_force > 0 else 0
        heading = rng.uniform(0.0, 2 * np.pi, m)
        wavelength = cfg.gust_length * rng.uniform(0.5, 1.5, m)  # [m]
        period = cfg.gust_period * rng.uniform(0.5, 1.5, m)  # [s]
        self.kappa = (2 * np.pi / wavelength)[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        self.omega = 2 * np.pi / period
        self.phase = rng.uniform(0.0, 2 * np.pi, m)
        force_dir = rng.uniform(0.0, 2 * np.pi, m)
        # each mode's sine has RMS a / sqrt(2) along its direction; over m modes with uniform directions the
        # per-axis RMS is a sqrt(m) / 2, so a = 2 gust_force / sqrt(m) gives gust_force per axis
        amp = 2 * cfg.gust_force / np.sqrt(max(m, 1))
        self.amplitude = amp * np.stack([np.cos(force_dir), np.sin(force_dir)], axis=1)  # (m, 2) [N]
        self.active = bool(self.bodies.size) and (bool(self.steady.any()) or m > 0)

    @classmethod
    def for_scene(cls, scenario: Scenario, model: mujoco.MjModel, rng: np.random.Generator) -> Wind:
        """The scenario's wind on its UAVs."""
        return cls(scenario.disturbances, model, [a.name for a in scenario.agents if a.kind == "uav"], rng)

    def force(self, p: np.ndarray, t: float) -> np.ndarray:
        """(n, 2) horizontal force [N] at UAV positions p (n, 2) [m] and time t [s]."""
        wave = np.sin(p @ self.kappa.T - self.omega * t + self.phase)  # (n, m)
        return self.steady + wave @ self.amplitude

    def apply(self, data: mujoco.MjData, t: float) -> None:
        """Set this control step's wind on every UAV body (held over the physics steps)."""
        if not self.active:
            return
        data.xfrc_applied[self.bodies, :2] = self.force(data.xpos[self.bodies, :2], t)
