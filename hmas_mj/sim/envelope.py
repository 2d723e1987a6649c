"""The feasibility envelope: which obstacle encounters the platforms can survive at all, decided before a run.

An encounter is one closest approach of an obstacle o to an agent i's *reference* (eta + f_i, known in
closed form) in i's layer: every local minimum of their distance that comes within the threat clearance,
not only the closest (a second pass after a turn is an encounter of its own). From the scenario and the
compiled scene alone:

    d*, t*      the closest approach and its time [m], [s]
    v_rel       relative speed there [m/s]
    D           required centre distance plus the barrier buffer [m] (``Scene.obstacle_safe_distances``)
    R           the detection radius: ``controller.sensing_radius``, or ``sensing.range`` where shorter [m]
    T           time from detection (o enters R, last time before t*) to t* [s]
    eps_p, eps_v  the robust margins a settled track carries (docs/sensing.md; zero with exact sensing)
    L = D + m_track + eps_p - |d*|    the sideways distance the agent must gain [m]
    a           what the platform can accelerate with [m/s^2], read from the compiled model
                (:meth:`~hmas_mj.sim.platforms.PlatformGroup.capability`: a UAV's rotor thrust against its
                weight, a UGV's motors), less what the disturbances' bound takes (the steady wind plus the
                gust field's peak over a UAV's mass, taken off what its tilt box leaves; a UGV's tyres
                grip what mu times its driven wheels' load allows). A controller setting can lower it (a
                UAV's ``tilt_max`` under ``tilt_limit``: g tan(tilt_max) where smaller), never raise it:
                the envelope judges the platform as the controller is allowed to use it, and reports the
                platform's own figure beside it
    tau         its reaction lag [s]: one control step, the sensing latency, the time a new track's
                velocity margin takes to settle (imperfect sensing), and a UAV's tilt-up time
                2 sqrt(theta_e / (F u_max)) to reach theta_e = k a / g at full torque

The robust rows see the obstacle eps_v faster along the line of sight than it is, so the warning time
counts at that speed: T_eff = T v_rel / (v_rel + eps_v). The pair is *inside* the envelope when
``0.5 k a (T_eff - tau)^2 >= L``: with a share k of its capability the agent can move L sideways between
detection and closest approach (a straight-line, constant-acceleration escape; the barrier's exponential
approach is gentler, hence k < 1). A *turn* of o between detection and t* (a velocity change its present
velocity and acceleration do not predict: a waypoint corner, the stop at a path's end), which no
controller sensing o can foresee, must also leave time for what it adds: with d*_pre the closest approach
of o's prediction from just before the turn, the part L_turn = L - max(D + m_track + eps_p - d*_pre, 0)
must pass the same test in the time T_turn from the turn to t* (a turn that makes the pass no closer than
predicted adds nothing). The encounter is *outside* when any pair fails that test, when the obstacle
starts within D + 1 m of an agent, or when two closest approaches (of two obstacles, or two passes of one)
threaten one agent at overlapping times (|t*_1 - t*_2| below the sum of their passing times
(D + 2) / v_rel: the single-pass escape assumes free space around the agent, and an agent still dodging
the first pass is off its reference for the second). ``m_track`` (0.5 m) covers the agent's tracking and
observer error; ``k`` is 0.5.

The verdict is *unknown* (never inside) where the envelope's model does not hold: under imperfect sensing
with a ``cv`` filter, an obstacle that accelerates (a circle) within R of the agent: the filter lags
behind it by more than its covariance says (a bias ``sensing.accel_bound``, which covers the latency's
prediction only, does not bound), and the robust margins assume the covariance.

Not modelled, and so tested by the campaign rather than excluded: neighbours in the agent's way, the
formation pulling it back, mask windows, drag. The controller's own design (ECBF poles, the psi_k >= 0
entry condition of errata 17) is reported per pair (``psi_ok``) but does not decide the class: the envelope
is a property of the platforms, the sensing and the disturbances, and a failure inside it is the
controller's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.barriers import psi_functions
from hmas_mj.control.dynamics import reference_track
from hmas_mj.sim.obstacle_sensing import track_margins
from hmas_mj.sim.obstacles import motion_state
from hmas_mj.sim.platforms import PlatformGroup
from hmas_mj.sim.scene import Scene

CAPABILITY_SHARE = 0.5  # k: the share of the acceleration capability an escape may count on
TRACKING_MARGIN = 0.5  # [m] m_track: how far the agent may be off its reference when the obstacle comes
THREAT_CLEARANCE = 2.0  # [m] a pair is an encounter when d* < D + this
START_CLEARANCE = 1.0  # [m] an obstacle starting within D + this of an agent is outside the envelope
#: [m/s] a velocity change over one control step this far from what the acceleration predicts is a turn
#: (a circle of radius r at rate w departs by about r w^3 dt^2 / 2: 4e-6 m/s for examples/unseen's orbiter)
TURN_TOLERANCE = 0.05
#: [m/s^2] an obstacle accelerating more than this near an agent is beyond a cv filter's model
ACCEL_TOLERANCE = 1e-3


@dataclass
class Threat:
    """One (agent, obstacle) encounter and its verdict."""

    agent: str
    obstacle: str
    time: float  # t* [s]
    miss: float  # d* [m]
    closing_speed: float  # v_rel [m/s]
    required: float  # D [m]
    warning_time: float  # T [s], or T_turn after a turn that adds to the escape
    turn: float | None  # the time of that turn [s] (None: no turn between detection and t* adds to it)
    accel: float  # a [m/s^2], as the envelope counts it (platform, disturbances, controller limit)
    lag: float  # tau [s]
    escape_margin: float  # 0.5 k a (T - tau)^2 / L (>= 1: inside; inf when L <= 0)
    psi_ok: bool  # the configured ECBF poles meet psi_k >= 0 at detection (errata 17)
    inside: bool
    accel_platform: float = math.nan  # [m/s^2] the platform's own capability, from the compiled model
    detection_radius: float = math.nan  # R [m]
    margin_position: float = 0.0  # eps_p [m] of a settled track (0: exact sensing)
    margin_speed: float = 0.0  # eps_v [m/s]


@dataclass
class Envelope:
    """The verdict on a scenario's encounters: ``verdict`` "inside" (every encounter passes), "outside"
    (``reasons`` say which fail) or "unknown" (``unknown`` says what the envelope cannot judge; never
    inside). ``inside`` is ``verdict == "inside"``."""

    inside: bool
    reasons: list[str]
    threats: list[Threat]
    unknown: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        return "outside" if self.reasons else ("unknown" if self.unknown else "inside")

    def to_dict(self) -> dict[str, Any]:
        return {
            "inside": self.inside,
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "unknown": list(self.unknown),
            "threats": [{k: _finite(v) for k, v in asdict(t).items()} for t in self.threats],
        }


def _finite(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    v = float(v) if isinstance(v, np.floating) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


def max_closing_speed(accel: float, lag: float, sensing_radius: float, need: float, miss: float = 0.0) -> float:
    """The largest relative speed [m/s] the envelope admits for one straight encounter.

    Args:
        accel: the platform's capability a [m/s^2]; lag: tau [s]; sensing_radius: R [m];
        need: the sideways distance L to gain [m]; miss: the miss distance d* [m] (sets the detection range).
    """
    if need <= 0:
        return math.inf
    reach = math.sqrt(max(sensing_radius**2 - miss**2, 0.0))
    t_needed = lag + math.sqrt(2 * need / (CAPABILITY_SHARE * accel))
    return reach / t_needed


def platform_limits(
    scenario: Scenario, groups: list[PlatformGroup]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) acceleration a [m/s^2] as the envelope counts it, (N,) reaction lag tau [s] and (N,) the
    platform's own capability [m/s^2] (module docstring)."""
    n = len(scenario.agents)
    accel, platform = np.zeros(n), np.zeros(n)
    s, c, dist = scenario.sensing, scenario.controller, scenario.disturbances
    lag = np.full(n, scenario.run.control_dt + (0.0 if s.exact else s.latency))
    if not s.exact:
        lag += track_margins(s, scenario.run.control_dt)[2]
    for g in groups:
        cap = g.capability()
        platform[g.indices] = cap
        if g.kind == "uav":
            # the disturbances' bound: the steady wind plus the gust field's peak (its modes in phase)
            modes = dist.gust_modes if dist.gust_force > 0 else 0
            push = math.hypot(*dist.wind_force) + 2.0 * math.sqrt(modes) * dist.gust_force
            a = np.minimum(cap, g.g * math.tan(c.tilt_max)) if c.tilt_limit else cap
            a = np.maximum(a - push / g.mass, 0.0)  # (what holding against the wind takes of it)
            accel[g.indices] = a
            theta_e = CAPABILITY_SHARE * a / g.g
            lag[g.indices] += 2 * np.sqrt(theta_e / (g.F.min(axis=1) * g.input_limit))
        else:
            accel[g.indices] = np.minimum(cap, g.input_limit)  # (cap: the motors and the tyres' grip)
    return accel, lag, platform


