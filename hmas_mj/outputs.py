"""Run outputs: ``config.toml``, ``metrics.json``, ``trajectory.npz`` and ``run.rrd``, each atomically.

Every file goes to a temporary name in the output folder first and is renamed into place, so a reader
(or a crash) never sees half a file. See the README's "Outputs" section for every field and unit.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from hmas_mj.errors import OutputError
from hmas_mj.metrics import scene_limits
from hmas_mj.runner import RunResult


def _atomic(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: Path, text: str) -> None:
    _atomic(path, lambda f: f.write(text.encode("utf-8")))


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary name in the same folder, then a rename)."""
    _atomic(path, lambda f: f.write(data))


def trajectory_arrays(result: RunResult) -> dict[str, np.ndarray]:
    """Everything ``trajectory.npz`` holds: per-step arrays plus the static facts needed to read them."""
    sc = result.scene.scenario
    scene = result.scene
    out = dict(result.trajectory.arrays())
    out.update(
        agent_names=np.array(sc.agent_names),
        agent_kinds=np.array([a.kind for a in sc.agents]),
        agent_extents=scene.agent_extents,
        input_limits=np.array([a.input_limit for a in sc.agents]),
        effective_input_limits=scene_limits(result),
        obstacle_names=np.array([o.name for o in sc.obstacles], dtype=str),
        obstacle_radii=np.array([o.radius for o in sc.obstacles], dtype=float),
        obstacle_layers=np.array([o.layer for o in sc.obstacles], dtype=str),
        safe_distances=scene.safe_distances,
        obstacle_safe_distances=scene.obstacle_safe_distances,
        graph_edges=np.array(sc.graph.edges, dtype=str).reshape(-1, 2),
        control_dt=np.array(sc.run.control_dt),
        completed=np.array(result.completed),
    )
    return out


def _finite(value: Any) -> Any:
    """JSON has no NaN or infinity: a non-finite figure (a diverged run) is written as null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


# What a run folder holds (besides what the user put there): the files a new run replaces or removes.
RUN_FILES = ("config.toml", "trajectory.npz", "run.rrd", "metrics.json", "video.mp4")
RUN_DIRS = ("figures",)
PARTIAL = ".partial"


def describe_run(out_dir: Path) -> str | None:
    """A line saying which run ``out_dir`` holds, or None when it holds none."""
    if not any((out_dir / f).exists() for f in RUN_FILES):
        return None
    try:
        m = json.loads((out_dir / "metrics.json").read_text())
        done = "completed" if m.get("completed") else "incomplete"
        return f"the run '{m.get('scenario', '?')}' ({done}, {m.get('steps', '?')} steps)"
    except (OSError, ValueError):
        return "the files of an unfinished run (no readable metrics.json)"


def check_out_dir(out_dir: Path, overwrite: bool = False) -> None:
    """Make sure ``out_dir`` can take a run's files, before any simulation: not holding another run
    (unless ``overwrite``), created (with its parents), and writable (a probe file written and removed).
    Raises :class:`~hmas_mj.errors.OutputError` saying why not."""
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"--out {out_dir}: exists and is not a folder")
    held = describe_run(out_dir) if out_dir.is_dir() else None
    if held and not overwrite:
        raise OutputError(
            f"--out {out_dir}: holds {held}; pass --overwrite to replace it, or choose another folder"
        )
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise OutputError(f"--out {out_dir}: cannot write there ({e.strerror or e})") from None


def _commit(stage: Path, out_dir: Path, names: list[str]) -> None:
    """Move a staged run into ``out_dir`` so that a reader never sees two runs: the old metrics.json goes
    first (no complete run is visible), then every file of the old run the new one does not write, then
    the new files, metrics.json last."""
    (out_dir / "metrics.json").unlink(missing_ok=True)
    for f in RUN_FILES:
        if f not in names:
            (out_dir / f).unlink(missing_ok=True)
    for d in RUN_DIRS:  # figures of the old run: the new run's are drawn after this
        if (out_dir / d).is_dir():
            shutil.rmtree(out_dir / d)
    for f in names:
        if f != "metrics.json":
            os.replace(stage / f, out_dir / f)
    os.replace(stage / "metrics.json", out_dir / "metrics.json")
    shutil.rmtree(stage, ignore_errors=True)


def write_outputs(
    out_dir: Path,
    result: RunResult,
    metrics: dict[str, Any],
    trajectory: bool = True,
    times: dict[str, float] | None = None,
) -> dict[str, Path]:
    """Write the run files into ``out_dir`` (created if needed); returns their paths.

    ``config.toml`` and ``metrics.json`` always; ``trajectory.npz`` unless ``trajectory`` is false (sweeps
    keep only the metrics); ``run.rrd`` when the scenario's ``output.rrd`` is on (its wall time [s] goes
    into ``times["recording"]`` when ``times`` is given, and into metrics.json). The files are staged in
    ``DIR/.partial/`` and moved into place with ``metrics.json`` last, after the previous run's files
    (and figures) are gone: ``metrics.json`` present means every other file is of the same run.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    # Everything is written into DIR/.partial/ first (temporary files included) and moved into place
    # at the end (see _commit): a run interrupted while writing leaves the previous run or nothing.
    stage = out_dir / PARTIAL
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir()
    staged = {"config": stage / "config.toml", "metrics": stage / "metrics.json"}
    write_text(staged["config"], result.scene.scenario.to_toml())
    arrays = trajectory_arrays(result)
    if trajectory:
        staged["trajectory"] = stage / "trajectory.npz"
        _atomic(staged["trajectory"], lambda f: np.savez(f, **arrays))
    if result.scene.scenario.output.rrd:
        from hmas_mj.recording import write_recording

        staged["recording"] = stage / "run.rrd"
        t0 = time.perf_counter()
        write_recording(staged["recording"], arrays, result.scene.scenario.run.name)
        spent = time.perf_counter() - t0
        metrics = {**metrics, "recording_wall_time": spent}
        if times is not None:
            times["recording"] = spent
    write_text(staged["metrics"], json.dumps(_finite(metrics), indent=2, allow_nan=False) + "\n")
    _commit(stage, out_dir, [p.name for p in staged.values()])
    paths = {k: out_dir / p.name for k, p in staged.items()}
    return paths
