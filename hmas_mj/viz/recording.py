"""Rerun recording of a run: ``DIR/run.rrd``, written after the run from the recorded trajectory.

Nothing here runs in the step loop: the recording is built from ``trajectory.npz``'s arrays with
batched ``send_columns`` calls, one per entity, on the timelines ``sim_time`` [s] and ``step``.

Entities (static ones logged once):
    world/arena               the floor's outline (static)
    world/bodies/NAME         each agent's pose body: a Transform3D per step (MuJoCo's xpos, xquat), its
                              visible geoms below it, logged once as boxes, cylinders, spheres, ellipsoids
                              or capsules of MuJoCo's sizes and colours (sim/shapes.py)
    world/agents/NAME         agent output points (3-D, UAVs at their altitude), labelled for small teams
    world/trails/NAME         the path of each agent and obstacle: one segment per 0.1 s; the 3-D view
                              shows the last 10 s of the trails and every other entity at the current time
    world/safety/NAME         a disc of radius D/2 about each agent (D its smallest safe distance to a
                              same-layer agent): two discs overlap exactly when the pair is too close;
                              coloured per step by the agent's smaller margin (nearest agent, nearest
                              obstacle): its own colour when clear, amber within ``NEAR`` m, red inside
    world/formation/KIND      the formation's ring at each layer: the circle about the leader through the
                              layer's references, every 0.1 s
    world/references/NAME     reference positions, the formation's targets (at the agent's height)
    world/estimates/NAME      each agent's leader-position estimate
    world/leader              the virtual leader
    world/obstacles/NAME      each obstacle as MuJoCo draws it: a cylinder of its radius and height
    metrics/formation_error/NAME, metrics/observer_error/NAME     [m]
    distances/agent/NAME, distances/obstacle/NAME                distance to the nearest same-layer agent /
                                                                 obstacle less the required one [m]
    distances/required                                           the zero line (static style)
    inputs/NAME/x, inputs/NAME/y, inputs/NAME/limit               applied inputs and the bound
    inputs/limits/KIND/J/upper, .../lower                         each kind's distinct applied limits
    qp/slack/NAME, qp/status/NAME, qp/solve_time_us/NAME, barrier/min_h/NAME
    privacy/attacker_error, privacy/neighbour_error               (with an eavesdropper) [m]
    comms/mask/SENDER                                            |delta_j| of each sender's mask
    comms/packets_lost                                           messages lost per step
    comms/loss_events                                            the same, only at steps with a loss
    graph                                                        the communication graph (static)

Time series carry the figures' agent colours (``viz.figures.agent_colours``); the trails and markers too.
A default blueprint (3-D view framed on the team, the plots in two tab groups, legends only where a plot
has few series, the time selection on the first encounter) is saved in the file. Open it with
``rerun DIR/run.rrd``.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import matplotlib.colors
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.encodings import AbsoluteTimeRange

from hmas_mj.analysis.metrics import safety_radius
from hmas_mj.analysis.rundir import atomic_path
from hmas_mj.viz.figures import agent_colours, distance_margins


def _rgb(colour: str) -> tuple[int, int, int]:
    """A matplotlib colour (the figures' agent colours, used for the same agents here) as 8-bit RGB."""
    r, g, b = matplotlib.colors.to_rgb(colour)
    return round(255 * r), round(255 * g), round(255 * b)


def _times(t: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("sim_time", duration=t), rr.TimeColumn("step", sequence=np.arange(len(t)))]


def _scalars(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray) -> None:
    values = np.asarray(values, float)
    keep = np.isfinite(values)
    if keep.any():
        rec.send_columns(path, indexes=_times(t[keep]), columns=rr.Scalars.columns(scalars=values[keep]))


TRAIL = 10.0  # [s] of path the 3-D view's trails show behind the time cursor
_TRAIL_DT = 0.1  # [s] between the trails' points
_MARKER = 0.08  # [m] radius of the output-point marker drawn on a body
_LABELLED = 16  # agents' names are drawn in the 3-D view for teams up to this size
NEAR = 0.5  # [m] a safety disc turns amber when its agent is this close to a required distance
_LEGEND_MAX = 8  # plots with more series than this show no legend (the agents' colours are the 3-D labels')
_CLEAR, _AMBER, _RED = 70, (240, 160, 0, 170), (220, 0, 0, 210)  # disc alpha when clear; near; inside


@dataclass(frozen=True)
class InputScale:
    """How one platform kind's input plot is scaled: the applied limits it draws and its y range."""

    limits: tuple[float, ...]  # the distinct applied limits of the kind's agents
    y_range: tuple[float, float]  # the curves, and the limits where they are not far beyond them


def input_scales(arrays: dict[str, np.ndarray]) -> dict[str, InputScale]:
    """Per platform kind: a y range that fits its inputs, widened to the limits when those are within 2x
    of the largest input (a far limit is named in the title instead, as in Fig. 5)."""
    kinds = np.array([str(k) for k in arrays["agent_kinds"]])
    out = {}
    for kind in dict.fromkeys(kinds):
        sel = kinds == kind
        limits = tuple(sorted({float(v) for v in arrays["effective_input_limits"][sel]}))
        u = np.abs(arrays["inputs"][:, sel])
        peak = float(np.nanmax(u)) if u.size and np.isfinite(u).any() else 0.0
        top = 1.1 * max(limits) if max(limits) <= 2.0 * peak or peak == 0.0 else 1.15 * peak
        out[str(kind)] = InputScale(limits, (-top, top))
    return out


class View(NamedTuple):
    """One view of the blueprint: ``kind`` "3d", "graph" or "series", its title, origin and entity rules,
    a y range where the plot should not fit itself to everything it shows, and how many series it draws
    (a legend only for a few: more would cover the plot)."""

    kind: str
    name: str
    origin: str
    contents: list[str]
    y_range: tuple[float, float] | None = None
    series: int = 0


def views(
    names: list[str], kinds: list[str], privacy: bool, scales: dict[str, InputScale] | None = None,
    distance_range: tuple[float, float] | None = None,
) -> list[View]:  # fmt: skip
    """The blueprint's views: the 3-D team and the graph, then one time
    series per quantity with its unit, the UAV and UGV inputs apart (torque command vs m/s^2, titled
    with their applied limits when ``scales`` is given), and the privacy errors only when the run has an
    eavesdropper. ``distance_range``: the distance plot's y range (:func:`distance_range`)."""
    n = len(names)
    out = [
        View("3d", "team", "world", ["+ /world/**"]),
        View("graph", "communication graph", "graph", ["+ /graph/**"]),
        View("series", "formation and observer errors [m]", "metrics", ["+ /metrics/**"], None, 2 * n),
        View("series", "distance less the required one [m], nearest agent / obstacle", "distances",
             ["+ /distances/**"], distance_range, 2 * n + 1),
        View("series", "smallest barrier value h [m^2]", "barrier", ["+ /barrier/**"], None, n),
    ]  # fmt: skip
    for kind, label in (("uav", "UAV torque commands [-]"), ("ugv", "UGV accelerations [m/s^2]")):
        members = [m for m, k in zip(names, kinds, strict=True) if k == kind]
        if members:
            scale = (scales or {}).get(kind)
            if scale is not None:
                label += ", applied limit " + " / ".join(f"{v:.3g}" for v in scale.limits)
            rules = [f"+ /inputs/{m}/**" for m in members] + [f"- /inputs/{m}/limit" for m in members]
            rules.append(f"+ /inputs/limits/{kind}/**")
            count = 2 * len(members) + 2 * len(scale.limits if scale else ())
            out.append(View("series", label, "inputs", rules, scale.y_range if scale else None, count))
    out += [
        View("series", "QP status and CLF slack", "qp", ["+ /qp/status/**", "+ /qp/slack/**"], None, 2 * n),
        View("series", "masks |delta_j| and packets lost", "comms", ["+ /comms/**"], None, n + 3),
    ]
    if privacy:
        out.append(View("series", "attacker vs neighbour error [m]", "privacy", ["+ /privacy/**"], None, 2))
    return out


def distance_range(
    arrays: dict[str, np.ndarray], margins: tuple[np.ndarray | None, np.ndarray | None] | None = None
) -> tuple[float, float] | None:
    """The distance plot's y range [m]: from a little below the worst margin (at least 0.25 m below zero, so
    the zero line and what dips under it show) to the team's closest margin at most steps (its 95th
    percentile, 1 to 6 m), not to the far margins of agents nowhere near anything. ``margins``: the run's
    :func:`hmas_mj.viz.figures.distance_margins`, where the caller has them (computed here otherwise)."""
    agent, obstacle = distance_margins(arrays) if margins is None else margins
    both = [m for m in (agent, obstacle) if m is not None and np.isfinite(m).any()]
    if not both:
        return None
    closest = np.nanmin(np.concatenate(both, axis=1), axis=1)
    closest = closest[np.isfinite(closest)]
    worst = float(closest.min())
    top = float(np.clip(np.percentile(closest, 95), 1.0, 6.0))
    return min(-0.25, worst - 0.1 * (top - worst)), top


def first_encounter(
    arrays: dict[str, np.ndarray], t: np.ndarray, obstacle: np.ndarray | None = None
) -> tuple[float, float] | None:
    """[s] a window about the first encounter, for the viewer's time selection: the first closest approach
    of an obstacle within ``2 NEAR`` m of some agent's required distance (the first local minimum of the
    team's smallest obstacle margin there), 5 s either side; None without one. ``obstacle``: the run's
    (T, N) obstacle margins, where the caller has them (computed here otherwise)."""
    if obstacle is None:
        obstacle = distance_margins(arrays)[1]
    if obstacle is None or not len(t) or not np.isfinite(obstacle).any():
        return None
    team = np.nanmin(np.where(np.isfinite(obstacle), obstacle, np.inf), axis=1)
    close = np.nonzero(team < 2 * NEAR)[0]
    if not close.size:
        return None
    k = int(close[0])
    while k + 1 < len(team) and team[k + 1] <= team[k]:  # down to the closest approach
        k += 1
    return max(float(t[0]), float(t[k]) - 5.0), min(float(t[-1]), float(t[k]) + 5.0)


def blueprint(
    names: list[str], kinds: list[str], privacy: bool, trails: tuple[str, ...] = (), eye: Eye | None = None,
    scales: dict[str, InputScale] | None = None, distances: tuple[float, float] | None = None,
    encounter: tuple[float, float] | None = None,
) -> rrb.Blueprint:  # fmt: skip
    """Opens on the ``sim_time`` timeline, paused, side panels folded, with the time selection on the
    first ``encounter`` [s] where there is one. The 3-D view shows every entity at the current time and the
    trails (``world/trails/NAME`` for each name in ``trails``) over the last ``TRAIL`` seconds; ``eye``
    frames it on where the team goes (:func:`team_eye`); ``distances`` is the distance plot's y range."""
    trail = rrb.VisibleTimeRanges(
        rrb.VisibleTimeRange(
            "sim_time",
            start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TRAIL),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        )
    )
    made = []
    for kind, name, origin, contents, y_range, series in views(names, kinds, privacy, scales, distances):
        if kind == "3d":
            controls = None
            if eye is not None:
                controls = rrb.EyeControls3D(position=eye.position, look_target=eye.target, eye_up=[0, 0, 1])
            overrides = {f"world/trails/{n}": trail for n in trails}
            made.append(
                rrb.Spatial3DView(
                    origin=origin, name=name, contents=contents, overrides=overrides, eye_controls=controls
                )
            )
        elif kind == "graph":
            made.append(rrb.GraphView(origin=origin, name=name, contents=contents))
        else:
            axis = None if y_range is None else rrb.ScalarAxis(range=y_range, zoom_lock=False)
            legend = rrb.PlotLegend(corner="RightTop", visible=series <= _LEGEND_MAX)
            made.append(rrb.TimeSeriesView(origin=origin, name=name, contents=contents, axis_y=axis,
                                           plot_legend=legend))  # fmt: skip
    selection = None
    if encounter is not None:
        selection = AbsoluteTimeRange(min=round(encounter[0] * 1e9), max=round(encounter[1] * 1e9))
    # The time series in two tab groups, so that each plot has half the column and its whole legend.
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*made[:2], row_shares=[3, 1]),
            rrb.Vertical(rrb.Tabs(*made[2:5]), rrb.Tabs(*made[5:])),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="paused", time_selection=selection),
    )


