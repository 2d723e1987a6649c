"""The safety campaign's report: encounters of a sweep classified by the envelope, against their outcome.

A sweep whose runs carry encounters (obstacles with ``encounter`` motions, usually drawn by an
``[encounters]`` section, see ``scenarios/encounter_campaign.toml``) gets three more files:

    campaign.csv   one row per obstacle: run, its draw (layer, target, speed, angle, miss, time), the
                   envelope's verdict and reason, its closest approach minus the required distance, and
                   the run's unsafe steps
    campaign.md    the table: runs and encounters inside and outside the envelope, with and without
                   unsafe steps, and every outside reason counted
    campaign.png   outcomes over obstacle speed and heading angle, inside (circles) and outside (crosses)

The class is decided before each run from the scenario and the platforms' limits alone
(:mod:`hmas_mj.sim.envelope`); the outcome is read from MuJoCo positions (``metrics.json``).
"""

from __future__ import annotations

import io
import tomllib
from collections import Counter
from collections.abc import Sequence
from typing import Any

from hmas_mj.analysis.metrics import SAFETY_TOLERANCE

COLUMNS = (
    "run", "obstacle", "layer", "target", "speed", "angle", "miss", "time", "closing_speed", "inside",
    "reason", "obstacle_margin", "run_unsafe_steps", "run_inside",
)  # fmt: skip


def encounter_rows(runs: Sequence[Any]) -> list[dict[str, Any]]:
    """One row per encounter obstacle of every completed run (``RunRecord`` s of a sweep)."""
    rows: list[dict[str, Any]] = []
    for rec in runs:
        m = rec.metrics
        if not m or "envelope" not in m:
            continue
        try:
            cfg = tomllib.loads((rec.path / "config.toml").read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError):
            continue
        env = m["envelope"]
        for o in cfg.get("obstacles", []):
            mo = o.get("motion", {})
            if mo.get("kind") != "encounter":
                continue
            name = o["name"]
            threats = [t for t in env["threats"] if t["obstacle"] == name]
            reasons = [r for r in env["reasons"] if name in r.split()]
            closing = max((t["closing_speed"] for t in threats), default=None)
            rows.append(
                {
                    "run": rec.path.name,
                    "obstacle": name,
                    "layer": o["layer"],
                    "target": mo["target"],
                    "speed": mo["speed"],
                    "angle": mo["angle"] % 360.0,
                    "miss": mo["miss"],
                    "time": mo["time"],
                    "closing_speed": closing,
                    "inside": not reasons,
                    "reason": _reason_kind(reasons[0]) if reasons else "",
                    "obstacle_margin": m.get("obstacle_margin_per_obstacle", {}).get(name),
                    "run_unsafe_steps": m.get("safety_violations"),
                    "run_inside": bool(env["inside"]),
                }
            )
    return rows


def _reason_kind(reason: str) -> str:
    if "together" in reason:
        return "two obstacles on one agent at once"
    if "twice" in reason:
        return "two passes of one obstacle on one agent at once"
    if "starts" in reason:
        return "starts within reach"
    if "cannot clear" in reason:
        return "too little warning for the platform's acceleration"
    return reason


def _runs_table(runs: Sequence[Any]) -> list[tuple[str, int, int, int]]:
    """(class, runs, runs with unsafe steps, unsafe steps) for inside, outside and all."""
    out = []
    done = [r.metrics for r in runs if r.metrics and "envelope" in r.metrics]
    for label, pick in (
        ("inside the envelope", lambda m: _verdict(m) == "inside"),
        ("outside the envelope", lambda m: _verdict(m) == "outside"),
        ("unknown to the envelope", lambda m: _verdict(m) == "unknown"),
        ("all", lambda m: True),
    ):
        ms = [m for m in done if pick(m)]
        unsafe = [m["safety_violations"] for m in ms]
        out.append((label, len(ms), sum(u > 0 for u in unsafe), sum(unsafe)))
    return out


def _verdict(m: dict[str, Any]) -> str:
    """A run's envelope verdict (runs recorded before the verdict key: inside or outside)."""
    env = m["envelope"]
    return env.get("verdict", "inside" if env["inside"] else "outside")


