"""The active-attack study: each attack of docs/channel_attacks.md on the paper scenario, without and with
authentication, against the clean run of the same seed.

    python -m hmas_mj.experiments.channel_attacks --out runs/channel_attacks

writes ``channel_attacks.md`` (the table the doc quotes), ``channel_attacks.json`` and
``channel_attacks.png`` (each agent's displacement from the clean run over time). The displacement
max_i ||p_i - p_i^clean|| [m] is how far an attack drags the formation; unsafe steps are judged on MuJoCo
positions as in every run.
"""

from __future__ import annotations

import argparse
import timeit
from pathlib import Path
from typing import Any

import numpy as np

from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.analysis.rundir import write_study
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_formation.toml"
#: each over 30-60 s: on one link into the team (the leader's to uav1, one of the two agents the leader
#: informs), and an injection on every link into ugv2 that pushes it 6 m, about the distance to its
#: neighbouring UGV's slot (the barriers, which read local sensing, must still keep the UGVs apart)
_WINDOW = "start = 30.0, stop = 60.0"
_LINK = 'link = ["leader", "uav1"]'
ATTACKS: dict[str, list[str]] = {
    "inject 2 m, leader -> uav1": [f'{{kind = "inject", {_LINK}, {_WINDOW}, offset = [2.0, 0.0]}}'],
    "replay 10 s old, leader -> uav1": [f'{{kind = "replay", {_LINK}, {_WINDOW}, delay = 10.0}}'],
    "jam, leader -> uav1": [f'{{kind = "jam", {_LINK}, {_WINDOW}}}'],
    "inject 6 m, every link into ugv2": [
        f'{{kind = "inject", link = ["{a}", "ugv2"], {_WINDOW}, offset = [-3.0, -5.2]}}'
        for a in ("leader", "uav1", "uav3")
    ],
}


def _run(path: Path, overrides: list[str]) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    sc = load_scenario(path, [*overrides, "output.rrd=false"])
    result = Simulation(sc).run()
    tr = result.trajectory.arrays()
    return compute_metrics(result), tr["time"], tr["positions"][:, :, :2]


def message_cost(n: int = 20000) -> dict[str, float]:
    """[us] one message sealed and one opened (AES-256-GCM, 32-byte plaintext), the fastest of 5 repeats."""
    from hmas_mj.cyber.link_security import Wire

    sc = load_scenario(PAPER, ["comms.auth=aes_gcm"])
    sim = Simulation(sc)
    wire: Wire = sim.channel.wire  # type: ignore[assignment]
    value = np.arange(4.0)
    pkt = wire.seal(0, 0, value)
    seal = min(timeit.repeat(lambda: wire.seal(0, 1, value), number=n, repeat=5)) / n * 1e6
    wire.last[:] = -1

    def open_once() -> None:
        wire.last[0] = -1
        wire.open(0, pkt)

    opened = min(timeit.repeat(open_once, number=n, repeat=5)) / n * 1e6
    return {"seal_us": seal, "open_us": opened}


def study(path: Path = PAPER) -> dict[str, Any]:
    clean_m, t, clean_p = _run(path, [])
    rows: list[dict[str, Any]] = []
    curves: dict[str, np.ndarray] = {}
    for name, tables in ATTACKS.items():
        for auth in ("none", "aes_gcm"):
            m, _, p = _run(path, [f"attacks=[{', '.join(tables)}]", f"comms.auth={auth}"])
            drag = np.linalg.norm(p - clean_p, axis=2).max(axis=1)  # (T,) the farthest agent
            curves[f"{name}, auth {auth}"] = drag
            att = m["comms"]["attacks"]
            total = {k: sum(int(a.get(k, 0)) for a in att) for k in
                     ("sent", "accepted", "rejected_tag", "rejected_replay", "jammed")}  # fmt: skip
            rows.append({
                "attack": name, "auth": auth, "sent": total["sent"], "accepted": total["accepted"],
                "rejected": total["rejected_tag"] + total["rejected_replay"], "jammed": total["jammed"],
                "drag_max": float(drag.max()),
                "receiver_observer_error_max": max(a["receiver_observer_error_max"] for a in att),
                "formation_error_mean": m["formation_error_mean"],
                "unsafe_steps": m["safety_violations"], "worst_margin": m["worst_safety_margin"],
            })  # fmt: skip
    return {
        "clean": {
            "formation_error_mean": clean_m["formation_error_mean"],
            "unsafe_steps": clean_m["safety_violations"],
        },
        "rows": rows,
        "cost": message_cost(),
        "time": t,
        "curves": curves,
    }


def table(res: dict[str, Any]) -> str:
    head = (
        "| attack | auth | attacker's packets | accepted | rejected | jammed "
        "| max displacement from clean [m] | receiver's observer error, max [m] | formation error mean [m] "
        "| unsafe steps |\n"
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n"
    )
    lines = [
        f"| {r['attack']} | {r['auth']} | {r['sent']} | {r['accepted']} | {r['rejected']} | {r['jammed']} | "
        f"{r['drag_max']:.3g} | {r['receiver_observer_error_max']:.3f} | {r['formation_error_mean']:.3f} | "
        f"{r['unsafe_steps']} |"
        for r in res["rows"]
    ]
    c, cost = res["clean"], res["cost"]
    return (
        head + "\n".join(lines) + f"\n\nClean run: formation error mean {c['formation_error_mean']:.3f} m, "
        f"{c['unsafe_steps']} unsafe steps. AES-256-GCM per message: seal {cost['seal_us']:.2f} us, "
        f"open {cost['open_us']:.2f} us (the fastest of 5 repeats of 20000 calls).\n"
    )


def figure(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.2), layout="constrained")
    for name, drag in res["curves"].items():
        ax.plot(res["time"], drag, lw=1.2, ls="-" if name.endswith("none") else "--", label=name)
    ax.axvspan(30.0, 60.0, color="0.9", zorder=0)
    ax.set(xlabel="t [s]", ylabel="max_i |p_i - p_i clean| [m]", title="Active attacks, 30-60 s")
    fig.legend(fontsize=7, ncols=2, loc="outside lower center")  # below the plot: it hides no curve
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the table, json and figure")
    ap.add_argument("--scenario", type=Path, default=PAPER)
    args = ap.parse_args(argv)
    res = study(args.scenario)
    keep = {k: v for k, v in res.items() if k not in ("time", "curves")}
    write_study(args.out, "channel_attacks", table(res), keep, lambda path: figure(res, path))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