@dataclass(frozen=True)
class Eye:
    """Where the 3-D view's eye starts [m]: ``position`` looking at ``target`` (the team's centre)."""

    position: tuple[float, float, float]
    target: tuple[float, float, float]


def team_eye(positions: np.ndarray) -> Eye:
    """A fixed eye that sees where the team goes all run long: it looks at the centre of the box that holds
    the agents' positions (1st to 99th percentile per axis, so that one straying agent does not shrink
    the rest) from behind and above, far enough for the box to fill the view. The arena (160 m across)
    would otherwise decide the framing, with the team a few pixels in it."""
    flat = positions.reshape(-1, 3)
    flat = flat[np.isfinite(flat).all(axis=1)]
    if not len(flat):
        return Eye((-30.0, -30.0, 25.0), (0.0, 0.0, 0.0))
    lo, hi = np.percentile(flat, 1, axis=0), np.percentile(flat, 99, axis=0)
    centre, radius = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)) + 2.0
    direction = np.array([-1.0, -1.0, 0.9]) / np.linalg.norm([-1.0, -1.0, 0.9])
    return Eye(tuple(map(float, centre + 2.0 * radius * direction)), tuple(map(float, centre)))


def write_recording(
    path: Path, arrays: dict[str, np.ndarray], name: str, recording_id: str | None = None
) -> str:
    """Write the run's recording to ``path`` (through a temporary name, then renamed); returns its id.

    Args:
        name: the recording's readable name in the viewer (scenario, seed, controller, ...).
        recording_id: the id Rerun tells recordings apart by; default a fresh random one, so two runs of
            one scenario opened together stay two recordings (Rerun merges recordings that share an id).
    """
    recording_id = recording_id or uuid.uuid4().hex
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id="hmas-mj", recording_id=recording_id)
        rec.save(str(tmp))
        rec.send_recording_name(name)
        t = arrays["time"]
        names = [str(n) for n in arrays["agent_names"]]
        half = 80.0  # the arena floor's half-size [m] (models/arena.xml)
        corners = [[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0], [-half, -half, 0]]
        rec.log("world/arena", rr.LineStrips3D([corners], colors=[(120, 120, 120)]), static=True)
        safety = safety_radius(arrays["safe_distances"], arrays["agent_extents"])
        agent_margin, obstacle_margin = distance_margins(arrays)
        margins = {"agent": agent_margin, "obstacle": obstacle_margin}
        colours = [_rgb(c) for c in agent_colours(len(names))]
        for i in range(len(names)):
            _log_agent(rec, arrays, t, i, names[i], colours[i], safety[i], margins)
        if len(t) and (agent_margin is not None or obstacle_margin is not None):
            style = rr.SeriesLines(colors=[(0, 0, 0)], names=["required (zero)"], widths=2.5)
            rec.log("distances/required", style, static=True)
            _scalars(rec, "distances/required", t, np.zeros(len(t)))
        _log_world(rec, arrays, t)
        _log_formation(rec, arrays, t)
        _log_cyber(rec, arrays, t, names)
        kinds = [str(k) for k in arrays["agent_kinds"]]
        privacy = bool(np.isfinite(arrays["eavesdrop_message"]).any())
        trails = (*names, *(str(o) for o in arrays["obstacle_names"]))
        eye = team_eye(arrays["positions"]) if len(t) else None
        scales = input_scales(arrays) if len(t) else None
        _log_limits(rec, t, scales or {})
        distances = distance_range(arrays, (agent_margin, obstacle_margin)) if len(t) else None
        encounter = first_encounter(arrays, t, obstacle_margin)
        rec.send_blueprint(blueprint(names, kinds, privacy, trails, eye, scales, distances, encounter))
        rec.flush()
        rec.disconnect()
    return recording_id


