"""Command line: ``hmas-mj run | validate | render | figures | view | reproduce | sweep | falsify | bench |
generate``.

``hmas-mj COMMAND -h`` describes each.

Exit status: 0 for a completed run (or a valid file), 1 for a run that failed, 2 for bad input
(a scenario error or bad arguments), 130 for a command stopped with Ctrl-C, 143 with SIGTERM (every
command, whatever was running when the signal came: a pool, a render, a run's video).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from hmas_mj import __version__
from hmas_mj.config.files import SCENARIOS_DIR
from hmas_mj.config.scenario import CAMERAS, VIDEO_QUALITIES
from hmas_mj.errors import HmasError, ScenarioError, Terminated, stop_status


def _error(e: object, code: int = 2) -> int:
    """Say what went wrong on one line (no traceback) and give the exit status (2: bad input)."""
    print(f"hmas-mj: error: {e}", file=sys.stderr)
    return code


def _overrides(q: argparse.ArgumentParser, help: str = "override a scenario key (repeatable)") -> None:
    q.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help)


def _scenario_args(q: argparse.ArgumentParser) -> None:
    q.add_argument("scenario", type=Path, help="scenario file (TOML)")
    _overrides(q, "override a scenario key, e.g. --set run.duration=20 (repeatable; value read as TOML)")


def _add_run(sub: argparse._SubParsersAction) -> None:
    run = sub.add_parser("run", help="run a scenario headless and write its outputs")
    _scenario_args(run)
    run.add_argument("--out", type=Path, required=True, help="output folder (created if missing)")
    run.add_argument("--overwrite", action="store_true", help="replace the run DIR already holds")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    run.add_argument("--video", action="store_true", help="also write DIR/video.mp4 (as output.video = true)")
    run.add_argument("--no-shadows", action="store_true", help="video without shadows (faster in software)")


def _add_render(sub: argparse._SubParsersAction) -> None:
    ren = sub.add_parser("render", help="re-render a finished run's video from DIR/trajectory.npz")
    ren.add_argument("run_dir", type=Path, help="a folder written by `hmas-mj run`")
    ren.add_argument("--out", type=Path, default=None, help="video file (default: DIR/video.mp4)")
    ren.add_argument("--camera", choices=CAMERAS, default=None, help="default: the run's output.camera")
    ren.add_argument("--follow", default=None, metavar="AGENT", help="agent the follow camera looks at")
    ren.add_argument("--size", type=_size, default=None, metavar="WxH", help="e.g. 1920x1080 (even numbers)")
    ren.add_argument("--fps", type=_positive_int, default=None, help="frames per second")
    ren.add_argument("--trail", type=float, default=None, help="seconds of path drawn behind each agent")
    ren.add_argument("--no-shadows", action="store_true", help="no shadows (about 1.6x faster in software)")
    ren.add_argument("--quality", choices=VIDEO_QUALITIES, default=None,
                     help="draft, standard or paper (default: the run's output.quality)")  # fmt: skip
    ren.add_argument("--quiet", action="store_true", help="no progress bar")
    ren.add_argument(
        "--from", dest="start", type=float, default=None, metavar="S", help="first second to render"
    )
    ren.add_argument("--to", dest="end", type=float, default=None, metavar="S", help="last second to render")
    ren.add_argument(
        "--workers", type=_positive_int, default=None, help="processes rendering frames (default: the cores)"
    )


def _add_still(sub: argparse._SubParsersAction) -> None:
    st = sub.add_parser("still", help="one frame of a finished run as a PNG (for figures)")
    st.add_argument("run_dir", type=Path, help="a folder written by `hmas-mj run`")
    st.add_argument("--time", type=float, required=True, metavar="S", help="the moment of the run [s]")
    st.add_argument("--out", type=Path, default=None, help="PNG file (default: DIR/still_<time>s.png)")
    st.add_argument("--camera", choices=CAMERAS, default=None, help="default: the run's output.camera")
    st.add_argument("--size", type=_size, default=None, metavar="WxH", help="e.g. 1920x1080 (even numbers)")
    st.add_argument("--no-shadows", action="store_true", help="no shadows")
    st.add_argument("--quality", choices=VIDEO_QUALITIES, default=None,
                    help="draft, standard or paper (default: the run's output.quality)")  # fmt: skip


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    rep = sub.add_parser(
        "reproduce", help="the paper's Tables I-III measured here, beside the paper's values"
    )
    rep.add_argument(
        "--table", dest="tables", action="append", choices=("1", "2", "3"), default=None,
        help="a table to run (repeatable; default all three)",
    )  # fmt: skip
    rep.add_argument(
        "--seeds", type=_positive_int, default=10, help="seeds per loss level (Table II; default 10)"
    )
    rep.add_argument(
        "--workers", type=_positive_int, default=None, help="processes (default: the core count)"
    )
    rep.add_argument(
        "--out", type=Path, default=Path("reproduce"), help="folder for tables.md and tables.csv"
    )
    rep.add_argument(
        "--readme", type=Path, default=None, help="also paste the tables into this README's markers"
    )
    _overrides(rep, "override applied to every run (e.g. a shorter run.duration for a quick look)")


def _add_bench(sub: argparse._SubParsersAction) -> None:
    ben = sub.add_parser("bench", help="time per step by phase, against the bare physics + solver loop")
    ben.add_argument("scenario", nargs="?", type=Path, default=None, help="default: the paper scenario")
    _overrides(ben)
    ben.add_argument("--no-recording", action="store_true", help="leave out the run.rrd timing")
    ben.add_argument(
        "--peer", action="store_true",
        help="also the six-agent controller through cvxpy (needs hmas-mj[bench])",
    )
    ben.add_argument("--peer-steps", type=_positive_int, default=300, help="control steps of --peer")
    ben.add_argument(
        "--scaling", action="store_true",
        help="bench scenarios/swarm_{16,64,256}.toml each in its own process (with --set applied)",
    )  # fmt: skip
    ben.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")


def _add_run_folder_tools(sub: argparse._SubParsersAction) -> None:
    fig = sub.add_parser("figures", help="(re)draw a finished run's figures into DIR/figures")
    fig.add_argument("run_dir", type=Path, help="a folder written by `hmas-mj run`")
    fig.add_argument(
        "--format", dest="formats", action="append", choices=("png", "pdf", "svg"), default=None,
        help="file format (repeatable; default png and pdf)",
    )  # fmt: skip
    view = sub.add_parser("view", help="open DIR/run.rrd in the Rerun viewer")
    view.add_argument("run_dir", type=Path, help="a run folder, or an .rrd file")
    view.add_argument(
        "--web", action="store_true", help="serve Rerun's web viewer on 127.0.0.1 (no display needed)"
    )
    view.add_argument("--port", type=_port, default=9090, help="the web viewer's port (--web; default 9090)")
    val = sub.add_parser("validate", help="check a scenario file and print its resolved form")
    _scenario_args(val)
    val.add_argument("--print", dest="show", action="store_true", help="print the resolved scenario")


def _add_study(sub: argparse._SubParsersAction) -> None:
    st = sub.add_parser(
        "study", help="run one of the paper's tables (or the scheme comparison), print Markdown"
    )
    st.add_argument("name", choices=("table1", "table2", "schemes", "privacy"))
    st.add_argument(
        "scenario", nargs="?", type=Path, default=Path("scenarios/privacy_agent4.toml"),
        help="scenario file (default: scenarios/privacy_agent4.toml)",
    )  # fmt: skip
    st.add_argument("--seeds", type=int, default=10, help="seeds per loss level (table2; default 10)")
    st.add_argument("--keys", type=int, default=20, help="mask keys per keyed scheme (privacy; default 20)")
    _overrides(st, "override a scenario key in every run (repeatable)")
    st.add_argument("--workers", type=int, default=None, help="processes (default: the core count)")
    st.add_argument("--out", type=Path, default=None, help="also write the table to this file")


def _parser() -> argparse.ArgumentParser:
    from hmas_mj.experiments import falsify, generate, sweep

    p = argparse.ArgumentParser(prog="hmas-mj", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"hmas-mj {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_render(sub)
    _add_still(sub)
    _add_reproduce(sub)
    _add_bench(sub)
    generate.add_parser(sub)
    sweep.add_parser(sub)
    falsify.add_parser(sub)
    _add_run_folder_tools(sub)
    _add_study(sub)
    return p


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WIDTHxHEIGHT, e.g. 1280x720") from None
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"'{text}': width and height must be positive and even (H.264)")
    return w, h


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a port number") from None
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v} is not a port (1 to 65535)")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v <= 0:
        raise argparse.ArgumentTypeError(f"'{text}' is not a positive whole number")
    return v


def _terminate(signum: int, frame: object) -> None:
    Terminated.seen = True
    raise Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; SIGTERM is handled like Ctrl-C (outputs kept), and neither prints a traceback."""
    import signal
    import threading

    Terminated.seen = False
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    else:  # called from a worker thread (tests): signals stay as they are
        previous = None
    try:
        return _main(argv)
    except KeyboardInterrupt as e:  # outside a run's own handling: start-up, planning, writing
        term = isinstance(e, Terminated) or Terminated.seen
        print(f"hmas-mj: {'terminated' if term else 'interrupted'}", file=sys.stderr)
        return 143 if term else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from hmas_mj.config.scenario import load_scenario

    handler = getattr(args, "handler", None) or _COMMANDS.get(args.command)
    if handler is not None:  # the commands that take no scenario file
        return handler(args)
    if args.command == "run" and args.video:
        args.overrides.append("output.video=true")
    try:
        scenario = load_scenario(args.scenario, args.overrides)
    except ScenarioError as e:
        return _error(e)
    for note in scenario.notes:
        print(f"hmas-mj: note: {note}", file=sys.stderr)
    if args.command == "validate":
        from hmas_mj.sim.runner import Simulation

        # The scene (its geometry decides some checks), the design (regulator, LQR, gains, masks) and the
        # first control step: what has no finite solution is refused here, not minutes into a run.
        try:
            Simulation(scenario).step()
        except HmasError as e:
            return _error(e)
        if args.show:
            print(scenario.to_toml(), end="")
        print(
            f"{args.scenario}: valid ({len(scenario.agents)} agents, {len(scenario.obstacles)} obstacles, "
            f"{scenario.run.n_steps} control steps)",
            file=sys.stderr,
        )
        return 0
    return _run(scenario, args.out, quiet=args.quiet, shadows=not args.no_shadows, overwrite=args.overwrite)


