"""Rerun recording of a run: ``DIR/run.rrd``, written after the run from the recorded trajectory.

Nothing here runs in the step loop: the recording is built from ``trajectory.npz``'s arrays with
batched ``send_columns`` calls, one per entity, on the timelines ``sim_time`` [s] and ``step``.

Entities (static ones logged once):
    world/arena               the floor's outline (static)
    world/agents/NAME         agent output points (3-D, UAVs at their altitude); the 3-D view shows the
                              last 10 s of every entity, so the points leave trails
    world/safety/NAME         a disc of radius D/2 about each agent (D its smallest safe distance to a
                              same-layer agent): two discs overlap exactly when the pair is too close
    world/references/NAME     reference positions (at the agent's height)
    world/estimates/NAME      each agent's leader-position estimate
    world/leader              the virtual leader
    world/obstacles/NAME      each obstacle as MuJoCo draws it: a cylinder of its radius and height
    metrics/formation_error/NAME, metrics/observer_error/NAME     [m]
    inputs/NAME/x, inputs/NAME/y, inputs/NAME/limit               applied inputs and the bound
    qp/slack/NAME, qp/status/NAME, qp/solve_time_us/NAME, barrier/min_h/NAME
    privacy/attacker_error, privacy/neighbour_error               (with an eavesdropper) [m]
    comms/mask/SENDER                                            |delta_j| of each sender's mask
    comms/packets_lost                                           messages lost per step
    comms/loss_events                                            the same, only at steps with a loss
    graph                                                        the communication graph (static)

A default blueprint (3-D view beside the error, input and privacy plots) is saved in the file.
Open it with ``rerun DIR/run.rrd``.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hmas_mj.analysis.metrics import safety_radius
from hmas_mj.analysis.rundir import atomic_path

_AGENT_COLOURS = {"uav": (60, 140, 230), "ugv": (230, 120, 40)}


def _times(t: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("sim_time", duration=t), rr.TimeColumn("step", sequence=np.arange(len(t)))]


def _scalars(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray) -> None:
    values = np.asarray(values, float)
    keep = np.isfinite(values)
    if keep.any():
        rec.send_columns(path, indexes=_times(t[keep]), columns=rr.Scalars.columns(scalars=values[keep]))


TRAIL = 10.0  # [s] of history the 3-D view shows behind the time cursor


def views(names: list[str], kinds: list[str], privacy: bool) -> list[tuple[str, str, str, list[str]]]:
    """The blueprint's views as (kind, name, origin, contents): the 3-D team and the graph, then one time
    series per quantity with its unit, the UAV and UGV inputs apart (torque command vs m/s^2), and the
    privacy errors only when the run has an eavesdropper."""
    uavs = [n for n, k in zip(names, kinds, strict=True) if k == "uav"]
    ugvs = [n for n, k in zip(names, kinds, strict=True) if k != "uav"]
    out = [
        ("3d", "team", "world", ["+ /world/**"]),
        ("graph", "communication graph", "graph", ["+ /graph/**"]),
        ("series", "formation and observer errors [m]", "metrics", ["+ /metrics/**"]),
        ("series", "smallest barrier value h [m^2]", "barrier", ["+ /barrier/**"]),
    ]
    per_kind = (("UAV torque commands [-] and limits", uavs), ("UGV accelerations [m/s^2] and limits", ugvs))
    for label, members in per_kind:
        if members:
            out.append(("series", label, "inputs", [f"+ /inputs/{n}/**" for n in members]))
    out += [
        ("series", "QP status and CLF slack", "qp", ["+ /qp/status/**", "+ /qp/slack/**"]),
        ("series", "masks |delta_j| and packets lost", "comms", ["+ /comms/**"]),
    ]
    if privacy:
        out.append(("series", "attacker vs neighbour error [m]", "privacy", ["+ /privacy/**"]))
    return out


def blueprint(names: list[str], kinds: list[str], privacy: bool) -> rrb.Blueprint:
    """Opens on the ``sim_time`` timeline (where the 3-D view's trail window applies), side panels folded."""
    trail = rrb.VisibleTimeRange(
        "sim_time",
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TRAIL),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    made = []
    for kind, name, origin, contents in views(names, kinds, privacy):
        if kind == "3d":
            made.append(rrb.Spatial3DView(origin=origin, name=name, contents=contents, time_ranges=trail))
        elif kind == "graph":
            made.append(rrb.GraphView(origin=origin, name=name, contents=contents))
        else:
            made.append(rrb.TimeSeriesView(origin=origin, name=name, contents=contents))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*made[:2], row_shares=[3, 1]), rrb.Vertical(*made[2:]), column_shares=[3, 2]
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time"),
    )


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
        for i, kind in enumerate(str(k) for k in arrays["agent_kinds"]):
            _log_agent(rec, arrays, t, i, names[i], _AGENT_COLOURS.get(kind, (200, 200, 200)), safety[i])
        _log_world(rec, arrays, t)
        _log_cyber(rec, arrays, t, names)
        kinds = [str(k) for k in arrays["agent_kinds"]]
        rec.send_blueprint(blueprint(names, kinds, bool(np.isfinite(arrays["eavesdrop_message"]).any())))
        rec.flush()
        rec.disconnect()
    return recording_id