def _log_agent(
    rec: rr.RecordingStream, arrays: dict[str, np.ndarray], t: np.ndarray, i: int, n: str,
    colour: tuple[int, int, int], safety: float, margins: dict[str, np.ndarray | None],
) -> None:  # fmt: skip
    """Agent i's body, trail, safety disc, reference and estimate in the world, and its time series."""
    pos = arrays["positions"]
    drawn = _log_body(rec, arrays, t, i, n)
    # The output point: a marker on the drawn body, or (a run recorded before bodies were) a ball as
    # large as the body.
    radius = _MARKER if drawn else float(arrays["agent_extents"][i])
    labels = [n] if len(arrays["agent_names"]) <= _LABELLED else None
    marker = rr.Points3D.from_fields(radii=radius, colors=[colour], labels=labels)
    rec.log(f"world/agents/{n}", marker, static=True)
    rec.send_columns(f"world/agents/{n}", indexes=_times(t), columns=rr.Points3D.columns(positions=pos[:, i]))
    _log_trail(rec, f"world/trails/{n}", t, pos[:, i], colour)
    rec.log(
        f"world/safety/{n}",
        rr.Ellipsoids3D.from_fields(half_sizes=[[safety, safety, 0.02]], fill_mode="solid"),
        static=True,
    )
    discs = rr.Ellipsoids3D.columns(centers=pos[:, i], colors=disc_colours(colour, margins, i, len(t)))
    rec.send_columns(f"world/safety/{n}", indexes=_times(t), columns=discs)
    ref = np.concatenate([arrays["references"][:, i], pos[:, i, 2:3]], axis=1)
    rec.log(f"world/references/{n}", rr.Points3D.from_fields(radii=0.12, colors=[colour]), static=True)
    rec.send_columns(f"world/references/{n}", indexes=_times(t), columns=rr.Points3D.columns(positions=ref))
    est = np.concatenate([arrays["estimates"][:, i, :2], pos[:, i, 2:3]], axis=1)
    rec.send_columns(f"world/estimates/{n}", indexes=_times(t), columns=rr.Points3D.columns(positions=est))
    series = _series_style(rec, n, colour)
    err = np.linalg.norm(pos[:, i, :2] - arrays["references"][:, i], axis=1)
    series(f"metrics/formation_error/{n}", t, err)
    obs = np.linalg.norm(arrays["estimates"][:, i, :2] - arrays["leader"][:, :2], axis=1)
    series(f"metrics/observer_error/{n}", t, obs, shade=0.5)
    for axis, label, shade in ((0, "x", 0.0), (1, "y", 0.5)):
        series(f"inputs/{n}/{label}", t, arrays["inputs"][:, i, axis], shade=shade)
    # the bound per agent (kept for scripts; the plots draw each kind's distinct limits once instead)
    _scalars(rec, f"inputs/{n}/limit", t, np.full(len(t), float(arrays["effective_input_limits"][i])))
    series(f"qp/slack/{n}", t, arrays["qp_slack"][:, i])
    series(f"qp/status/{n}", t, arrays["qp_status"][:, i], shade=0.5)
    series(f"qp/solve_time_us/{n}", t, arrays["qp_solve_time_us"][:, i])
    series(f"barrier/min_h/{n}", t, arrays["barrier_min_h"][:, i])
    for kind, margin in margins.items():
        if margin is not None and np.isfinite(margin[:, i]).any():
            series(f"distances/{kind}/{n}", t, margin[:, i], shade=0.0 if kind == "agent" else 0.5)