def _frame_bar(quiet: bool, label: str):  # noqa: ANN202 - (progress callback, bar) or (None, None)
    if quiet or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(unit="frame", desc=label, file=sys.stderr, mininterval=0.25)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    return progress, bar


def _render(args: argparse.Namespace) -> int:
    from hmas_mj.viz.video import render_run

    progress, bar = _frame_bar(args.quiet, "render")
    keys = ("camera", "size", "fps", "follow", "trail", "start", "end", "quality")
    options = {k: getattr(args, k) for k in keys}
    from hmas_mj.workers import cores

    options["workers"] = args.workers or cores()
    try:
        info = render_run(args.run_dir, args.out, **options, shadows=not args.no_shadows, progress=progress)
    except (HmasError, ScenarioError) as e:
        return _error(e)
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        print(
            f"video              {info.path} ({info.frames} frames, {info.size[0]}x{info.size[1]} at "
            f"{info.fps} fps, camera {info.camera}; rendered in {info.wall_time:.1f} s)"
        )
    return 0


def _still(args: argparse.Namespace) -> int:
    from hmas_mj.viz.video import render_still

    try:
        path = render_still(
            args.run_dir, args.time, args.out, camera=args.camera, size=args.size, shadows=not args.no_shadows,
            quality=args.quality,
        )
    except (HmasError, ScenarioError) as e:
        return _error(e)
    print(f"still              {path}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from hmas_mj.analysis.rundir import write_text
    from hmas_mj.config.scenario import load_scenario
    from hmas_mj.experiments import reproduce

    tables = sorted(set(args.tables or reproduce.TABLES))
    if "2" in tables and args.seeds < 2:
        print("hmas-mj: error: --seeds: need at least 2 seeds for a standard deviation", file=sys.stderr)
        return 2
    try:  # fail fast on a bad override, before any worker starts
        for name in ("privacy_agent4", *(f"obstacle_{c}" for c in reproduce.OBSTACLE_CASES)):
            load_scenario(SCENARIOS_DIR / f"{name}.toml", args.overrides)
    except ScenarioError as e:
        return _error(e)

    run = reproduce.sweep_runner(args.out / "runs", args.overrides, args.workers)
    try:
        rows = reproduce.reproduce(tables, run, SCENARIOS_DIR, args.seeds)
    except reproduce.IncompleteRunsError as e:
        return _error(e, 1)
    except HmasError as e:  # bad input found while planning (nothing was run)
        return _error(e)
    except KeyboardInterrupt:
        print(
            f"hmas-mj: interrupted; rerun the same command to resume ({args.out / 'runs'})", file=sys.stderr
        )
        return stop_status()
    args.out.mkdir(parents=True, exist_ok=True)
    md = reproduce.tables_markdown(rows)
    write_text(args.out / "tables.md", md)
    write_text(args.out / "tables.csv", reproduce.tables_csv(rows))
    print(md)
    print(f"written            {args.out / 'tables.md'}, {args.out / 'tables.csv'}")
    if args.readme is not None:
        try:
            done = reproduce.update_readme(args.readme, rows)
        except (ValueError, OSError) as e:
            return _error(e)
        print(f"README             {args.readme}: table(s) {', '.join(done)} replaced")
    return 0


def _bench(args: argparse.Namespace) -> int:
    import json

    from hmas_mj.config.scenario import load_scenario
    from hmas_mj.experiments import bench

    path = args.scenario or SCENARIOS_DIR / "paper_formation.toml"
    try:
        load_scenario(path, args.overrides)
    except ScenarioError as e:
        return _error(e)
    out: dict = {}
    if args.scaling:
        rows = bench.scaling([SCENARIOS_DIR / f"swarm_{n}.toml" for n in (16, 64, 256)], args.overrides)
        print(bench.scaling_report(rows))
        out["scaling"] = rows
    else:
        r = bench.bench(path, args.overrides, recording=not args.no_recording)
        print(bench.report(r))
        print(f"  peak RSS       {bench.peak_rss_mib():9.0f} MiB")
        out["bench"] = r.as_dict()
    if args.peer:
        from hmas_mj.experiments.cvxpy_qp import MissingExtraError, compare

        try:
            peer = compare(SCENARIOS_DIR / "paper_formation.toml", steps=args.peer_steps)
        except MissingExtraError as e:
            return _error(e)
        runs, ratio = peer["runs"], peer["ratio"]
        print(
            f"peer (cvxpy {peer['cvxpy_version']}, {peer['solver']}), paper scenario, {peer['steps']} steps:"
        )
        for way in ("shipped", "proxsuite", "cvxpy"):
            print(
                f"  {way:<10} controller {runs[way]['median_us']:9.1f} us median, "
                f"{runs[way]['mean_us']:9.1f} us mean per step"
            )
        for way in ("shipped", "proxsuite"):
            print(
                f"  cvxpy / {way:<10} {ratio[way]['median']:6.1f}x (median)  "
                f"{ratio[way]['mean']:6.1f}x (mean)"
            )
        out["peer"] = peer
    if args.json is not None:
        from hmas_mj.analysis.rundir import write_text

        write_text(args.json, json.dumps(out, indent=2, default=float) + "\n")
    return 0


def _figures(args: argparse.Namespace) -> int:
    from hmas_mj.viz.figures import write_figures

    try:
        paths = write_figures(args.run_dir, args.formats or ("png", "pdf"))
    except (FileNotFoundError, ValueError) as e:
        return _error(e)
    for path in paths:
        print(path)
    return 0


def _view(args: argparse.Namespace) -> int:
    path = args.run_dir / "run.rrd" if args.run_dir.is_dir() else args.run_dir
    if not path.is_file():
        print(
            f"hmas-mj: error: {path}: no such recording (was the run made with output.rrd = false?)",
            file=sys.stderr,
        )
        return 2
    if not args.web and not _has_display():
        print(
            "hmas-mj: error: no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
            f"use `hmas-mj view {args.run_dir} --web` and open the printed address in a browser",
            file=sys.stderr,
        )
        return 2
    grpc = free_port(_GRPC_PORT) if args.web else None
    if args.web:
        if free_port(args.port) != args.port:
            print(f"hmas-mj: error: --port {args.port}: in use on 127.0.0.1 (another viewer?); choose "
                  "another port", file=sys.stderr)  # fmt: skip
            return 2
        url = web_viewer_url(args.port, grpc)
        print(f"serving the Rerun web viewer at {url} (Ctrl-C to stop)", file=sys.stderr)
    # The viewer ships with rerun-sdk; `python -m rerun FILE` is the same as the `rerun` command. It runs
    # in a process group of its own, which is stopped whole however this command ends (Ctrl-C, SIGTERM,
    # an error): a web viewer left behind kept its ports and a core busy.
    proc = subprocess.Popen(viewer_command(path, args.web, args.port, grpc), start_new_session=True)
    try:
        return proc.wait()
    finally:
        _stop_group(proc)


def _stop_group(proc: subprocess.Popen, grace: float = 5.0) -> None:
    """SIGTERM to ``proc``'s process group, SIGKILL after ``grace`` seconds if it is still there."""
    import os
    import signal

    if proc.poll() is not None:
        return
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=grace)
            return
        except subprocess.TimeoutExpired:
            continue