def _log_agent(
    rec: rr.RecordingStream, arrays: dict[str, np.ndarray], t: np.ndarray, i: int, n: str,
    colour: tuple[int, int, int], safety: float,
) -> None:  # fmt: skip
    """Agent i's body, safety disc, reference and estimate in the world, and its time series."""
    pos = arrays["positions"]
    rec.log(
        f"world/agents/{n}",
        rr.Points3D.from_fields(radii=float(arrays["agent_extents"][i]), colors=[colour]),
        static=True,
    )
    rec.send_columns(f"world/agents/{n}", indexes=_times(t), columns=rr.Points3D.columns(positions=pos[:, i]))
    rec.log(
        f"world/safety/{n}",
        rr.Ellipsoids3D.from_fields(
            half_sizes=[[safety, safety, 0.02]], colors=[(*colour, 60)], fill_mode="solid"
        ),
        static=True,
    )
    centres = rr.Ellipsoids3D.columns(centers=pos[:, i])
    rec.send_columns(f"world/safety/{n}", indexes=_times(t), columns=centres)
    ref = np.concatenate([arrays["references"][:, i], pos[:, i, 2:3]], axis=1)
    rec.send_columns(f"world/references/{n}", indexes=_times(t), columns=rr.Points3D.columns(positions=ref))
    est = np.concatenate([arrays["estimates"][:, i, :2], pos[:, i, 2:3]], axis=1)
    rec.send_columns(f"world/estimates/{n}", indexes=_times(t), columns=rr.Points3D.columns(positions=est))
    err = np.linalg.norm(pos[:, i, :2] - arrays["references"][:, i], axis=1)
    _scalars(rec, f"metrics/formation_error/{n}", t, err)
    obs = np.linalg.norm(arrays["estimates"][:, i, :2] - arrays["leader"][:, :2], axis=1)
    _scalars(rec, f"metrics/observer_error/{n}", t, obs)
    for axis, label in ((0, "x"), (1, "y")):
        _scalars(rec, f"inputs/{n}/{label}", t, arrays["inputs"][:, i, axis])
    _scalars(rec, f"inputs/{n}/limit", t, np.full(len(t), float(arrays["effective_input_limits"][i])))
    _scalars(rec, f"qp/slack/{n}", t, arrays["qp_slack"][:, i])
    _scalars(rec, f"qp/status/{n}", t, arrays["qp_status"][:, i])
    _scalars(rec, f"qp/solve_time_us/{n}", t, arrays["qp_solve_time_us"][:, i])
    _scalars(rec, f"barrier/min_h/{n}", t, arrays["barrier_min_h"][:, i])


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
