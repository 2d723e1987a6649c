"""Record the golden trajectory hashes of every shipped scenario: ``python tests/golden/record.py``
(``--as-default``: see :func:`main`).

The test ``tests/test_golden.py`` reruns each scenario (shortened as listed in ``RUNS``) and compares the
SHA-256 of every deterministic trajectory array, and the run's main metrics (``METRICS``), with the file
this writes. Rerecord only for a change
that is meant to alter the simulation, and say so in the commit: a refactor must leave them bit-identical.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
# One recording per SIMD level numpy dispatches to (AVX2 and AVX-512 round sums differently, and a run
# whose barriers bind amplifies a last bit into a different vertex of the QP): trajectories-<level>.json
# for each level recorded, and trajectories.json the default for the others (X86_V3's own, or, after
# ``--as-default``, a copy of the last level recorded: its versions name the level; see main).
DEFAULT_FILE = Path(__file__).with_name("trajectories.json")


def file_for(simd: str) -> Path:
    """The recording for numpy's SIMD level ``simd``: its own file where one exists, else the default."""
    own = DEFAULT_FILE.with_name(f"trajectories-{simd}.json")
    return own if simd != _DEFAULT_SIMD and own.exists() else DEFAULT_FILE


_DEFAULT_SIMD = "X86_V3"
# Scenario -> the overrides of its golden run (long enough to reach what the scenario is for, short
# enough for the suite: about a minute in all on 2 cores).
RUNS = {
    "paper_formation.toml": ["run.duration=20"],
    "privacy_agent4.toml": ["run.duration=20"],
    "obstacle_low_speed_crossing.toml": ["run.duration=60"],
    "obstacle_medium_speed_cutin.toml": ["run.duration=60"],
    "obstacle_high_speed_headon.toml": ["run.duration=60"],
    "encounter_campaign.toml": ["run.duration=70", "run.seed=3"],
    "swarm_16.toml": ["run.duration=20"],
    "swarm_64.toml": ["run.duration=10"],
    "swarm_256.toml": ["run.duration=2"],
    "heterogeneous_team.toml": ["run.duration=50"],
    "heterogeneous_formation.toml": ["run.duration=20"],
}
# Wall-clock figures, not simulation: left out.
TIMING = {"qp_solve_time_us", "controller_time_us"}
# Compared across machines and package versions (where bits cannot be): the physical state, to STATE_RTOL.
# The QP's internals and inputs are left out there: wherever a barrier binds, a last-bit difference in a
# row picks another vertex of the same feasible set (inputs differ by 2% of their sum in the crossing
# between AVX2 and AVX-512 machines, while positions differ by 7e-6).
STATE = (
    "positions", "velocities", "qpos", "body_positions", "estimates", "attitudes", "leader", "references"
)
STATE_RTOL = 1e-4
# metrics.json figures recorded beside the arrays ("qp.failed_solves": a nested key). On the recording's
# versions they must agree to METRICS_RTOL (a metric may sum in another order, never differ more); elsewhere
# the continuous physical ones (PHYSICAL_METRICS) to STATE_RTOL, and counts are not compared.
METRICS = (
    "formation_rmse", "formation_error_mean", "formation_error_max", "observer_rmse", "min_distance_agents",
    "min_distance_obstacle", "worst_safety_margin", "safety_violations", "input_rate_rms",
    "input_clipped_steps_total", "qp.infeasible_steps", "qp.failed_solves", "qp.max_clf_slack",
    "altitude_error_rms", "privacy.against_private.privacy_gain",
)  # fmt: skip
PHYSICAL_METRICS = ("formation_rmse", "formation_error_mean", "observer_rmse", "min_distance_agents")
METRICS_RTOL = 1e-12


def versions() -> dict[str, str]:
    """What the bits depend on: the packages (a newer numpy, scipy, MuJoCo or ProxSuite may round
    differently) and the SIMD level numpy dispatches to on this CPU (AVX2 and AVX-512 kernels round sums
    and products differently, so the same versions give other bits on another machine)."""
    from importlib.metadata import version

    from numpy._core._multiarray_umath import __cpu_features__ as cpu

    out = {p: version(p) for p in ("mujoco", "numpy", "scipy", "proxsuite")}
    out["numpy_simd"] = next((lvl for lvl in ("X86_V4", "X86_V3", "X86_V2") if cpu.get(lvl)), "other")
    return out


def digests(name: str) -> tuple[dict[str, str], dict[str, list[float]], dict[str, float | None]]:
    """SHA-256 of each deterministic trajectory array of one golden run (dtype and shape included), its
    (sum, sum of |x|, max |x|) over finite entries, for a comparison across package versions, and the
    run's METRICS."""
    sys.path.insert(0, str(ROOT))
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    sc = load_scenario(ROOT / "scenarios" / name, [*RUNS[name], "output.rrd=false"])
    result = Simulation(sc).run()
    arrays = result.trajectory.arrays()
    metrics = compute_metrics(result)
    picked: dict[str, float | None] = {}
    for key in METRICS:
        value = metrics
        for part in key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        picked[key] = None if value is None else float(value)
    out, stats = {}, {}
    for key in sorted(arrays):
        if key in TIMING:
            continue
        a = np.ascontiguousarray(arrays[key])
        h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
        out[key] = h.hexdigest()
        x = a[np.isfinite(a)].astype(float) if a.dtype.kind in "fiub" else np.zeros(0)
        stats[key] = [float(x.sum()), float(np.abs(x).sum()), float(np.abs(x).max(initial=0.0))]
    return out, stats, picked


def main(argv: list[str] | None = None) -> None:
    """Record this machine's level. ``--as-default`` also writes it to the default file: after a change
    meant to alter the simulation, made where no X86_V3 machine is at hand, the old X86_V3 recording
    would fail there bit for bit; the default file then holds this level's recording (its ``versions``
    name the level), which other levels compare to ``STATE_RTOL`` until one of them records its own."""
    argv = sys.argv[1:] if argv is None else argv
    data: dict = {"versions": versions()}
    simd = data["versions"]["numpy_simd"]
    out = DEFAULT_FILE if simd == _DEFAULT_SIMD else DEFAULT_FILE.with_name(f"trajectories-{simd}.json")
    for name in RUNS:
        sha, stats, metrics = digests(name)
        data[name] = {"overrides": RUNS[name], "sha256": sha, "stats": stats, "metrics": metrics}
    text = json.dumps(data, indent=1, sort_keys=True) + "\n"
    for path in {out, DEFAULT_FILE} if "--as-default" in argv else {out}:
        path.write_text(text)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