def _has_display() -> bool:
    import os

    return sys.platform in ("darwin", "win32") or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


_GRPC_PORT = 9876  # Rerun's default for the server the web viewer reads the recording from


def free_port(preferred: int) -> int:
    """``preferred`` if nothing listens on it on 127.0.0.1, else a free port the system picks (so that two
    web viewers, or a viewer and a test, do not collide on Rerun's fixed default)."""
    import socket

    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", preferred))
        except OSError:
            s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def web_viewer_url(port: int, grpc: int | None) -> str:
    """The address that opens the web viewer on the served recording."""
    return f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc or _GRPC_PORT}%2Fproxy"


def viewer_command(path: Path, web: bool = False, port: int = 9090, grpc: int | None = None) -> list[str]:
    """The Rerun viewer command for a recording: native, or its web viewer served on 127.0.0.1:port with
    the recording's server on 127.0.0.1:grpc (default Rerun's 9876)."""
    cmd = [sys.executable, "-m", "rerun"]
    if web:
        cmd += ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(port)]
        cmd += ["--port", str(grpc or _GRPC_PORT)]
    return [*cmd, str(path)]


def _study(args: argparse.Namespace) -> int:
    from hmas_mj.config.scenario import load_scenario
    from hmas_mj.experiments import reproduce
    from hmas_mj.sim.runner import Simulation

    try:  # fail fast, before starting workers: the file, the overrides, and what building the run imports
        Simulation(load_scenario(args.scenario, list(args.overrides)))
    except HmasError as e:
        return _error(e)
    if args.seeds < 2 and args.name == "table2":
        print("hmas-mj: error: --seeds: need at least 2 seeds for a standard deviation", file=sys.stderr)
        return 2
    if args.keys < 1 and args.name == "privacy":
        print("hmas-mj: error: --keys: need at least 1 key", file=sys.stderr)
        return 2
    try:
        table = reproduce.study(
            args.name, args.scenario, args.seeds, args.keys, tuple(args.overrides), args.workers
        )
    except reproduce.IncompleteRunsError as e:
        return _error(e, 1)
    except KeyboardInterrupt:
        print("hmas-mj: interrupted", file=sys.stderr)
        return stop_status()
    print(table)
    if args.out is not None:
        from hmas_mj.analysis.rundir import write_text

        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text(args.out, table + "\n")
    return 0


def _run(scenario, out_dir: Path, quiet: bool, shadows: bool = True, overwrite: bool = False) -> int:  # noqa: ANN001
    """``hmas-mj run``: one run per folder at a time (a second one is refused, naming the first)."""
    from hmas_mj.analysis.rundir import lock_out_dir, unlock_out_dir

    try:
        lock_out_dir(out_dir)
    except HmasError as e:
        return _error(e)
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
        return _error(e)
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

            per_frame, frames = _frame_bar(quiet, "video")
            # no bar (not a terminal): say what takes the next minutes
            notice = None if quiet or frames is not None else _notice
            try:
                stage_figures_and_video(staged, result, times, shadows=shadows, workers=cores(),
                                        progress=per_frame, notice=notice)  # fmt: skip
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


def _notice(line: str) -> None:
    print(f"hmas-mj: {line}", file=sys.stderr, flush=True)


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


# The commands that take no scenario file, by name (generate and sweep set their own handler).
_COMMANDS = {
    "study": _study,
    "render": _render,
    "still": _still,
    "view": _view,
    "figures": _figures,
    "reproduce": _reproduce,
    "bench": _bench,
}

if __name__ == "__main__":
    sys.exit(main())
