"""Figures in space: the team's 3-D trajectories (Fig. 4) and the obstacle encounters (Fig. 6, in 3-D and
from above, with each agent's closest approach). :mod:`hmas_mj.viz.figures` writes them."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from mpl_toolkits.mplot3d.axes3d import Axes3D

from hmas_mj.viz.figure_style import (
    FIGSIZE,
    LEADER_COLOUR,
    OBSTACLE_COLOUR,
    Arrays,
    _has,
    _names,
    _style,
    agent_colours,
    closest_first,
    path_styles,
    team_handles,
)


def _box(points: np.ndarray, margin: float = 0.08, floor: float = 1.0) -> np.ndarray:
    """(2, 2) [[xmin, xmax], [ymin, ymax]] of the finite (M, 2) points, padded by ``margin`` of the span
    (at least ``floor`` [m]) and made square so that x and y share one scale."""
    pts = points[np.isfinite(points).all(axis=1)]
    if not len(pts):
        return np.array([[-1.0, 1.0], [-1.0, 1.0]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    half = max(float((hi - lo).max()) * (0.5 + margin), floor)
    mid = 0.5 * (lo + hi)
    return np.stack([mid - half, mid + half], axis=1)


def _clip(xy: np.ndarray, box: np.ndarray) -> np.ndarray:
    """(T, 2) points with those outside ``box`` set to NaN (the line breaks there)."""
    out = np.array(xy, dtype=float)
    outside = (
        (out[:, 0] < box[0, 0]) | (out[:, 0] > box[0, 1]) | (out[:, 1] < box[1, 0]) | (out[:, 1] > box[1, 1])
    )
    out[outside] = np.nan
    return out


def _team_points(arrays: Arrays) -> np.ndarray:
    parts = [arrays["positions"][:, :, :2].reshape(-1, 2)]
    if "references" in arrays:
        parts.append(arrays["references"].reshape(-1, 2))
    if "leader" in arrays:
        parts.append(arrays["leader"][:, :2])
    return np.concatenate(parts)


def _obstacle_heights(arrays: Arrays) -> list[list[float]]:
    """Per obstacle, the heights [m] to draw its path at: those of the agents its layer concerns (a
    ``both`` column at the ground and at the UAVs' altitude), else its recorded centre."""
    pos = arrays["positions"]
    obs = arrays["obstacle_positions"]
    safe = arrays.get("obstacle_safe_distances")
    heights: list[list[float]] = []
    for k in range(obs.shape[1]):
        concerned = np.isfinite(safe[:, k]) if safe is not None and safe.shape[1] > k else np.zeros(0, bool)
        zs = sorted({round(float(np.nanmedian(pos[:, i, 2])), 1) for i in np.flatnonzero(concerned)})
        heights.append(zs or [float(np.nanmedian(obs[:, k, 2]))])
    return heights


def closest_approaches(arrays: Arrays) -> list[dict[str, Any]]:
    """Per agent, its closest approach to an obstacle whose layer concerns it (as ``metrics``: planar,
    centre to centre): ``{"agent", "agent_index", "obstacle", "obstacle_index", "step", "time" [s],
    "distance" [m], "safe_distance" [m]}``. Agents that no obstacle concerns are left out."""
    if not _has(arrays, "obstacle_positions", "positions") or arrays["obstacle_positions"].shape[1] == 0:
        return []
    p = arrays["positions"][:, :, :2]
    o = arrays["obstacle_positions"][:, :, :2]
    n, k = p.shape[1], o.shape[1]
    safe = arrays.get("obstacle_safe_distances", np.zeros((n, k)))
    obstacle_names = [str(s) for s in arrays.get("obstacle_names", [f"obstacle{j}" for j in range(k)])]
    dist = np.linalg.norm(p[:, :, None, :] - o[:, None, :, :], axis=-1)  # (T, N, K)
    out = []
    for i, name in enumerate(_names(arrays)):
        d = np.where(np.isfinite(safe[i])[None, :] & np.isfinite(dist[:, i, :]), dist[:, i, :], np.inf)
        if not np.isfinite(d).any():
            continue
        step, j = np.unravel_index(int(np.argmin(d)), d.shape)
        out.append(
            {
                "agent": name,
                "agent_index": i,
                "obstacle": obstacle_names[j],
                "obstacle_index": int(j),
                "step": int(step),
                "time": float(arrays["time"][step]),
                "distance": float(d[step, j]),
                "safe_distance": float(safe[i, j]),
            }
        )
    return out


def _draw_team_3d(ax: Axes3D, arrays: Arrays, box: np.ndarray) -> list[Any]:
    """Agents, references, leader and obstacle paths (clipped to ``box``); returns the legend handles."""
    pos = arrays["positions"]
    names = _names(arrays)
    colours = agent_colours(len(names))
    styles = path_styles(len(names))
    handles: list[Any] = []
    for i, name in enumerate(names):
        x, y, z = pos[:, i, 0], pos[:, i, 1], pos[:, i, 2]
        style, width = styles[i]
        ax.plot(x, y, z, color=colours[i], linestyle=style, linewidth=width)
        if "references" in arrays:
            r = arrays["references"][:, i]
            ax.plot(r[:, 0], r[:, 1], z, color=colours[i], linestyle="--", linewidth=0.8, alpha=0.8)
        ax.scatter(x[:1], y[:1], z[:1], color=colours[i], marker="o", s=14, depthshade=False)
        ax.scatter(x[-1:], y[-1:], z[-1:], color=colours[i], marker="s", s=14, depthshade=False)
        handles.append(Line2D([], [], color=colours[i], linestyle=style, linewidth=width, label=name))
    handles += [
        Line2D([], [], color="0.3", linestyle="--", linewidth=0.8, label="reference"),
        Line2D([], [], color="0.3", marker="o", linestyle="", markersize=4, label="start"),
        Line2D([], [], color="0.3", marker="s", linestyle="", markersize=4, label="end"),
    ]
    if "leader" in arrays:
        lead = arrays["leader"]
        ax.plot(
            lead[:, 0], lead[:, 1], np.zeros(len(lead)), color=LEADER_COLOUR, linestyle=":", linewidth=1.0
        )
        handles.append(Line2D([], [], color=LEADER_COLOUR, linestyle=":", label="leader (ground)"))
    obs = arrays.get("obstacle_positions")
    if obs is not None and obs.shape[1]:
        drawn = False
        for k, zs in enumerate(_obstacle_heights(arrays)):
            xy = _clip(obs[:, k, :2], box)
            if not np.isfinite(xy).any():
                continue
            for z in zs:
                ax.plot(xy[:, 0], xy[:, 1], np.full(len(xy), z), color=OBSTACLE_COLOUR, linewidth=1.6)
            drawn = True
        if drawn:
            handles.append(Line2D([], [], color=OBSTACLE_COLOUR, linewidth=1.6, label="obstacle path"))
    return handles


def _new_3d(arrays: Arrays, box: np.ndarray) -> tuple[Figure, Axes3D]:
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot(projection="3d")
    assert isinstance(ax, Axes3D)
    z = arrays["positions"][:, :, 2]
    ztop = float(np.nanmax(z)) if np.isfinite(z).any() else 1.0
    ax.set_xlim(*box[0])
    ax.set_ylim(*box[1])
    ax.set_zlim(0.0, max(1.1 * ztop, 1.0))
    ax.set_box_aspect((1.0, 1.0, 0.65), zoom=1.0)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=24.0, azim=-58.0)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
    return fig, ax


