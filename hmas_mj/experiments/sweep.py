"""Parameter sweeps: a grid of ``--set`` overrides times seeds, each point a normal run, one tidy table.

``hmas-mj sweep FILE --grid KEY=V1,V2 [--grid ...] --seeds N --out DIR`` runs the cross product of the
grid values and the seeds. Every (point, seed) is a normal run of the scenario with overrides

    base (--set) + the point's KEY=VALUE pairs + run.seed=S, output.rrd=false, output.video=false,
    output.figures=false

(recording and video stay on only with ``--keep rrd`` / ``--keep video``; ``--keep trajectory`` keeps
``trajectory.npz``). Layout of ``DIR``::

    sweep.json                what was asked (scenario and its SHA-256, points, seeds, base overrides)
    runs/p000_s00/            one normal run folder per (point, seed): point.json, config.toml,
                              metrics.json (written last), failed.json when the run failed
    results.csv               one row per run: swept keys, seed, run, status, error, every scalar metric
    summary.csv               one row per grid point: n_runs, n_ok, n_failed, and per numeric metric
                              METRIC.mean, .std (sample, ddof = 1), .min, .max over the point's ok runs
    summary.png               each chosen metric against the first swept key: mean +- std, min-max band

Nothing is lost: a run is done when its ``metrics.json`` says ``"completed": true`` (and its ``config.toml``
is the one this sweep resolves); rerunning the same command skips done runs and redoes failed and
missing ones. Workers only simulate and hand back the run's files as bytes; the parent process writes
every file, each atomically (temporary name, then rename), so a killed sweep or worker never leaves half
a file, and a worker orphaned by a killed sweep cannot write into a folder a rerun is using.

Executors: ``local`` is a process pool (``spawn`` start method, so it is safe whatever threads the parent
runs); ``ray`` sends the same worker function to Ray tasks (the optional extra ``hmas-mj[ray]``). Both
give the same table, since a run depends only on its resolved scenario. See ``docs/sweeps.md``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import itertools
import json
import math
import os
import signal
import sys
import time
import tomllib
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hmas_mj.config.scenario import Scenario, load_scenario
from hmas_mj.errors import HmasError, ScenarioError

KEEP_CHOICES = ("rrd", "trajectory", "video")
EXECUTORS = ("local", "ray")
# Keys a sweep sets itself: seeds come from --seeds, recording and video from --keep.
_RESERVED = {
    "run.seed": "set seeds with --seeds and --seed-start",
    "output.rrd": "use --keep rrd to keep the Rerun recordings",
    "output.video": "use --keep video to render each run's video",
    "output.figures": "sweeps write no per-run figures (--keep trajectory, then `hmas-mj figures` a run)",
}
# The plot's default metrics (those present with at least one value are drawn).
DEFAULT_PLOT_METRICS = (
    "formation_rmse",
    "observer_rmse",
    "min_distance_agents",
    "min_distance_obstacle",
    "safety_violations",
    "privacy.against_private.privacy_gain",
)
FIXED_COLUMNS = ("seed", "run", "status", "error")
RAY_MISSING = "--executor ray needs the ray extra: pip install 'hmas-mj[ray]'"
_DIED = (
    "worker process died (killed, out of memory or crashed) before returning this run; "
    "rerun the same command to redo it"
)


class SweepError(HmasError, ValueError):
    """A sweep is asked for wrongly (bad grid, seeds or folder) or cannot use the executor asked for."""


# --------------------------------------------------------------------------------------------------
# The grid.


def _split_top(text: str, sep: str) -> list[str]:
    """Split ``text`` on ``sep`` outside brackets, braces and quotes (TOML lists hold commas)."""
    parts: list[str] = []
    depth, quote, start = 0, "", 0
    for i, c in enumerate(text):
        if quote:
            if c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
            if depth < 0:
                raise ValueError(f"unbalanced '{c}' in '{text}'")
        elif c == sep and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    if depth or quote:
        raise ValueError(f"unclosed {'quote' if quote else 'bracket'} in '{text}'")
    parts.append(text[start:].strip())
    return parts


def _check_key(key: str, where: str) -> None:
    if not key or any(not part.strip() for part in key.split(".")) or key != key.strip():
        raise SweepError(f"{where}: '{key}' is not a dotted scenario key such as comms.loss_follower")
    if key in _RESERVED:
        raise SweepError(f"{where}: {key} cannot be swept or set here; {_RESERVED[key]}")


def _expand(key: str, values: Sequence[str], where: str) -> list[dict[str, str]]:
    """One grid axis as a list of override sets: a linked key ``k1+k2`` gives two overrides per value."""
    keys = key.split("+")
    for k in keys:
        _check_key(k, where)
    if len(set(keys)) < len(keys):
        raise SweepError(f"{where}: a key is linked with itself in '{key}'")
    if not values:
        raise SweepError(f"{where}: no values for {key}")
    out: list[dict[str, str]] = []
    for v in values:
        if not isinstance(v, str) or not v.strip():
            raise SweepError(f"{where}: empty value in the values of {key}")
        try:
            parts = _split_top(v, ":") if len(keys) > 1 else [v.strip()]
        except ValueError as e:
            raise SweepError(f"{where}: {e}") from None
        if len(parts) != len(keys) or not all(parts):
            raise SweepError(
                f"{where}: value '{v}' of the linked keys {key} needs {len(keys)} non-empty parts "
                f"separated by ':' (e.g. {':'.join(['0.01'] * len(keys))})"
            )
        out.append(dict(zip(keys, parts, strict=True)))
    if len({tuple(d.values()) for d in out}) < len(out):
        raise SweepError(f"{where}: repeated value in the values of {key}")
    return out


def parse_grid(specs: Sequence[str]) -> dict[str, list[str]]:
    """Parse ``--grid`` specs into ``{key: [value text, ...]}``, in the order given.

    ``key=v1,v2,...`` sweeps one scenario key; values are TOML values (as for ``--set``), split on commas
    outside brackets, so ``run.eval_window=[0.0,5.0],[5.0,10.0]`` has two values. Keys that move together
    are joined with ``+`` and their values with ``:``: ``comms.loss_leader+comms.loss_follower=0:0,0.01:0.05``
    is two points, not four. The result keeps a linked key as ``"k1+k2"`` with values ``"a1:a2"``;
    :func:`grid_points` expands it into one override per key.

    Raises:
        SweepError: a malformed spec, an empty value, a linked value with the wrong number of parts, or a
            key given twice (also inside linked keys).
    """
    grid: dict[str, list[str]] = {}
    seen: dict[str, str] = {}
    for spec in specs:
        where = f"--grid '{spec}'"
        key, sep, text = spec.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            raise SweepError(
                f"{where}: expected KEY=V1,V2,... (or KEY1+KEY2=A1:A2,B1:B2 for keys that move together)"
            )
        keys = [k.strip() for k in key.split("+")]
        key = "+".join(keys)
        for k in keys:
            if k in seen:
                raise SweepError(f"{where}: {k} is already swept by --grid '{seen[k]}'")
            seen[k] = spec
        try:
            values = _split_top(text, ",")
        except ValueError as e:
            raise SweepError(f"{where}: {e}") from None
        _expand(key, values, where)  # checks the values now, so the error names this spec
        grid[key] = values
    return grid


def grid_points(grid: Mapping[str, Sequence[str]]) -> list[dict[str, str]]:
    """The cross product of the grid's axes, first key slowest: one ``{dotted key: value text}`` per point.

    A linked key ``"k1+k2"`` with values ``"a1:a2"`` contributes ``{"k1": "a1", "k2": "a2"}``. An empty grid
    is one point with no overrides (a sweep over seeds only).

    Raises:
        SweepError: as :func:`parse_grid`, for a grid built by hand.
    """
    axes = [_expand(key, list(values), f"grid key {key}") for key, values in grid.items()]
    seen: set[str] = set()
    for axis in axes:
        for k in axis[0]:
            if k in seen:
                raise SweepError(f"grid: {k} is swept twice")
            seen.add(k)
    points = []
    for combo in itertools.product(*axes):
        point: dict[str, str] = {}
        for part in combo:
            point.update(part)
        points.append(point)
    return points


# --------------------------------------------------------------------------------------------------
# Records.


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


@dataclass
class SweepResult:
    """What a sweep did. ``rows`` are ``results.csv``'s rows (raw values), in point-then-seed order."""

    rows: list[dict[str, Any]]
    runs: list[RunRecord]
    n_ok: int
    n_failed: int
    n_skipped: int
    n_pending: int
    interrupted: bool
    paths: dict[str, Path]
    wall_time: float  # [s]
    notes: list[str] = field(default_factory=list)
    n_timeout: int = 0  # runs stopped by their time limit