def disc_colours(
    colour: tuple[int, int, int], margins: dict[str, np.ndarray | None], i: int, steps: int
) -> np.ndarray:
    """(T, 4) RGBA of agent i's safety disc per step, by its smaller margin [m] (nearest same-layer agent,
    nearest obstacle of its layer): its own colour, faint, when clear; amber within ``NEAR``; red inside
    (below zero), where its disc and its neighbour's overlap or the obstacle is too close."""
    found = [m[:, i] for m in margins.values() if m is not None]
    worst = np.fmin.reduce(found) if found else np.full(steps, np.nan)
    out = np.empty((steps, 4), np.uint8)
    out[:] = (*colour, _CLEAR)
    out[worst < NEAR] = _AMBER
    out[worst < 0.0] = _RED
    return out


def formation_rings(arrays: dict[str, np.ndarray], at: np.ndarray, points: int = 64) -> dict[str, np.ndarray]:
    """Per platform kind, (len(at), points + 1, 3) the formation's ring at the steps ``at``: the circle
    about the leader's position through the kind's references (radius their mean distance to it [m]),
    at the layer's height (the median of its agents'), closed."""
    kinds = np.array([str(k) for k in arrays["agent_kinds"]])
    theta = np.linspace(0.0, 2 * np.pi, points + 1)
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    centre = arrays["leader"][at, :2]
    out = {}
    for kind in dict.fromkeys(kinds):
        sel = kinds == kind
        refs = arrays["references"][at][:, sel]
        radius = np.linalg.norm(refs - centre[:, None], axis=2).mean(axis=1)
        height = np.median(arrays["positions"][at][:, sel, 2], axis=1)
        ring = centre[:, None] + radius[:, None, None] * circle[None]
        out[str(kind)] = np.concatenate(
            [ring, np.broadcast_to(height[:, None, None], (*ring.shape[:2], 1))], 2
        )
    return out


