"""A run's phases by windows of control steps: the table "The phases of one run of swarm_256 by windows"
in docs/performance.md.

    python examples/phase_windows.py scenarios/swarm_256.toml
    python examples/phase_windows.py scenarios/swarm_64.toml --edges 3,1000,5000 --set run.duration=50

Prints, per window, the wall time per control step [us] of the whole step and of each phase
(``Simulation.enable_phase_timing``), the share of agent-steps whose QP went to ProxSuite
(``qp_iterations > 0``) and the mean number of active barrier rows per agent. The first steps before the
first edge are run untimed (numba loads its kernels there). One process, nothing written.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from hmas_mj.errors import HmasError
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--edges", default="3,500,1000,3000,6000,9000",
                    help="window starts [control steps], ascending (the end closes the last)")  # fmt: skip
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key")
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario, args.set)
    except HmasError as e:
        print(f"phase_windows: {e}", file=sys.stderr)
        return 2
    try:
        edges = [int(x) for x in args.edges.split(",")]
    except ValueError:
        edges = []
    steps = sc.run.n_steps
    if not edges or edges != sorted(set(edges)) or edges[0] < 0 or edges[-1] >= steps:
        print(f"phase_windows: --edges must be ascending integers in [0, {steps}): {args.edges}",
              file=sys.stderr)  # fmt: skip
        return 2
    edges.append(steps)
    sim = Simulation(sc)
    while sim.k < edges[0]:
        sim.step()
    acc = sim.enable_phase_timing()
    print("| steps | full | " + " | ".join(sim.PHASES) + " | ProxSuite | active rows per agent |")
    print("| --- |" + " ---: |" * (len(sim.PHASES) + 3))
    start = time.perf_counter()
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        acc[:] = 0.0
        t0 = time.perf_counter()
        while sim.k < b:
            sim.step()
        per = 1e6 / (b - a)
        it, active = sim.trajectory.qp_iterations[a:b], sim.trajectory.barrier_active[a:b]
        cells = [f"{(time.perf_counter() - t0) * per:.0f}", *(f"{x * per:.0f}" for x in acc)]
        share = np.count_nonzero(it > 0) / it.size * 100
        print(f"| {a}-{b} | " + " | ".join(cells) + f" | {share:.2f}% | {active.mean():.3f} |", flush=True)
    print(f"({time.perf_counter() - start:.1f} s of loop)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
