"""Scenario validation: every kind of bad input is rejected with the file, the key and what is allowed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from conftest import PAPER, ROOT, minimal_raw, paper_raw
from hmas_mj.config.loading import apply_override
from hmas_mj.errors import ScenarioError
from hmas_mj.loading import load_scenario, parse_scenario


def _bad(raw: dict, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(raw, source="bad.toml")


def test_paper_scenario_loads_with_the_papers_values() -> None:
    s = load_scenario(PAPER)
    assert s.leader.radius == 10.0 and s.leader.omega == 0.07
    assert s.leader.initial_state == (0.0, 10.0, 0.7, 0.0)
    assert s.formation.radius == 3.5 and s.formation.uav_altitude == 20.0
    assert [a.kind for a in s.agents] == ["uav", "ugv"] * 3
    assert [a.phase for a in s.agents] == pytest.approx(
        [0, 0, 2 * math.pi / 3, 2 * math.pi / 3, 4 * math.pi / 3, 4 * math.pi / 3]
    )
    assert all(a.input_limit == 15.0 for a in s.agents)
    assert s.observer.gain == 1.5 and s.controller.weights == (1.0, 10.0)
    assert s.privacy.threat_threshold == 15.0
    assert s.run.substeps == 5 and s.run.n_steps == 10000


def test_unknown_key_names_file_key_and_allowed_keys() -> None:
    raw = paper_raw()
    raw["run"]["durration"] = 5.0
    _bad(raw, r"bad\.toml: run\.durration: unknown key; allowed keys are name, duration")


def test_unknown_section() -> None:
    raw = paper_raw()
    raw["extras"] = {}
    _bad(raw, r"extras: unknown section; allowed are run, leader")


def test_wrong_type() -> None:
    raw = paper_raw()
    raw["run"]["duration"] = "long"
    _bad(raw, r"run\.duration: expected a number, got 'long'")
    raw = paper_raw()
    raw["agents"][2]["initial_position"] = [1.0]
    _bad(raw, r"agents\[2\]\.initial_position: expected a list of 2 numbers")
    raw = paper_raw()
    raw["run"]["seed"] = 1.5
    _bad(raw, r"run\.seed: expected an integer")


def test_impossible_values() -> None:
    raw = minimal_raw(
        obstacles=[
            {"name": "o", "layer": "air", "radius": -1.0, "motion": {"kind": "static", "position": [0, 0]}}
        ]
    )
    _bad(raw, r"obstacles\[0\]\.radius: expected a positive number, got -1\.0")
    raw = paper_raw()
    raw["agents"][0]["kind"] = "boat"
    _bad(raw, r"agents\[0\]\.kind: expected one of 'uav', 'ugv', got 'boat'")
    raw = paper_raw()
    raw["comms"] = {"loss_leader": 1.5}
    _bad(raw, r"comms\.loss_leader: expected a probability in \[0, 1\)")
    raw = paper_raw()
    raw["run"]["eval_window"] = [50.0, 20.0]
    _bad(raw, r"run\.eval_window: \[50\.0, 20\.0\] must satisfy 0 <= t0 < t1")


def test_control_dt_must_be_a_multiple_of_physics_dt() -> None:
    raw = paper_raw()
    raw["run"]["control_dt"] = 0.005
    raw["run"]["physics_dt"] = 0.002
    _bad(raw, r"run\.control_dt: 0\.005 s is not a whole multiple of run\.physics_dt = 0\.002 s")


def test_graph_edge_to_unknown_agent() -> None:
    raw = paper_raw()
    raw["graph"]["edges"].append(["uav1", "uav9"])
    _bad(raw, r"graph\.edges\[14\]: unknown agent 'uav9'; known are leader, uav1")


def test_graph_without_spanning_tree_from_the_leader() -> None:
    raw = paper_raw()
    raw["graph"]["edges"] = [e for e in raw["graph"]["edges"] if e[0] != "leader"]
    _bad(raw, r"graph\.edges: no spanning tree from the leader: uav1, ugv2, .* cannot be reached")


def test_graph_with_disconnected_followers() -> None:
    raw = minimal_raw(graph={"edges": [["leader", "uav1"], ["leader", "ugv1"]]})
    _bad(raw, r"followers' subgraph is not connected \(ugv1 apart from 'uav1'\)")


def test_overlapping_initial_positions() -> None:
    raw = paper_raw()
    raw["agents"][2]["initial_position"] = [1.5, 12.0]  # 0.7 m from uav1
    _bad(
        raw,
        r"agents\[2\]\.initial_position: \[1\.5, 12\.0\] is 0\.707 m from agents\[0\] \('uav1'\), "
        r"closer than",
    )


def test_duplicate_names_and_reserved_leader() -> None:
    raw = paper_raw()
    raw["agents"][1]["name"] = "uav1"
    _bad(raw, r"agents\[1\]\.name: 'uav1' is already used by agents\[0\]")
    raw = paper_raw()
    raw["agents"][1]["name"] = "leader"
    _bad(raw, r"'leader' is reserved")


def test_leader_initial_state_must_lie_on_its_circle() -> None:
    raw = paper_raw()
    raw["leader"]["initial_state"] = [0.0, 10.0, 0.07, 0.0]
    _bad(raw, r"leader\.initial_state: .* is not on the leader's circle .* e\.g\. \[0, 10\.0, 0\.7, 0\]")


def test_obstacle_motion_kind_and_keys() -> None:
    raw = minimal_raw(obstacles=[{"name": "o", "layer": "air", "radius": 1.0, "motion": {"kind": "spiral"}}])
    _bad(raw, r"obstacles\[0\]\.motion\.kind: expected one of 'static', 'line', 'waypoints', 'circle'")
    raw = minimal_raw(
        obstacles=[{"name": "o", "layer": "air", "radius": 1.0, "motion": {"kind": "line", "start": [0, 0]}}]
    )
    _bad(raw, r"obstacles\[0\]\.motion\.velocity: missing required key")


def test_missing_file_and_invalid_toml(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"nope\.toml: scenario file not found"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[run\nduration = 3")
    with pytest.raises(ScenarioError, match=r"broken\.toml: not valid TOML"):
        load_scenario(bad)


def test_overrides_are_parsed_as_toml_and_validated() -> None:
    s = load_scenario(
        PAPER,
        ["run.duration=20", "run.eval_window=[5.0,20.0]", "privacy.scheme=none", "agents.1.drive=holonomic"],
    )
    assert s.run.duration == 20.0 and s.run.eval_window == (5.0, 20.0)
    assert s.privacy.scheme == "none" and s.agents[1].drive == "holonomic"
    with pytest.raises(ScenarioError, match=r"run\.duration: expected a positive number, got -3"):
        load_scenario(PAPER, ["run.duration=-3"])
    with pytest.raises(ScenarioError, match=r"--set agents\.9\.phase: 'agents' has 6 entries"):
        load_scenario(PAPER, ["agents.9.phase=1.0"])
    with pytest.raises(ScenarioError, match=r"expected dotted\.key=value"):
        apply_override({}, "no-equals-sign")


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "scenarios").glob("*.toml")))
def test_resolved_config_round_trips(tmp_path: Path, name: str) -> None:
    """Every shipped scenario's config.toml loads back to the same scenario (render and sweeps rely on it)."""
    s = load_scenario(ROOT / "scenarios" / name)
    path = tmp_path / "config.toml"
    path.write_text(s.to_toml())
    again = load_scenario(path)
    assert again == s


