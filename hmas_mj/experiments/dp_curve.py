"""The differentially private observer's accuracy against its privacy budget (docs/privacy.md).

    python -m hmas_mj.experiments.dp_curve --out runs/dp_curve

runs ``scenarios/privacy_agent4.toml`` (76 s, every agent tapped) with ``privacy.scheme = "dp"`` at each
epsilon of :data:`EPSILONS` (delta 1e-5, sensitivity 0.5 m, decay 1 /s) and once without masks, and
writes ``dp_curve.md``, ``dp_curve.json`` and ``dp_curve.png``: the epsilon computed back from the noise
used, the noise's initial size sigma0, the observation RMSE over the first 25 s and over the window
(25-75 s), the largest formation error over the run and the unsafe steps, all from MuJoCo positions.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.analysis.rundir import write_study
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "privacy_agent4.toml"
EPSILONS = (0.1, 0.3, 1.0, 3.0, 10.0)
BASE = ("run.duration=76", "output.rrd=false", 'privacy.tapped=["all"]')


def _point(overrides: list[str]) -> dict[str, Any]:
    sc = load_scenario(SCENARIO, [*BASE, *overrides])
    result = Simulation(sc).run()
    m = compute_metrics(result)
    tr = result.trajectory.arrays()
    t = tr["time"]
    err = np.linalg.norm(tr["estimates"][:, :, :2] - tr["leader"][:, None, :2], axis=2)  # (T, N)
    early = t < 25.0
    form = np.linalg.norm(tr["positions"][:, :, :2] - tr["references"], axis=2)
    return {
        "dp": m["privacy"].get("dp"),
        "observer_rmse_0_25": float(np.sqrt(np.mean(err[early] ** 2))),
        "observer_rmse_window": m["observer_rmse"],
        "formation_error_max": float(form.max()),
        "formation_rmse_window": m["formation_rmse"],
        "unsafe_steps": m["safety_violations"],
        # what message 0 alone says about an agent's initial estimate (the protected value)
        "first_message_error": float(
            np.mean(np.linalg.norm(tr["wire_sent"][0, 1:, :2] - tr["estimates"][0, :, :2], axis=1))
        ),  # fmt: skip
    }


def curve() -> dict[str, Any]:
    rows = {"none": _point(["privacy.scheme=none"])}
    for eps in EPSILONS:
        rows[f"{eps:g}"] = _point(["privacy.scheme=dp", f"privacy.dp_epsilon={eps}"])
    return rows


def table(rows: dict[str, Any]) -> str:
    lines = [
        "| masks | epsilon (computed) | sigma0 [m] | message 0's error on the initial estimate [m] "
        "| observation RMSE, 0-25 s [m] | observation RMSE, 25-75 s [m] | formation error, max [m] "
        "| unsafe steps |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, r in rows.items():
        dp = r["dp"] or {}
        eps = f"{dp['epsilon']:.3g}" if dp else "-"
        sig = f"{dp['sigma0']:.3g}" if dp else "0"
        label = "none" if name == "none" else f"dp, epsilon {name}"
        lines.append(
            f"| {label} | {eps} | {sig} | {r['first_message_error']:.3g} | {r['observer_rmse_0_25']:.3g} | "
            f"{r['observer_rmse_window']:.3g} | {r['formation_error_max']:.3g} | {r['unsafe_steps']} |"
        )
    return "\n".join(lines) + "\n"


def figure(rows: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = [float(k) for k in rows if k != "none"]
    pts = [rows[k] for k in rows if k != "none"]
    fig, ax = plt.subplots(figsize=(6.0, 3.6), layout="constrained")
    ax.loglog(eps, [p["observer_rmse_0_25"] for p in pts], "o-", label="observation RMSE, 0-25 s")
    ax.loglog(eps, [p["formation_error_max"] for p in pts], "s-", label="formation error, max over the run")
    ax.axhline(
        rows["none"]["formation_error_max"], color="0.5", ls="--", lw=1, label="formation max, no masks"
    )
    ax.axhline(rows["none"]["observer_rmse_0_25"], color="C0", ls=":", lw=1, label="observation, no masks")
    ax.set(xlabel="epsilon (delta 1e-5, sensitivity 0.5 m)", ylabel="[m]", title="dp observer: accuracy")
    fig.legend(fontsize=7, loc="outside lower center", ncols=2)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the table, json and figure")
    args = ap.parse_args(argv)
    rows = curve()
    write_study(args.out, "dp_curve", table(rows), rows, lambda path: figure(rows, path))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
