"""Encounter obstacles: the random draw of ``[encounters]`` and the straight line of an ``encounter``
motion, laid out from the target agent's reference trajectory (docs/scenario_reference.md, "motion";
docs/safety_campaign.md). The scene's first step: :func:`resolve_encounters` turns a scenario as written
into one whose every obstacle has its line (idempotent), and :func:`hmas_mj.load_scenario` returns it so.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hmas_mj.config.scenario import AgentConfig, MotionConfig, ObstacleConfig, Scenario
from hmas_mj.control.dynamics import reference_track
from hmas_mj.errors import ScenarioError

#: the draw's own random stream, beside the run's others (seeded by run.seed)
_STREAM = 0x0E7C0


def resolve_encounters(scenario: Scenario) -> Scenario:
    """The scenario with its ``[encounters]`` drawn (joining the obstacles as ``encounter1``, ...) and
    every ``encounter`` motion given its start and velocity; the scenario itself where nothing is left
    to do. Raises ScenarioError (naming the file) where a draw or a line cannot be made."""
    if scenario.resolved:
        return scenario
    try:
        obstacles = list(scenario.obstacles)
        if scenario.encounters is not None:
            obstacles += draw_encounters(scenario, {*scenario.agent_names, *(o.name for o in obstacles)})
        obstacles = [encounter_line(o, i, scenario) for i, o in enumerate(obstacles)]
    except ScenarioError as e:
        raise ScenarioError(f"{scenario.source}: {e.args[0]}") from None
    return dataclasses.replace(scenario, obstacles=tuple(obstacles), encounters=None)


def _reference(scenario: Scenario, agent: AgentConfig, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The agent's reference position [m] and velocity [m/s] at time t [s]."""
    ld, fm = scenario.leader, scenario.formation
    return reference_track(
        ld.omega, ld.initial_state, fm.omega, scenario.formation_radius(agent), agent.phase, t
    )


