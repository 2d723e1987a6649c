"""Controller benchmark: time per control step for a scenario's agents, and the share inside ProxSuite.

Not a test: timings on shared machines are noisy, so this prints figures measured in one process, for
the same scenario with the exact fast path on (the default) and off (ProxSuite called for every agent
at every step), and the bare ProxSuite cost of the same QP size.

    python benchmarks/controller_bench.py [SCENARIO] [--duration S]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hmas_mj.metrics import compute_metrics
from hmas_mj.runner import Simulation
from hmas_mj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def _run(path: Path, duration: float, fast_path: bool) -> dict:
    sc = load_scenario(
        path,
        [
            f"run.duration={duration}",
            f"run.eval_window=[0.0,{duration}]",
            f"controller.qp_fast_path={str(fast_path).lower()}",
        ],
    )
    result = Simulation(sc).run()
    m = compute_metrics(result)
    tr = result.trajectory.arrays()
    ctrl = tr["controller_time_us"]
    return {
        "median": float(np.median(ctrl)),
        "p99": float(np.percentile(ctrl, 99)),
        "share": m["qp"]["proxsuite_share"],
        "solves": m["qp"]["proxsuite_solves"],
        "fast": m["qp"]["fast_path_solves"],
        "rtf": m["real_time_factor"],
        "agents": len(sc.agents),
        "formation_rmse": m["formation_rmse"],
    }


def _bare_proxsuite(rows: int, repeats: int = 5000) -> float:
    """us per warm update + solve of one 3-variable QP with ``rows`` rows, no other work."""
    from proxsuite import proxqp

    qp = proxqp.dense.QP(3, 0, rows, True)
    qp.settings.eps_abs, qp.settings.eps_rel = 1e-6, 0.0
    qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    H = np.diag([2.0, 2.0, 2000.0])
    C = np.zeros((rows, 3))
    C[0] = [0.6, 0.8, -1.0]
    u = np.ones(rows)
    lb, ub = np.array([-15.0, -15.0, 0.0]), np.array([15.0, 15.0, 1e20])
    g = np.array([-1.0, -2.0, 0.0])
    qp.init(H, g, None, None, C, np.full(rows, -1e20), u, lb, ub)
    qp.solve()
    t0 = time.perf_counter()
    for k in range(repeats):
        g[0] = -1.0 - 1e-3 * (k % 100)
        qp.update(g=g, C=C, u=u, l_box=lb, u_box=ub, update_preconditioner=False)
        qp.solve()
    return (time.perf_counter() - t0) / repeats * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "scenario", nargs="?", type=Path, default=ROOT / "scenarios" / "obstacle_low_speed_crossing.toml"
    )
    p.add_argument("--duration", type=float, default=100.0)
    args = p.parse_args()
    print(f"scenario {args.scenario.name}, {args.duration:g} s")
    for fast in (True, False):
        r = _run(args.scenario, args.duration, fast)
        label = "fast path on " if fast else "fast path off"
        print(
            f"  {label}: controller {r['median']:.0f} us median, {r['p99']:.0f} us p99 per step "
            f"({r['agents']} agents); inside ProxSuite {100 * (r['share'] or 0):.0f}% "
            f"({r['solves']} solves, {r['fast']} exact fast-path answers); "
            f"run {r['rtf']:.1f}x real time; formation RMSE {r['formation_rmse']:.4g} m"
        )
    print(f"  bare ProxSuite warm update+solve, 3 variables, 8 rows: {_bare_proxsuite(8):.1f} us")


if __name__ == "__main__":
    main()
