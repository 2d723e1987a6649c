"""``hmas-mj figures``: a finished run's figures, drawn again."""

from __future__ import annotations

import argparse
from pathlib import Path

from hmas_mj.cli.common import error


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj figures``."""
    fig = sub.add_parser("figures", help="(re)draw a finished run's figures into DIR/figures")
    fig.add_argument("run_dir", type=Path, help="a folder written by `hmas-mj run`")
    fig.add_argument(
        "--format", dest="formats", action="append", choices=("png", "pdf", "svg"), default=None,
        help="file format (repeatable; default png and pdf)",
    )  # fmt: skip
    fig.set_defaults(handler=_figures)


def _figures(args: argparse.Namespace) -> int:
    from hmas_mj.viz.figures import write_figures

    try:
        paths = write_figures(args.run_dir, args.formats or ("png", "pdf"))
    except (FileNotFoundError, ValueError) as e:
        return error(e)
    for path in paths:
        print(path)
    return 0