def _log_formation(rec: rr.RecordingStream, arrays: dict[str, np.ndarray], t: np.ndarray) -> None:
    """The formation's rings (``world/formation/KIND``, :func:`formation_rings`), every ``_TRAIL_DT``."""
    if len(t) < 2:
        return
    stride = max(1, int(round(_TRAIL_DT / max(float(t[1] - t[0]), 1e-9))))
    at = np.arange(0, len(t), stride)
    for kind, strips in formation_rings(arrays, at).items():
        if not np.isfinite(strips).all():
            continue
        path = f"world/formation/{kind}"
        # 1.5 px whatever the distance (a ring of centimetres vanishes at the eye's distance)
        ring = rr.LineStrips3D.from_fields(colors=[(70, 70, 70)], radii=rr.Radius.ui_points(1.5))
        rec.log(path, ring, static=True)
        rec.send_columns(path, indexes=_times(t[at]), columns=rr.LineStrips3D.columns(strips=strips))


def _log_limits(rec: rr.RecordingStream, t: np.ndarray, scales: dict[str, InputScale]) -> None:
    """Each kind's applied input limits as +- lines, once per distinct value (not once per agent)."""
    for kind, scale in scales.items():
        for j, limit in enumerate(scale.limits):
            for side, sign in (("upper", 1.0), ("lower", -1.0)):
                path = f"inputs/limits/{kind}/{j}/{side}"
                name = f"applied limit {'+' if sign > 0 else '-'}{limit:g}"
                rec.log(path, rr.SeriesLines(colors=[(120, 120, 120)], names=[name], widths=1.0), static=True)
                _scalars(rec, path, t, np.full(len(t), sign * limit))


