"""The controller's and the observer's keys (``[controller]``, ``[observer]``), each declared once with its
check, default and doc (:func:`hmas_mj.config.fields.key`). docs/physical_layer.md explains each
controller setting and what it prevents."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hmas_mj.config.checks import (
    angle_deg,
    auto_or,
    boolean,
    builtin_or_import,
    integer,
    nonneg,
    one_of,
    positive,
    positive_int,
    table_of_values,
    vector,
    within,
)
from hmas_mj.config.fields import key

CONTROLLER_KINDS = ("qp", "nominal")
OBJECTIVES = ("paper", "filter")
# (w1, w2) that controller.weights = "auto" picks per objective. The paper's w2 = 1e3 is for its own
# objective, where the CLF slack is the only push toward the formation; under "filter" the tracker's
# input carries that push, and w2 = 1e3 makes the QP chatter while a barrier blocks the CLF (see
# docs/physical_layer.md, "Chatter while a barrier blocks the CLF").
AUTO_WEIGHTS = {"paper": (1.0, 1000.0), "filter": (1.0, 10.0)}
OBSERVER_KINDS = ("distributed", "true_leader")


@dataclass(frozen=True, kw_only=True)
class _TrackerKeys:
    """[controller], part 1: the controller kind, the tracker's LQR design and the QP's objective."""

    kind: str = key(
        builtin_or_import(CONTROLLER_KINDS),
        "qp",
        '"qp": the CLF-ECBF QP (44) | "nominal": the tracker alone, no barriers | '
        '"package.module:Name": a plug-in controller (see "Python API and plug-ins")',
    )
    lqr_state_weight: float = key(positive, 1.0, "Q = q I on chi = (x, z)")
    lqr_input_weight: float = key(positive, 40.0, "R = r I on u")
    objective: str = key(
        one_of(OBJECTIVES),
        "filter",
        '"filter" (w1 |u - u_nom|^2 + w2 d^2) | "paper" (w1 |u|^2 + w2 d^2)',
    )
    weights: tuple[float, float] = key(
        auto_or(vector(2, positive), "a list of 2 positive numbers"),
        "auto",
        '[w1, w2] | "auto": [1, 10] under "filter", the paper\'s [1, 1000] under "paper" (w2 = 1e3 '
        'under "filter" chatters while a barrier blocks the CLF; docs/physical_layer.md)',
    )
    input_rate_weight: float = key(
        nonneg,
        0.0,
        "rho of + rho |u - u_prev|^2 in the objective of the steps the QP solves: the CLF slack's "
        "weight otherwise throws a blocked agent's input across its feasible segment every step "
        '(docs/physical_layer.md, "Chatter"); 0: none',
    )
    disturbance_observer: float | str = key(
        auto_or(nonneg, "a number >= 0 [s]"),
        "auto",
        "[s] the UAV barrier rows add each UAV's unmodelled acceleration, dv/dt - G theta filtered "
        'with this time constant (drag, wind, the rigid plant\'s own loops; docs/plants.md); "auto": '
        "0.1, or 0.05 where [disturbances] has gusts; 0: off, the rows trust model (22) alone",
    )
    disturbance_rate: bool | str = key(
        auto_or(boolean, "true or false"),
        "auto",
        "true: the estimate's rate (filtered the same way) enters the UAV rows' jerk as well; "
        '"auto": true where [disturbances] has gusts (docs/plants.md, "Wind")',
    )
    clf_rate: float | str = key(
        auto_or(positive, "a positive number"),
        "auto",
        'beta: "auto" = 0.9 lambda_min(Q + K^T R K) / lambda_max(P), or a number',
    )
    clf_observer_term: str = key(
        one_of(("iss", "cancel")),
        "iss",
        '"iss": the CLF row tolerates the observer\'s correction eps as a disturbance; "cancel": '
        "errata 11's row, which asks u to cancel it within the step (chatters)",
    )


@dataclass(frozen=True, kw_only=True)
class _BarrierKeys(_TrackerKeys):
    """[controller], part 2: the ECBF barrier rows, the safe distances and the platform rows."""

    ecbf_poles_uav: tuple[float, float, float, float] = key(
        vector(4, positive),
        (3.0, 3.0, 3.0, 3.0),
        "p_k > 0 (poles -p_k): UAV-UAV rows",
    )
    ecbf_poles_ugv: tuple[float, float] = key(vector(2, positive), (1.5, 1.5), "UGV-UGV rows")
    ecbf_poles_uav_obstacle: tuple[float, float, float, float] = key(
        vector(4, positive),
        (2.0, 2.0, 2.0, 2.0),
        "UAV-obstacle rows",
    )
    ecbf_poles_ugv_obstacle: tuple[float, float] = key(vector(2, positive), (1.5, 1.5), "UGV-obstacle rows")
    safe_distance_agents: float = key(
        positive,
        2.0,
        "[m] centre-to-centre D_ij between same-layer agents (raised to the sum of the two bodies' "
        "extents if that is larger)",
    )
    obstacle_margin: float = key(
        nonneg,
        2.5,
        "[m] clearance between an agent's body and an obstacle's surface: the required centre "
        "distance is obstacle radius + margin + the agent's extent",
    )
    sensing_radius: float = key(
        positive,
        25.0,
        "[m] only bodies this close give barrier rows (every pair tested; a k-d tree for layers over 256 agents)",
    )
    barrier_buffer: float = key(
        nonneg,
        0.05,
        "[m] the barrier rows ask for this much more than each safe distance (the input is held "
        "over a control step; metrics check the distances themselves)",
    )
    ugv_barrier: str = key(
        one_of(("squared", "braking_pairs", "braking", "cone")),
        "braking",
        "UGV rows: braking-distance barrier sqrt(2 a (|dp| - D)) + dp.dv/|dp| with a from the "
        'limits | "braking_pairs": only UGV-UGV rows | "squared": |dp|^2 - D^2 with the poles above '
        '| "cone": braking rows for UGV pairs, collision-cone rows dp.dv + |dv| sqrt(|dp|^2 - D^2) '
        'for obstacles, gamma = braking_gain (measured worse than "braking": '
        "docs/physical_layer.md)",
    )
    braking_gain: float = key(positive, 1.5, "[1/s] gamma of its row h_b' >= -gamma h_b")
    cone_horizon: float = key(
        nonneg,
        0.0,
        "[s] T: the cone rows add (|dp|^2 - D^2) / T, so they bind only near (0: none)",
    )
    braking_share: float = key(
        positive,
        0.25,
        "the share of each agent's limit the braking-distance barrier counts on",
    )
    ecbf_repole: str = key(
        one_of(("off", "obstacles")),
        "off",
        '"obstacles": every step, a UAV obstacle row whose psi_k < 0 at the configured poles (an '
        "obstacle that turned at the agent) takes 1.05 x the slowest pole that makes them >= 0; off "
        'by default, as it costs swarm_256 unsafe steps (docs/physical_layer.md, "UAV pairs in a crowd")',
    )
    uav_pair_share: str = key(
        one_of(("limits", "headroom")),
        "headroom",
        "UAV pairs: each agent's share of the pair condition in proportion to the acceleration it "
        'has left along its way out before the tilt box (the two add to one) | "limits": u_i_max / '
        "(u_i_max + u_j_max), the paper's d_ij (1/2 for equal UAVs), which leaves swarm_256 unsafe "
        '(docs/physical_layer.md, "UAV pairs in a crowd")',
    )
    barrier_limits: str = key(
        one_of(("platform", "scenario")),
        "platform",
        'the QP plans with the limit each platform applies | "scenario": with input_limit even '
        "where the platform delivers less (a weakened ablation)",
    )
    give_way_distance: float = key(
        nonneg,
        3.0,
        "[m] an agent this close to an obstacle's safe distance leaves its pair rows to free "
        "neighbours, which take the whole condition (0: the paper's fixed split)",
    )
    ecbf_poles_from_psi: bool = key(
        boolean,
        False,
        "UAV rows: each row's repeated pole chosen when it enters range, 1.5 x the slowest that "
        "keeps every psi_k >= 0 (errata 17), at most the configured one",
    )
    wheel_torque_rows: bool = key(
        boolean,
        True,
        "diff-drive UGVs: rows keeping the wheel torques within the motors' limits",
    )
    yaw_rate_max: float = key(
        nonneg,
        1.5,
        "[rad/s] diff-drive UGVs: rows keeping |yaw rate| under this (0: none)",
    )
    yaw_rate_reverse_speed: float = key(
        nonneg,
        0.0,
        "[m/s] > 0: in reverse the limit is yaw_rate_max / (1 + |v| / this), so a reversing vehicle "
        "(unstable heading) backs up nearly straight; 0: one limit (off: it trades campaign seeds, "
        'docs/physical_layer.md "Oblique slow obstacles")',
    )


@dataclass(frozen=True, kw_only=True)
class _GateKeys(_BarrierKeys):
    """[controller], part 3: the diff-drive UGVs' backup gate (hmas_mj.control.backup_gate)."""

    backup_gate: str = key(
        one_of(("off", "reversing", "always")),
        "always",
        "diff-drive UGVs: the QP's input stands only while a backup manoeuvre from where it leads "
        "stays clear of the obstacles over the horizon and after, else the backup drives "
        '("reversing": checked only while the vehicle reverses or brakes; "off": the QP alone; '
        "hmas_mj/control/backup_gate.py; evidence: docs/safety_campaign.md)",
    )
    backup_horizon: float = key(
        positive,
        4.0,
        "[s] how far ahead the backups are simulated (unicycle; obstacles at their present velocity "
        "and acceleration)",
    )
    backup_step: float = key(positive, 0.05, "[s] their time step (substepped where the vehicle is fast)")
    backup_margin: float = key(
        nonneg,
        0.05,
        "[m] clearance beyond the required distance a backup must keep: barrier_buffer's 0.05, so a "
        "vehicle the barrier holds at its distance still passes, and more than the unicycle "
        "rollout's error",
    )
    backup_speed: float = key(positive, 1.5, "[m/s] the speed a backup drives off at")
    backup_dash_speed: float = key(
        nonneg,
        4.0,
        "[m/s] where no backup at backup_speed is clear, the headings again at this speed (straight "
        "back excepted), driven where their clearest is clearer: a UGV can then flee an obstacle faster "
        "than backup_speed (above it; 0: off; docs/safety_campaign.md)",
    )
    backup_headings: int = key(
        positive_int,
        12,
        "drive-off headings, evenly spaced (with stop, straight back and hold on: 15 backups)",
    )
    backup_pairs: str = key(
        one_of(("never", "infeasible")),
        "never",
        'only obstacles decide the gate | "infeasible": where a UGV\'s QP was infeasible (softened '
        "or failed), its same-layer neighbours decide too (the softened QP gave up their rows); "
        "off by default: it costs swarm_256 unsafe steps under ipp (docs/physical_layer.md, "
        '"The backup gate")',
    )
    backup_resolve: bool = key(
        boolean,
        True,
        "an agent next to one the gate overrode, or whose QP was softened, this step solves its QP again "
        "with that neighbour's input of this step known and the whole pair condition its own, then goes "
        "through the gate itself; then a free agent next to one busy with an obstacle (give_way_distance) "
        "does the same with the busy agent's input as it then stands (docs/safety_campaign.md)",
    )