def _rotation(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def encounter_line(o: ObstacleConfig, i: int, scenario: Scenario) -> ObstacleConfig:
    """An ``encounter`` motion's straight line: at ``time`` the obstacle is ``miss`` beside the target's
    reference, across the relative velocity, and moves at ``speed`` at ``angle`` to the reference velocity
    (so ``time`` is exactly the closest approach of the obstacle to that reference, to first order)."""
    m = o.motion
    if m.kind != "encounter" or m.start is not None:
        return o
    target = next(a for a in scenario.agents if a.name == m.target)  # (the config checked the name)
    p_ref, v_ref = _reference(scenario, target, m.time)
    sv = np.hypot(*v_ref)
    heading = (v_ref / sv if sv > 1e-9 else np.array([1.0, 0.0])) @ _rotation(math.radians(m.angle)).T
    v_ob = m.speed * heading
    dv = v_ob - v_ref
    closing = float(np.hypot(*dv))
    if closing < 1e-3:
        raise ScenarioError(
            f"obstacles[{i}].motion: speed {m.speed} m/s at angle {m.angle} deg moves with the target's "
            f"reference (relative speed {closing:.2g} m/s): the obstacle never reaches it; change speed or "
            "angle"
        )
    left = np.array([-dv[1], dv[0]]) / closing
    p_ca = p_ref + m.miss * left  # where the obstacle is at its closest approach
    start = p_ca - v_ob * m.time
    motion = dataclasses.replace(
        m, start=(float(start[0]), float(start[1])), velocity=(float(v_ob[0]), float(v_ob[1]))
    )
    return dataclasses.replace(o, motion=motion)


def draw_encounters(scenario: Scenario, taken: set[str]) -> list[ObstacleConfig]:
    """Random encounters from the ``[encounters]`` ranges, seeded by ``run.seed`` (their own stream).

    Each obstacle draws its layer, a target agent in that layer, speed, heading angle, a miss distance of
    random sign and a time of closest approach; ``masks`` then moves that time into a periodic mask window
    ("open") or the gap between two ("closed") of the scenario's privacy schedule (global clock). A draw
    that barely closes on the reference (``min_closing_speed``), or whose line would start within
    radius + obstacle_margin + barrier_buffer + ``start_clearance`` of an agent of its layer (the scene
    refuses obstacles starting inside an agent's barrier; the clearance covers the agent's own extent,
    at most 0.62 m for the shipped models), is drawn again.
    """
    enc, c = scenario.encounters, scenario.controller
    period, window = scenario.privacy.period, scenario.privacy.window
    rng = np.random.default_rng(np.random.SeedSequence([scenario.run.seed, _STREAM]))
    clear = (
        enc.radius + c.obstacle_margin + c.barrier_buffer + enc.start_clearance
    )  # [m] least start distance
    out: list[ObstacleConfig] = []
    n_obs = int(rng.integers(enc.count[0], enc.count[1] + 1))
    for k in range(n_obs):
        layer = str(enc.layers[int(rng.integers(len(enc.layers)))])
        pool = [a for a in scenario.agents if layer == "both" or (layer == "air") == (a.kind == "uav")]
        if not pool:
            raise ScenarioError(f"encounters.layers: no agent is in layer '{layer}'")
        target = pool[int(rng.integers(len(pool)))]
        motion = _draw_line(scenario, rng, target, pool, (k, layer), clear, (period, window))
        name = f"encounter{k + 1}"
        while name in taken:
            name += "_"
        taken.add(name)
        out.append(ObstacleConfig(name=name, layer=layer, radius=enc.radius, motion=motion))
    return out


def _draw_line(
    scenario: Scenario, rng: np.random.Generator, target: AgentConfig, pool: list[AgentConfig],
    which: tuple[int, str], clear: float, schedule: tuple[float, float],
) -> MotionConfig:  # fmt: skip
    """One obstacle's encounter motion, drawn until it closes on the target's reference and starts
    ``clear`` [m] from every agent of its layer (``pool``)."""
    enc = scenario.encounters
    period, window = schedule
    k, layer = which
    closing_ok = False
    for _ in range(1000):
        speed = float(rng.uniform(*enc.speed))
        angle = float(rng.uniform(*enc.angle))
        miss = float(rng.uniform(*enc.miss) * rng.choice([-1.0, 1.0]))
        t = float(rng.uniform(*enc.time))
        mask = str(enc.masks[int(rng.integers(len(enc.masks)))])
        if mask != "any" and window < period:
            base = math.floor(t / period) * period
            lo, hi = (base + 0.5, base + window - 0.5) if mask == "open" else (base + window, base + period)
            lo, hi = max(lo, enc.time[0]), min(hi, enc.time[1])
            if hi <= lo:  # that window or gap lies outside the time range: draw again
                continue
            t = float(rng.uniform(lo, hi))
        _, v_ref = _reference(scenario, target, t)
        heading = v_ref / max(float(np.hypot(*v_ref)), 1e-9) @ _rotation(math.radians(angle)).T
        if np.hypot(*(speed * heading - v_ref)) < enc.min_closing_speed:
            continue
        closing_ok = True
        motion = MotionConfig(
            kind="encounter", target=target.name, speed=round(speed, 4), angle=round(angle, 3),
            miss=round(miss, 4), time=round(t, 4),
        )  # fmt: skip
        candidate = ObstacleConfig(name="", layer="both", radius=enc.radius, motion=motion)
        start = np.array(encounter_line(candidate, k, scenario).motion.start)
        if min((math.dist(a.initial_position, start) for a in pool), default=math.inf) >= clear:
            return motion
    if not closing_ok:
        raise ScenarioError(
            f"encounters.min_closing_speed: {enc.min_closing_speed} m/s cannot be reached with "
            f"speeds {list(enc.speed)} m/s against the agents' reference speeds"
        )
    raise ScenarioError(
        f"encounters: no draw of obstacle {k + 1} in 1000 starts {clear:g} m or more from every "
        f"'{layer}' agent (encounters.radius + controller.obstacle_margin + "
        "barrier_buffer + encounters.start_clearance); lower start_clearance or widen encounters.time"
    )
