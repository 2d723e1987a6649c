"""Publication figures of a run, drawn from ``trajectory.npz`` (and ``metrics.json``): the paper's Fig. 3-6.

``write_figures(run_dir)`` writes ``run_dir/figures/NAME.png`` (200 dpi) and ``NAME.pdf`` (vector) for:

* ``fig3_errors`` (paper Fig. 3): observation error |C^eta (eta^_i - eta)| and formation error
  |e_i| = |p_i - r_i| per agent over time [m], two stacked panels;
* ``fig4_trajectories_3d`` (Fig. 4): the team in 3-D (UAVs at altitude, UGVs on the ground), references
  dashed, start/end markers, the virtual leader, obstacle paths where they cross the team's area;
* ``fig5_inputs`` (Fig. 5): |u_i|_inf per agent over time under the applied bound (dashed), one panel
  per platform kind (UAV torque command [-], UGV acceleration [m/s^2]);
* ``fig6_obstacles_3d`` (Fig. 6): the 3-D view of an obstacle run with each agent's closest approach;
* ``fig6_obstacles_top`` (Fig. 6, from above): planar paths with the safe-distance circle at each
  closest approach;
* ``masks`` (the masks (6)): |delta_j(t)| per sender, the leader and each agent, threat windows shaded;
* ``privacy`` (Table I over time): attacker vs legitimate-neighbour error on the tapped agent's message.

A figure whose data is absent is skipped (and a stale file of that name from an earlier run in the same
folder removed): ``fig6_*`` without obstacles, ``masks`` when every mask is zero, ``privacy`` without an
eavesdropper. Colours are fixed per agent index in every figure; the leader is black, obstacles red.

Each ``plot_*`` function takes the loaded arrays (:func:`hmas_mj.analysis.rundir.load_run`) and returns a
``matplotlib.figure.Figure`` (or ``None`` when its data is absent). No pyplot: figures are plain ``Figure``
objects drawn by the Agg (PNG) and PDF backends, every line vector, never rasterised; the style is applied
with ``matplotlib.rc_context`` only while a figure is drawn or saved. Files are written atomically
(``.NAME.png.tmp`` in the same folder, then renamed).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from hmas_mj.analysis.rundir import atomic_path, load_run
from hmas_mj.viz.figure_style import (
    ATTACKER_COLOUR,
    DPI,
    FIGSIZE,
    FORMATS,
    LEADER_COLOUR,
    NEIGHBOUR_COLOUR,
    Arrays,
    _eval_window,
    _has,
    _kinds,
    _legend_cols,
    _names,
    _style,
    _tapped_agent,
    _time_axis,
    agent_colours,
    path_styles,
    team_handles,
)  # fmt: skip
from hmas_mj.viz.figures_space import (
    closest_approaches,
    plot_obstacles_3d,
    plot_obstacles_top,
    plot_trajectories_3d,
)

__all__ = [  # (the style and the figures in space live in their own modules; these are the public ones)
    "DPI", "FIGSIZE", "FIGURES", "FORMATS", "agent_colours", "closest_approaches", "distance_margins",
    "path_styles", "plot_distances", "plot_errors", "plot_inputs", "plot_masks", "plot_obstacles_3d",
    "plot_obstacles_top", "plot_privacy", "plot_trajectories_3d", "save_figure", "write_figures",
]  # fmt: skip


def plot_errors(arrays: Arrays) -> Figure | None:
    """Fig. 3: observation and formation tracking errors per agent over time.

    Top: |C^eta (eta^_i - eta)| [m], the distance from agent i's estimate of the leader position to the
    true one. Bottom: |e_i| = |p_i - r_i| [m], the planar distance from the agent's output point (from
    MuJoCo) to its reference r_i = leader position + f_i. A run without the observer
    (``observer.kind = "true_leader"``) has a zero top panel, and says so. ``None`` without positions or
    references.
    """
    if not _has(arrays, "positions", "references", "agent_names"):
        return None
    t = arrays["time"]
    names = _names(arrays)
    colours = agent_colours(len(names))
    formation = np.linalg.norm(arrays["positions"][:, :, :2] - arrays["references"], axis=2)
    observation = None
    if _has(arrays, "estimates", "leader"):
        observation = np.linalg.norm(arrays["estimates"][:, :, :2] - arrays["leader"][:, None, :2], axis=2)
    with _style():
        fig = Figure(figsize=FIGSIZE, layout="constrained")
        panels = [observation, formation] if observation is not None else [formation]
        axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
        labels = [r"$\|C^\eta(\hat\eta_i - \eta)\|$ [m]", r"$\|e_i\| = \|p_i - r_i\|$ [m]"]
        titles = ["(a) observation error", "(b) formation tracking error"]
        if observation is None:
            labels, titles = labels[1:], titles[1:]
        for ax, data, label, title in zip(axes, panels, labels, titles, strict=True):
            for i, name in enumerate(names):
                ax.plot(t, data[:, i], color=colours[i], label=name)
            ax.set_ylabel(label)
            ax.set_title(title, loc="left")
            ax.set_ylim(bottom=0.0)
            if data is observation and not np.any(np.nan_to_num(data)):
                ax.text(
                    0.5,
                    0.5,
                    "zero: the agents use the true leader state (no observer)",
                    transform=ax.transAxes,
                    ha="center",
                    va="center",
                    color="0.3",
                )
        _time_axis(axes[-1], t)
        handles = team_handles(list(axes[0].get_lines()), arrays)
        fig.legend(handles=handles, loc="outside upper center", ncols=_legend_cols(len(handles)))
    return fig


def plot_inputs(arrays: Arrays) -> Figure | None:
    """Fig. 5: control input magnitude |u_i|_inf = max(|u_x|, |u_y|) per agent over time.

    One panel per platform kind, since their inputs differ in meaning and unit: the UAV's is the torque
    command of model (22) (q' = F u) [-], the UGV's the output-point acceleration of model (30) [m/s^2].
    The curves are the controller's output before the platforms clip it (``u_qp``; the applied
    ``inputs`` for a trajectory that lacks it), so a controller that asks for more than a platform can
    give shows above the dashed lines: the bounds actually applied (``effective_input_limits``: the
    scenario's, capped by what the platform can deliver). Each panel is scaled to its curves; a bound more
    than twice their peak is named at the panel's top instead of squashing them (the UAVs' 15 against
    torque commands under 3).
    """
    if not _has(arrays, "inputs", "agent_names", "agent_kinds"):
        return None
    t = arrays["time"]
    names, kinds = _names(arrays), _kinds(arrays)
    colours = agent_colours(len(names))
    u_inf = np.abs(arrays.get("u_qp", arrays["inputs"])).max(axis=2)  # (T, N)
    limits = arrays.get("effective_input_limits", arrays.get("input_limits"))
    units = {"uav": "UAV torque command [-]", "ugv": r"UGV acceleration [m/s$^2$]"}
    order = list(dict.fromkeys(kinds))
    with _style():
        fig = Figure(figsize=FIGSIZE, layout="constrained")
        axes = fig.subplots(len(order), 1, sharex=True, squeeze=False)[:, 0]
        handles: list[Any] = []
        for ax, kind in zip(axes, order, strict=True):
            members = [i for i, k in enumerate(kinds) if k == kind]
            for i in members:
                handles += ax.plot(t, u_inf[:, i], color=colours[i], label=names[i])
            finite = u_inf[:, members][np.isfinite(u_inf[:, members])]
            data_top = float(finite.max()) if finite.size else 0.0
            top = data_top
            groups: dict[float, list[int]] = {}
            for i in members if limits is not None else []:
                groups.setdefault(float(f"{float(limits[i]):.6g}"), []).append(i)
            above = []  # bounds far over the data: said at the top instead of flattening the curves
            for group in groups.values():
                value = float(limits[group[0]])
                colour = "black" if len(groups) == 1 else colours[group[0]]
                ax.axhline(value, color=colour, linestyle="--", linewidth=1.0)
                who = "" if len(groups) == 1 else " (" + ", ".join(names[i] for i in group) + ")"
                if data_top > 0 and value > 2 * data_top:
                    above.append(f"limit {value:.3g}{who}")
                    continue
                ax.text(0.005, value, f"limit {value:.3g}{who}", transform=ax.get_yaxis_transform(),
                        color=colour, fontsize=7.0, va="bottom")  # fmt: skip
                top = max(top, value)
            if above:
                ax.text(0.005, 0.98, ", ".join(above) + " (above the axis)", transform=ax.transAxes,
                        fontsize=7.0, va="top")  # fmt: skip
            ax.set_ylim(0.0, 1.15 * top if top > 0 else 1.0)
            ax.set_ylabel(r"$\|u_i\|_\infty$")
            ax.set_title(units.get(kind, f"{kind} input [-]"), loc="left")  # (not a second label line)
        _time_axis(axes[-1], t)
        handles.append(
            Line2D([], [], color="black", linestyle="--", linewidth=1.0, label="applied input limit")
        )
        handles = team_handles(handles, arrays)
        fig.legend(handles=handles, loc="outside upper center", ncols=_legend_cols(len(handles)))
    return fig


def plot_masks(arrays: Arrays) -> Figure | None:
    """The privacy masks (6) over time: |delta_j(t)| per sender j (the leader, then each agent).

    delta_j stacks a position part [m] and a velocity part [m/s] (amplitudes ``privacy.amplitude``); the
    norm is dominated by the position part. Shaded: control steps in which some agent's threat-triggered
    window is open. ``None`` when every mask is zero (``privacy.scheme = "none"``, or no channel).
    """
    if not _has(arrays, "mask_norms", "agent_names"):
        return None
    masks = arrays["mask_norms"]
    if masks.size == 0 or not np.any(np.nan_to_num(masks) != 0.0):
        return None
    t = arrays["time"]
    names = _names(arrays)
    senders = ["leader", *names]
    colours = [LEADER_COLOUR, *agent_colours(len(names))]
    with _style():
        fig = Figure(figsize=FIGSIZE, layout="constrained")
        ax = fig.add_subplot()
        for j, name in enumerate(senders[: masks.shape[1]]):
            ax.plot(t, masks[:, j], color=colours[j], label=name, linestyle="--" if j == 0 else "-")
        threat = arrays.get("threat_open")
        if threat is not None and threat.size and threat.any():
            ymax = float(np.nanmax(masks)) * 1.05
            ax.fill_between(
                t,
                0.0,
                ymax,
                where=threat.any(axis=1),
                color="0.5",
                alpha=0.2,
                linewidth=0.0,
                label="threat window open",
            )
        ax.set_ylabel(r"mask norm $\|\delta_j(t)\|$ [m, m/s]")
        ax.set_ylim(bottom=0.0)
        _time_axis(ax, t)
        handles = team_handles(ax.get_legend_handles_labels()[0], arrays)
        fig.legend(handles=handles, loc="outside upper center", ncols=_legend_cols(len(handles)))
    return fig


def distance_margins(arrays: Arrays) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(T, N) each agent's distance to its nearest same-layer agent, and to its nearest obstacle of its
    layer, less the distance required of that pair [m] (negative: inside it); ``None`` where no such
    pair exists. Planar distances of the output points, as the metrics' safety check uses; a block of
    steps at a time (all steps at once would need gigabytes for a team of hundreds)."""
    p = arrays["positions"][:, :, :2]
    pairs = ((p, arrays["safe_distances"]),
             (arrays.get("obstacle_positions"), arrays.get("obstacle_safe_distances")))  # fmt: skip
    out: list[np.ndarray | None] = []
    for others, need in pairs:
        need = None if need is None else np.where(np.isnan(need), np.inf, need)
        if others is None or need is None or not np.isfinite(need).any():
            out.append(None)
            continue
        T, N, M = p.shape[0], p.shape[1], need.shape[1]
        offset = np.where(np.isfinite(need), -need, np.inf)
        margin = np.full((T, N), np.nan)
        block = max(1, 2_000_000 // max(1, N * M))
        for k in range(0, T, block):
            diff = p[k : k + block, :, None] - others[k : k + block, None, :, :2]
            d = np.sqrt(np.einsum("tnmi,tnmi->tnm", diff, diff))  # |diff|, 3x faster than linalg.norm here
            d += offset[None]  # less the required distance; +inf where none is: never the nearest
            d = d.min(axis=2)
            margin[k : k + block] = np.where(np.isfinite(d), d, np.nan)
        out.append(margin)
    return out[0], out[1]


def plot_distances(arrays: Arrays) -> Figure | None:
    """Distances over time: each agent's margin to its nearest same-layer agent and to its nearest obstacle
    (distance less the required one [m]; below the zero line the pair is inside its safe distance).
    Shaded: steps in which some barrier row of the agent binds at the QP's solution."""
    if not _has(arrays, "positions", "safe_distances", "agent_names"):
        return None
    agents, obstacles = distance_margins(arrays)
    both = ((agents, "nearest agent"), (obstacles, "nearest obstacle"))
    panels = [(m, label) for m, label in both if m is not None and np.isfinite(m).any()]
    if not panels:
        return None
    t, names = arrays["time"], _names(arrays)
    colours = agent_colours(len(names))
    active = arrays.get("barrier_active")
    with _style():
        fig = Figure(figsize=FIGSIZE, layout="constrained")
        axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
        for ax, (margin, label) in zip(axes, panels, strict=True):
            for i, name in enumerate(names):
                if np.isfinite(margin[:, i]).any():
                    ax.plot(t, margin[:, i], color=colours[i], label=name)
            ax.axhline(0.0, color="black", linestyle="--", linewidth=1.0)
            if active is not None and active.size and (active > 0).any():
                ax.fill_between(t, 0, 1, where=(active > 0).any(axis=1), transform=ax.get_xaxis_transform(),
                                color="0.5", alpha=0.15, linewidth=0.0,
                                label="a barrier row binds")  # fmt: skip
            ax.set_ylabel(f"{label} [m]")
        fig.supylabel("distance less the required distance", fontsize=9)
        _time_axis(axes[-1], t)
        handles = team_handles(axes[0].get_legend_handles_labels()[0], arrays)
        fig.legend(handles=handles, loc="outside upper center", ncols=_legend_cols(len(handles)))
    return fig


def plot_privacy(
    arrays: Arrays, eval_window: tuple[float, float] | None = None, tapped_agent: str | None = None
) -> Figure | None:
    """Table I over time: what the eavesdropper and a legitimate neighbour read of the tapped agent.

    Attacker error |C^eta (eta_bar_j - eta^_j)| [m]: the intercepted message against the private estimate
    it carries. Neighbour error |C^eta (eta_bar_j - delta'_i - eta^_j)| [m]: the same message after the
    receiver's decryption (errata 20, 22). Rows with NaN (no message) are left out. ``eval_window``
    (t0, t1) [s], e.g. ``metrics["eval_window"]``, is shaded and the legend gives each RMSE over it.
    ``None`` without an eavesdropper (all NaN).
    """
    if not _has(arrays, "eavesdrop_message", "eavesdrop_private", "eavesdrop_neighbour"):
        return None
    t = arrays["time"]
    private = arrays["eavesdrop_private"][:, :2]
    attacker = np.linalg.norm(arrays["eavesdrop_message"][:, :2] - private, axis=1)
    neighbour = np.linalg.norm(arrays["eavesdrop_neighbour"][:, :2] - private, axis=1)
    keep = np.isfinite(attacker) & np.isfinite(neighbour)
    if not keep.any():
        return None
    t, attacker, neighbour = t[keep], attacker[keep], neighbour[keep]
    labels = ["attacker (eavesdropped message)", "legitimate neighbour (decrypted)"]
    if eval_window is not None:
        inside = (t >= eval_window[0] - 1e-9) & (t <= eval_window[1] + 1e-9)
        if inside.any():
            rms = [float(np.sqrt(np.mean(x[inside] ** 2))) for x in (attacker, neighbour)]
            labels = [f"{lab}, RMSE {r:.3f} m" for lab, r in zip(labels, rms, strict=True)]
    with _style():
        fig = Figure(figsize=FIGSIZE, layout="constrained")
        ax = fig.add_subplot()
        ax.plot(t, attacker, color=ATTACKER_COLOUR, label=labels[0])
        ax.plot(t, neighbour, color=NEIGHBOUR_COLOUR, label=labels[1])
        if eval_window is not None:
            ax.axvspan(*eval_window, color="0.5", alpha=0.15, linewidth=0.0, label="evaluation window")
        who = f" of {tapped_agent}" if tapped_agent else ""
        ax.set_ylabel(f"error on the position estimate{who} [m]")
        ax.set_ylim(0.0, 1.3 * float(max(attacker.max(), neighbour.max())) or 1.0)
        _time_axis(ax, t)
        ax.legend(loc="upper right")
    return fig


# ------------------------------------------------------------------------------------------ the registry

FigureBuilder = Callable[[Arrays, Mapping[str, Any] | None], Figure | None]
FIGURES: dict[str, FigureBuilder] = {
    "fig3_errors": lambda a, m: plot_errors(a),
    "fig4_trajectories_3d": lambda a, m: plot_trajectories_3d(a),
    "fig5_inputs": lambda a, m: plot_inputs(a),
    "fig6_obstacles_3d": lambda a, m: plot_obstacles_3d(a),
    "fig6_obstacles_top": lambda a, m: plot_obstacles_top(a),
    "distances": lambda a, m: plot_distances(a),
    "masks": lambda a, m: plot_masks(a),
    "privacy": lambda a, m: plot_privacy(a, _eval_window(m), _tapped_agent(m)),
}
"""Every figure ``write_figures`` knows, in the order it writes them: name -> builder."""


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` atomically, in the format of its suffix (PNG at ``DPI``); returns path.

    The figure goes to ``.NAME.tmp`` in the same folder and is renamed into place, so a reader never
    sees half a file. PDF and SVG keep every line a vector path; no creation date is stored, so the
    same run gives the same bytes.
    """
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise ValueError(f"cannot write {path}: unknown format {fmt!r}; use one of {', '.join(FORMATS)}")
    metadata: dict[str, Any] = {
        "png": {"Software": None},
        "pdf": {"CreationDate": None},
        "svg": {"Date": None},
    }[fmt]
    with atomic_path(path) as tmp, _style():
        fig.savefig(tmp, format=fmt, dpi=DPI, metadata=metadata)
    return path


def write_figures(run_dir: Path, formats: Sequence[str] = ("png", "pdf")) -> list[Path]:
    """Read ``run_dir/trajectory.npz`` (and ``run_dir/metrics.json`` if present) and write the figures.

    Each figure of ``FIGURES`` whose data is present goes to ``run_dir/figures/NAME.FORMAT`` for every
    format (created or overwritten, atomically); a skipped figure's old files in those formats are
    removed, so the folder always describes this run. Returns the written paths, in ``FIGURES`` order.

    Args:
        run_dir: a run folder, as written by ``hmas-mj run FILE --out DIR``.
        formats: file formats, from ``FORMATS`` (``png`` at 200 dpi, ``pdf`` and ``svg`` vector).

    Raises:
        FileNotFoundError: ``run_dir/trajectory.npz`` does not exist.
        ValueError: an unknown format, or an unreadable trajectory file.
    """
    formats = [f.lower().lstrip(".") for f in formats]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise ValueError(f"unknown figure format(s) {unknown}; use any of {', '.join(FORMATS)}")
    run_dir = Path(run_dir)
    run = load_run(run_dir)
    arrays, metrics = run.arrays, run.metrics
    out_dir = run_dir / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, build in FIGURES.items():
        fig = build(arrays, metrics)
        paths = [out_dir / f"{name}.{fmt}" for fmt in dict.fromkeys(formats)]
        if fig is None:
            for path in paths:
                path.unlink(missing_ok=True)
            continue
        written += [save_figure(fig, path) for path in paths]
    return written