# --------------------------------------------------------------------------------------------------
# The worker.


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole process group; only the parent handles it (and stops the workers).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_job(scenario: Scenario, trajectory: bool = False, time_limit: float | None = None) -> dict[str, Any]:
    """Simulate one run and return its files as bytes (the function every executor's worker runs).

    ``time_limit`` [s] stops the simulation where it is once that much wall-clock time has passed (status
    ``"timeout"``; the files say ``"stopped_by": "timeout"``).

    The files are the ones ``hmas-mj run`` writes (via :func:`hmas_mj.outputs.write_outputs` into a
    temporary folder, and ``video.mp4`` when the scenario's ``output.video`` is on), so a sweep's run
    folder is a normal run folder; the parent writes them, which also works where the worker does not
    share the parent's disk (a Ray cluster).

    Returns:
        ``status`` ("ok", "failed", "timeout" or "interrupted"), ``error`` and ``traceback`` (``None``
        when ok),
        ``files`` ({file name: bytes}; empty when the run raised before it had metrics) and
        ``wall_time`` [s].
    """
    import tempfile

    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.outputs import write_outputs
    from hmas_mj.sim.runner import Simulation

    start = time.perf_counter()
    try:
        result = Simulation(scenario).run(time_limit=time_limit)
        metrics = compute_metrics(result)
        with tempfile.TemporaryDirectory(prefix="hmas-sweep-") as tmp:
            paths = write_outputs(Path(tmp), result, metrics, trajectory=trajectory)
            if scenario.output.video and result.trajectory.steps:
                paths["video"] = _render_video(result, Path(tmp) / "video.mp4")
            files = {p.name: p.read_bytes() for p in paths.values()}
    except Exception as e:  # noqa: BLE001 - any failure of one run is recorded; the others go on
        return {
            "status": "failed",
            "error": f"{type(e).__name__}: {e}",
            "traceback": traceback.format_exc(),
            "files": {},
            "wall_time": time.perf_counter() - start,
        }
    if result.interrupted:
        status = "interrupted"
    elif result.completed:
        status = "ok"
    else:
        status = "timeout" if result.extra.get("stopped_by") == "timeout" else "failed"
    return {
        "status": status,
        "error": None if status == "ok" else (result.error or "run did not complete"),
        "traceback": None,
        "files": files,
        "wall_time": time.perf_counter() - start,
    }