def _series_style(rec: rr.RecordingStream, n: str, colour: tuple[int, int, int]) -> Callable[..., None]:
    """A writer of agent n's time series: each in the agent's colour (lightened by ``shade`` in [0, 1],
    to tell two series of one agent apart), named "n x" (inputs) or "n formation" in the legend."""

    def write(path: str, t: np.ndarray, values: np.ndarray, shade: float = 0.0) -> None:
        rgb = tuple(int(c + shade * (255 - c) * 0.6) for c in colour)
        parts = path.split("/")  # inputs/NAME/x, or QUANTITY/WHAT/NAME
        label = f"{n} {parts[-1]}" if parts[0] == "inputs" else f"{n} {parts[1].removesuffix('_error')}"
        rec.log(path, rr.SeriesLines(colors=[rgb], names=[label], widths=1.5), static=True)
        _scalars(rec, path, t, values)

    return write


def _log_body(rec: rr.RecordingStream, arrays: dict[str, np.ndarray], t: np.ndarray, i: int, n: str) -> bool:
    """Agent i's geoms, logged once in its pose body's frame, moved by one pose per step; False for a
    run recorded before poses were (nothing logged)."""
    if "body_quaternions" not in arrays or "agent_geom_agent" not in arrays:
        return False
    path = f"world/bodies/{n}"
    wxyz = np.asarray(arrays["body_quaternions"][:, i], np.float32)
    xyzw = wxyz[:, [1, 2, 3, 0]]  # Rerun's order
    pose = rr.Transform3D.columns(translation=arrays["body_positions"][:, i], quaternion=xyzw)
    rec.send_columns(path, indexes=_times(t), columns=pose)
    mine = arrays["agent_geom_agent"] == i
    for kind in ("box", "cylinder", "sphere", "ellipsoid", "capsule"):
        sel = mine & (arrays["agent_geom_type"] == kind)
        if sel.any():
            rec.log(f"{path}/{kind}", _geoms(kind, arrays, sel), static=True)
    return True