def assess(scenario: Scenario, scene: Scene, groups: list[PlatformGroup]) -> Envelope:
    """Classify every encounter of the scenario (see the module docstring); runs no physics."""
    obstacles = scenario.obstacles
    if not obstacles:
        return Envelope(True, [], [])
    c, sensing = scenario.controller, scenario.sensing
    dt = scenario.run.control_dt
    t = np.arange(int(round(scenario.run.duration / dt)) + 1) * dt
    ref_p, ref_v = _references(scenario, t)
    accel, lag, platform = platform_limits(scenario, groups)
    D_all = scene.obstacle_safe_distances + c.barrier_buffer  # (N, K), inf where the layers differ
    R = c.sensing_radius if sensing.range is None else min(c.sensing_radius, sensing.range)
    eps_p, eps_v = (0.0, 0.0) if sensing.exact else track_margins(sensing, dt)[:2]
    if not sensing.robust:
        eps_v = 0.0
    threats: list[Threat] = []
    reasons: list[str] = []
    unknown: list[str] = []
    start = np.array([a.initial_position for a in scenario.agents], float)
    for k, o in enumerate(obstacles):
        states = [motion_state(o.motion, float(tk)) for tk in t]
        op = np.array([s[0] for s in states])
        ov = np.array([s[1] for s in states])
        oa = np.array([s[2] for s in states])
        jump = np.hypot(*(ov[1:] - ov[:-1] - oa[:-1] * dt).T) > TURN_TOLERANCE
        turns = np.nonzero(jump)[0] + 1  # (indices of the first steps at the new velocity)
        for i, a in enumerate(scenario.agents):
            D = float(D_all[i, k])
            if not math.isfinite(D):
                continue
            d0 = float(np.hypot(*(start[i] - op[0])))
            if d0 < D + START_CLEARANCE:
                reasons.append(f"{o.name} starts {d0:.2f} m from {a.name} (required {D:.2f} m)")
            dist = np.hypot(*(ref_p[:, i] - op).T)
            if not sensing.exact and sensing.filter == "cv":
                a_max = float(np.hypot(*oa[dist <= R].T).max(initial=0.0))
                if a_max > ACCEL_TOLERANCE:
                    unknown.append(_lagging(o.name, a.name, a_max))
            for j in _closest_approaches(dist, D + THREAT_CLEARANCE):
                d_star = float(dist[j])
                v_rel = float(np.hypot(*(ref_v[j, i] - ov[j])))
                slow = v_rel / (v_rel + eps_v) if v_rel > 0 else 1.0  # T_eff / T
                far = np.nonzero(dist[: j + 1] > R)[0]
                t_det = float(t[far[-1] + 1]) if far.size else 0.0
                warning = float(t[j]) - t_det
                need = D + TRACKING_MARGIN + eps_p - d_star
                margin = math.inf if need <= 0 else _reach(accel[i], slow * warning - lag[i]) / need
                turn, added = _turn(t, j, turns[t[turns] > t_det], ref_p[:, i], op, ov, oa, D + eps_p)
                if turn is not None:  # (then 0 < added <= need)
                    warning = float(t[j]) - turn
                    margin = min(margin, _reach(accel[i], slow * warning - lag[i]) / added)
                psi_ok = _psi_at_detection(scenario, a.kind, ref_p[:, i], ref_v[:, i], op, ov, dist, R, D)
                ok, margin = bool(margin >= 1.0), float(margin)
                threats.append(
                    Threat(a.name, o.name, float(t[j]), d_star, v_rel, D, warning, turn, float(accel[i]),
                           float(lag[i]), margin, psi_ok, ok, float(platform[i]), float(R), eps_p,
                           eps_v)  # fmt: skip
                )
                if not ok:
                    since = f" ({added:.2f} m of it after {o.name} turns at {turn:.2f} s)" if turn else ""
                    reasons.append(
                        f"{a.name} cannot clear {o.name} at {t[j]:.2f} s: needs {need:.2f} m sideways in "
                        f"{warning:.2f} s{since} (escape margin {margin:.2f} < 1 at {v_rel:.2f} m/s closing)"
                    )
    reasons += _overlaps(threats)
    return Envelope(not reasons and not unknown, reasons, threats, unknown)