def plot_trajectories_3d(arrays: Arrays) -> Figure | None:
    """Fig. 4: 3-D trajectories of the heterogeneous team.

    Each agent's output point (x, y, z) [m] from MuJoCo: UAVs at their altitude, UGVs on the ground;
    references r_i dashed at the agent's height, start (circle) and end (square) markers, the virtual
    leader dotted on the ground, and obstacle paths (red) where they cross the team's area. x and y share
    one scale. ``None`` without positions.
    """
    if not _has(arrays, "positions", "agent_names"):
        return None
    box = _box(_team_points(arrays))
    with _style():
        fig, ax = _new_3d(arrays, box)
        handles = _draw_team_3d(ax, arrays, box)
        fig.legend(handles=team_handles(handles, arrays), loc="outside right center")
    return fig


#: where a closest-approach label may sit, offsets [pt] from its marker, tried in this order
_LABEL_OFFSETS = [(4, 4), (4, -11), (-30, 4), (-30, -11), (4, 13), (-30, 13), (4, -20), (-30, -20), (14, -4),
                  (-40, -4), (4, 22), (-30, 22), (4, -29), (-30, -29)]  # fmt: skip


def spread_labels(fig: Figure, labels: list[Any]) -> None:
    """Move each annotation, in order, to the first offset of :data:`_LABEL_OFFSETS` where its text
    overlaps no label placed before it and no tick label (drawn extents, after the layout); one that fits
    nowhere keeps its first place. Closest approaches of one agent to two obstacles, or of two agents at
    one spot, otherwise print their times on top of each other."""
    if len(labels) < 2:
        return
    FigureCanvasAgg(fig)
    fig.canvas.draw()  # the constrained layout, so that the extents are the saved figure's
    r = fig.canvas.get_renderer()
    ax = labels[0].axes
    taken = [t.get_window_extent(r) for t in (*ax.get_xticklabels(), *ax.get_yticklabels())
             if t.get_visible() and t.get_text()]  # fmt: skip
    for label in labels:
        for offset in _LABEL_OFFSETS:
            label.xyann = offset
            box = label.get_window_extent(r)
            if not any(box.overlaps(b) for b in taken):
                break
        else:
            label.xyann = _LABEL_OFFSETS[0]
            box = label.get_window_extent(r)
        taken.append(box)


def _obstacle_box(arrays: Arrays, approaches: list[dict[str, Any]]) -> np.ndarray:
    """The team's area grown to hold each closest approach with its safe-distance circle."""
    pts = [_team_points(arrays)]
    obs = arrays["obstacle_positions"]
    for a in approaches:
        c = obs[a["step"], a["obstacle_index"], :2]
        r = a["safe_distance"]
        pts.append(np.array([c - r, c + r]))
    return _box(np.concatenate(pts))


