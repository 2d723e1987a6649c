"""``hmas-mj render`` and ``hmas-mj still``: a finished run's video, or one frame of it, from its
trajectory."""

from __future__ import annotations

import argparse
from pathlib import Path

from hmas_mj.cli.common import error, frame_bar, positive_int, size_arg
from hmas_mj.config.physics import FLOORS
from hmas_mj.config.scenario import CAMERAS, VIDEO_QUALITIES
from hmas_mj.errors import HmasError, ScenarioError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj render`` and ``hmas-mj still``."""
    ren = sub.add_parser("render", help="re-render a finished run's video from DIR/trajectory.npz")
    ren.add_argument("run_dir", type=Path, help="a folder written by `hmas-mj run`")
    ren.add_argument("--out", type=Path, default=None, help="video file (default: DIR/video.mp4)")
    _frame_args(ren, "no shadows (about 1.6x faster in software)")
    ren.add_argument("--follow", default=None, metavar="AGENT", help="agent the follow camera looks at")
    ren.add_argument("--fps", type=positive_int, default=None, help="frames per second")
    ren.add_argument("--trail", type=float, default=None, help="seconds of path drawn behind each agent")
    ren.add_argument("--quiet", action="store_true", help="no progress bar")
    ren.add_argument(
        "--from", dest="start", type=float, default=None, metavar="S", help="first second to render"
    )
    ren.add_argument("--to", dest="end", type=float, default=None, metavar="S", help="last second to render")
    ren.add_argument(
        "--workers", type=positive_int, default=None, help="processes rendering frames (default: the cores)"
    )
    ren.set_defaults(handler=_render)
    _add_still(sub)


def _add_still(sub: argparse._SubParsersAction) -> None:
    st = sub.add_parser("still", help="one frame of a finished run as a PNG (for figures)")
    st.add_argument("run_dir", type=Path, help="a folder written by `hmas-mj run`")
    st.add_argument("--time", type=float, required=True, metavar="S", help="the moment of the run [s]")
    st.add_argument("--out", type=Path, default=None, help="PNG file (default: DIR/still_<time>s.png)")
    _frame_args(st, "no shadows")
    st.set_defaults(handler=_still)


def _frame_args(p: argparse.ArgumentParser, shadows_help: str) -> None:
    """The options a video and a still share: the camera, the size and how a frame is drawn."""
    p.add_argument("--camera", choices=CAMERAS, default=None, help="default: the run's output.camera")
    p.add_argument("--size", type=size_arg, default=None, metavar="WxH", help="e.g. 1920x1080 (even numbers)")
    p.add_argument("--no-shadows", action="store_true", help=shadows_help)
    p.add_argument("--quality", choices=VIDEO_QUALITIES, default=None,
                   help="draft, standard or paper (default: the run's output.quality)")  # fmt: skip
    p.add_argument("--no-annotate", action="store_true", help="no time stamp, names, markers or legend")
    p.add_argument("--floor", choices=FLOORS, default=None,
                   help="checker, plain or auto (default: the run's output.floor)")  # fmt: skip


def _render(args: argparse.Namespace) -> int:
    from hmas_mj.viz.video import render_run

    progress, bar = frame_bar(args.quiet, "render")
    keys = ("camera", "size", "fps", "follow", "trail", "start", "end", "quality", "floor")
    options = {k: getattr(args, k) for k in keys}
    if args.no_annotate:
        options["annotate"] = False
    from hmas_mj.workers import cores

    options["workers"] = args.workers or cores()
    try:
        info = render_run(args.run_dir, args.out, **options, shadows=not args.no_shadows, progress=progress)
    except (HmasError, ScenarioError) as e:
        return error(e)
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
            args.run_dir, args.time, args.out, camera=args.camera, size=args.size,
            shadows=not args.no_shadows, quality=args.quality, annotate=False if args.no_annotate else None,
            floor=args.floor,
        )
    except (HmasError, ScenarioError) as e:
        return error(e)
    print(f"still              {path}")
    return 0
