"""Run metrics: formation and observer errors, distances and safety, input saturation.

Every figure is computed from the recorded trajectory (MuJoCo positions), never from controller internals.
Distances are planar and centre to centre (agent output point to agent output point or obstacle centre);
a control step is a safety violation when any distance is more than ``SAFETY_TOLERANCE`` under its safe
distance (the discrete-time tolerance).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hmas_mj.analysis.blocks import blocks
from hmas_mj.analysis.requirements import requirements
from hmas_mj.sim.trajectory import RunResult

SAFETY_TOLERANCE = 0.01  # [m]
# A clip smaller than this fraction of the limit is ProxSuite's tolerance on the box (answers come back up
# to 4e-7 of the limit outside it), not a controller asking for more than the platform can do.
CLIP_TOLERANCE = 1e-6


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x**2))) if x.size else None


def safety_radius(safe_distances: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """(N,) the safety disc drawn around each agent [m]: D/2, D its smallest safe distance to a same-layer
    agent (two discs overlap exactly when a pair is closer than D), or its extent if it has no such pair.
    ``safe_distances`` (N, N) may mark pairs that never meet with inf or NaN."""
    D = np.where(np.isnan(safe_distances), np.inf, safe_distances)
    d = D.min(axis=1) if D.size else np.zeros(0)
    return np.where(np.isfinite(d), 0.5 * d, extents)


def _pair_distances(a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """(T, P) planar distances between points ia of the (T, n, 2) set a and points ib of b (index pairs,
    so only the pairs asked for are formed, not every n x m)."""
    return _planar_distance(a[:, ia], b[:, ib])


def _planar_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| over the last axis (x, y) of two broadcasting arrays, as np.linalg.norm gives it bit for bit,
    with temporaries of the result's size instead of twice it (a 256-agent 100 s run: 20 MB, not 60)."""
    d = a[..., 0] - b[..., 0]
    d *= d
    e = a[..., 1] - b[..., 1]
    e *= e
    d += e
    return np.sqrt(d, out=d)


def compute_metrics(result: RunResult) -> dict[str, Any]:
    """The ``metrics.json`` dictionary of a (possibly incomplete) run."""
    sc = result.scene.scenario
    scene = result.scene
    tr = result.trajectory.arrays()
    t = tr["time"]
    steps = len(t)
    sim_time = steps * sc.run.control_dt
    names = sc.agent_names
    t0, t1 = sc.run.eval_window
    window = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)

    p = tr["positions"][:, :, :2]
    # (T, N) arrays, the largest this function keeps (a 256-agent 100 s run: 20 MB each)
    observer_rmse = _rms(_planar_distance(tr["estimates"], tr["leader"][:, None])[window])
    err = _planar_distance(p, tr["references"])  # (T, N) ||e_i|| [m]
    ew = err[window]

    Do = scene.obstacle_safe_distances
    obstacles = tr["obstacle_positions"][:, :, :2]
    metrics: dict[str, Any] = {
        "scenario": sc.run.name,
        "seed": sc.run.seed,
        "completed": result.completed,
        "sim_time": sim_time,
        "steps": steps,
        "wall_time": result.wall_time,
        "real_time_factor": sim_time / result.wall_time if result.wall_time > 0 else None,
        # the same after the first step, whose wall time holds numba's one-time compile (a fresh install
        # compiles for tens of seconds; later runs load the cache): what the loop itself runs at
        "real_time_factor_after_first_step": _steady_rtf(result, sim_time),
        "first_step_wall_time": result.extra.get("first_step_wall_time"),
        "eval_window": [t0, t1],
        "formation_rmse": _rms(ew),
        "formation_error_mean": float(ew.mean()) if ew.size else None,
        "formation_error_max": float(ew.max()) if ew.size else None,
        "formation_rmse_per_agent": {n: _rms(ew[:, i]) for i, n in enumerate(names)},
        "formation_error_at": _errors_at(t, err, names),
        "observer_rmse": observer_rmse,
        **_safety_metrics(p, obstacles, scene.safe_distances, Do),
        **_input_metrics(tr, scene_limits(result), names, window, sc.run.control_dt),
        "input_limit": {a.name: a.input_limit for a in sc.agents},
        "controller": sc.controller.kind,
        "observer": sc.observer.kind,
        "effective_input_limit": {n: float(v) for n, v in zip(names, scene_limits(result), strict=True)},
        "qp": {**_qp_metrics(tr), **_active_set_count(result.extra)},
        "ecbf_rows_entering_range": result.extra.get("psi_checks", 0),
        "ecbf_rows_entering_with_negative_psi": result.extra.get("psi_negative", 0),
        "ecbf_rows_repoled": result.extra.get("repoled", 0),
        "barrier_rows_dropped": result.extra.get("barrier_rows_dropped", 0),
        "ugv_torque_saturated_substeps": result.extra.get("ugv_torque_saturated_substeps", 0),
        "ugv_traction_control_substeps": result.extra.get("ugv_traction_control_substeps", 0),
        "uav_plant": sc.plant.uav,
        "uav_rotor_saturated_substeps": result.extra.get("uav_rotor_saturated_substeps", 0),
        **_altitude_metrics(sc, tr["positions"], window),
        "obstacle_sensing": result.extra.get("obstacle_sensing"),  # null: the scripted motion, exact
        "neighbour_sensing": result.extra.get("neighbour_sensing"),  # null: neighbours broadcast
    }
    metrics["requirements"] = requirements(sc, scene, tr, metrics["qp"])
    metrics["obstacle_margin_per_obstacle"] = _per_obstacle_margins(p, obstacles, Do, sc)
    if "envelope" in result.extra:
        metrics["envelope"] = result.extra["envelope"]
    metrics["privacy"] = _privacy_metrics(sc, tr, window, result.extra.get("privacy_accounting"))
    eav = _eavesdropper_metrics(sc, tr, window)
    if eav is not None:
        metrics["privacy"]["eavesdroppers"] = eav
    metrics["comms"] = _comms_metrics(result, tr)
    if result.interrupted:
        metrics["stopped_by"] = result.extra.get("stopped_by") or "interrupt"
    elif result.extra.get("stopped_by"):  # "timeout": a sweep's per-run time limit
        metrics["stopped_by"] = result.extra["stopped_by"]
    if result.error is not None:
        metrics["error"] = result.error
    return metrics


