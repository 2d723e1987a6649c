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
import sys
from collections.abc import Sequence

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
        args = _parser().parse_args(argv)
        return args.handler(args)
    except KeyboardInterrupt as e:  # outside a command's own handling: start-up, planning, writing
        term = isinstance(e, Terminated) or Terminated.seen
        print(f"hmas-mj: {'terminated' if term else 'interrupted'}", file=sys.stderr)
        return 143 if term else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
