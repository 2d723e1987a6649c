"""``hmas-mj reproduce`` and ``hmas-mj study``: the paper's tables, reproduced."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hmas_mj.cli.common import add_overrides, error, positive_int
from hmas_mj.config.files import SCENARIOS_DIR
from hmas_mj.errors import HmasError, ScenarioError, stop_status


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``hmas-mj reproduce`` and ``hmas-mj study``."""
    rep = sub.add_parser(
        "reproduce", help="the paper's Tables I-III measured here, beside the paper's values"
    )
    rep.add_argument(
        "--table", dest="tables", action="append", choices=("1", "2", "3"), default=None,
        help="a table to run (repeatable; default all three)",
    )  # fmt: skip
    rep.add_argument(
        "--seeds", type=positive_int, default=10, help="seeds per loss level (Table II; default 10)"
    )
    rep.add_argument(
        "--workers", type=positive_int, default=None, help="processes (default: the core count)"
    )
    rep.add_argument(
        "--out", type=Path, default=Path("reproduce"), help="folder for tables.md and tables.csv"
    )
    rep.add_argument(
        "--readme", type=Path, default=None, help="also paste the tables into this README's markers"
    )
    add_overrides(rep, "override applied to every run (e.g. a shorter run.duration for a quick look)")
    rep.set_defaults(handler=_reproduce)
    _add_study(sub)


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
    add_overrides(st, "override a scenario key in every run (repeatable)")
    st.add_argument("--workers", type=int, default=None, help="processes (default: the core count)")
    st.add_argument("--out", type=Path, default=None, help="also write the table to this file")
    st.set_defaults(handler=_study)


def _reproduce(args: argparse.Namespace) -> int:
    from hmas_mj.analysis.rundir import write_text
    from hmas_mj.experiments import reproduce
    from hmas_mj.loading import load_scenario

    tables = sorted(set(args.tables or reproduce.TABLES))
    if "2" in tables and args.seeds < 2:
        print("hmas-mj: error: --seeds: need at least 2 seeds for a standard deviation", file=sys.stderr)
        return 2
    try:  # fail fast on a bad override, before any worker starts
        for name in ("privacy_agent4", *(f"obstacle_{c}" for c in reproduce.OBSTACLE_CASES)):
            load_scenario(SCENARIOS_DIR / f"{name}.toml", args.overrides)
    except ScenarioError as e:
        return error(e)

    run = reproduce.sweep_runner(args.out / "runs", args.overrides, args.workers)
    try:
        rows = reproduce.reproduce(tables, run, SCENARIOS_DIR, args.seeds)
    except reproduce.IncompleteRunsError as e:
        return error(e, 1)
    except HmasError as e:  # bad input found while planning (nothing was run)
        return error(e)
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
            return error(e)
        print(f"README             {args.readme}: table(s) {', '.join(done)} replaced")
    return 0


def _study(args: argparse.Namespace) -> int:
    from hmas_mj.experiments import reproduce
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    try:  # fail fast, before starting workers: the file, the overrides, and what building the run imports
        Simulation(load_scenario(args.scenario, list(args.overrides)))
    except HmasError as e:
        return error(e)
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
        return error(e, 1)
    except KeyboardInterrupt:
        print("hmas-mj: interrupted", file=sys.stderr)
        return stop_status()
    print(table)
    if args.out is not None:
        from hmas_mj.analysis.rundir import write_text

        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text(args.out, table + "\n")
    return 0