def plot_obstacles_3d(arrays: Arrays) -> Figure | None:
    """Fig. 6: 3-D trajectories of an obstacle scenario, with each agent's closest approach.

    As ``plot_trajectories_3d``, with the obstacle paths drawn at the heights of the layers they threaten
    and, per agent, a cross at its position at the moment of closest (planar, centre-to-centre) approach
    joined to the obstacle's centre at that moment; the legend gives each distance [m] and time [s].
    ``None`` without obstacles.
    """
    approaches = closest_approaches(arrays)
    if not approaches:
        return None
    box = _obstacle_box(arrays, approaches)
    pos, obs = arrays["positions"], arrays["obstacle_positions"]
    colours = agent_colours(len(_names(arrays)))
    with _style():
        fig, ax = _new_3d(arrays, box)
        handles = _draw_team_3d(ax, arrays, box)
        for a in approaches:
            i, k, s = a["agent_index"], a["obstacle_index"], a["step"]
            p = pos[s, i]
            c = obs[s, k, :2]
            ax.plot([p[0], c[0]], [p[1], c[1]], [p[2], p[2]], color=colours[i], linewidth=0.8, linestyle=":")
            ax.scatter([p[0]], [p[1]], [p[2]], color=colours[i], marker="X", s=30, depthshade=False)
            ax.scatter([c[0]], [c[1]], [p[2]], color=OBSTACLE_COLOUR, marker="o", s=12, depthshade=False)
        handles.append(Line2D([], [], color="0.3", marker="X", linestyle=":", label="closest approach"))
        fig.legend(handles=team_handles(handles, arrays), loc="outside right center")
        shown = closest_first(approaches)
        text = "\n".join(f"{a['agent']}: {a['distance']:.2f} m at {a['time']:.1f} s" for a in shown)
        if len(shown) < len(approaches):
            text += f"\n(and {len(approaches) - len(shown)} more)"
        ax.text2D(0.0, 1.0, "closest approach\n" + text, transform=ax.transAxes, fontsize=6.5, va="top")
    return fig


def plot_obstacles_top(arrays: Arrays) -> Figure | None:
    """Fig. 6, seen from above: planar paths [m] of the team and the obstacles, with each agent's closest
    approach (cross), the obstacle's position then (dot), its body (filled) and the agent's safe distance
    D_ik around it (dashed circle), labelled with its time: a cross outside its circle is a safe pass.
    ``None`` without obstacles.
    """
    approaches = closest_approaches(arrays)
    if not approaches:
        return None
    box = _obstacle_box(arrays, approaches)
    names = _names(arrays)
    colours = agent_colours(len(names))
    pos, obs = arrays["positions"], arrays["obstacle_positions"]
    radii = arrays.get("obstacle_radii", np.zeros(obs.shape[1]))

    with _style():
        fig = Figure(figsize=FIGSIZE, layout="constrained")
        ax = fig.add_subplot()
        for i, (name, (style, width)) in enumerate(zip(names, path_styles(len(names)), strict=True)):
            xy = pos[:, i, :2]
            ax.plot(xy[:, 0], xy[:, 1], color=colours[i], linestyle=style, linewidth=width, label=name)
        for k in range(obs.shape[1]):
            xy = _clip(obs[:, k, :2], box)
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                color=OBSTACLE_COLOUR,
                linewidth=1.6,
                label="obstacle path" if k == 0 else None,
            )
        labels, labelled = [], closest_first(approaches)
        for a in approaches:
            i, k, s = a["agent_index"], a["obstacle_index"], a["step"]
            c = obs[s, k, :2]
            ax.add_patch(Circle(tuple(c), float(radii[k]), color=OBSTACLE_COLOUR, alpha=0.25, lw=0))
            ax.add_patch(
                Circle(
                    tuple(c),
                    a["safe_distance"],
                    fill=False,
                    edgecolor=colours[i],
                    linestyle="--",
                    linewidth=0.8,
                )
            )
            ax.plot(*pos[s, i, :2], marker="X", color=colours[i], markersize=6, linestyle="")
            if a in labelled:
                label = f"{a['time']:.1f} s"
                labels.append(ax.annotate(label, pos[s, i, :2], xytext=(4, 4), textcoords="offset points",
                                          fontsize=6.5, color=colours[i]))  # fmt: skip
            ax.plot(*c, marker="o", color=OBSTACLE_COLOUR, markersize=3, linestyle="")
        ax.set_xlim(*box[0])
        ax.set_ylim(*box[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        handles, _ = ax.get_legend_handles_labels()
        handles += [
            Line2D([], [], color="0.3", marker="X", linestyle="", label="closest approach"),
            Line2D([], [], color="0.3", linestyle="--", linewidth=0.8, label=r"safe distance $D_{ik}$"),
            Patch(color=OBSTACLE_COLOUR, alpha=0.25, label="obstacle body"),
        ]
        fig.legend(handles=team_handles(handles, arrays), loc="outside right center")
        spread_labels(fig, labels)
    return fig


# -------------------------------------------------------------------------------------------- writing
