"""Run outputs: ``config.toml``, ``metrics.json``, ``trajectory.npz`` and ``run.rrd``, one run per folder.

The files are written into a staging folder and replace what the output folder held in one step
(:class:`hmas_mj.analysis.rundir.StagedRun`). This module composes the analysis layer (the arrays, the
metrics) with the visualisation layer (the Rerun recording); see the README's "Outputs" section for every
field and unit.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from hmas_mj.analysis.rundir import (
    StagedRun,
    open_stage,
    trajectory_arrays,
    write_json,
    write_npz,
    write_text,
)
from hmas_mj.sim.trajectory import RunResult

__all__ = ["stage_outputs", "write_outputs"]


def stage_outputs(
    out_dir: Path,
    result: RunResult,
    metrics: dict[str, Any],
    trajectory: bool = True,
    times: dict[str, float] | None = None,
) -> StagedRun:
    """Write the run files into a staging folder for ``out_dir`` (created if needed); see :class:`StagedRun`.

    ``config.toml`` and ``metrics.json`` always; ``trajectory.npz`` unless ``trajectory`` is false (sweeps
    keep only the metrics); ``run.rrd`` when the scenario's ``output.rrd`` is on (its wall time [s] goes
    into ``times["recording"]`` when ``times`` is given, and into metrics.json).
    """
    staged = open_stage(out_dir)
    stage = staged.folder
    names = {"config": "config.toml", "metrics": "metrics.json"}
    write_text(stage / "config.toml", result.scene.scenario.to_toml())
    arrays = trajectory_arrays(result)
    if trajectory:
        names["trajectory"] = "trajectory.npz"
        write_npz(stage / "trajectory.npz", arrays)
    if result.scene.scenario.output.rrd:
        from hmas_mj.viz.recording import write_recording

        names["recording"] = "run.rrd"
        t0 = time.perf_counter()
        sc = result.scene.scenario
        parts = [sc.run.name, f"seed {sc.run.seed}", sc.controller.kind, sc.observer.kind, sc.privacy.scheme]
        if sc.overrides:  # two runs of one file told apart in the viewer's list
            parts.append("set " + " ".join(sc.overrides))
        label = ", ".join(parts)
        recording_id = write_recording(stage / "run.rrd", arrays, label)
        spent = time.perf_counter() - t0
        metrics = {**metrics, "recording_wall_time": spent, "recording_id": recording_id}
        if times is not None:
            times["recording"] = spent
    write_json(stage / "metrics.json", metrics)
    staged.paths = {k: out_dir / n for k, n in names.items()}
    return staged


def write_outputs(
    out_dir: Path, result: RunResult, metrics: dict[str, Any], **options: Any
) -> dict[str, Path]:
    """:func:`stage_outputs` (the same arguments: ``trajectory``, ``times``) then :meth:`StagedRun.commit`:
    the run replaces what ``out_dir`` held (its previous run's files and figures included) in one step;
    returns the files' paths."""
    return stage_outputs(out_dir, result, metrics, **options).commit()
