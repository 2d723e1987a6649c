"""Run outputs: ``config.toml``, ``metrics.json``, ``trajectory.npz`` and ``run.rrd``, each atomically.

Every file goes to a temporary name in the output folder first and is renamed into place, so a reader
(or a crash) never sees half a file. See the README's "Outputs" section for every field and unit.
"""

from __future__ import annotations

import json
import os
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


def check_out_dir(out_dir: Path) -> None:
    """Make sure ``out_dir`` can take a run's files, before any simulation: create it (and its parents)
    and write and remove a probe file. Raises :class:`~hmas_mj.errors.OutputError` saying why not."""
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"--out {out_dir}: exists and is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise OutputError(f"--out {out_dir}: cannot write there ({e.strerror or e})") from None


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
    into ``times["recording"]`` when ``times`` is given, and into metrics.json). ``metrics.json`` is
    written last, so its presence means the other files are complete.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"config": out_dir / "config.toml", "metrics": out_dir / "metrics.json"}
    write_text(paths["config"], result.scene.scenario.to_toml())
    arrays = trajectory_arrays(result)
    if trajectory:
        paths["trajectory"] = out_dir / "trajectory.npz"
        _atomic(paths["trajectory"], lambda f: np.savez(f, **arrays))
    if result.scene.scenario.output.rrd:
        from hmas_mj.recording import write_recording

        paths["recording"] = out_dir / "run.rrd"
        t0 = time.perf_counter()
        write_recording(paths["recording"], arrays, result.scene.scenario.run.name)
        spent = time.perf_counter() - t0
        metrics = {**metrics, "recording_wall_time": spent}
        if times is not None:
            times["recording"] = spent
    write_text(paths["metrics"], json.dumps(_finite(metrics), indent=2, allow_nan=False) + "\n")
    return paths