def _render_video(result: Any, path: Path) -> Path:
    """``video.mp4`` of a finished run, as ``hmas-mj run --video`` renders it."""
    from hmas_mj.analysis.rundir import trajectory_arrays
    from hmas_mj.viz.video import render_arrays

    o = result.scene.scenario.output
    info = render_arrays(
        result.scene,
        trajectory_arrays(result),
        path,
        camera=o.camera,
        size=o.video_size,
        fps=o.fps,
        follow=o.follow,
        trail=o.trail,
    )
    return info.path


def _failure(error: str) -> dict[str, Any]:
    return {"status": "failed", "error": error, "traceback": None, "files": {}, "wall_time": None}


# --------------------------------------------------------------------------------------------------
# Executors: each runs jobs, hands every payload to `handle` as it arrives, returns True if interrupted.

Handle = Callable[[int, dict[str, Any]], None]
Job = tuple[Scenario, bool, float | None]  # (scenario, keep the trajectory, soft time limit [s])


def default_timeout(scenario: Scenario) -> float:
    """A sweep run's default time limit [s]: 60 s + 2 ms per agent and control step.

    About ten times what a run takes on one core of a laptop (the paper's 100 s scenario: 180 s for
    ~15 s; ``swarm_256``: 5180 s for ~720 s), so only a run that hangs or crawls reaches it.
    """
    return 60.0 + 2e-3 * scenario.run.n_steps * len(scenario.agents)


def hard_limit(soft: float | None) -> float | None:
    """When the parent kills a worker that has not answered [s]: the soft limit, then time to write
    the run's files (which the soft limit does not cover)."""
    return None if soft is None else soft + 60.0 + 0.25 * soft


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))  # the cores this process may use (containers, taskset)
    except AttributeError:
        return os.cpu_count() or 1


def _run_local(jobs: Sequence[Job], workers: int, handle: Handle) -> bool:
    if workers == 1:  # in-process: no worker start-up; the soft time limit only
        try:
            for k, job in enumerate(jobs):
                payload = run_job(*job)
                if payload["status"] == "interrupted":
                    return True
                handle(k, payload)
        except KeyboardInterrupt:
            return True
        return False
    from hmas_mj.experiments.workers import Outcome, WorkerPool

    def take(k: int, outcome: Outcome) -> None:
        if outcome.kind == "answer":
            handle(k, outcome.value)
        elif outcome.kind == "timeout":
            handle(k, {**_failure(outcome.error or "timeout"), "status": "timeout"})
        elif outcome.kind == "died":
            handle(k, _failure(_DIED))
        else:
            handle(k, _failure(outcome.error or "the worker raised"))

    pool = WorkerPool(run_job, workers, limit=lambda k: hard_limit(jobs[k][2]))
    return pool.run(jobs, take)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise SweepError(RAY_MISSING) from None
    return ray


