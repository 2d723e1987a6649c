"""The hmas-mj command line: run, validate, render, still, figures, view, reproduce, study, sweep, falsify.

Also bench and generate. ``hmas-mj COMMAND -h`` describes each. Each command lives in a module of
:mod:`hmas_mj.cli` (or of :mod:`hmas_mj.experiments`) with an ``add_parser`` that names its handler;
this module only dispatches.

Exit status: 0 for a completed run (or a valid file), 1 for a run that failed, 2 for bad input
(a scenario error or bad arguments), 130 for a command stopped with Ctrl-C, 143 with SIGTERM (every
command, whatever was running when the signal came: a pool, a render, a run's video).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from hmas_mj import __version__
from hmas_mj.cli import bench, figures, render, reproduce, run, validate, view
from hmas_mj.cli.view import free_port, viewer_command, web_viewer_url
from hmas_mj.errors import Terminated

__all__ = ["free_port", "main", "viewer_command", "web_viewer_url"]


def _parser() -> argparse.ArgumentParser:
    from hmas_mj.experiments import falsify, generate, sweep

    p = argparse.ArgumentParser(prog="hmas-mj", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"hmas-mj {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for module in (run, render, reproduce, bench, generate, sweep, falsify, figures, view, validate):
        module.add_parser(sub)
    return p


# [s] how soon a signal that came inside a finalizer is delivered again (:func:`_stop`)
_REDELIVER = 0.05


def _in_finalizer(frame: FrameType | None) -> bool:
    """Whether the interrupted code runs inside an object's ``__del__``: Python prints an exception raised
    there ("Exception ignored in ...", with its traceback) and drops it."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


_received: list[int] = []  # the signals _stop took during this main()


def _stop(signum: int, frame: FrameType | None) -> None:
    """SIGTERM raises :class:`Terminated`, Ctrl-C KeyboardInterrupt, as Python's own handler does; one
    that lands in a finalizer (llvmlite's ``ObjectRef.__del__`` while numba loads its cache at start-up)
    is sent again a moment later instead of being printed and lost."""
    _received.append(signum)
    if signum == signal.SIGTERM:
        Terminated.seen = True
    if _in_finalizer(frame):
        threading.Timer(_REDELIVER, os.kill, (os.getpid(), signum)).start()
        return
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; SIGTERM is handled like Ctrl-C (outputs kept), and neither prints a traceback."""
    Terminated.seen = False
    _received.clear()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, _stop)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # (not where it is ignored)
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, _stop)
    # (called from a worker thread, as tests do, signals stay as they are)
    try:
        args = _parser().parse_args(argv)
        return args.handler(args)
    except KeyboardInterrupt as e:  # outside a command's own handling: start-up, planning, writing
        term = isinstance(e, Terminated) or Terminated.seen
        print(f"hmas-mj: {'terminated' if term else 'interrupted'}", file=sys.stderr)
        return 143 if term else 130
    except Exception:
        # The stop raised inside a C call's argument conversion comes out as that call's error: ctypes
        # reports it as ``ArgumentError: argument 2: Terminated`` (a SIGTERM during PyOpenGL's EGL set-up,
        # which importing dm_control runs at start-up). After a signal, an error on the way out is the stop.
        if not _received:
            raise
        term = Terminated.seen
        print(f"hmas-mj: {'terminated' if term else 'interrupted'}", file=sys.stderr)
        return 143 if term else 130
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


if __name__ == "__main__":
    sys.exit(main())
