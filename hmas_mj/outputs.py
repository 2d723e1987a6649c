"""Run outputs: ``config.toml``, ``metrics.json``, ``trajectory.npz``, ``run.rrd``, ``figures/`` and
``video.mp4``, one run per folder, written by one function for the command line, the sweeps and the API
(:func:`write_outputs`).

The files are written into a staging folder and replace what the output folder held in one step
(:class:`hmas_mj.analysis.rundir.StagedRun`). This module composes the analysis layer (the arrays, the
metrics) with the visualisation layer (the Rerun recording); see docs/outputs.md for every
field and unit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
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

__all__ = ["stage_figures_and_video", "stage_outputs", "write_outputs"]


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


def stage_figures_and_video(
    staged: StagedRun,
    result: RunResult,
    times: dict[str, float] | None = None,
    *,
    figures: bool | None = None,
    video: bool | None = None,
    shadows: bool = True,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    notice: Callable[[str], None] | None = None,
) -> None:
    """Add ``figures/`` and ``video.mp4`` to a staged run (``figures`` / ``video``: None follows the
    scenario's ``output.figures`` / ``output.video``). Nothing for a run with no step or one stopped by the
    user (a video can take minutes); figures need the staged ``trajectory.npz``. ``workers``: render
    processes; ``progress(done, total)`` per frame; ``notice`` gets a line before a video starts. Wall
    times [s] go into ``times``."""
    sc = result.scene.scenario
    o = sc.output
    figures = o.figures if figures is None else figures
    video = o.video if video is None else video
    if not result.trajectory.steps or result.interrupted:
        return
    folder, out_dir = staged.folder, staged.out_dir
    times = {} if times is None else times
    if figures and (folder / "trajectory.npz").exists():
        from hmas_mj.viz.figures import write_figures

        t0 = time.perf_counter()
        if write_figures(folder):
            staged.paths["figures"] = out_dir / "figures"
        times["figures"] = time.perf_counter() - t0
    if video:
        from hmas_mj.viz.video import frame_steps, render_arrays

        if notice is not None:
            n = frame_steps(result.trajectory.steps, sc.run.control_dt, o.fps).size  # render_arrays's frames
            procs = max(1, min(workers, n // 30))  # render_arrays's chunks: at least 30 frames each
            notice(f"rendering video.mp4: {n} frames at {o.video_size[0]}x{o.video_size[1]} on "
                   f"{procs} process(es)")  # fmt: skip
        options = {k: getattr(o, k) for k in ("camera", "fps", "follow", "trail", "quality")}
        info = render_arrays(
            result.scene, trajectory_arrays(result), folder / "video.mp4", **options, size=o.video_size,
            shadows=shadows, progress=progress, workers=workers,
        )  # fmt: skip
        staged.paths["video"] = out_dir / "video.mp4"
        times["video"] = info.wall_time


def write_outputs(
    out_dir: Path,
    result: RunResult,
    metrics: dict[str, Any],
    *,
    trajectory: bool = True,
    times: dict[str, float] | None = None,
    figures: bool | None = None,
    video: bool | None = None,
    shadows: bool = True,
    workers: int = 1,
) -> dict[str, Path]:
    """A run folder, as ``hmas-mj run`` writes it: :func:`stage_outputs` (``trajectory``, ``times``), then
    :func:`stage_figures_and_video` (``figures``, ``video``: None follows the scenario's ``output`` keys;
    ``shadows``, ``workers``), then :meth:`StagedRun.commit`: the run replaces what ``out_dir`` held (its
    previous run's files and figures included) in one step. Returns the files' paths. Where the figures or
    the video fail, the run's files are committed before the error is raised."""
    staged = stage_outputs(out_dir, result, metrics, trajectory=trajectory, times=times)
    try:
        stage_figures_and_video(staged, result, times, figures=figures, video=video, shadows=shadows,
                                workers=workers)  # fmt: skip
    finally:
        paths = staged.commit()
    return paths
