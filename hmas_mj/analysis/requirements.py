"""What a run required of its agents, and what it used (``metrics.json``'s ``requirements``).

"0 unsafe steps" means nothing without the distances it was measured against: a scenario may lower
``obstacle_margin`` or ``safe_distance_agents``, switch the tilt limit off or shrink the sensing range,
and the run still reports 0. So the metrics name the required centre distances per pair kind [m], the
margins and buffers, the UAVs' tilt limit and the largest tilt reached [rad], the diff-drive UGVs' yaw-rate
limit and the largest yaw rate reached [rad/s] (finite differences of the recorded headings), the sensing
configuration, the backup gate's overrides (and those with no clear backup), and one line per requirement
relaxed from the design's defaults (those that reproduce the paper: docs/physical_layer.md).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hmas_mj.analysis.blocks import blocks
from hmas_mj.config.scenario import default_value

#: (section, key, which way relaxes it): "below" a smaller value, "above" a larger one, "off" False / "off"
RELAXABLE = (
    ("controller", "safe_distance_agents", "below"),
    ("controller", "obstacle_margin", "below"),
    ("controller", "barrier_buffer", "below"),
    ("controller", "sensing_radius", "below"),
    ("controller", "tilt_limit", "off"),
    ("controller", "tilt_max", "above"),
    ("controller", "yaw_rate_max", "above"),
    ("controller", "backup_gate", "off"),
    ("controller", "backup_dash_speed", "below"),
    ("controller", "backup_resolve", "off"),
    ("sensing", "margin_sigmas", "below"),
    ("sensing", "robust", "off"),
    ("sensing", "coast_sigma_max", "above"),
)


def requirements(scenario: Any, scene: Any, tr: dict[str, np.ndarray], qp: dict[str, Any]) -> dict[str, Any]:
    """The ``requirements`` section of metrics.json: ``scenario`` the run's, ``scene`` its compiled scene
    (required distances), ``tr`` the trajectory's arrays, ``qp`` the metrics' ``qp`` section."""
    c, s = scenario.controller, scenario.sensing
    kinds = np.array([a.kind for a in scenario.agents])
    uav = kinds == "uav"
    diff = np.array([a.kind == "ugv" and a.drive == "diff" for a in scenario.agents])
    gate = qp.get("backup_gate")
    return {
        "distances": _distances(scene.safe_distances, scene.obstacle_safe_distances, uav),
        "safe_distance_agents": c.safe_distance_agents,
        "obstacle_margin": c.obstacle_margin,
        "barrier_buffer": c.barrier_buffer,
        "sensing_radius": c.sensing_radius,
        "tilt_limit": c.tilt_limit,
        "tilt_max": c.tilt_max,
        "tilt_reached": _abs_max(tr["attitudes"], uav),
        "yaw_rate_max": c.yaw_rate_max,
        "yaw_rate_reached": _yaw_rate_max(tr["body_quaternions"], diff, scenario.run.control_dt),
        "controller": c.kind,
        "sensing": dataclasses.asdict(s),
        "backup_gate": {
            "mode": c.backup_gate,
            "overrides": None if gate is None else gate["overrides"],
            "no_clear_backup": None if gate is None else gate["no_clear_backup"],
        },
        "relaxed": relaxed(scenario),
    }


def relaxed(scenario: Any) -> list[str]:
    """One line per requirement the scenario relaxes from the defaults, e.g. "controller.obstacle_margin
    0.0 < default 2.5"."""
    out = []
    if scenario.controller.kind != "qp":
        out.append(f"controller.kind {scenario.controller.kind!r}: not the CLF-ECBF QP (no barrier rows "
                   "unless the plug-in adds its own)")  # fmt: skip
    for section, key, way in RELAXABLE:
        value, default = getattr(getattr(scenario, section), key), default_value(section, key)
        name = f"{section}.{key}"
        if key == "yaw_rate_max" and value == 0:  # (0: no yaw-rate rows at all)
            out.append(f"{name} 0 (no limit; default {default:g})")
        elif way == "below" and value < default:
            out.append(f"{name} {value:g} < default {default:g}")
        elif way == "above" and value > default:
            out.append(f"{name} {value:g} > default {default:g}")
        elif way == "off" and value in (False, "off") and value != default:
            out.append(f"{name} {_show(value)} (default {_show(default)})")
    s, radius = scenario.sensing, scenario.controller.sensing_radius
    if s.range is not None and s.range < radius:
        out.append(f"sensing.range {s.range:g} < controller.sensing_radius {radius:g}: obstacles are "
                   "measured only that close")  # fmt: skip
    return out


def _show(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else repr(v)


def _distances(D: np.ndarray, Do: np.ndarray, uav: np.ndarray) -> dict[str, list[float] | None]:
    """[min, max] required centre distance [m] per pair kind (None where the run has no such pair)."""

    def span(x: np.ndarray) -> list[float] | None:
        x = x[np.isfinite(x)]
        return [float(x.min()), float(x.max())] if x.size else None

    off = ~np.eye(uav.size, dtype=bool)
    return {
        "uav_uav": span(D[np.ix_(uav, uav)][off[np.ix_(uav, uav)]]),
        "ugv_ugv": span(D[np.ix_(~uav, ~uav)][off[np.ix_(~uav, ~uav)]]),
        "uav_obstacle": span(Do[uav]),
        "ugv_obstacle": span(Do[~uav]),
    }


def _abs_max(x: np.ndarray, columns: np.ndarray) -> float | None:
    """The largest |entry| of the (T, N, ...) array ``x`` over the agents in the boolean mask ``columns``
    (None where there are none), a block of steps at a time."""
    if not columns.any() or not len(x):
        return None
    n = int(columns.sum()) * int(np.prod(x.shape[2:]))
    return float(max(np.abs(x[sl][:, columns]).max() for sl in blocks(len(x), n)))


def _yaw_rate_max(quat: np.ndarray, columns: np.ndarray, dt: float) -> float | None:
    """The largest |yaw rate| [rad/s] of the (T, N, 4) recorded body quaternions (w, x, y, z) of the agents
    in the boolean mask ``columns``, by finite differences of the unwrapped heading at the control step.

    A block of agents at a time: each agent's heading is unwrapped along its own steps, so the result is
    the one a single pass over all agents gives, bit for bit (a 256-agent 100 s run: 5 MB, not 130)."""
    cols = np.nonzero(columns)[0]
    if cols.size == 0 or quat.shape[0] < 2:
        return None
    largest = 0.0
    for sl in blocks(cols.size, 4 * quat.shape[0]):
        q = quat[:, cols[sl]].astype(float)
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        yaw = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)), axis=0)
        largest = max(largest, float(np.abs(np.diff(yaw, axis=0)).max()))
    return largest / dt
