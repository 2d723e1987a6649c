"""``hmas-mj run`` and ``hmas-mj validate``: a scenario file run headless into a run folder, or checked."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hmas_mj.cli.common import add_scenario_args, error, frame_bar, load, notice
from hmas_mj.errors import HmasError, Terminated, stop_status


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj run``."""
    run = sub.add_parser("run", help="run a scenario headless and write its outputs")
    add_scenario_args(run)
    run.add_argument("--out", type=Path, required=True, help="output folder (created if missing)")
    run.add_argument("--overwrite", action="store_true", help="replace the run DIR already holds")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    run.add_argument("--video", action="store_true", help="also write DIR/video.mp4 (as output.video = true)")
    run.add_argument("--no-shadows", action="store_true", help="video without shadows (faster in software)")
    run.set_defaults(handler=command)


def command(args: argparse.Namespace) -> int:
    """Run the scenario into ``args.out``."""
    if args.video:
        args.overrides.append("output.video=true")
    scenario = load(args)
    if isinstance(scenario, int):
        return scenario
    return _run(scenario, args.out, quiet=args.quiet, shadows=not args.no_shadows, overwrite=args.overwrite)


def _run(scenario, out_dir: Path, quiet: bool, shadows: bool = True, overwrite: bool = False) -> int:  # noqa: ANN001
    """``hmas-mj run``: one run per folder at a time (a second one is refused, naming the first)."""
    from hmas_mj.analysis.rundir import lock_out_dir, unlock_out_dir

    try:
        lock_out_dir(out_dir)
    except HmasError as e:
        return error(e)
    try:
        return _run_locked(scenario, out_dir, quiet, shadows, overwrite)
    finally:
        unlock_out_dir(out_dir)


def _step_bar(quiet: bool, n: int, label: str):  # noqa: ANN202 - (progress callback, bar) or (None, None)
    """A progress bar over a run's n steps on a terminal (refreshed 200 times at most)."""
    if quiet or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=n, unit="step", desc=label, file=sys.stderr, mininterval=0.25)
    every = max(1, n // 200)

    def progress(k: int) -> None:
        if k % every == 0 or k == n:
            bar.n = k
            bar.refresh()

    return progress, bar


def _run_locked(scenario, out_dir: Path, quiet: bool, shadows: bool, overwrite: bool) -> int:  # noqa: ANN001
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.analysis.rundir import check_out_dir
    from hmas_mj.outputs import stage_figures_and_video, stage_outputs
    from hmas_mj.sim.runner import Simulation

    try:
        sim = Simulation(scenario)
        existed = out_dir.is_dir()
        check_out_dir(out_dir, overwrite)  # before the simulation: a bad --out is found at once
    except HmasError as e:
        return error(e)
    progress, bar = _step_bar(quiet, scenario.run.n_steps, scenario.run.name)
    try:
        result = sim.run(progress)
    finally:
        if bar is not None:
            bar.close()
    if result.interrupted and not result.trajectory.steps:
        # stopped before one step was done: no run folder (a 0-step one would refuse the rerun)
        if not existed and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()
        word = "terminated" if Terminated.seen else "interrupted"
        print(f"hmas-mj: {word} before the first step; nothing written", file=sys.stderr)
        return stop_status()
    metrics = compute_metrics(result)
    times = {"simulation": result.wall_time}
    # Everything, figures and video included, goes into a staging folder that replaces DIR's content in
    # one step at the end (outputs.StagedRun): a reader or a kill sees the previous run or this one.
    staged = stage_outputs(out_dir, result, metrics, times=times)
    stop: int | None = None
    try:
        # Figures and video only for a run that was not stopped by the user (a video can take minutes).
        if result.trajectory.steps and not result.interrupted:
            from hmas_mj.workers import cores

            per_frame, frames = frame_bar(quiet, "video")
            # no bar (not a terminal): say what takes the next minutes
            say = None if quiet or frames is not None else notice
            try:
                stage_figures_and_video(staged, result, times, shadows=shadows, workers=cores(),
                                        progress=per_frame, notice=say)  # fmt: skip
            except (HmasError, OSError, RuntimeError, ValueError) as e:
                print(f"hmas-mj: error: figures or video: {e} (the run's files are written)", file=sys.stderr)
                stop = 1 if result.completed else None
            except KeyboardInterrupt:
                print("hmas-mj: figures or video interrupted (the run's files are written)", file=sys.stderr)
                stop = stop_status()
            finally:
                if frames is not None:
                    frames.close()
    finally:
        paths = staged.commit()
    if stop is not None:
        return stop
    if not quiet:
        _summary(metrics, paths)
        print("wall time          " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items()))
    if result.completed:
        return 0
    terminated = metrics.get("stopped_by") == "terminate"
    stop = "terminated" if terminated else "interrupted"
    reason = stop if result.interrupted else f"failed: {result.error}"
    print(
        f"hmas-mj: run {reason} at t = {metrics['sim_time']:.2f} s; "
        f'kept what was recorded ({metrics["steps"]} steps, "completed": false) in {out_dir}',
        file=sys.stderr,
    )
    if result.interrupted:
        return 143 if terminated else 130
    return 1


def _fmt(x: float | None, unit: str = "m") -> str:
    return "n/a" if x is None else f"{x:.4g} {unit}"


def _summary(m: dict, paths: dict[str, Path]) -> None:
    steady, first = m.get("real_time_factor_after_first_step"), m.get("first_step_wall_time")
    speed = (f"{steady:.1f}x real time after the first step, which took {first:.2f} s with numba's one-time "
             "compile" if steady is not None and first is not None
             else f"{m['real_time_factor']:.1f}x real time")  # fmt: skip
    print(
        f"scenario           {m['scenario']} (seed {m['seed']}), {m['sim_time']:.2f} s simulated "
        f"in {m['wall_time']:.2f} s ({speed})"
    )
    print(
        f"formation RMSE     {_fmt(m['formation_rmse'])} over {m['eval_window']} s "
        f"(mean {_fmt(m['formation_error_mean'])})"
    )
    print(f"observer RMSE      {_fmt(m['observer_rmse'])}")
    print(
        f"min distance       agents {_fmt(m['min_distance_agents'])}, obstacles "
        f"{_fmt(m['min_distance_obstacle'])}; safety violations {m['safety_violations']}"
    )
    limits = m.get("effective_input_limit", m["input_limit"])  # the bound applied (scenario's or platform's)
    worst = max((m["max_input"][n] or 0.0) / limits[n] for n in m["max_input"]) if m["max_input"] else 0
    clipped = m.get("input_clipped_steps_total", 0)
    print(
        f"largest input      {worst:.0%} of its applied limit (controller output, before clipping); "
        f"clipped in {clipped} steps"
    )
    for name, path in paths.items():
        print(f"{name:<18} {path}")