def _references(scenario: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 2) each agent's reference position [m] and velocity [m/s] (leader + formation) at times t."""
    lead = scenario.leader
    ref_p = np.empty((t.size, len(scenario.agents), 2))
    ref_v = np.empty_like(ref_p)
    for i, a in enumerate(scenario.agents):
        ref_p[:, i], ref_v[:, i] = reference_track(
            lead.omega, lead.initial_state, scenario.formation.omega, scenario.formation_radius(a), a.phase, t
        )
    return ref_p, ref_v


def _lagging(obstacle: str, agent: str, a_max: float) -> str:
    return (
        f"{obstacle} accelerates at {a_max:.2f} m/s^2 near {agent}: a cv filter lags behind it by more than "
        'its covariance says, which the robust margins assume (sensing.filter = "ca" models the acceleration)'
    )


def _overlaps(threats: list[Threat]) -> list[str]:
    """Two closest approaches on one agent at overlapping times (two obstacles, or two passes of one),
    both marked outside: the one-pass escape assumed free space and an agent on its reference."""
    reasons = []
    by_agent: dict[str, list[Threat]] = {}
    for th in threats:
        by_agent.setdefault(th.agent, []).append(th)
    for agent, ths in by_agent.items():
        for x in range(len(ths)):
            for y in range(x + 1, len(ths)):
                a_, b_ = ths[x], ths[y]
                passing = (a_.required + THREAT_CLEARANCE) / max(a_.closing_speed, 1e-9) + (
                    b_.required + THREAT_CLEARANCE
                ) / max(b_.closing_speed, 1e-9)
                if abs(a_.time - b_.time) < passing:
                    a_.inside = b_.inside = False
                    what = (
                        f"{a_.obstacle} passes {agent} twice" if a_.obstacle == b_.obstacle
                        else f"{a_.obstacle} and {b_.obstacle} threaten {agent} together"
                    )  # fmt: skip
                    reasons.append(f"{what} (t* = {a_.time:.1f} s and {b_.time:.1f} s)")
    return reasons