def _run_ray(
    jobs: Sequence[Job],
    workers: int | None,
    address: str | None,
    handle: Handle,
    init: Mapping[str, Any] | None,
) -> bool:
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, **dict(init or {}))
    task = ray.remote(num_cpus=1)(run_job)
    pending: dict[Any, int] = {}
    queue: Iterator[tuple[int, Job]] = iter(enumerate(jobs))
    limit = workers or len(jobs)  # at most this many in flight; Ray schedules them on its CPUs

    def fill() -> None:
        while len(pending) < limit:
            nxt = next(queue, None)
            if nxt is None:
                return
            pending[task.remote(*nxt[1])] = nxt[0]

    try:
        fill()
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(ref)
            try:
                payload = ray.get(ref)
            except Exception as e:  # noqa: BLE001 - a worker or node that died (after Ray's retries)
                payload = _failure(f"{type(e).__name__}: {e}".splitlines()[0])
            handle(k, payload)
            fill()
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        return True
    finally:
        if started:
            ray.shutdown()
    return False


# --------------------------------------------------------------------------------------------------
# Files.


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


# --------------------------------------------------------------------------------------------------
# Tables.


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested metrics as ``{dotted name: scalar}``: dicts by key, lists by index (``eval_window.0``)."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, (list, tuple)):
            out.update(flatten({str(i): v for i, v in enumerate(value)}, f"{name}."))
        else:
            out[name] = value
    return out


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def _rows(runs: Sequence[RunRecord], keys: Sequence[str]) -> tuple[list[dict[str, Any]], list[str]]:
    fixed = [*keys, *FIXED_COLUMNS]
    columns = dict.fromkeys(fixed)
    rows = []
    for r in runs:
        row: dict[str, Any] = {k: r.point.get(k) for k in keys}
        row.update(seed=r.seed, run=r.name, status=r.status, error=r.error)
        for name, value in flatten(r.metrics or {}).items():
            if name not in row:  # "seed", "error" and the comms.loss_* rates are columns already
                row[name] = value
                columns.setdefault(name)
        rows.append(row)
    return [{c: row.get(c) for c in columns} for row in rows], list(columns)


def _csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow(["" if row.get(c) is None else row[c] for c in columns])
    return buf.getvalue()


def _summary(
    runs: Sequence[RunRecord], rows: Sequence[Mapping[str, Any]], columns: Sequence[str], keys: Sequence[str]
) -> tuple[list[dict[str, Any]], list[str]]:
    """One row per grid point (runs are grouped by point, in order): counts and per-metric statistics."""
    metric_cols = [
        c
        for c in columns[len(keys) + len(FIXED_COLUMNS) :]
        if any(row["status"] == "ok" and _number(row.get(c)) is not None for row in rows)
    ]
    groups: dict[int, list[int]] = {}
    for i, r in enumerate(runs):
        groups.setdefault(r.index, []).append(i)
    out = []
    for members in groups.values():
        first = runs[members[0]]
        entry: dict[str, Any] = {k: first.point.get(k) for k in keys}
        ok = [rows[i] for i in members if runs[i].status == "ok"]
        entry.update(
            n_runs=len(members),
            n_ok=len(ok),
            n_failed=sum(runs[i].status == "failed" for i in members),
            n_timeout=sum(runs[i].status == "timeout" for i in members),
        )
        for c in metric_cols:
            vals = [x for x in (_number(row.get(c)) for row in ok) if x is not None]
            n = len(vals)
            mean = sum(vals) / n if n else None
            std = math.sqrt(sum((x - mean) ** 2 for x in vals) / (n - 1)) if n > 1 else None
            entry.update(
                {
                    f"{c}.mean": mean,
                    f"{c}.std": std,
                    f"{c}.min": min(vals) if n else None,
                    f"{c}.max": max(vals) if n else None,
                }
            )
        out.append(entry)
    stats = [f"{c}.{s}" for c in metric_cols for s in ("mean", "std", "min", "max")]
    return out, [*keys, "n_runs", "n_ok", "n_failed", "n_timeout", *stats]


def _toml_number(text: str) -> float | None:
    try:
        return _number(tomllib.loads(f"v = {text}")["v"])
    except tomllib.TOMLDecodeError:
        return None


