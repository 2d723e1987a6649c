"""What the commands share: one-line errors, the scenario and --set arguments, argument types, the
frame progress bar."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def error(e: object, code: int = 2) -> int:
    """Say what went wrong on one line (no traceback) and give the exit status (2: bad input)."""
    print(f"hmas-mj: error: {e}", file=sys.stderr)
    return code


def add_overrides(q: argparse.ArgumentParser, help: str = "override a scenario key (repeatable)") -> None:
    q.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help)


def add_scenario_args(q: argparse.ArgumentParser) -> None:
    q.add_argument("scenario", type=Path, help="scenario file (TOML)")
    add_overrides(q, "override a scenario key, e.g. --set run.duration=20 (repeatable; value read as TOML)")


def size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WIDTHxHEIGHT, e.g. 1280x720") from None
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"'{text}': width and height must be positive and even (H.264)")
    return w, h


def port_arg(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a port number") from None
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v} is not a port (1 to 65535)")
    return v


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v <= 0:
        raise argparse.ArgumentTypeError(f"'{text}' is not a positive whole number")
    return v


def frame_bar(quiet: bool, label: str):  # noqa: ANN202 - (progress callback, bar) or (None, None)
    if quiet or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(unit="frame", desc=label, file=sys.stderr, mininterval=0.25)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    return progress, bar


def notice(line: str) -> None:
    print(f"hmas-mj: {line}", file=sys.stderr, flush=True)


def load(args: argparse.Namespace):  # noqa: ANN201 - a Scenario, or the exit status of a refusal
    """The scenario of ``args.scenario`` with ``args.overrides``, its notes printed; an int (2) where it is
    refused, the error said."""
    from hmas_mj.errors import ScenarioError
    from hmas_mj.loading import load_scenario

    try:
        scenario = load_scenario(args.scenario, args.overrides)
    except ScenarioError as e:
        return error(e)
    for line in scenario.notes:
        print(f"hmas-mj: note: {line}", file=sys.stderr)
    return scenario
