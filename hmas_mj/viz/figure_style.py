"""The figures' common style: sizes, the agent colours and line styles, and the small readers of the
loaded arrays every figure uses (:mod:`hmas_mj.viz.figures`)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D

Arrays = Mapping[str, np.ndarray]

FIGSIZE = (6.4, 4.0)  # [in]
DPI = 200  # PNG resolution [dots per inch]
FORMATS = ("png", "pdf", "svg")  # what ``write_figures`` accepts

LEADER_COLOUR = "black"
OBSTACLE_COLOUR = "#d62728"
ATTACKER_COLOUR = "#d62728"
NEIGHBOUR_COLOUR = "black"
# Agent colours: tab10 without its red (obstacles, attacker) and grey (limits, shading).
_AGENT_PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
    "#17becf",
)

_STYLE = {
    "font.size": 9.0,
    "axes.labelsize": 9.0,
    "axes.titlesize": 9.0,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "lines.linewidth": 1.1,
    "legend.framealpha": 0.85,
    "pdf.fonttype": 42,  # embed TrueType, not Type 3: text stays editable and searchable
    "svg.fonttype": "none",
}


@contextlib.contextmanager
def _style() -> Iterator[None]:
    """The figures' rcParams, for the duration of one figure (restored afterwards)."""
    with matplotlib.rc_context(_STYLE):
        yield


def agent_colours(n: int) -> list[str]:
    """The colour of agent i in every figure (index order of ``agent_names``)."""
    if n <= len(_AGENT_PALETTE):
        return list(_AGENT_PALETTE[:n])
    tab20 = [matplotlib.colors.to_hex(c) for c in matplotlib.colormaps["tab20"].colors]
    return [tab20[i % len(tab20)] for i in range(n)]


# Line styles of agents' paths, by agent index: agents on one circle at different phases trace the same
# path (in the top view a UAV and a UGV too), and with one style the last drawn hides the others. Each
# later line is narrower and broken differently, so every earlier one shows beside and between it.
_PATH_STYLES = (
    ("-", 4.2),
    ((0, (5.0, 3.0)), 2.8),
    ((0, (2.0, 3.0)), 1.9),
    ((0, (6.0, 3.0, 1.0, 3.0)), 1.2),
    ((0, (1.0, 2.0)), 0.9),
    ((0, (4.0, 4.0)), 0.7),
)


def path_styles(n: int) -> list[tuple[Any, float]]:
    """(linestyle, linewidth) of each of n agents' paths in the trajectory figures (index order)."""
    return [_PATH_STYLES[i % len(_PATH_STYLES)] for i in range(n)]


# --------------------------------------------------------------------------------------------- loading


def _eval_window(metrics: Mapping[str, Any] | None) -> tuple[float, float] | None:
    """``metrics["eval_window"]`` as (t0, t1) [s], or ``None`` if absent or malformed."""
    if not metrics:
        return None
    w = metrics.get("eval_window")
    try:
        t0, t1 = (float(v) for v in w)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        return None
    return (t0, t1) if np.isfinite([t0, t1]).all() and t1 > t0 else None


def _tapped_agent(metrics: Mapping[str, Any] | None) -> str | None:
    privacy = (metrics or {}).get("privacy")
    tapped = privacy.get("tapped_agent") if isinstance(privacy, dict) else None
    return str(tapped) if tapped else None


def _has(arrays: Arrays, *keys: str) -> bool:
    return all(k in arrays for k in keys) and len(arrays["time"]) > 0


def _names(arrays: Arrays) -> list[str]:
    return [str(n) for n in arrays["agent_names"]]


def _kinds(arrays: Arrays) -> list[str]:
    return [str(k) for k in arrays["agent_kinds"]]


def _time_axis(ax: Axes, t: np.ndarray) -> None:
    ax.set_xlabel("time [s]")
    if len(t) > 1:
        ax.set_xlim(float(t[0]), float(t[-1]))


def _legend_cols(n: int) -> int:
    """Legend columns for n entries: at most 5 (a row of 5 short names fits the 6.4 in width), in as few
    rows as that allows, evenly filled."""
    rows = -(-n // 5)
    return max(1, -(-n // rows))


# ---------------------------------------------------------------------------------------- time series


#: a legend lists each agent up to this many; a larger team is listed by kind (the colours stay per agent)
MAX_LEGEND_AGENTS = 12
#: the figures in space label at most this many closest approaches, the closest first
MAX_APPROACH_LABELS = 8


def team_handles(handles: list[Any], arrays: Arrays) -> list[Any]:
    """Legend entries: as given for a team of up to :data:`MAX_LEGEND_AGENTS`; for a larger one, the
    agents' own entries (those labelled with an agent's name) replaced by one per kind, "64 UGVs (a colour
    each)", so that the legend leaves the panels their room."""
    names, kinds = _names(arrays), _kinds(arrays)
    if len(names) <= MAX_LEGEND_AGENTS:
        return handles
    agent = set(names)
    out = [h for h in handles if h.get_label() not in agent]
    for kind in dict.fromkeys(kinds):
        count = kinds.count(kind)
        out.insert(0, Line2D([], [], color="0.45", label=f"{count} {kind.upper()}s (a colour each)"))
    return out


def closest_first(approaches: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The :data:`MAX_APPROACH_LABELS` approaches with the least distance beyond the safe one."""
    return sorted(approaches, key=lambda a: a["distance"] - a["safe_distance"])[:MAX_APPROACH_LABELS]