def _plot(
    summary: Sequence[Mapping[str, Any]], keys: Sequence[str], metrics: Sequence[str], title: str
) -> bytes:
    """summary.png: one panel per metric against the first swept key; a line per value of the other keys.

    Keys that move with the first one (linked keys) do not split the lines. The x axis is numeric when
    every value of the first key is a number, categorical otherwise.
    """
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    x_key = keys[0] if keys else None
    # A key splits the lines when two points share the first key's value but not this key's.
    series_keys, linked = [], []
    for k in keys[1:]:
        seen: dict[Any, Any] = {}
        varies = any(seen.setdefault(p.get(x_key), p.get(k)) != p.get(k) for p in summary)
        (series_keys if varies else linked).append(k)
    xs_text = list(dict.fromkeys(p.get(x_key) for p in summary)) if x_key else [None]
    numeric = x_key is not None and all(_toml_number(v) is not None for v in xs_text)
    pos = {v: (_toml_number(v) if numeric else i) for i, v in enumerate(xs_text)}

    n = max(1, len(metrics))
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(4.4 * ncols, 3.4 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    if not metrics:
        axes[0].text(0.5, 0.5, "no completed runs to plot", ha="center", va="center")
        axes[0].set_axis_off()
    lines: dict[tuple, list[Mapping[str, Any]]] = {}
    for p in summary:
        lines.setdefault(tuple(p.get(k) for k in series_keys), []).append(p)
    for ax, m in zip(axes, metrics, strict=False):
        for label, members in lines.items():
            pts = sorted((pos[p.get(x_key)], p) for p in members if p.get(f"{m}.mean") is not None)
            if not pts:
                continue
            x = [a for a, _ in pts]
            mean = [p[f"{m}.mean"] for _, p in pts]
            std = [p.get(f"{m}.std") or 0.0 for _, p in pts]
            name = ", ".join(f"{k}={v}" for k, v in zip(series_keys, label, strict=True)) or None
            line = ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, label=name)
            lo = [p[f"{m}.min"] for _, p in pts]
            hi = [p[f"{m}.max"] for _, p in pts]
            ax.fill_between(x, lo, hi, alpha=0.15, color=line[0].get_color(), linewidth=0)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel(" / ".join([x_key, *linked]) if x_key else "all runs", fontsize=8)
        if not numeric:
            ax.set_xticks(list(pos.values()), [str(v) if v is not None else "base" for v in pos])
        ax.ticklabel_format(axis="y", useOffset=False)  # tiny spreads: plain values, not "1e-5+0.16"
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
    if series_keys and metrics:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"{title}: mean +- std over seeds, band min-max", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


# --------------------------------------------------------------------------------------------------
# The sweep.


def _plan(
    scenario: Path,
    points: Sequence[Mapping[str, str]],
    seeds: Sequence[int],
    base: Sequence[str],
    keep: Sequence[str],
) -> list[_Spec]:
    """Resolve every run's scenario now, in the parent, so a bad key fails before anything runs."""
    tail = ["output.rrd=false"] * ("rrd" not in keep) + ["output.video=false"] * ("video" not in keep)
    tail.append("output.figures=false")
    specs = []
    for i, point in enumerate(points):
        for s in seeds:
            overrides = (*base, *(f"{k}={v}" for k, v in point.items()), f"run.seed={s}", *tail)
            try:
                sc = load_scenario(scenario, overrides)
            except ScenarioError as e:
                where = ", ".join(f"{k}={v}" for k, v in point.items()) or "the base scenario"
                raise ScenarioError(f"sweep point {i} ({where}): {e}") from None
            specs.append(_Spec(i, run_name(i, s, len(points)), dict(point), s, overrides, sc))
    return specs


