"""``hmas-mj view``: a run's recording in the Rerun viewer, native or served to a browser."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from hmas_mj.cli.common import port_arg


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj view``."""
    view = sub.add_parser("view", help="open DIR/run.rrd in the Rerun viewer")
    view.add_argument("run_dir", type=Path, help="a run folder, or an .rrd file")
    view.add_argument(
        "--web", action="store_true", help="serve Rerun's web viewer on 127.0.0.1 (no display needed)"
    )
    view.add_argument("--port", type=port_arg, default=9090, help="the web viewer's port (--web; default 9090)")
    view.set_defaults(handler=_view)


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
