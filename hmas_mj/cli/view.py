"""``hmas-mj view``: a run's recording in the Rerun viewer, native or served to a browser."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hmas_mj.cli.common import port_arg


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj view``."""
    view = sub.add_parser("view", help="open DIR/run.rrd in the Rerun viewer")
    view.add_argument("run_dir", type=Path, help="a run folder, or an .rrd file")
    view.add_argument(
        "--web", action="store_true", help="serve Rerun's web viewer on 127.0.0.1 (no display needed)"
    )
    view.add_argument(
        "--port", type=port_arg, default=9090, help="the web viewer's port (--web; default 9090)"
    )
    view.set_defaults(handler=_view)


def _view(args: argparse.Namespace) -> int:
    path = args.run_dir / "run.rrd" if args.run_dir.is_dir() else args.run_dir
    if not path.is_file():
        print(
            f"hmas-mj: error: {path}: no such recording (was the run made with output.rrd = false?)",
            file=sys.stderr,
        )
        return 2
    if path.suffix != ".rrd":
        print(f"hmas-mj: error: {path}: not a Rerun recording (.rrd); give a run folder or its run.rrd",
              file=sys.stderr)  # fmt: skip
        return 2
    if not args.web and not _has_display():
        print(
            "hmas-mj: error: no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
            f"use `hmas-mj view {args.run_dir} --web` and open the printed address in a browser",
            file=sys.stderr,
        )
        return 2
    if not args.web:
        # The viewer ships with rerun-sdk; `python -m rerun FILE` is the same as the `rerun` command. It runs
        # in a process group of its own, stopped whole however this command ends.
        proc = subprocess.Popen(viewer_command(path), start_new_session=True)
        try:
            return proc.wait()
        finally:
            _stop_group(proc)
    if free_port(args.port) != args.port:
        print(f"hmas-mj: error: --port {args.port}: in use on 127.0.0.1 (another viewer?); choose "
              "another port", file=sys.stderr)  # fmt: skip
        return 2
    with serve_web(path, args.port) as (url, proc):
        print(f"serving the Rerun web viewer at {url} (Ctrl-C to stop)", file=sys.stderr)
        return proc.wait()


@contextmanager
def serve_web(path: Path, port: int, quiet: bool = False) -> Iterator[tuple[str, subprocess.Popen]]:
    """Rerun's web viewer on 127.0.0.1:``port`` with the recording ``path`` served beside it as a file
    (:class:`RecordingServer`); gives the address that opens the one on the other, and the viewer's
    process. The viewer runs in a process group of its own, stopped whole however the block ends (Ctrl-C,
    SIGTERM, an error): a web viewer left behind kept its ports and a core busy. ``quiet``: its output to
    /dev/null (its INFO log, which names a proxy address that shows an empty viewer, is off either way)."""
    with RecordingServer(path) as rrd_url:
        env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}
        out = subprocess.DEVNULL if quiet else None
        cmd = viewer_command(None, True, port, free_port(_GRPC_PORT))
        proc = subprocess.Popen(cmd, start_new_session=True, env=env, stdout=out, stderr=out)
        try:
            yield web_viewer_url(port, rrd_url), proc
        finally:
            _stop_group(proc)


class RecordingServer:
    """Serves one recording file over HTTP on 127.0.0.1 (a free port, a thread of this process) for the web
    viewer to load as a file: loaded so, the viewer lists it as loading until the last byte is in
    (``examples/viewer_screenshot.py`` waits for that) and shows no "latency" badge, which a recording
    streamed through Rerun's gRPC proxy gets (its age: the time since the file was written).
    ``with RecordingServer(path) as url:`` gives the file's URL."""

    def __init__(self, path: Path):
        import http.server

        name = path.name

        class Handler(http.server.SimpleHTTPRequestHandler):
            def send_head(self):  # noqa: ANN202 - the one file, nothing else
                if self.path.split("?")[0].lstrip("/") != name:
                    self.send_error(404)
                    return None
                return super().send_head()

            def translate_path(self, url_path: str) -> str:
                return str(path)

            def end_headers(self) -> None:  # the viewer's page comes from another port
                self.send_header("Access-Control-Allow-Origin", "*")
                super().end_headers()

            def log_message(self, *args: object) -> None:
                pass

        self._server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}/{name}"

    def __enter__(self) -> str:
        import threading

        threading.Thread(target=self._server.serve_forever, name="rrd-server", daemon=True).start()
        return self.url

    def __exit__(self, *exc: object) -> None:
        self._server.shutdown()
        self._server.server_close()


def _stop_group(proc: subprocess.Popen, grace: float = 5.0) -> None:
    """SIGTERM to ``proc``'s process group, SIGKILL after ``grace`` seconds if it is still there."""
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


def web_viewer_url(port: int, recording_url: str) -> str:
    """The address that opens the web viewer served on ``port`` on the recording at ``recording_url`` (an
    http:// file URL, :class:`RecordingServer`)."""
    from urllib.parse import quote

    return f"http://127.0.0.1:{port}/?url={quote(recording_url, safe='')}"


def viewer_command(
    path: Path | None, web: bool = False, port: int = 9090, grpc: int | None = None
) -> list[str]:
    """The Rerun viewer command: the native viewer on the recording ``path``, or (``web``) Rerun's web viewer
    served on 127.0.0.1:port, with its gRPC endpoint on 127.0.0.1:grpc (default Rerun's 9876) and the
    recording ``path`` streamed through it, or none (None: the page loads one by URL,
    :func:`web_viewer_url`)."""
    cmd = [sys.executable, "-m", "rerun"]
    if web:
        cmd += ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(port)]
        cmd += ["--port", str(grpc or _GRPC_PORT)]
    return cmd if path is None else [*cmd, str(path)]