def _altitude_metrics(sc: Any, positions: np.ndarray, window: np.ndarray) -> dict[str, float | None]:
    """RMS and largest |z - formation.uav_altitude| [m] of the UAVs over the evaluation window (the planar
    plant has no z joint: 0 by construction; the rigid plant holds its altitude by control)."""
    uav = [i for i, a in enumerate(sc.agents) if a.kind == "uav"]
    dz = positions[:, uav, 2][window] - sc.formation.uav_altitude
    return {
        "altitude_error_rms": _rms(dz),
        "altitude_error_max": float(np.abs(dz).max()) if dz.size else None,
    }


def _safety_metrics(p: np.ndarray, obstacles: np.ndarray, D: np.ndarray, Do: np.ndarray) -> dict[str, Any]:
    """Closest distances and margins to the required distances over the run, and the unsafe steps.

    Agent-agent (same layer) and agent-obstacle distances are taken for the pairs that have a required
    distance only, a block of steps at a time: (steps, pairs) at once would need gigabytes for a team of
    hundreds (the block keeps the temporaries near 10 MB).
    """
    steps = p.shape[0]
    pair_mask = np.isfinite(D)
    obs_mask = np.isfinite(Do) if Do.size else np.zeros(Do.shape, bool)
    pi, pj = np.nonzero(pair_mask)  # row-major, the order D[pair_mask] lists them in
    oi, ok = np.nonzero(obs_mask)
    min_agents = min_obstacle = worst = worst_obs = None
    violations = 0
    if steps and (pair_mask.any() or obs_mask.any()):
        lo_a, lo_o, lo_m, lo_om = [], [], [], []  # per block (np.min of them keeps a NaN, as one big min did)
        for sl in blocks(steps, pi.size + oi.size):
            parts = []
            if pair_mask.any():
                pair = _pair_distances(p[sl], p[sl], pi, pj)
                lo_a.append(pair.min())
                parts.append(pair - D[pair_mask])
            if obs_mask.any():
                pair = _pair_distances(p[sl], obstacles[sl], oi, ok)
                lo_o.append(pair.min())
                parts.append(pair - Do[obs_mask])
                lo_om.append(parts[-1].min())
            margin = np.concatenate(parts, axis=1)  # (block, pairs)
            lo_m.append(margin.min())
            violations += int(np.count_nonzero((margin < -SAFETY_TOLERANCE).any(axis=1)))
        min_agents = float(np.min(lo_a)) if pair_mask.any() else None
        min_obstacle = float(np.min(lo_o)) if obs_mask.any() else None
        worst_obs = float(np.min(lo_om)) if obs_mask.any() else None
        worst = float(np.min(lo_m))
    return {
        "min_distance_obstacle": min_obstacle,
        "min_distance_agents": min_agents,
        "safety_violations": violations,
        "worst_safety_margin": worst,
        "worst_obstacle_margin": worst_obs,
    }