def test_defaults_fill_a_minimal_file(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(
        '[[agents]]\nname = "a"\nkind = "ugv"\ninitial_position = [0.0, 13.5]\n'
        '[graph]\nedges = [["leader", "a"]]\n'
    )
    s = load_scenario(path)
    assert s.run.duration == 100.0 and s.run.eval_window == (25.0, 100.0)
    assert s.agents[0].drive == "diff" and s.agents[0].input_limit == 15.0


def test_tapped_agents_and_attackers_are_checked() -> None:
    raw = paper_raw()
    raw.setdefault("privacy", {})["tapped"] = ["ugv4", "ghost"]
    _bad(raw, r"bad\.toml: privacy\.tapped: unknown agent\(s\) 'ghost'; agents are uav1, ugv2")
    raw["privacy"]["tapped"] = ["all"]
    assert parse_scenario(raw).privacy.tapped == tuple(a["name"] for a in raw["agents"])
    raw["privacy"]["attackers"] = ["naive", "psychic"]
    _bad(raw, r"bad\.toml: privacy\.attackers: expected a non-empty list of distinct values from 'naive'")
    raw = paper_raw()
    raw.setdefault("privacy", {})["eavesdrop"] = "ugv4"
    assert parse_scenario(raw).privacy.tapped == ("ugv4",)  # the Table I agent, by default


def test_a_shortened_run_has_its_eval_window_follow_the_default_rule() -> None:
    # --set run.duration=20 on a file whose window is [25, 100]: the README's example runs as printed
    s = load_scenario(PAPER, ["run.duration=20"])
    assert s.run.eval_window == (5.0, 20.0)
    assert len(s.notes) == 1
    assert "follows the default rule [min(25, duration / 4), duration] = [5, 20]" in s.notes[0]
    assert "notes" not in s.to_dict()
    assert load_scenario(PAPER, ["run.duration=60"]).run.eval_window == (15.0, 60.0)
    # a window that still fits, or one given with the duration, is kept, without a note
    assert load_scenario(PAPER, ["run.duration=100"]).notes == ()
    kept = load_scenario(PAPER, ["run.duration=20", "run.eval_window=[2.0,20.0]"])
    assert kept.run.eval_window == (2.0, 20.0) and kept.notes == ()
    # a window that does not fit the file's own duration is still refused, with the window to set
    raw = paper_raw()
    raw["run"]["duration"] = 20.0
    with pytest.raises(ScenarioError, match=r"set --set run\.eval_window=\[5,20\] \(the default rule"):
        parse_scenario(raw)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("observer.gain=1e300", r"observer\.gain: expected a number of magnitude at most 1e\+09, got 1e\+300"),
        ("controller.sensing_radius=1e300", r"controller\.sensing_radius: expected a number of magnitude"),
        ("controller.lqr_input_weight=1e-300", r"lqr_input_weight: expected a positive number of at least 1e-09"),
        ("run.seed=-1", r"run\.seed: expected an integer >= 0, got -1"),
        ("run.duration=1e8", r"run\.duration: 100000000\.0 s is 1e\+10 control steps of 0\.01 s; at most 2000000"),
    ],
)
def test_magnitudes_that_only_overflow_are_refused(override: str, message: str) -> None:
    # each of these used to validate and then hang in ProxSuite or crash with a traceback (issue 13)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(PAPER, [override, "run.eval_window=[0.0,1.0]"])