def markdown(runs: Sequence[Any], rows: Sequence[dict[str, Any]], command: str | None = None) -> str:
    """campaign.md: the outcome table, the outside reasons and the worst encounters."""
    lines = ["# Safety campaign", ""]
    if command:
        lines += ["```", command, "```", ""]
    lines += [
        "Runs are classified before they start (`hmas_mj/sim/envelope.py`); a run is unsafe when some step has",
        f"an agent closer than its required distance (minus {SAFETY_TOLERANCE} m) to another agent of its",
        "layer or to an obstacle, read from MuJoCo positions.",
        "",
        "| runs | count | with unsafe steps | unsafe steps |",
        "| --- | ---: | ---: | ---: |",
    ]
    for label, n, n_unsafe, steps in _runs_table(runs):
        lines.append(f"| {label} | {n} | {n_unsafe} | {steps} |")
    inside = [r for r in rows if r["inside"]]
    outside = [r for r in rows if not r["inside"]]
    lines += [
        "",
        f"Encounters: {len(rows)} obstacles, {len(inside)} inside and {len(outside)} outside the envelope.",
        "",
    ]
    reasons = Counter(r["reason"] for r in outside)
    if reasons:
        lines += ["| outside because | obstacles |", "| --- | ---: |"]
        lines += [f"| {k} | {v} |" for k, v in reasons.most_common()]
        lines.append("")
    margins = [r for r in rows if r["obstacle_margin"] is not None]
    worst = sorted(margins, key=lambda r: r["obstacle_margin"])[:10]
    if worst:
        lines += [
            "Closest encounters (distance minus required, over the obstacle's layer):",
            "",
            "| run | obstacle | layer | target | speed [m/s] | angle [deg] | miss [m] | inside | margin [m] | run unsafe steps |",
            "| --- | --- | --- | --- | ---: | ---: | ---: | --- | ---: | ---: |",
        ]
        for r in worst:
            lines.append(
                f"| {r['run']} | {r['obstacle']} | {r['layer']} | {r['target']} | {r['speed']:.2f} | "
                f"{r['angle']:.0f} | {r['miss']:.2f} | {'yes' if r['inside'] else 'no'} | "
                f"{r['obstacle_margin']:.3f} | {r['run_unsafe_steps']} |"
            )
        lines.append("")
    return "\n".join(lines)


def csv_text(rows: Sequence[dict[str, Any]]) -> str:
    out = [",".join(COLUMNS)]
    for r in rows:
        cells = []
        for c in COLUMNS:
            v = r.get(c)
            cells.append("" if v is None else f"{v:.9g}" if isinstance(v, float) else str(v))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def plot(rows: Sequence[dict[str, Any]], title: str = "safety campaign") -> bytes:
    """campaign.png: each encounter at (speed, angle); colour = outcome, marker = envelope class."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 4.8), layout="constrained")
    ax = fig.subplots()
    groups = {
        ("safe", True): ("tab:green", "o", "inside, safe"),
        ("agents", True): ("tab:orange", "o", "inside, its own distance kept, its run unsafe"),
        ("obstacle", True): ("tab:red", "o", "inside, obstacle distance violated"),
        ("safe", False): ("tab:green", "x", "outside, safe"),
        ("agents", False): ("tab:orange", "x", "outside, its own distance kept, its run unsafe"),
        ("obstacle", False): ("tab:red", "x", "outside, obstacle distance violated"),
    }
    buckets: dict[tuple[str, bool], list[tuple[float, float]]] = {k: [] for k in groups}
    for r in rows:
        margin = r["obstacle_margin"]
        if margin is not None and margin < -SAFETY_TOLERANCE:
            outcome = "obstacle"
        elif (r["run_unsafe_steps"] or 0) > 0:
            outcome = "agents"
        else:
            outcome = "safe"
        buckets[(outcome, bool(r["inside"]))].append((r["speed"], r["angle"]))
    for key, pts in buckets.items():
        if not pts:
            continue
        color, marker, label = groups[key]
        ax.scatter([p[0] for p in pts], [p[1] for p in pts], c=color, marker=marker, s=28,
                   label=f"{label} ({len(pts)})", alpha=0.85)  # fmt: skip
    ax.set_xlabel("obstacle speed [m/s]")
    ax.set_ylabel("heading vs the target's reference velocity [deg]\n(180 = head-on)")
    ax.set_yticks([0, 90, 180, 270, 360])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    n = len(rows)
    ax.set_title(f"{title}: {n} encounters", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()