def _input_metrics(
    tr: dict[str, np.ndarray], limits: np.ndarray, names: Sequence[str], window: np.ndarray, dt: float
) -> dict[str, Any]:
    """Largest inputs, clipped steps and input rates per agent.

    Inputs are the controller's output before the platforms clip it (u_qp), so a limit check can fail,
    beside what was applied. Taken a block of steps at a time (hmas_mj.analysis.blocks), so the temporaries
    stay a few MB however long the run and large the team (a 256-agent 100 s run: 95 MB at once before).
    """
    u_out, applied = tr["u_qp"], tr["inputs"]
    steps, n = u_out.shape[:2]
    u_inf, applied_inf = np.full(n, -np.inf), np.full(n, -np.inf)
    clipped, clipped_any = np.zeros(n, np.int64), 0
    tol = CLIP_TOLERANCE * limits[None, :]
    for sl in blocks(steps, n):
        u, a = u_out[sl], applied[sl]
        np.maximum(u_inf, np.maximum(np.abs(u[..., 0]), np.abs(u[..., 1])).max(axis=0), out=u_inf)
        np.maximum(applied_inf, np.maximum(np.abs(a[..., 0]), np.abs(a[..., 1])).max(axis=0), out=applied_inf)
        # steps where clipping changed the output by more than the QP's own tolerance on its box
        c = np.abs(u[..., 0] - a[..., 0]) > tol
        c |= np.abs(u[..., 1] - a[..., 1]) > tol
        clipped += c.sum(axis=0)
        clipped_any += int(c.any(axis=1).sum())
    sq, count = _input_rate_squares(u_out, window, dt)
    per_agent = np.sqrt(sq / (2 * count)) if count else None
    return {
        "max_input": {m: float(u_inf[i]) if steps else None for i, m in enumerate(names)},
        "max_input_applied": {m: float(applied_inf[i]) if steps else None for i, m in enumerate(names)},
        "input_clipped_steps": {m: int(clipped[i]) for i, m in enumerate(names)},
        "input_clipped_steps_total": clipped_any,
        "input_rate_rms": float(np.sqrt(sq.sum() / (2 * count * len(names)))) if count else None,
        "input_rate_rms_per_agent": {
            m: float(per_agent[i]) if per_agent is not None else None for i, m in enumerate(names)
        },
    }


def _per_obstacle_margins(
    p: np.ndarray, obstacles: np.ndarray, Do: np.ndarray, sc: Any
) -> dict[str, float | None]:
    """Per obstacle, the smallest distance minus the required one over its layer's agents and all steps [m]
    (a block of steps at a time)."""
    out: dict[str, float | None] = {}
    for k, o in enumerate(sc.obstacles):
        cols = np.nonzero(np.isfinite(Do[:, k]))[0]
        if not cols.size or not len(p):
            out[o.name] = None
            continue
        lows = [
            (_planar_distance(p[sl, cols], obstacles[sl, k, None]) - Do[cols, k]).min()
            for sl in blocks(len(p), cols.size)
        ]
        out[o.name] = float(np.min(lows))  # np.min keeps a NaN, as one min over all steps did
    return out


def _input_rate_squares(u: np.ndarray, window: np.ndarray, dt: float) -> tuple[np.ndarray, int]:
    """(N,) sum over both axes and every pair of consecutive steps inside the window of (du/dt)^2, with
    du/dt = (u_k+1 - u_k) / dt, and the number of such pairs (the RMS is sqrt(sum / (2 pairs))).

    A block of steps at a time; each block's rows are added after the running total, in step order, so the
    sum is bit for bit the one a single pass over all steps gives."""
    both = window[1:] & window[:-1]
    count = int(both.sum())
    total = np.zeros(u.shape[1])
    if count:
        for c in range(u.shape[2]):
            acc = None
            for sl in blocks(len(both), u.shape[1]):
                r = np.diff(u[sl.start : sl.stop + 1, :, c], axis=0)[both[sl]]
                if not len(r):
                    continue
                r /= dt
                r *= r
                acc = r.sum(axis=0) if acc is None else np.concatenate([acc[None], r]).sum(axis=0)
            total += acc
    return total, count


