"""``hmas-mj validate``: a scenario file checked as a run would use it, and optionally printed whole."""

from __future__ import annotations

import argparse
import sys

from hmas_mj.cli.common import add_scenario_args, error, load
from hmas_mj.errors import HmasError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj validate``."""
    val = sub.add_parser("validate", help="check a scenario file and print its resolved form")
    add_scenario_args(val)
    val.add_argument("--print", dest="show", action="store_true", help="print the resolved scenario")
    val.set_defaults(handler=command)


def command(args: argparse.Namespace) -> int:
    """0 where the file is valid, 2 (the error said) where not."""
    from hmas_mj.sim.runner import Simulation

    scenario = load(args)
    if isinstance(scenario, int):
        return scenario
    # The scene (its geometry decides some checks), the design (regulator, LQR, gains, masks) and the
    # first control step: what has no finite solution is refused here, not minutes into a run.
    try:
        Simulation(scenario).step()
    except HmasError as e:
        return error(e)
    if args.show:
        print(scenario.to_toml(), end="")
    print(
        f"{args.scenario}: valid ({len(scenario.agents)} agents, {len(scenario.obstacles)} obstacles, "
        f"{scenario.run.n_steps} control steps)",
        file=sys.stderr,
    )
    return 0
