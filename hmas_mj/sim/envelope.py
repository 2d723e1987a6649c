"""The feasibility envelope: which obstacle encounters the platforms can survive at all, decided before a run.

An encounter is a pair (agent i, obstacle o in i's layer) whose scripted path comes near the agent's
*reference* (eta + f_i, known in closed form). From the scenario and the compiled scene alone:

    d*, t*      closest approach of o to i's reference and its time [m], [s]
    v_rel       relative speed there [m/s]
    D           required centre distance plus the barrier buffer [m] (``Scene.obstacle_safe_distances``)
    T           time from detection (o enters the sensing radius R, last time before t*) to t* [s]
    L = D + m_track - |d*|    the sideways distance the agent must gain [m]
    a           what the platform can accelerate with [m/s^2]: the UGV's effective input limit (the
                diff-drive vehicle's 2.7), a UAV's g tan(tilt_max)
    tau         its reaction lag [s]: one control step; a UAV also needs to tilt first,
                2 sqrt(theta_e / (F u_max)) to reach theta_e = k a / g at full torque

The pair is *inside* the envelope when ``0.5 k a (T - tau)^2 >= L``: with a share k of its capability the
agent can move L sideways between detection and closest approach (a straight-line, constant-acceleration
escape; the barrier's exponential approach is gentler, hence k < 1). A *turn* of o between detection and
t* (a velocity change its present velocity and acceleration do not predict: a waypoint corner, the stop
at a path's end), which no controller sensing o can foresee, must also leave time for what it adds: with
d*_pre the closest approach of o's prediction from just before the turn, the part L_turn = L - max(D +
m_track - d*_pre, 0) must pass the same test in the time T_turn from the turn to t* (a turn that makes
the pass no closer than predicted adds nothing). The encounter is *outside* when any
pair fails that test, when the obstacle starts within D + 1 m of an agent, or when two obstacles threaten
one agent at overlapping times (|t*_1 - t*_2| below the sum of their passing times (D + 2) / v_rel: the
single-obstacle escape assumes free space around the agent). ``m_track`` (0.5 m) covers the agent's
tracking and observer error; ``k`` is 0.5.

Not modelled, and so tested by the campaign rather than excluded: neighbours in the agent's way, the
formation pulling it back, mask windows. The controller's own design (ECBF poles, the psi_k >= 0 entry
condition of errata 17) is reported per pair (``psi_ok``) but does not decide the class: the envelope is a
property of the platforms and the sensing radius, and a failure inside it is the controller's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.barriers import psi_functions
from hmas_mj.control.dynamics import reference_track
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
    accel: float  # a [m/s^2]
    lag: float  # tau [s]
    escape_margin: float  # 0.5 k a (T - tau)^2 / L (>= 1: inside; inf when L <= 0)
    psi_ok: bool  # the configured ECBF poles meet psi_k >= 0 at detection (errata 17)
    inside: bool


@dataclass
class Envelope:
    """The verdict on a scenario's encounters (``inside`` is True when no encounter is outside)."""

    inside: bool
    reasons: list[str]
    threats: list[Threat]

    def to_dict(self) -> dict[str, Any]:
        return {
            "inside": self.inside,
            "reasons": list(self.reasons),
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


def platform_limits(scenario: Scenario, groups: list[PlatformGroup]) -> tuple[np.ndarray, np.ndarray]:
    """(N,) acceleration capability a [m/s^2] and (N,) reaction lag tau [s] per agent."""
    n = len(scenario.agents)
    accel = np.zeros(n)
    lag = np.full(n, scenario.run.control_dt)
    c = scenario.controller
    for g in groups:
        if g.kind == "uav":
            a = g.g * math.tan(c.tilt_max)
            accel[g.indices] = a
            theta_e = CAPABILITY_SHARE * a / g.g
            lag[g.indices] += 2 * np.sqrt(theta_e / (g.F.min(axis=1) * g.input_limit))
        else:
            accel[g.indices] = g.input_limit
    return accel, lag


def assess(scenario: Scenario, scene: Scene, groups: list[PlatformGroup]) -> Envelope:
    """Classify every encounter of the scenario (see the module docstring); runs no physics."""
    obstacles = scenario.obstacles
    if not obstacles:
        return Envelope(True, [], [])
    c = scenario.controller
    dt = scenario.run.control_dt
    t = np.arange(int(round(scenario.run.duration / dt)) + 1) * dt
    lead = scenario.leader
    ref_p = np.empty((t.size, len(scenario.agents), 2))
    ref_v = np.empty_like(ref_p)
    for i, a in enumerate(scenario.agents):
        ref_p[:, i], ref_v[:, i] = reference_track(
            lead.omega, lead.initial_state, scenario.formation.omega, scenario.formation_radius(a), a.phase, t
        )
    accel, lag = platform_limits(scenario, groups)
    D_all = scene.obstacle_safe_distances + c.barrier_buffer  # (N, K), inf where the layers differ
    R = c.sensing_radius
    threats: list[Threat] = []
    reasons: list[str] = []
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
            j = int(np.argmin(dist))
            d_star = float(dist[j])
            if d_star >= D + THREAT_CLEARANCE:
                continue
            v_rel = float(np.hypot(*(ref_v[j, i] - ov[j])))
            far = np.nonzero(dist[: j + 1] > R)[0]
            t_det = float(t[far[-1] + 1]) if far.size else 0.0
            warning = float(t[j]) - t_det
            need = D + TRACKING_MARGIN - d_star
            margin = math.inf if need <= 0 else _reach(accel[i], warning - lag[i]) / need
            turn, added = _turn(t, j, turns[t[turns] > t_det], ref_p[:, i], op, ov, oa, D)
            if turn is not None:  # (then 0 < added <= need)
                warning = float(t[j]) - turn
                margin = min(margin, _reach(accel[i], warning - lag[i]) / added)
            psi_ok = _psi_at_detection(scenario, a.kind, ref_p[:, i], ref_v[:, i], op, ov, dist, R, D)
            ok, margin = bool(margin >= 1.0), float(margin)
            threats.append(
                Threat(a.name, o.name, float(t[j]), d_star, v_rel, D, warning, turn, float(accel[i]),
                       float(lag[i]), margin, psi_ok, ok)  # fmt: skip
            )
            if not ok:
                since = "" if turn is None else f" ({added:.2f} m of it after {o.name} turns at {turn:.2f} s)"
                reasons.append(
                    f"{a.name} cannot clear {o.name}: needs {need:.2f} m sideways in {warning:.2f} s{since} "
                    f"(escape margin {margin:.2f} < 1 at {v_rel:.2f} m/s closing)"
                )
    # Two obstacles on one agent at overlapping times: the one-obstacle escape assumed free space.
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
                    reasons.append(
                        f"{a_.obstacle} and {b_.obstacle} threaten {agent} together "
                        f"(t* = {a_.time:.1f} s and {b_.time:.1f} s)"
                    )
    return Envelope(not reasons, reasons, threats)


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