def scene_limits(result: RunResult) -> np.ndarray:
    """(N,) the |u|_inf bounds actually applied (the scenario's, capped by what a platform can deliver)."""
    return np.asarray(
        result.extra.get("effective_input_limits", [a.input_limit for a in result.scene.scenario.agents])
    )


def _active_set_count(extra: dict[str, Any]) -> dict[str, Any]:
    """The QPs the exact active-set path answered (a part of ``fast_path_solves``: both skip ProxSuite);
    only the QP controller reports the count. With ``controller.backup_gate`` on, also the gate's
    agent-steps checked, overridden, those where every backup came inside the required distance, and
    those where no backup was clear by the margin but the QP's step gained on them, so it stood
    (:mod:`hmas_mj.control.backup_gate`)."""
    out: dict[str, Any] = {}
    if "qp_active_set_solves" in extra:
        out["active_set_solves"] = int(extra["qp_active_set_solves"])
    if "backup_checks" in extra:
        out["backup_gate"] = {
            "checks": int(extra["backup_checks"]),
            "overrides": int(extra["backup_overrides"]),
            "no_clear_backup": int(extra["backup_none"]),
            "qp_stood": int(extra["backup_qp_stood"]),
        }
    return out


def _qp_metrics(tr: dict[str, np.ndarray]) -> dict[str, Any]:
    """QP statistics: infeasible steps (fallback or failed), solve times, the share inside ProxSuite."""
    status = tr["qp_status"]
    ran = status >= 0
    if not ran.any():  # the nominal controller: no QP
        return {
            "infeasible_steps": 0,
            "fallback_solves": 0,
            "failed_solves": 0,
            "solve_time_us_median": None,
            "solve_time_us_p99": None,
            "iterations_median": None,
            "controller_time_us_median": _pct(tr["controller_time_us"], 50),
            "controller_time_us_p99": _pct(tr["controller_time_us"], 99),
            "proxsuite_share": None,
        }
    called = ran & (tr["qp_solve_time_us"] > 0)  # the rest took an exact path (fast path or active sets)
    solve = tr["qp_solve_time_us"][called]
    ctrl = tr["controller_time_us"]
    return {
        "infeasible_steps": int(np.count_nonzero((status > 0).any(axis=1))),
        "fallback_solves": int(np.count_nonzero(status == 1)),
        "failed_solves": int(np.count_nonzero(status == 2)),
        "proxsuite_solves": int(np.count_nonzero(called)),
        "fast_path_solves": int(np.count_nonzero(ran & ~called)),
        "solve_time_us_median": _pct(solve, 50),
        "solve_time_us_p99": _pct(solve, 99),
        "iterations_median": _pct(tr["qp_iterations"][called], 50),
        "controller_time_us_median": _pct(ctrl, 50),
        "controller_time_us_p99": _pct(ctrl, 99),
        "proxsuite_share": (  # float64 sums of the float32 timings
            float(tr["qp_solve_time_us"].sum(dtype=float) / ctrl.sum(dtype=float)) if ctrl.sum() > 0 else None
        ),
        "max_clf_slack": float(tr["qp_slack"].max()),
        "max_softened_violation": float(tr["qp_soft_slack"].max()),
        "steps_with_active_barrier": int(np.count_nonzero((tr["barrier_active"] > 0).any(axis=1))),
    }