def run_sweep(
    scenario: str | Path,
    points: Sequence[Mapping[str, str]],
    seeds: Sequence[int],
    out_dir: Path,
    *,
    base: Sequence[str] = (),
    workers: int | None = None,
    executor: str = "local",
    address: str | None = None,
    keep: Sequence[str] = (),
    progress: Callable[[int, int], None] | None = None,
    on_run: Callable[[RunRecord], None] | None = None,
    plot_metrics: Sequence[str] | None = None,
    ray_init: Mapping[str, Any] | None = None,
    timeout: float | None = None,
) -> SweepResult:
    """Run every (point, seed) of a sweep into ``out_dir``, skipping runs finished by an earlier call.

    Args:
        scenario: the scenario file.
        points: the grid points (see :func:`grid_points`), each ``{dotted key: value text}``.
        seeds: the ``run.seed`` values run at every point.
        out_dir: the sweep folder (created; see the module docstring for its layout).
        base: ``dotted.key=value`` overrides applied to every run before the point's.
        workers: processes for ``local`` (default: the cores this process may use; 1 runs in-process),
            tasks in flight for ``ray`` (default: all, Ray schedules them).
        executor: ``"local"`` (a process pool) or ``"ray"`` (the optional extra).
        address: the Ray cluster to connect to (``ray.init(address=...)``); default a local instance.
        keep: any of ``"rrd"``, ``"trajectory"``, ``"video"``: outputs a run keeps (off by default).
        progress: called as ``progress(done, total)`` once at the start and after each run (``done``
            counts the runs skipped as already done).
        on_run: called with each run's record as it finishes (not for skipped runs).
        plot_metrics: the metrics in ``summary.png`` (flattened names); default
            :data:`DEFAULT_PLOT_METRICS` that have values.
        ray_init: extra keyword arguments for ``ray.init`` when the sweep starts Ray itself.
        timeout: each run's wall-clock limit [s]: ``None`` the rule of :func:`default_timeout`, 0 none.
            A run that reaches it stops where it is and is recorded as ``timeout`` (its files kept); a
            local worker that does not answer by :func:`hard_limit` is killed and replaced (a run that
            hangs inside a solver); ``workers=1`` runs in-process, so there only the first applies.

    Returns:
        The records, ``results.csv``'s rows and the counts; the tables and the plot are written also
        when the sweep was interrupted (Ctrl-C) or runs failed.

    Raises:
        ScenarioError: a point's scenario is invalid (nothing is written).
        SweepError: bad seeds, keep, workers or executor, ``ray`` missing, or ``out_dir`` holding another
            sweep (nothing is written).
    """
    t_start = time.perf_counter()
    scenario, out_dir = Path(scenario), Path(out_dir)
    seeds, points, keep = _check_request(scenario, seeds, points, keep, executor, workers, timeout, base)
    specs = _plan(scenario, points, seeds, base, keep)
    desc = _describe(scenario, points, seeds, base, keep)
    _check_folder(out_dir, desc)

    # Nothing was written until here.
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    _write_json(out_dir / "sweep.json", desc)
    notes: list[str] = list(dict.fromkeys(n for spec in specs for n in spec.scenario.notes))
    records, todo, stale = _records(specs, runs_dir, keep)
    if stale:
        notes.append(
            f"{stale} finished run(s) had another configuration (the scenario's defaults or --keep changed) "
            f"and are run again"
        )
    n_skipped = len(specs) - len(todo)
    total, done = len(specs), n_skipped
    if progress is not None:
        progress(done, total)

    def handle(j: int, payload: dict[str, Any]) -> None:
        nonlocal done
        k = todo[j]
        _store(specs[k], records[k], payload)
        done += 1
        if on_run is not None:
            on_run(records[k])
        if progress is not None:
            progress(done, total)

    jobs = [(specs[k].scenario, "trajectory" in keep, _run_limit(specs[k].scenario, timeout)) for k in todo]
    interrupted = False
    if jobs:
        if executor == "ray":
            interrupted = _run_ray(jobs, workers, address, handle, ray_init)
        else:
            interrupted = _run_local(jobs, min(workers or _cores(), len(jobs)), handle)
    return _finish(out_dir, records, points, plot_metrics, n_skipped, interrupted, notes, t_start)


