"""``hmas-mj bench``: where a control step's time goes."""

from __future__ import annotations

import argparse
from pathlib import Path

from hmas_mj.cli.common import add_overrides, error, positive_int
from hmas_mj.config.files import SCENARIOS_DIR
from hmas_mj.errors import ScenarioError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj bench``."""
    ben = sub.add_parser("bench", help="time per step by phase, against the bare physics + solver loop")
    ben.add_argument("scenario", nargs="?", type=Path, default=None, help="default: the paper scenario")
    add_overrides(ben)
    ben.add_argument("--no-recording", action="store_true", help="leave out the run.rrd timing")
    ben.add_argument(
        "--peer", action="store_true",
        help="also the six-agent controller through cvxpy (needs hmas-mj[bench])",
    )
    ben.add_argument("--peer-steps", type=positive_int, default=300, help="control steps of --peer")
    ben.add_argument(
        "--scaling", action="store_true",
        help="bench scenarios/swarm_{16,64,256}.toml each in its own process (with --set applied)",
    )  # fmt: skip
    ben.add_argument(
        "--physics-options", action="store_true",
        help="MuJoCo's step and integrator options on the paper and obstacle scenarios (or the one named): "
        "each one's mj_step cost and what it changes against a 1 ms reference (a Markdown table)",
    )  # fmt: skip
    ben.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    ben.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    import json

    from hmas_mj.experiments import bench
    from hmas_mj.loading import load_scenario

    path = args.scenario or SCENARIOS_DIR / "paper_formation.toml"
    try:
        load_scenario(path, args.overrides)
    except ScenarioError as e:
        return error(e)
    out: dict = {}
    if args.physics_options:
        from hmas_mj.experiments import physics_options

        rows = physics_options.study([args.scenario] if args.scenario else (), overrides=args.overrides)
        print(physics_options.table(rows))
        out["physics_options"] = rows
    elif args.scaling:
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
            return error(e)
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