def test_obstacles_that_start_inside_an_agent_or_exceed_the_arena_are_refused(
    capsys: pytest.CaptureFixture,
) -> None:
    from hmas_mj.cli.main import main
    from hmas_mj.sim.scene import build_scene

    crossing = ROOT / "scenarios" / "obstacle_low_speed_crossing.toml"
    at_uav1 = ['obstacles.0.motion={kind = "static", position = [1.0, 12.5]}']  # where uav1 starts
    with pytest.raises(ScenarioError, match=r"obstacle 'intruder' starts 0\.00 m from uav1, inside their"):
        build_scene(load_scenario(crossing, at_uav1))
    assert main(["validate", str(crossing), "--set", at_uav1[0]]) == 2
    assert "starts 0.00 m from uav1" in capsys.readouterr().err
    build_scene(load_scenario(crossing, [*at_uav1, "obstacles.0.start_inside=true"]))  # on purpose: allowed
    with pytest.raises(ScenarioError, match=r"obstacle 'intruder': radius 500 m is larger than the arena"):
        build_scene(load_scenario(crossing, ["obstacles.0.radius=500"]))
    build_scene(load_scenario(crossing))  # the shipped file itself is fine


_NYQUIST = r"is at or above the Nyquist frequency of the control step, pi / run\.control_dt = 314\.2 rad/s"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["formation.omega=400"], r"formation\.omega: 400 rad/s " + _NYQUIST),
        (
            ["leader.omega=400", "leader.initial_state=[0.0,10.0,4e3,0.0]"],
            r"leader\.omega: 400 rad/s " + _NYQUIST,
        ),
        (["controller.clf_rate=101"], r"controller\.clf_rate: 101 1/s .* 1 / run\.control_dt = 100 1/s"),
    ],
)
def test_rates_the_control_step_cannot_represent_are_refused(overrides: list[str], message: str) -> None:
    # formation.omega = 1e9 used to reach scipy's Riccati solver and end in a traceback; clf_rate = 1e9
    # made every QP so badly scaled that ProxSuite took ~30000 iterations a solve (hours for 100 s)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(PAPER, overrides)
    load_scenario(PAPER, ["formation.omega=314", "controller.clf_rate=100"])  # just inside: accepted


_ARENA = r"the arena \(half-size 80 m"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("formation.radius=71", r"formation\.radius = 71 m on leader\.radius = 10 m puts uav1's reference up "
         r"to 81 m from the centre, outside " + _ARENA),
        ("agents.2.formation_radius=75", r"agents\[2\]\.formation_radius = 75 m"),
        ("agents.0.initial_position=[81.0,0.0]", r"agents\[0\]\.initial_position \[81\.0, 0\.0\] is outside"),
        ("observer.initial_error_std=[81.0,0.05]", r"initial_error_std = \[81\.0, 0\.05\] is larger than "),
        ("privacy.amplitude=[0.87,1e9]", r"privacy\.amplitude = \[0\.87, 1000000000\.0\] is larger than "),
        ("controller.barrier_buffer=2.62", r"agents 'uav1' and 'uav3' start 4\.61 m apart, inside their "
         r"barrier 4\.62 m .*controller\.barrier_buffer = 2\.62 m"),
    ],
)
def test_geometry_leaving_the_arena_or_starting_in_a_barrier_is_refused(override: str, message: str) -> None:
    from hmas_mj.sim.scene import build_scene

    sc = load_scenario(PAPER, [override])  # each parses: the limits come from the compiled arena and extents
    with pytest.raises(ScenarioError, match=message):
        build_scene(sc)