def _geoms(kind: str, arrays: dict[str, np.ndarray], sel: np.ndarray) -> rr.AsComponents:
    """The selected geoms (all of one kind) as the Rerun archetype of that shape, MuJoCo's sizes kept."""
    size, centre = arrays["agent_geom_size"][sel], arrays["agent_geom_pos"][sel]
    wxyz = arrays["agent_geom_quat"][sel]
    quat, colours = wxyz[:, [1, 2, 3, 0]], np.round(255 * arrays["agent_geom_rgba"][sel]).astype(np.uint8)
    style = {"quaternions": quat, "colors": colours, "fill_mode": "solid"}
    if kind == "box":
        return rr.Boxes3D(half_sizes=size, centers=centre, **style)
    if kind in ("sphere", "ellipsoid"):
        half = np.repeat(size[:, :1], 3, axis=1) if kind == "sphere" else size
        return rr.Ellipsoids3D(half_sizes=half, centers=centre, **style)
    length = 2 * size[:, 1]
    if kind == "cylinder":  # both centred on their frame, axis z
        return rr.Cylinders3D(lengths=length, radii=size[:, 0], centers=centre, **style)
    # Rerun's capsule runs from its origin along +z; MuJoCo's is centred: start half a length back
    axis = np.array([_rotate(q, np.array([0.0, 0.0, 1.0])) for q in wxyz])
    start = centre - 0.5 * length[:, None] * axis
    return rr.Capsules3D(lengths=length, radii=size[:, 0], translations=start, **style)


