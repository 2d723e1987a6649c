"""The feasibility envelope and the random encounters: closed forms and the scenario's own geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import ROOT, minimal_raw
from hmas_mj.control.dynamics import reference_track
from hmas_mj.errors import ScenarioError
from hmas_mj.loading import load_scenario, parse_scenario
from hmas_mj.sim.envelope import CAPABILITY_SHARE, TRACKING_MARGIN, assess, max_closing_speed
from hmas_mj.sim.obstacles import motion_state
from hmas_mj.sim.platforms import make_groups
from hmas_mj.sim.scene import build_scene

CAMPAIGN = ROOT / "scenarios" / "encounter_campaign.toml"
UGV = [
    {"name": "g", "kind": "ugv", "drive": "holonomic", "initial_position": [0.0, 13.5], "input_limit": 2.0}
]


def _encounter(speed: float, angle: float, miss: float, t: float, **controller: float) -> dict:
    return minimal_raw(
        UGV,
        run={"duration": t + 10.0, "eval_window": [0.0, t + 10.0]},
        controller=controller,
        obstacles=[
            {
                "name": "o",
                "layer": "ground",
                "radius": 1.0,
                "motion": {"kind": "encounter", "target": "g", "speed": speed, "angle": angle, "miss": miss,
                           "time": t},
            }
        ],
    )  # fmt: skip


def test_encounter_line_meets_the_target_reference_at_its_time_and_miss() -> None:
    """The resolved line's closest approach to the target's reference (sampled) is |miss| near ``time``,
    and its heading is ``angle`` from the reference velocity there."""
    sc = parse_scenario(_encounter(3.0, 150.0, -1.2, 20.0))
    m = sc.obstacles[0].motion
    lead, a = sc.leader, sc.agents[0]
    t = np.arange(0.0, 30.0, 0.001)
    ref, _ = reference_track(
        lead.omega, lead.initial_state, sc.formation.omega, sc.formation_radius(a), a.phase, t
    )
    ob = np.array(m.start) + np.outer(t, m.velocity)
    d = np.linalg.norm(ob - ref, axis=1)
    k = int(np.argmin(d))
    assert d[k] == pytest.approx(1.2, abs=2e-3)  # the reference curves: second order in the offset
    assert t[k] == pytest.approx(20.0, abs=0.05)
    _, v_ref = reference_track(
        lead.omega, lead.initial_state, sc.formation.omega, sc.formation_radius(a), a.phase, 20.0
    )
    cos = np.dot(v_ref, m.velocity) / np.linalg.norm(v_ref) / np.linalg.norm(m.velocity)
    assert math.degrees(math.acos(cos)) == pytest.approx(150.0, abs=1e-6)
    assert np.linalg.norm(m.velocity) == pytest.approx(3.0)
    np.testing.assert_allclose(motion_state(m, 20.0)[0], ob[20000], atol=1e-9)
    # the resolved form keeps the encounter, not the line, and reads back to the same obstacle
    again = parse_scenario(sc.to_dict())
    assert again.obstacles == sc.obstacles
    assert "start" not in sc.to_dict()["obstacles"][0]["motion"]


def test_encounter_errors_name_the_key() -> None:
    raw = _encounter(3.0, 150.0, 0.5, 20.0)
    raw["obstacles"][0]["motion"]["target"] = "nobody"
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.motion\.target: unknown agent 'nobody'"):
        parse_scenario(raw)
    raw = minimal_raw(UGV, encounters={"speed": [3.0, 1.0]})
    with pytest.raises(ScenarioError, match=r"encounters\.speed: \[3\.0, 1\.0\] must be \[low, high\]"):
        parse_scenario(raw)
    raw = minimal_raw(UGV, encounters={"time": [1.0, 50.0]})
    with pytest.raises(ScenarioError, match="encounters.time: 50.0 s is after the end of the run"):
        parse_scenario(raw)
    raw = minimal_raw(UGV, encounters={"layers": ["air", "water"]})
    with pytest.raises(ScenarioError, match="encounters.layers: expected a non-empty list"):
        parse_scenario(raw)


def test_random_encounters_are_seeded_and_within_their_ranges() -> None:
    def draw(seed: int):
        return load_scenario(CAMPAIGN, [f"run.seed={seed}"]).obstacles

    assert draw(3) == draw(3)
    seen = [draw(s) for s in range(30)]
    assert len({tuple(o) for o in seen}) == 30  # every seed its own draw
    counts = {len(o) for o in seen}
    assert counts == {1, 2, 3}
    layers, masks = set(), {"open": 0, "closed": 0}
    for obs in seen:
        for o in obs:
            m = o.motion
            assert m.kind == "encounter" and 0.5 <= m.speed <= 5.0 and 0.0 <= abs(m.miss) <= 2.0
            assert 35.0 <= m.time <= 65.0 and 0.0 <= m.angle <= 360.0
            layers.add(o.layer)
            # closest approach inside a periodic window (0.5 s from its edges) or in the 1 s gap
            masks["open" if (m.time % 10.0) < 9.0 else "closed"] += 1
    assert layers == {"air", "ground", "both"}
    assert masks["open"] > 0 and masks["closed"] > 0
    # the drawn obstacles are ordinary obstacles: the resolved scenario has no [encounters] left
    sc = load_scenario(CAMPAIGN, ["run.seed=4"])
    assert "encounters" not in sc.to_dict() and parse_scenario(sc.to_dict()).obstacles == sc.obstacles


def test_an_encounter_that_would_start_inside_an_agent_is_drawn_again() -> None:
    # Seeds 233 and 436 first drew an obstacle starting 3.69 m and 3.37 m from uav5, inside their barrier
    # (3.91 m): the scene refused the whole run. Now such a draw is redrawn (seeds 0-199 draw as before).
    for seed in (233, 436):
        sc = load_scenario(CAMPAIGN, [f"run.seed={seed}"])
        build_scene(sc)  # no longer refused
        c = sc.controller
        clear = 1.0 + c.obstacle_margin + c.barrier_buffer + 1.0  # radius, margins, start_clearance
        for o in sc.obstacles:
            agents = [a for a in sc.agents if o.layer == "both" or (o.layer == "air") == (a.kind == "uav")]
            assert min(math.dist(a.initial_position, o.motion.start) for a in agents) >= clear
    # (a line starts at most ~5 m/s x 70 s from its closest approach: 1000 m more is never clear)
    with pytest.raises(ScenarioError, match=r"no draw of obstacle 1 in 1000 starts 1003\.55 m or more"):
        load_scenario(CAMPAIGN, ["encounters.start_clearance=1000.0"])


def _assess(raw: dict):
    sc = parse_scenario(raw)
    scene = build_scene(sc)
    return assess(sc, scene, make_groups(scene.model, sc.agents)), sc, scene


def test_envelope_boundary_is_the_closed_form_escape() -> None:
    """A head-on encounter just under max_closing_speed is inside, just over it outside."""
    R = 6.0  # a short sensing radius puts the boundary inside the speed range
    env, sc, scene = _assess(_encounter(1.0, 180.0, 0.0, 25.0, sensing_radius=R))
    th = env.threats[0]
    need = th.required + TRACKING_MARGIN - th.miss
    v_max = max_closing_speed(th.accel, th.lag, R, need, th.miss)
    assert th.accel == pytest.approx(2.0) and th.lag == pytest.approx(sc.run.control_dt)
    assert v_max == pytest.approx(
        math.sqrt(R**2 - th.miss**2) / (th.lag + math.sqrt(2 * need / (CAPABILITY_SHARE * 2.0)))
    )
    v_ref = th.closing_speed - 1.0  # the reference's own speed along the line (head-on: they add)
    verdicts = {}
    for factor in (0.9, 1.1):
        env, _, _ = _assess(_encounter(factor * v_max - v_ref, 180.0, 0.0, 25.0, sensing_radius=R))
        verdicts[factor] = env.inside
        # the measured margin is (T - tau)^2 over the closed form's: under 1 outside, over 1 inside
    assert verdicts == {0.9: True, 1.1: False}
    env, _, _ = _assess(_encounter(1.1 * v_max - v_ref, 180.0, 0.0, 25.0, sensing_radius=R))
    assert "cannot clear o" in env.reasons[0]


def test_two_obstacles_on_one_agent_at_once_are_outside() -> None:
    raw = _encounter(2.0, 180.0, 0.0, 25.0)
    second = dict(
        raw["obstacles"][0], name="p", motion=dict(raw["obstacles"][0]["motion"], angle=90.0, time=25.5)
    )
    raw["obstacles"].append(second)
    env, _, _ = _assess(raw)
    assert not env.inside and any("o and p threaten g together" in r for r in env.reasons)
    raw["obstacles"][1]["motion"]["time"] = 33.0  # far apart in time: each alone is inside
    env, _, _ = _assess(raw)
    assert env.inside, env.reasons


def test_a_turn_toward_the_agent_starts_its_warning_time() -> None:
    """An obstacle that joins the head-on line by a waypoint corner 2 s before the closest approach, from a
    path far to its side: the escape must fit in the time from the corner (no sensing controller can
    foresee the turn), not from the sensing radius as for the same line driven all along, and the pair is
    outside with the turn as the reason. A kink that only widens the pass changes nothing."""
    line = _encounter(2.0, 180.0, 0.0, 25.0)
    env_line, sc, _ = _assess(line)
    m = sc.obstacles[0].motion
    start, v = np.array(m.start), np.array(m.velocity)
    corner = start + v * 23.0
    side = np.array([-v[1], v[0]]) / np.linalg.norm(v)  # away from the line, 46 m off at 2 m/s for 23 s
    raw = _encounter(2.0, 180.0, 0.0, 25.0)
    end = start + v * 35.0
    raw["obstacles"][0]["motion"] = {"kind": "waypoints", "points": [list(corner + 46.0 * side), list(corner),
                                                                     list(end)], "speed": 2.0}  # fmt: skip
    env, _, _ = _assess(raw)
    th, th_line = env.threats[0], env_line.threats[0]
    assert th.time == pytest.approx(th_line.time) and th.miss == pytest.approx(th_line.miss, abs=1e-6)
    assert th.turn == pytest.approx(23.0, abs=sc.run.control_dt + 1e-9)
    assert th.warning_time == pytest.approx(th.time - th.turn)
    assert th_line.turn is None and th_line.warning_time > th.warning_time + 5.0
    assert env_line.inside and not env.inside
    assert "after o turns at 23." in env.reasons[0]
    # A 3 deg kink off the head-on line at 24 s widens the miss: it adds nothing, and the pass stays inside.
    c, s_ = math.cos(math.radians(3.0)), math.sin(math.radians(3.0))
    kink = start + v * 24.0
    bent = kink + 11.0 * np.array([c * v[0] - s_ * v[1], s_ * v[0] + c * v[1]])
    raw["obstacles"][0]["motion"] = {"kind": "waypoints", "points": [list(start), list(kink), list(bent)],
                                     "speed": 2.0}  # fmt: skip
    env, _, _ = _assess(raw)
    assert env.threats[0].turn is None and env.threats[0].miss > th_line.miss
    assert env.inside and env.threats[0].warning_time == pytest.approx(th_line.warning_time, abs=0.05)


def _two_passes(second_at: float, second_miss: float) -> dict:
    """A head-on pass of g's reference at 20 s (miss 0), then a waypoint corner that brings the obstacle
    back past it ``second_miss`` aside at about ``second_at`` s: the first pass is the closest."""
    raw = _encounter(2.0, 180.0, 0.0, 20.0)
    sc = parse_scenario(raw)
    m, a, lead = sc.obstacles[0].motion, sc.agents[0], sc.leader
    start, v = np.array(m.start), np.array(m.velocity)
    r2, _ = reference_track(lead.omega, lead.initial_state, sc.formation.omega, sc.formation_radius(a), a.phase,
                            second_at)  # fmt: skip
    tc = 23.0
    for _ in range(50):  # the corner on the first line from which the obstacle reaches the point in time
        corner = start + v * tc
        d = r2 - corner
        aim = r2 + second_miss * np.array([-d[1], d[0]]) / np.linalg.norm(d)
        tc = second_at - np.linalg.norm(aim - corner) / 2.0
    beyond = aim + (aim - corner) / np.linalg.norm(aim - corner) * 20.0
    raw["obstacles"][0]["motion"] = {"kind": "waypoints", "points": [list(start), list(corner), list(aim),
                                                                     list(beyond)], "speed": 2.0}  # fmt: skip
    raw["run"] = {"duration": 40.0, "eval_window": [0.0, 40.0]}
    return raw


def test_every_closest_approach_is_an_encounter_and_a_second_pass_is_outside() -> None:
    """Two passes of one obstacle 5 s apart: the envelope judges both closest approaches (the second, 0.87 m
    aside after a turn, is not the run's closest), and an agent still dodging the first pass meets the
    second off its reference, so the pair is outside, the reason naming both passes. One closest approach
    per pair would have called it inside (the first pass alone has a wide escape margin)."""
    env, _, _ = _assess(_two_passes(27.0, 1.5))
    times = sorted(th.time for th in env.threats)
    assert len(times) == 2 and times[0] == pytest.approx(20.0, abs=0.02) and 24.0 < times[1] < 27.0
    first = min(env.threats, key=lambda th: th.time)
    assert first.escape_margin > 5.0 and first.miss < min(th.miss for th in env.threats if th is not first)
    assert env.verdict == "outside" and any("o passes g twice" in r for r in env.reasons)


def test_the_sensing_range_is_the_detection_radius() -> None:
    """sensing.range shorter than the controller's sensing radius: detection (and so the warning time) is
    at the range. The shipped cut-in with a 0.5 m range is outside; with the range at 25 m it is inside."""
    for rng, verdict in ((0.5, "outside"), (25.0, "inside")):
        sc = load_scenario(ROOT / "scenarios" / "obstacle_medium_speed_cutin.toml", [f"sensing.range={rng}"])
        scene = build_scene(sc)
        env = assess(sc, scene, make_groups(scene.model, sc.agents))
        assert env.verdict == verdict, env.reasons
        assert {th.detection_radius for th in env.threats} == {min(rng, sc.controller.sensing_radius)}


def test_sensing_noise_adds_the_settled_track_margins() -> None:
    """Imperfect sensing: each encounter needs eps_p more sideways, sees the obstacle eps_v faster, and
    the lag grows by the latency and the track's settling time (obstacle_sensing.track_margins)."""
    from hmas_mj.sim.obstacle_sensing import track_margins

    exact, sc, _ = _assess(_encounter(2.0, 180.0, 0.0, 25.0))
    raw = _encounter(2.0, 180.0, 0.0, 25.0)
    raw["sensing"] = {"noise_std": 0.1, "latency": 0.05}
    noisy, sc_noisy, _ = _assess(raw)
    eps_p, eps_v, settle = track_margins(sc_noisy.sensing, sc.run.control_dt)
    e, n = exact.threats[0], noisy.threats[0]
    assert (e.margin_position, e.margin_speed) == (0.0, 0.0)
    assert (n.margin_position, n.margin_speed) == (eps_p, eps_v) and eps_p > 0.05 and eps_v > 0.3
    assert n.lag == pytest.approx(e.lag + 0.05 + settle)
    slow = e.closing_speed / (e.closing_speed + eps_v)
    need = e.required + TRACKING_MARGIN + eps_p - e.miss
    want = 0.5 * CAPABILITY_SHARE * e.accel * (slow * e.warning_time - n.lag) ** 2 / need
    assert n.escape_margin == pytest.approx(want, rel=1e-12)


def test_the_capability_is_the_platforms_never_raised_by_a_setting() -> None:
    """a is read from the compiled model: a UAV's rotors against its weight, sqrt(T^2 - (m g)^2) / m, so a
    heavier airframe gets less; ``tilt_max`` can lower the figure (g tan tilt_max), never raise it past
    the platform's (1.5 rad asks 138 m/s^2 of a 38 m/s^2 airframe)."""
    import mujoco

    from hmas_mj.sim.envelope import platform_limits

    sc = load_scenario(ROOT / "scenarios" / "paper_formation.toml")
    scene = build_scene(sc)
    groups = make_groups(scene.model, sc.agents)
    uav = next(g for g in groups if g.kind == "uav")
    T, m, g = uav.thrust_max[0], uav.mass[0], uav.g
    assert uav.capability()[0] == pytest.approx(math.sqrt(T**2 - (m * g) ** 2) / m)
    accel, _, platform = platform_limits(sc, groups)
    i = uav.indices[0]
    assert accel[i] == pytest.approx(g * math.tan(0.35)) and platform[i] == pytest.approx(uav.capability()[0])
    wide = load_scenario(ROOT / "scenarios" / "paper_formation.toml", ["controller.tilt_max=1.5"])
    accel_wide, _, _ = platform_limits(wide, groups)
    assert accel_wide[i] == pytest.approx(platform[i]) and platform[i] < g * math.tan(1.5)
    # twice the mass: the same rotors give less
    model = scene.model
    body = model.body(f"{sc.agents[i].name}/body").id
    model.body_mass[body] *= 2.0
    mujoco.mj_setConst(model, mujoco.MjData(model))
    heavy = next(gr for gr in make_groups(model, sc.agents) if gr.kind == "uav")
    assert heavy.capability()[0] < 0.5 * uav.capability()[0]


def test_an_accelerating_obstacle_under_a_cv_filter_is_unknown() -> None:
    """A circling obstacle (centripetal acceleration r w^2) sensed through a constant-velocity filter
    breaks the robust margins' assumption (the filter lags behind it by more than its covariance says,
    whatever accel_bound): the verdict is unknown, never inside; with exact sensing, or the "ca" filter
    that models the acceleration, the envelope judges it as usual."""
    raw = minimal_raw(UGV, run={"duration": 30.0, "eval_window": [0.0, 30.0]}, obstacles=[
        {"name": "o", "layer": "ground", "radius": 1.0,
         "motion": {"kind": "circle", "center": [0.0, 0.0], "radius": 30.0, "omega": 0.2}},
    ])  # fmt: skip
    exact, _, _ = _assess(raw)
    raw["sensing"] = {"noise_std": 0.1}
    noisy, _, _ = _assess(raw)
    assert noisy.verdict == "unknown" and not noisy.inside and "cv filter lags" in noisy.unknown[0]
    raw["sensing"]["accel_bound"] = 1.3  # above 30 x 0.2^2 = 1.2 m/s^2: still the filter's own lag
    assert _assess(raw)[0].verdict == "unknown"
    raw["sensing"]["filter"] = "ca"
    modelled, _, _ = _assess(raw)
    assert modelled.verdict == exact.verdict != "unknown"


def test_a_ugv_on_a_slippery_floor_can_do_what_its_tyres_grip() -> None:
    """A diff-drive UGV's capability (and so its input limit) is capped at half of mu times the load on its
    driven wheels over its mass. The load, from the static balance about the caster, equals the tyres'
    contact normal forces MuJoCo computes for the vehicle at rest; at floor_friction 0.6 the grip (2.0
    m/s^2), not the motors (2.7), decides."""
    import mujoco

    sc = load_scenario(ROOT / "scenarios" / "paper_formation.toml", ["disturbances.floor_friction=0.6"])
    scene = build_scene(sc)
    model = scene.model
    ugv = next(g for g in make_groups(model, sc.agents) if g.drive == "diff")
    data = scene.make_data()  # every agent at its initial position, at rest
    for _ in range(500):  # 1 s at rest: the contacts settle
        mujoco.mj_step(model, data)
    name = ugv.names[0]
    tyres = {model.geom(f"{name}/{t}_tyre").id for t in ("left", "right")}
    force, normal = np.zeros(6), 0.0
    for c in range(data.ncon):
        if {data.contact[c].geom1, data.contact[c].geom2} & tyres:
            mujoco.mj_contactForce(model, data, c, force)
            normal += force[0]
    mu, g = 0.6, 9.81
    assert ugv.traction_capability[0] == pytest.approx(0.5 * mu * normal / ugv.mass[0], rel=0.02)
    assert ugv.capability()[0] == ugv.input_limit[0] == pytest.approx(ugv.traction_capability[0])
    assert ugv.traction_capability[0] < ugv.motor_capability[0] == pytest.approx(2.699, abs=1e-3)
    assert normal == pytest.approx(0.68 * ugv.mass[0] * g, rel=0.03)  # about a third on the caster