@dataclass(frozen=True, kw_only=True)
class ControllerConfig(_GateKeys):
    """Controller settings.

    ``kind = "qp"`` is the CLF-ECBF QP controller (44); ``kind = "nominal"`` the output-regulation tracker
    alone (no QP, no barriers: the "unfiltered" baseline). ECBF poles are the positive p_k of real Hurwitz
    poles -p_k. ``weights = "auto"`` in a file is resolved by the loader to ``AUTO_WEIGHTS[objective]``.
    """

    # (the keys of parts 1-3 come first, from the bases: one class each, for readability)
    max_barrier_rows: int = key(
        positive_int,
        32,
        "rows an agent's QP holds; with more bodies in range the largest h are dropped",
    )
    anti_windup: bool = key(
        boolean,
        True,
        "no e^ into the internal model while a barrier binds or the input saturates",
    )
    error_clamp: float = key(
        nonneg,
        2.0,
        "[m] the tracker's feedback sees at most this position error (0: off); z is frozen "
        "meanwhile (a saturated UAV chain cannot be stabilised globally by linear feedback)",
    )
    tilt_limit: bool = key(boolean, True, "UAV tilt rows F u <= a (tilt_max - th) - b q, and mirrored")
    tilt_max: float = key(positive, 0.35, "[rad]")
    tilt_gains: tuple[float, float] = key(vector(2, positive), (25.0, 10.0), "a, b")
    fallback: bool = key(
        boolean,
        True,
        "infeasible QP: soften the barrier rows (weight 1e6), apply, count; if even that fails, an "
        "evasive backup input (docs/physical_layer.md)",
    )
    fallback_pair_share: float = key(
        positive,
        10.0,
        "per unit of the fallback's slack, an agent pair's row gives this much and an obstacle's or "
        "a platform's 1 (the pair gives way first, as its other agent still holds its own half; a "
        "pair whose other agent did not hold it last step, overridden by the backup gate or "
        'softened itself, keeps 1; 1: all alike; docs/physical_layer.md "Infeasibility")',
    )
    head_on: bool = key(boolean, True, "shift the target sideways when an obstacle comes (nearly) head-on")
    head_on_margin: float = key(nonneg, 1.0, "[m] act while the predicted miss distance is under D + this")
    head_on_rate: float = key(positive, 1.0, "[rad/s] of the critically damped filter the shift follows")
    head_on_max: float = key(positive, 4.0, "[m] largest shift")
    head_on_horizon: float = key(positive, 10.0, "[s] act on closest approaches at most this far ahead")
    head_on_angle: float = key(
        angle_deg,
        45.0,
        "[deg] act only on obstacles coming within this of head-on against the agent's motion, or "
        "nearly still in its path (a line-of-sight deadlock)",
    )
    qp_tolerance: float = key(positive, 1e-6, "ProxSuite eps_abs")
    qp_fast_path: bool = key(
        boolean,
        True,
        "skip ProxSuite when (u_ref, 0) satisfies every row (then it is the optimum)",
    )
    qp_active_sets: int = key(
        within(integer, lambda x: 0 <= x <= 3, "an integer from 0 to 3"),
        3,
        "solve exactly (KKT-checked) where at most this many rows are active, before ProxSuite "
        "(0-3; 0: ProxSuite for every QP the fast path leaves); see hmas_mj/control/active_set.py",
    )
    params: dict[str, Any] = key(
        table_of_values,
        {},
        "a plug-in controller's own parameters (`[controller.params]`), checked by its `Params` "
        "(docs/howto/plugins.md); a built-in controller takes none",
    )


@dataclass(frozen=True, kw_only=True)
class ObserverConfig:
    """Leader observer: ``distributed`` is (10) over the comms channel; ``true_leader`` hands every agent
    the exact leader state (no communication). Initial estimates: the leader's state plus Gaussian errors
    of ``initial_error_std`` [m, m/s] (position, velocity parts), from the run's seeded generator."""

    kind: str = key(
        one_of(OBSERVER_KINDS),
        "distributed",
        'the observer (10) over the comms channel | "true_leader": exact leader state',
    )
    gain: float = key(positive, 1.5, "k")
    initial_error_std: tuple[float, float] = key(
        vector(2, nonneg),
        (0.5, 0.05),
        "[m, m/s] initial estimate errors (position, velocity; seeded)",
    )