def _rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by the unit quaternion (w, x, y, z)."""
    w, u = wxyz[0], wxyz[1:]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _log_trail(
    rec: rr.RecordingStream, path: str, t: np.ndarray, pos: np.ndarray, colour: tuple[int, int, int]
) -> None:
    """The path behind a body: one short segment per ``_TRAIL_DT``, each logged at its end time. The 3-D
    view shows the trails' last ``TRAIL`` seconds and everything else at the current time only."""
    if len(t) < 2:
        return
    stride = max(1, int(round(_TRAIL_DT / max(float(t[1] - t[0]), 1e-9))))
    ends = np.arange(stride, len(t), stride)
    if ends.size == 0:
        return
    segments = np.stack([pos[ends - stride], pos[ends]], axis=1)
    rec.log(path, rr.LineStrips3D.from_fields(colors=[colour], radii=0.03), static=True)
    rec.send_columns(path, indexes=_times(t[ends]), columns=rr.LineStrips3D.columns(strips=segments))


def _log_world(rec: rr.RecordingStream, arrays: dict[str, np.ndarray], t: np.ndarray) -> None:
    """The virtual leader and the obstacles."""
    leader = np.concatenate([arrays["leader"][:, :2], np.zeros((len(t), 1))], axis=1)
    rec.send_columns("world/leader", indexes=_times(t), columns=rr.Points3D.columns(positions=leader))
    half = arrays.get("obstacle_half_heights")
    for k, n in enumerate(str(o) for o in arrays["obstacle_names"]):
        path, radius = f"world/obstacles/{n}", float(arrays["obstacle_radii"][k])
        centres = arrays["obstacle_positions"][:, k]
        if half is None:  # a trajectory written before obstacle heights were recorded: centres only
            rec.log(path, rr.Points3D.from_fields(radii=radius, colors=[(220, 40, 40)]), static=True)
            rec.send_columns(path, indexes=_times(t), columns=rr.Points3D.columns(positions=centres))
            continue
        # the obstacle as MuJoCo draws it: a cylinder of its radius and height about its centre
        shape = rr.Cylinders3D.from_fields(
            lengths=[2 * float(half[k])], radii=[radius], colors=[(220, 40, 40, 140)], fill_mode="solid"
        )
        rec.log(path, shape, static=True)
        rec.send_columns(path, indexes=_times(t), columns=rr.Cylinders3D.columns(centers=centres))
        # its ground track (a trail at mid-height reads as a line in the air between the layers)
        _log_trail(rec, f"world/trails/{n}", t, centres * [1.0, 1.0, 0.0], (220, 40, 40))


def _log_cyber(
    rec: rr.RecordingStream, arrays: dict[str, np.ndarray], t: np.ndarray, names: list[str]
) -> None:
    """The eavesdropper's and the neighbour's errors, the masks, packet losses and the graph."""
    msg = arrays["eavesdrop_message"]
    if np.isfinite(msg).any():
        private = arrays["eavesdrop_private"]
        _scalars(rec, "privacy/attacker_error", t, np.linalg.norm(msg[:, :2] - private[:, :2], axis=1))
        neighbour = np.linalg.norm(arrays["eavesdrop_neighbour"][:, :2] - private[:, :2], axis=1)
        _scalars(rec, "privacy/neighbour_error", t, neighbour)
    masks = arrays["mask_norms"]
    if masks.size and np.any(masks):
        for j, sender in enumerate(["leader", *names]):
            _scalars(rec, f"comms/mask/{sender}", t, masks[:, j])
    if arrays["packets_lost"].size:
        lost = arrays["packets_lost"].sum(axis=1)
        _scalars(rec, "comms/packets_lost", t, lost)
        events = lost > 0
        if events.any():
            rec.log("comms/loss_events", rr.SeriesPoints(markers="cross"), static=True)
            _scalars(rec, "comms/loss_events", t[events], lost[events])
    edges = [(str(a), str(b)) for a, b in arrays.get("graph_edges", np.zeros((0, 2), str))]
    if edges:
        rec.log(
            "graph",
            rr.GraphNodes(node_ids=["leader", *names], labels=["leader", *names]),
            rr.GraphEdges(edges, graph_type="directed"),
            static=True,
        )