def test_validate_runs_the_design_and_refuses_masks_that_vanish(capsys: pytest.CaptureFixture) -> None:
    from hmas_mj.cli.main import main

    ipp = ["--set", "privacy.scheme='ipp'"]
    assert main(["validate", str(PAPER), *ipp, "--set", "privacy.sharpness=1e9"]) == 2  # peak exp(-4e9) = 0
    err = capsys.readouterr().err
    assert "privacy.sharpness = 1e+09 gives masks whose peak exp(-4 sharpness) = 0 is below 1e-12" in err
    assert "Traceback" not in err
    assert main(["validate", str(PAPER), *ipp, "--set", "privacy.sharpness=6.9"]) == 0


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def test_a_scenario_file_can_build_on_a_base() -> None:
    paper = _flat(load_scenario(PAPER).to_dict())
    table1 = _flat(load_scenario(PAPER.parent / "privacy_agent4.toml").to_dict())
    changed = {k for k in paper.keys() | table1.keys() if paper.get(k) != table1.get(k)}
    assert changed == {"run.name", "run.eval_window", "privacy.eavesdrop", "privacy.tapped"}
    assert table1["privacy.tapped"] == ["ugv4"] and table1["run.eval_window"] == [25.0, 75.0]


def test_bases_chain_merge_tables_and_replace_arrays_and_loops_are_refused(tmp_path: Path) -> None:
    a = f'base = "{PAPER}"\n[run]\nseed = 7\n[controller]\nweights = [2.0, 500.0]\n'
    (tmp_path / "a.toml").write_text(a)
    (tmp_path / "b.toml").write_text(
        'base = "a.toml"\n[run]\nname = "b"\n[[agents]]\nname = "solo"\nkind = "uav"\n'
        "initial_position = [0.0, 13.5]\n[graph]\nedges = [[\"leader\", \"solo\"]]\n"
    )
    b = load_scenario(tmp_path / "b.toml")
    assert (b.run.seed, b.run.name, b.run.duration) == (7, "b", 100.0)  # tables merge key by key
    assert b.controller.weights == (2.0, 500.0) and b.controller.kind == "qp"
    assert b.agent_names == ("solo",)  # an array of tables replaces the base's whole
    (tmp_path / "c.toml").write_text('base = "d.toml"\n')
    (tmp_path / "d.toml").write_text('base = "c.toml"\n')
    with pytest.raises(ScenarioError, match=r"base: 'c\.toml' includes itself"):
        load_scenario(tmp_path / "c.toml")
    (tmp_path / "e.toml").write_text('base = "missing.toml"\n')
    with pytest.raises(ScenarioError, match=r"e\.toml: base 'missing\.toml': .*missing\.toml: scenario file"):
        load_scenario(tmp_path / "e.toml")
    (tmp_path / "f.toml").write_text("base = 3\n")
    with pytest.raises(ScenarioError, match=r"f\.toml: base: expected the file name of a scenario, got 3"):
        load_scenario(tmp_path / "f.toml")
    raw = paper_raw()
    raw["base"] = "paper_formation.toml"
    with pytest.raises(ScenarioError, match=r"base: a file's base is read by load_scenario"):
        parse_scenario(raw)


def test_auto_weights_follow_the_objective_and_a_bad_pair_is_named(tmp_path: Path) -> None:
    """'auto' picks the CLF slack weight per objective: the paper's 1e3 for its own objective, 10 under
    the filter objective (1e3 there makes a blocked agent's input chatter)."""
    def weights(extra: str) -> tuple[float, float]:
        (tmp_path / "w.toml").write_text(f'base = "{PAPER}"\n[controller]\n{extra}\n')
        return load_scenario(tmp_path / "w.toml").controller.weights

    assert weights('objective = "filter"') == (1.0, 10.0)
    assert weights('objective = "paper"') == (1.0, 1000.0)
    assert weights('objective = "paper"\nweights = [2.0, 3.0]') == (2.0, 3.0)
    with pytest.raises(ScenarioError, match=r'w\.toml: controller\.weights: expected "auto" or a list of 2'):
        weights("weights = [1.0, -1.0]")


def test_a_reverse_yaw_limit_without_yaw_rows_is_said() -> None:
    on = "controller.yaw_rate_reverse_speed=0.2"
    assert load_scenario(PAPER, [on]).notes == ()
    for off in ("controller.yaw_rate_max=0", "controller.wheel_torque_rows=false"):
        (note,) = load_scenario(PAPER, [on, off]).notes
        assert "yaw_rate_reverse_speed has no effect" in note
