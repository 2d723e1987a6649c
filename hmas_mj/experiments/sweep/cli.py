"""The ``hmas-mj sweep`` command."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from hmas_mj.errors import HmasError, stop_status
from hmas_mj.experiments.sweep.errors import EXECUTORS, KEEP_CHOICES, SweepError
from hmas_mj.experiments.sweep.grid import grid_points, parse_grid
from hmas_mj.experiments.sweep.run import run_sweep
from hmas_mj.experiments.sweep.store import RunRecord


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
    """Run ``hmas-mj sweep``; returns the exit status (0 ok, 1 a run failed, 2 bad input, 130 Ctrl-C, 143 SIGTERM)."""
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
        return stop_status()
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
        return stop_status()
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