def _privacy_metrics(sc: Any, tr: dict[str, np.ndarray], window: np.ndarray,
                     accounting: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """Table I's figures for the tapped agent over the evaluation window (errata 22).

    Attacker error |C (eta_bar_j - ref)|, neighbour error |C (eta_bar_j - delta'_i - ref)| for the
    tapped agent's first legitimate receiver i, against ref = eta^_j (the private value it sent) and
    against ref = eta (the true leader state); the privacy gain is the ratio of their RMS values.
    """
    out: dict[str, Any] = {"scheme": sc.privacy.scheme, "tapped_agent": sc.privacy.eavesdrop}
    if accounting is not None:
        out["dp"] = accounting
    msg = tr["eavesdrop_message"][window]
    if sc.privacy.eavesdrop is None or not msg.size or np.isnan(msg).all():
        return out
    private = tr["eavesdrop_private"][window]
    neighbour = tr["eavesdrop_neighbour"][window]
    leader = tr["leader"][window]
    for name, ref in (("against_private", private), ("against_leader", leader)):
        att = np.linalg.norm(msg[:, :2] - ref[:, :2], axis=1)
        nb = np.linalg.norm(neighbour[:, :2] - ref[:, :2], axis=1)
        a_rms, n_rms = _rms(att), _rms(nb)
        out[name] = {
            "attacker_rmse": a_rms,
            "neighbour_rmse": n_rms,
            "attacker_max": float(att.max()),
            "privacy_gain": a_rms / n_rms if n_rms else None,
        }
    out["window_steps"] = [int(np.nonzero(window)[0][0]), int(np.nonzero(window)[0][-1])]
    return out


def _eavesdropper_metrics(sc: Any, tr: dict[str, np.ndarray], window: np.ndarray) -> dict[str, Any] | None:
    """The eavesdropper family on every tapped agent (``privacy.tapped``), or None when nothing is tapped."""
    if not sc.privacy.tapped or tr["wire_sent"].shape[1] == 0 or not window.any():
        return None
    from hmas_mj.cyber.eavesdroppers import evaluate, watched_leader

    # f_i = reference - leader (the formation offsets, independent of the leader's state)
    offsets = tr["references"] - tr["leader"][:, None, :2]
    watched = watched_leader(tr["positions"][:, :, :2], offsets)
    return evaluate(sc, tr["wire_sent"], tr["wire_decoded"], tr["estimates"], window, watched)


def _comms_metrics(result: RunResult, tr: dict[str, np.ndarray]) -> dict[str, Any]:
    """Packet losses per link class, measured, beside the configured rates."""
    sc = result.scene.scenario
    lost = tr["packets_lost"]
    leader_edge = np.array([a == "leader" for a, _ in sc.graph.edges])
    out: dict[str, Any] = {"loss_leader": sc.comms.loss_leader, "loss_follower": sc.comms.loss_follower}
    if lost.size and sc.observer.kind == "distributed":
        out["lost_messages"] = int(lost.sum())
        out["measured_loss_leader"] = float(lost[:, leader_edge].mean()) if leader_edge.any() else None
        out["measured_loss_follower"] = float(lost[:, ~leader_edge].mean()) if (~leader_edge).any() else None
        out["threat_window_steps"] = int(tr["threat_open"].any(axis=1).sum())
    security = result.extra.get("channel_security")
    out["auth"] = sc.comms.auth
    if security is not None:
        out["authentication"] = security["auth"]
        out["attacks"] = [_attack_effect(a, sc, tr) for a in security["attacks"]]
    return out


def _attack_effect(a: dict[str, Any], sc: Any, tr: dict[str, np.ndarray]) -> dict[str, Any]:
    """An attack's counters and what it did within its window: the receiver's observer error
    ||eta^_r - eta|| on the position [m] (largest, and mean beside the same length just before), and the
    team's mean formation error there [m]."""
    t = tr["time"]
    win = (t >= a["start"]) & (t < a["stop"])
    before = (t >= a["start"] - (a["stop"] - a["start"])) & (t < a["start"])
    r = list(sc.agent_names).index(a["link"][1])
    err = np.linalg.norm(tr["estimates"][:, r, :2] - tr["leader"][:, :2], axis=1)
    form = _planar_distance(tr["positions"][:, :, :2], tr["references"]).mean(axis=1)
    mean = lambda x, m: float(x[m].mean()) if m.any() else None  # noqa: E731
    return {
        **a,
        "receiver_observer_error_max": float(err[win].max()) if win.any() else None,
        "receiver_observer_error_mean": mean(err, win),
        "receiver_observer_error_mean_before": mean(err, before),
        "formation_error_mean": mean(form, win),
        "formation_error_mean_before": mean(form, before),
    }


def _pct(x: np.ndarray, q: float) -> float | None:
    return float(np.percentile(x, q)) if x.size else None


def _errors_at(t: np.ndarray, err: np.ndarray, names: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """Formation error ||e_i|| [m] at a few round times (and at the last recorded step)."""
    out: dict[str, dict[str, float]] = {}
    if not len(t):
        return out
    marks = [m for m in (10.0, 25.0, 50.0, 75.0) if m <= t[-1]] + [float(t[-1])]
    for m in marks:
        k = int(np.argmin(np.abs(t - m)))
        out[f"{t[k]:g}"] = {n: float(err[k, i]) for i, n in enumerate(names)}
    return out


def _steady_rtf(result: RunResult, sim_time: float) -> float | None:
    """Simulated over wall-clock time after the run's first step (None with fewer than two steps)."""
    first = result.extra.get("first_step_wall_time")
    if first is None or result.trajectory.steps < 2 or result.wall_time <= first:
        return None
    return (sim_time - result.scene.scenario.run.control_dt) / (result.wall_time - first)