def _check_request(
    scenario: Path, seeds: Sequence[int], points: Sequence[Mapping[str, str]], keep: Sequence[str],
    executor: str, workers: int | None, timeout: float | None, base: Sequence[str],
) -> tuple[list[int], list[dict[str, str]], list[str]]:  # fmt: skip
    """The sweep's arguments checked before anything is written: seeds, points, keep, workers, executor."""
    seeds = [int(s) for s in seeds]
    points = [dict(p) for p in points]
    keep = list(dict.fromkeys(keep))
    if not seeds:
        raise SweepError("seeds: need at least one seed")
    if len(set(seeds)) < len(seeds) or min(seeds) < 0:
        raise SweepError(f"seeds: expected distinct seeds >= 0, got {seeds}")
    if not points:
        raise SweepError("points: need at least one grid point")
    bad = [k for k in keep if k not in KEEP_CHOICES]
    if bad:
        raise SweepError(f"keep: unknown output '{bad[0]}'; choose from {', '.join(KEEP_CHOICES)}")
    if executor not in EXECUTORS:
        raise SweepError(f"executor: unknown '{executor}'; choose from {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise SweepError(f"workers: expected a positive number, got {workers}")
    if timeout is not None and not (math.isfinite(timeout) and timeout >= 0):
        raise SweepError(f"timeout: expected seconds >= 0 (0: no limit), got {timeout}")
    for item in base:
        _check_key(item.partition("=")[0].strip(), f"--set '{item}'")
    for p in points:
        for k in p:
            _check_key(k, f"grid point {p}")
    if executor == "ray":
        _import_ray()
    if not scenario.is_file():
        raise ScenarioError(f"{scenario}: scenario file not found")
    return seeds, points, keep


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


def _run_limit(sc: Scenario, timeout: float | None) -> float | None:
    """A run's soft time limit [s]: ``None`` asks for :func:`default_timeout`, 0 for none."""
    return default_timeout(sc) if timeout is None else (float(timeout) or None)

def _finish(
    out_dir: Path,
    records: list[RunRecord],
    points: Sequence[Mapping[str, str]],
    plot_metrics: Sequence[str] | None,
    n_skipped: int,
    interrupted: bool,
    notes: list[str],
    t_start: float,
) -> SweepResult:
    """Write results.csv, summary.csv and summary.png; return the result."""
    from hmas_mj.analysis.rundir import write_text

    keys = list(dict.fromkeys(k for p in points for k in p))
    rows, columns = _rows(records, keys)
    paths = {
        "sweep": out_dir / "sweep.json",
        "runs": out_dir / "runs",
        "results": out_dir / "results.csv",
        "summary": out_dir / "summary.csv",
        "plot": out_dir / "summary.png",
    }
    write_text(paths["results"], _csv(rows, columns))
    summary, scolumns = _summary(records, rows, columns, keys)
    write_text(paths["summary"], _csv(summary, scolumns))
    available = {c[: -len(".mean")] for c in scolumns if c.endswith(".mean")}
    if plot_metrics is None:
        chosen = [m for m in DEFAULT_PLOT_METRICS if m in available]
    else:
        chosen = [m for m in plot_metrics if m in available]
        missing = [m for m in plot_metrics if m not in available]
        if missing:
            hint = ", ".join(sorted(available)[:8])
            notes.append(
                f"--metrics: no values for {', '.join(missing)} (numeric metrics include {hint}, ...)"
            )
    title = next((r.metrics["scenario"] for r in records if r.metrics and "scenario" in r.metrics), "sweep")
    try:
        _write_bytes(paths["plot"], _plot(summary, keys, chosen, title))
    except Exception as e:  # noqa: BLE001 - the tables are written; a plotting problem must not hide them
        notes.append(f"summary.png not written: {type(e).__name__}: {e}")
        del paths["plot"]
    _write_campaign(out_dir, records, paths, notes)
    n_ok = sum(r.status == "ok" for r in records)
    n_failed = sum(r.status == "failed" for r in records)
    n_timeout = sum(r.status == "timeout" for r in records)
    return SweepResult(
        rows=rows,
        runs=records,
        n_ok=n_ok,
        n_failed=n_failed,
        n_skipped=n_skipped,
        n_pending=len(records) - n_ok - n_failed - n_timeout,
        n_timeout=n_timeout,
        interrupted=interrupted,
        paths=paths,
        wall_time=time.perf_counter() - t_start,
        notes=notes,
    )


def _write_campaign(out_dir: Path, records: list[RunRecord], paths: dict[str, Path], notes: list[str]) -> None:
    """campaign.csv, campaign.md and campaign.png when the runs have encounters (:mod:`hmas_mj.experiments.campaign`)."""
    from hmas_mj.analysis.rundir import write_text
    from hmas_mj.experiments import campaign

    rows = campaign.encounter_rows(records)
    if not rows:
        return
    paths["campaign_table"] = out_dir / "campaign.csv"
    paths["campaign"] = out_dir / "campaign.md"
    write_text(paths["campaign_table"], campaign.csv_text(rows))
    write_text(paths["campaign"], campaign.markdown(records, rows) + "\n")
    try:
        _write_bytes(out_dir / "campaign.png", campaign.plot(rows))
        paths["campaign_plot"] = out_dir / "campaign.png"
    except Exception as e:  # noqa: BLE001 - the tables are written; a plotting problem must not hide them
        notes.append(f"campaign.png not written: {type(e).__name__}: {e}")


# --------------------------------------------------------------------------------------------------
# Command line: `hmas-mj sweep` (cli.py adds this parser and calls `command`).


def add_parser(subparsers: Any) -> None:
    """Add the ``sweep`` subcommand to an ``argparse`` subparsers object (its handler is :func:`command`)."""
    p = subparsers.add_parser(
        "sweep",
        help="run a scenario over a grid of overrides and seeds; one table of metrics",
        description="Run the cross product of --grid values and seeds, each point a normal run under "
        "OUT/runs/, then write OUT/results.csv, OUT/summary.csv and OUT/summary.png. Rerunning the same "
        "command redoes only failed or missing runs. See docs/sweeps.md.",
    )
    p.add_argument("scenario", type=Path, help="scenario file (TOML)")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="sweep a scenario key over values (repeatable: the cross product); KEY1+KEY2=A1:A2,B1:B2 "
        "moves two keys together; values are TOML, split on commas outside brackets",
    )
    p.add_argument("--seeds", type=int, default=1, help="seeds per grid point (default 1)")
    p.add_argument("--seed-start", type=int, default=0, help="first seed (default 0)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key in every run, e.g. --set run.duration=20 (repeatable)",
    )
    p.add_argument("--out", type=Path, required=True, help="sweep folder (created; reused to resume)")
    p.add_argument(
        "--workers", type=int, default=None, help="processes (local; default: the core count) or Ray tasks"
    )
    p.add_argument("--executor", choices=EXECUTORS, default="local", help="local process pool or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (with --executor ray)")
    p.add_argument(
        "--keep", action="append", choices=KEEP_CHOICES, default=[], help="also keep this output (repeatable)"
    )
    p.add_argument(
        "--metrics",
        action="append",
        default=None,
        metavar="NAME[,NAME...]",
        help="metrics to plot in summary.png (flattened names, e.g. privacy.against_private.attacker_rmse)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="each run's wall-clock limit in seconds; a run reaching it is recorded as 'timeout' and the "
        "sweep goes on (default: 60 s + 2 ms per agent and control step; 0: no limit)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress and no summary (failures still shown)")
    p.set_defaults(handler=command)


