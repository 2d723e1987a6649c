"""The sweep folder on disk: run names, ``sweep.json``, each run's files and whether it is done."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hmas_mj.config.scenario import Scenario
from hmas_mj.experiments.sweep.errors import SweepError


@dataclass(frozen=True)
class _Spec:
    """One planned run: where it goes and the resolved scenario it simulates."""

    index: int  # the point's index
    name: str
    point: dict[str, str]
    seed: int
    overrides: tuple[str, ...]
    scenario: Scenario


@dataclass
class RunRecord:
    """One run of a sweep.

    Attributes:
        index: its grid point's index in the sweep's points.
        name: its folder name under ``DIR/runs``.
        point: the swept ``{key: value text}``.
        seed: its ``run.seed``.
        status: ``"ok"``, ``"failed"``, ``"timeout"`` (stopped by its time limit) or ``"pending"`` (not
            run: the sweep was interrupted first).
        error: why it failed (``None`` when ok).
        metrics: its ``metrics.json`` (also for a failed run that got that far), else ``None``.
        path: its folder.
        skipped: done by an earlier invocation and not run again.
        wall_time: seconds the worker spent on it [s] (``None`` when skipped or pending).
    """

    index: int
    name: str
    point: dict[str, str]
    seed: int
    status: str
    error: str | None
    metrics: dict[str, Any] | None
    path: Path
    skipped: bool = False
    wall_time: float | None = None


def _write_bytes(path: Path, data: bytes) -> None:
    from hmas_mj.analysis.rundir import write_bytes

    write_bytes(path, data)


def _write_json(path: Path, data: Any) -> None:
    _write_bytes(path, (json.dumps(data, indent=2) + "\n").encode("utf-8"))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def run_name(index: int, seed: int, n_points: int = 1000) -> str:
    """The folder name of a run: ``p003_s07`` for point 3, seed 7 (wider indices past 1000 points)."""
    return f"p{index:0{max(3, len(str(n_points - 1)))}d}_s{seed:02d}"


def _files_kept(keep: Sequence[str]) -> tuple[str, ...]:
    return ("trajectory.npz",) * ("trajectory" in keep) + ("run.rrd",) * ("rrd" in keep)


def _done(spec: _Spec, folder: Path, keep: Sequence[str]) -> tuple[dict[str, Any] | None, bool]:
    """(metrics, stale): the metrics of a finished run, or None; stale when it is another configuration."""
    metrics = _read_json(folder / "metrics.json")
    if not isinstance(metrics, dict) or metrics.get("completed") is not True:
        return None, False
    try:
        config = (folder / "config.toml").read_text(encoding="utf-8")
    except OSError:
        return None, True
    if config != spec.scenario.to_toml() or not all((folder / f).exists() for f in _files_kept(keep)):
        return None, True
    return metrics, False


def _describe(
    path: Path,
    points: Sequence[Mapping[str, str]],
    seeds: Sequence[int],
    base: Sequence[str],
    keep: Sequence[str],
) -> dict[str, Any]:
    from hmas_mj import __version__

    return {
        "scenario": str(path),
        "scenario_resolved": str(path.resolve()),
        "scenario_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "points": [dict(p) for p in points],
        "seeds": list(seeds),
        "base": list(base),
        "keep": list(keep),
        "hmas_mj_version": __version__,
    }


def _check_folder(out_dir: Path, desc: Mapping[str, Any]) -> None:
    """Refuse to resume into a folder that holds another sweep (seeds and --keep may change)."""
    old = _read_json(out_dir / "sweep.json")
    if (out_dir / "sweep.json").exists() and not isinstance(old, dict):
        raise SweepError(f"{out_dir / 'sweep.json'}: not readable; delete it or use another --out")
    if old is None:
        return
    labels = {
        "scenario_sha256": "the scenario file's content",
        "points": "the grid",
        "base": "the --set overrides",
    }
    differ = [label for key, label in labels.items() if old.get(key) != desc[key]]
    if differ:
        raise SweepError(
            f"{out_dir} holds a different sweep ({', '.join(differ)} differ from {out_dir / 'sweep.json'}); "
            f"use another --out, or delete {out_dir / 'sweep.json'} to reuse the runs whose configuration "
            f"still matches"
        )


def _records(
    specs: Sequence[_Spec], runs_dir: Path, keep: Sequence[str]
) -> tuple[list[RunRecord], list[int], int]:
    """A record per run (``ok`` and skipped where an earlier call finished it), the indices still to run,
    and how many finished runs had another configuration (run again)."""
    records: list[RunRecord] = []
    todo: list[int] = []
    stale = 0
    for k, spec in enumerate(specs):
        folder = runs_dir / spec.name
        metrics, was_stale = _done(spec, folder, keep)
        stale += was_stale
        ok = metrics is not None
        records.append(
            RunRecord(spec.index, spec.name, spec.point, spec.seed, "ok" if ok else "pending", None, metrics,
                      folder, skipped=ok)
        )  # fmt: skip
        if not ok:
            todo.append(k)
    return records, todo, stale


def _store(spec: _Spec, rec: RunRecord, payload: dict[str, Any]) -> None:
    """Write a finished run's files into its folder (metrics.json last: the "done" marker) and its record."""
    rec.path.mkdir(parents=True, exist_ok=True)
    where = {"point": spec.point, "seed": spec.seed, "overrides": list(spec.overrides)}
    _write_json(rec.path / "point.json", where)
    files = payload["files"]
    for name in sorted(files, key=lambda n: n == "metrics.json"):
        _write_bytes(rec.path / name, files[name])
    if "metrics.json" in files:
        rec.metrics = json.loads(files["metrics.json"])
    else:  # raised before it had metrics: no earlier attempt's metrics.json may describe it
        rec.metrics = None
        (rec.path / "metrics.json").unlink(missing_ok=True)
    rec.status, rec.error, rec.wall_time = payload["status"], payload["error"], payload["wall_time"]
    if rec.status == "ok":
        (rec.path / "failed.json").unlink(missing_ok=True)
    else:
        _write_json(
            rec.path / "failed.json",
            {
                "error": rec.error,
                "traceback": payload["traceback"],
                **where,
            },
        )
