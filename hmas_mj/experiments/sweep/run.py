""":func:`run_sweep`: plan, skip what is done, execute, store, tabulate."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hmas_mj.config.scenario import Scenario
from hmas_mj.errors import ScenarioError
from hmas_mj.experiments.sweep.errors import EXECUTORS, KEEP_CHOICES, SweepError
from hmas_mj.experiments.sweep.grid import _check_key
from hmas_mj.experiments.sweep.jobs import _import_ray, default_timeout, execute
from hmas_mj.experiments.sweep.plot import DEFAULT_PLOT_METRICS, _plot
from hmas_mj.experiments.sweep.store import (
    RunRecord,
    _check_folder,
    _describe,
    _records,
    _Spec,
    _store,
    _write_bytes,
    _write_json,
    run_name,
)
from hmas_mj.experiments.sweep.tables import _csv, _rows, _summary, _write_campaign
from hmas_mj.loading import load_scenario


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
    from hmas_mj.analysis.rundir import lock_out_dir, unlock_out_dir

    t_start = time.perf_counter()
    scenario, out_dir = Path(scenario), Path(out_dir)
    seeds, points, keep = _check_request(scenario, seeds, points, keep, executor, workers, timeout, base)
    lock_out_dir(out_dir)  # one sweep per folder at a time (OutputError, an HmasError, names the holder)
    try:
        specs, records, todo, notes = _open(scenario, points, seeds, base, keep, out_dir)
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

        keep_trajectory = "trajectory" in keep
        jobs = [(specs[k].scenario, keep_trajectory, _run_limit(specs[k].scenario, timeout)) for k in todo]
        interrupted = execute(jobs, executor, workers, address, handle, ray_init)
        return _finish(out_dir, records, points, plot_metrics, n_skipped, interrupted, notes, t_start)
    finally:
        unlock_out_dir(out_dir)


def _open(
    scenario: Path, points: list[dict[str, str]], seeds: list[int], base: Sequence[str], keep: list[str],
    out_dir: Path,
) -> tuple[list[_Spec], list[RunRecord], list[int], list[str]]:  # fmt: skip
    """Plan the runs, check ``out_dir`` holds this sweep or nothing, and only then write ``sweep.json``.

    Returns the planned runs, a record per run (done ones from disk), the indices still to run, and the
    notes for the summary (the scenario's, and how many finished runs are run again).
    """
    from hmas_mj.analysis.rundir import refuse_foreign_folder

    refuse_foreign_folder(out_dir, ("sweep.json", "runs"), "a sweep")  # before any work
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
    return specs, records, todo, notes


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
