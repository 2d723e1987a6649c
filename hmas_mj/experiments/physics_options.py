"""MuJoCo's options for these scenes, each measured against a fine-step reference: what it costs and what
it changes (``hmas-mj bench --physics-options``).

For each scenario and option the whole run is simulated, and reported are:

* the floor: ``mj_step`` calls per control step, timed from the run's own states (every few steps'
  integration state set back and stepped, the best of three passes: :func:`hmas_mj.experiments.bench`'s
  floor, per option);
* the changes against the reference (``physics_dt`` = 1 ms): the mean formation error and the worst
  safety margin over the evaluation window [m], and the run's unsafe steps.

Named options (the names the docs use; each is the ``--set`` override or solver change it lists):

* ``reference``: ``run.physics_dt = 0.001``, half the default step;
* ``default``: ``run.physics_dt = 0.002``, Euler, constraint islands on (MuJoCo's default);
* ``fast`` and ``fastest``: ``run.physics_dt = 0.005`` and ``0.01`` (2 and 1 substeps per control step);
* ``implicitfast`` and ``no_islands``: the default step with that integrator, or with MuJoCo's constraint
  islands off (studied, not offered: neither is faster here).

The defaults stay as they are: every golden run is recorded with them. The table in docs/performance.md is
this module's output.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.config.files import SCENARIOS_DIR
from hmas_mj.experiments.bench import replayed_steps
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation


@dataclass(frozen=True)
class PhysicsOption:
    name: str
    overrides: tuple[str, ...] = ()
    integrator: str | None = None
    islands: bool | None = None

    @property
    def how(self) -> str:
        """How a user asks for it."""
        parts = [f"--set {o}" for o in self.overrides]
        if self.integrator is not None:
            parts.append(f"integrator {self.integrator}")
        if self.islands is False:
            parts.append("islands off")
        return ", ".join(parts) or "(as shipped)"


OPTIONS = (
    PhysicsOption("reference", ("run.physics_dt=0.001",)),
    PhysicsOption("default"),
    PhysicsOption("fast", ("run.physics_dt=0.005",)),
    PhysicsOption("fastest", ("run.physics_dt=0.01",)),
    PhysicsOption("implicitfast", integrator="implicitfast"),
    PhysicsOption("no_islands", islands=False),
)
SCENARIOS = (
    "paper_formation.toml",
    "obstacle_low_speed_crossing.toml",
    "obstacle_medium_speed_cutin.toml",
    "obstacle_high_speed_headon.toml",
)


def measure(
    path: str | Path, option: PhysicsOption, overrides: Sequence[str] = (), samples: int = 300
) -> tuple[dict[str, Any], Any]:
    """One run of the scenario under ``option``: its metrics, and a function that times one pass of its
    floor (``mj_step`` per control step from ``samples`` of the run's states) [us]."""
    scenario = load_scenario(path, [*overrides, *option.overrides])
    sim = Simulation(scenario)
    sim.scene.set_solver_options(option.integrator, option.islands)
    stride = max(1, scenario.run.n_steps // samples)
    states: list[np.ndarray] = []

    def keep(loop: Simulation, snap: Any) -> None:
        if snap.k % stride == 0:
            states.append(loop.scene.integration_state(loop.data))

    sim.add_hook("before_physics", keep)
    result = sim.run()
    metrics = compute_metrics(result)

    def floor_pass() -> float:
        return 1e6 * replayed_steps(sim, sim.data, states) / max(1, len(states))

    row = {
        "scenario": scenario.run.name,
        "option": option.name,
        "physics_dt": scenario.run.physics_dt,
        "completed": result.completed,
        "formation_error_mean": metrics["formation_error_mean"],
        "worst_safety_margin": metrics["worst_safety_margin"],
        "safety_violations": metrics["safety_violations"],
    }
    return row, floor_pass


def study(
    scenarios: Sequence[str | Path] = (),
    options: Sequence[PhysicsOption] = OPTIONS,
    overrides: Sequence[str] = (),
    passes: int = 5,
) -> list[dict[str, Any]]:
    """:func:`measure` for every scenario (default: :data:`SCENARIOS`) and option, each row with its
    changes against the scenario's first option (``reference``) and its floor against ``default``'s. The
    floors are timed in turns, option after option, ``passes`` times, and the best pass kept: a machine
    that slows down for a while slows every option alike."""
    rows = []
    for path in scenarios or [SCENARIOS_DIR / s for s in SCENARIOS]:
        measured = [measure(path, option, overrides) for option in options]
        best = [np.inf] * len(measured)
        for _ in range(passes):
            for j, (_, floor_pass) in enumerate(measured):
                best[j] = min(best[j], floor_pass())
        ref = measured[0][0]
        names = [o.name for o in options]
        default = best[names.index("default")] if "default" in names else np.nan
        for (row, _), floor in zip(measured, best, strict=True):
            row["floor_us"] = floor
            row["floor_vs_default"] = floor / default
            row["d_formation_error_mean"] = row["formation_error_mean"] - ref["formation_error_mean"]
            row["d_worst_safety_margin"] = row["worst_safety_margin"] - ref["worst_safety_margin"]
            rows.append(row)
    return rows


def table(rows: Sequence[dict[str, Any]]) -> str:
    """The Markdown table of :func:`study`'s rows."""
    how = {o.name: o.how for o in OPTIONS}
    lines = [
        "| scenario | option | how | floor [us/step] | vs default | formation error mean [m] (vs reference) "
        "| worst safety margin [m] (vs reference) | unsafe steps |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['option']} | {how.get(r['option'], '')} | {r['floor_us']:.1f} "
            f"| {r['floor_vs_default']:.2f} "
            f"| {r['formation_error_mean']:.4f} ({r['d_formation_error_mean']:+.4f}) "
            f"| {r['worst_safety_margin']:.4f} ({r['d_worst_safety_margin']:+.4f}) "
            f"| {r['safety_violations']} |"
        )
    return "\n".join(lines)