def _closest_approaches(dist: np.ndarray, within: float) -> np.ndarray:
    """Step indices of every local minimum of ``dist`` (T,) below ``within``: each closest approach,
    the run's ends included where the distance is still falling (or rising from the start)."""
    if dist.size < 2:
        return np.nonzero(dist < within)[0]
    before = np.concatenate([[np.inf], dist[:-1]])
    after = np.concatenate([dist[1:], [np.inf]])
    return np.nonzero((dist <= before) & (dist < after) & (dist < within))[0]


def _reach(accel: float, time: float) -> float:
    """0.5 k a t^2 [m]: how far the agent moves sideways with a share k of its capability in ``time``."""
    return 0.5 * CAPABILITY_SHARE * accel * max(time, 0.0) ** 2


def _turn(
    t: np.ndarray, j: int, turns: np.ndarray, rp: np.ndarray, op: np.ndarray, ov: np.ndarray, oa: np.ndarray,
    D: float,
) -> tuple[float | None, float]:  # fmt: skip
    """The obstacle's last turn (``turns``: step indices, after detection) before the closest approach at
    step j and the sideways distance it adds [m]: what the actual pass needs beyond what the prediction
    from just before the turn (its position, velocity and acceleration then) already asked for, over the
    same stretch of time (to t* as far past it as the turn came before). (None, 0): none that adds."""
    before = turns[turns <= j]
    if not before.size:
        return None, 0.0
    k = int(before[-1])
    stop = min(t.size, j + (j - k) + 2)
    tau = (t[k - 1 : stop] - t[k - 1])[:, None]
    pred = op[k - 1] + ov[k - 1] * tau + 0.5 * oa[k - 1] * tau**2
    d_pre = float(np.hypot(*(rp[k - 1 : stop] - pred).T).min())
    need = D + TRACKING_MARGIN - float(np.hypot(*(rp[j] - op[j])))
    added = need - max(D + TRACKING_MARGIN - d_pre, 0.0)
    return (float(t[k]), added) if added > 0 else (None, 0.0)


def _psi_at_detection(
    scenario: Scenario,
    kind: str,
    rp: np.ndarray,
    rv: np.ndarray,
    op: np.ndarray,
    ov: np.ndarray,
    dist: np.ndarray,
    R: float,
    D: float,
) -> bool:
    """psi_k >= 0 (errata 17) for the configured obstacle poles where o first comes within R of the
    reference, with the agent on its reference (relative acceleration and beyond taken as zero)."""
    inside = np.nonzero(dist <= R)[0]
    if not inside.size:
        return True
    j = int(inside[0])
    dp, dv = rp[j] - op[j], rv[j] - ov[j]
    c = scenario.controller
    poles = np.asarray(c.ecbf_poles_uav_obstacle if kind == "uav" else c.ecbf_poles_ugv_obstacle, float)
    H = np.zeros(poles.size)
    H[0] = dp @ dp - D * D
    H[1] = 2 * dp @ dv
    if poles.size > 2:
        H[2] = 2 * dv @ dv
    return bool(np.all(psi_functions(H[None], poles)[0] >= 0))
