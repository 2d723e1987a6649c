"""hmas-mj: a MuJoCo testbed for secure, collision-free time-varying formation control of UAV/UGV teams.

The public API (imported on first use, so ``import hmas_mj`` stays light)::

    import hmas_mj
    sc = hmas_mj.load_scenario("scenarios/paper_formation.toml", ["run.duration=20"])  # or parse_scenario(d)
    sim = hmas_mj.Simulation(sc)             # scene, design, observer, channel, controller
    sim.add_hook("after_control", fn)        # fn(sim, snap) around any phase (Simulation.HOOKS)
    result = sim.run()                       # or sim.step() k times; result.trajectory.arrays()
    metrics = hmas_mj.compute_metrics(result)
    hmas_mj.write_outputs(Path("runs/api"), result, metrics)   # the folder `hmas-mj run` writes

A plug-in controller is any class built as ``Name(scenario, plant)`` (``plant``: the scene as plain arrays,
:class:`hmas_mj.control.platform.Plant`) with the :class:`Controller` protocol's ``compute``; name it in a
scenario as ``controller.kind = "package.module:Name"`` (``examples/centralised_barrier.py``). Mask schemes
(:class:`MaskScheme`, built from a :class:`MaskContext`) and attackers (:class:`Attacker`, built from
:class:`PublicKnowledge`) plug in the same way; each takes parameters of its own from its scenario by
declaring a ``Params`` dataclass of :func:`key` fields (:func:`plugin_params`; docs/howto/plugins.md).
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import TYPE_CHECKING, Any


def _headless_gl() -> None:
    """MuJoCo and dm_control pick their GL backend at import time. On Linux with no display, offscreen
    EGL is the one that works (with Mesa's software EGL, or on a GPU), so it is chosen there; a backend
    the user chose, a display (X11 or Wayland) and macOS / Windows (whose default is the only one that
    works) leave the environment as it was."""
    env = os.environ
    if "MUJOCO_GL" in env or not sys.platform.startswith("linux"):
        return
    if env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"):
        return
    env["MUJOCO_GL"] = "egl"


_headless_gl()

__version__ = "0.1.0"

# name -> the module that defines it
_API = {
    "load_scenario": "hmas_mj.loading",
    "parse_scenario": "hmas_mj.loading",
    "Scenario": "hmas_mj.config.scenario",
    "Simulation": "hmas_mj.sim.runner",
    "RunResult": "hmas_mj.sim.trajectory",
    "StepSnapshot": "hmas_mj.sim.trajectory",
    "Trajectory": "hmas_mj.sim.trajectory",
    "Plant": "hmas_mj.control.platform",
    "PlatformSpec": "hmas_mj.control.platform",
    "compute_metrics": "hmas_mj.analysis.metrics",
    "write_outputs": "hmas_mj.outputs",
    "Controller": "hmas_mj.control.interface",
    "ControlRecord": "hmas_mj.control.interface",
    "Sensing": "hmas_mj.control.interface",
    "MaskScheme": "hmas_mj.cyber.masks",
    "MaskContext": "hmas_mj.cyber.masks",
    "Attacker": "hmas_mj.cyber.eavesdroppers",
    "PublicKnowledge": "hmas_mj.cyber.eavesdroppers",
    "plugin_params": "hmas_mj.config.plugins",
    "key": "hmas_mj.config.fields",
    "HmasError": "hmas_mj.errors",
    "ScenarioError": "hmas_mj.errors",
}
__all__ = [
    "Attacker",
    "ControlRecord",
    "Controller",
    "HmasError",
    "MaskContext",
    "MaskScheme",
    "PlatformSpec",
    "Plant",
    "PublicKnowledge",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "Sensing",
    "Simulation",
    "StepSnapshot",
    "Trajectory",
    "compute_metrics",
    "key",
    "load_scenario",
    "parse_scenario",
    "plugin_params",
    "write_outputs",
]

if TYPE_CHECKING:
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.config.scenario import Scenario
    from hmas_mj.control.interface import Controller, ControlRecord, Sensing
    from hmas_mj.control.platform import Plant, PlatformSpec
    from hmas_mj.errors import HmasError, ScenarioError
    from hmas_mj.loading import load_scenario, parse_scenario
    from hmas_mj.outputs import write_outputs
    from hmas_mj.sim.runner import Simulation
    from hmas_mj.sim.trajectory import RunResult, StepSnapshot, Trajectory
    from hmas_mj.config.fields import key
    from hmas_mj.config.plugins import plugin_params
    from hmas_mj.cyber.eavesdroppers import Attacker, PublicKnowledge
    from hmas_mj.cyber.masks import MaskContext, MaskScheme


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'hmas_mj' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