def command(args: argparse.Namespace) -> int:
    """Run ``hmas-mj sweep``; returns the exit status (0 ok, 1 a run failed, 2 bad input, 130 Ctrl-C)."""
    err = sys.stderr
    try:
        if args.seeds < 1:
            raise SweepError(f"--seeds: expected at least 1, got {args.seeds}")
        if args.seed_start < 0:
            raise SweepError(f"--seed-start: expected a seed >= 0, got {args.seed_start}")
        if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout >= 0):
            raise SweepError(f"--timeout: expected seconds >= 0 (0: no limit), got {args.timeout:g}")
        if args.address is not None and args.executor != "ray":
            raise SweepError("--address: only with --executor ray")
        points = grid_points(parse_grid(args.grid))
        seeds = list(range(args.seed_start, args.seed_start + args.seeds))
        metrics = [m.strip() for item in args.metrics or [] for m in item.split(",") if m.strip()] or None
        reporter = _Reporter(quiet=args.quiet)
        try:
            options = {k: getattr(args, k) for k in ("workers", "executor", "address", "keep", "timeout")}
            result = run_sweep(
                args.scenario, points, seeds, args.out, base=args.overrides, **options,
                progress=reporter.progress, on_run=reporter.on_run, plot_metrics=metrics,
            )  # fmt: skip
        finally:
            reporter.close()
    except HmasError as e:
        print(f"hmas-mj: error: {e}", file=err)
        return 2
    except KeyboardInterrupt:
        print("hmas-mj: sweep interrupted; rerun the same command to finish it", file=err)
        return 130
    except OSError as e:  # the sweep folder cannot be written (permissions, a full disk)
        print(f"hmas-mj: error: {e}", file=err)
        return 1
    for note in result.notes:
        print(f"hmas-mj: note: {note}", file=err)
    failed = [r for r in result.runs if r.status in ("failed", "timeout")]
    for r in failed:
        what = "timed out" if r.status == "timeout" else "failed"
        print(f"hmas-mj: run {r.name} {what}: {r.error} ({r.path / 'failed.json'})", file=err)
    if not args.quiet:
        timeouts = f"{result.n_timeout} timed out, " if result.n_timeout else ""
        print(
            f"sweep: {len(result.runs)} runs: {result.n_ok} ok ({result.n_skipped} already done), "
            f"{result.n_failed} failed, {timeouts}{result.n_pending} not run, in {result.wall_time:.1f} s",
            file=err,
        )
        for name, path in result.paths.items():
            print(f"{name:<9} {path}", file=err)
    if result.interrupted:
        print(
            f"hmas-mj: sweep interrupted; kept {result.n_ok} finished runs in {args.out}; rerun the same "
            f"command to finish it",
            file=err,
        )
        return 130
    if failed:
        print(
            f"hmas-mj: {len(failed)} run(s) failed or timed out; rerun the same command to redo them", file=err
        )
        return 1
    return 0


class _Reporter:
    """Progress on stderr: a tqdm bar on a terminal, else a line per finished run."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.bar: Any = None
        self.tty = sys.stderr.isatty()
        self.done, self.total = 0, 0

    def progress(self, done: int, total: int) -> None:
        self.done, self.total = done, total
        if self.quiet or not self.tty:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", desc="sweep", file=sys.stderr)
        self.bar.n = done
        self.bar.refresh()

    def on_run(self, rec: RunRecord) -> None:
        if self.quiet or self.tty:
            return
        wall = f" in {rec.wall_time:.1f} s" if rec.wall_time is not None else ""
        why = f": {rec.error}" if rec.error else ""
        print(
            f"sweep: [{self.done + 1}/{self.total}] {rec.name} {rec.status}{wall}{why}",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
