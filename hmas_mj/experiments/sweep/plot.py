"""``summary.png``: each chosen metric against the first swept key."""

from __future__ import annotations

import io
import math
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any

from hmas_mj.experiments.sweep.tables import _number

# The plot's default metrics (those present with at least one value are drawn).
DEFAULT_PLOT_METRICS = (
    "formation_rmse",
    "observer_rmse",
    "min_distance_agents",
    "min_distance_obstacle",
    "safety_violations",
    "privacy.against_private.privacy_gain",
)


def _toml_number(text: str) -> float | None:
    try:
        return _number(tomllib.loads(f"v = {text}")["v"])
    except tomllib.TOMLDecodeError:
        return None


def _plot(
    summary: Sequence[Mapping[str, Any]], keys: Sequence[str], metrics: Sequence[str], title: str
) -> bytes:
    """summary.png: one panel per metric against the first swept key; a line per value of the other keys.

    Keys that move with the first one (linked keys) do not split the lines. The x axis is numeric when
    every value of the first key is a number, categorical otherwise.
    """
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    x_key = keys[0] if keys else None
    # A key splits the lines when two points share the first key's value but not this key's.
    series_keys, linked = [], []
    for k in keys[1:]:
        seen: dict[Any, Any] = {}
        varies = any(seen.setdefault(p.get(x_key), p.get(k)) != p.get(k) for p in summary)
        (series_keys if varies else linked).append(k)
    xs_text = list(dict.fromkeys(p.get(x_key) for p in summary)) if x_key else [None]
    numeric = x_key is not None and all(_toml_number(v) is not None for v in xs_text)
    pos = {v: (_toml_number(v) if numeric else i) for i, v in enumerate(xs_text)}

    n = max(1, len(metrics))
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(4.4 * ncols, 3.4 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    if not metrics:
        axes[0].text(0.5, 0.5, "no completed runs to plot", ha="center", va="center")
        axes[0].set_axis_off()
    lines: dict[tuple, list[Mapping[str, Any]]] = {}
    for p in summary:
        lines.setdefault(tuple(p.get(k) for k in series_keys), []).append(p)
    for ax, m in zip(axes, metrics, strict=False):
        for label, members in lines.items():
            pts = sorted((pos[p.get(x_key)], p) for p in members if p.get(f"{m}.mean") is not None)
            if not pts:
                continue
            x = [a for a, _ in pts]
            mean = [p[f"{m}.mean"] for _, p in pts]
            std = [p.get(f"{m}.std") or 0.0 for _, p in pts]
            name = ", ".join(f"{k}={v}" for k, v in zip(series_keys, label, strict=True)) or None
            line = ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, label=name)
            lo = [p[f"{m}.min"] for _, p in pts]
            hi = [p[f"{m}.max"] for _, p in pts]
            ax.fill_between(x, lo, hi, alpha=0.15, color=line[0].get_color(), linewidth=0)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel(" / ".join([x_key, *linked]) if x_key else "all runs", fontsize=8)
        if not numeric:
            ax.set_xticks(list(pos.values()), [str(v) if v is not None else "base" for v in pos])
        ax.ticklabel_format(axis="y", useOffset=False)  # tiny spreads: plain values, not "1e-5+0.16"
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
    if series_keys and metrics:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"{title}: mean +- std over seeds, band min-max", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()
