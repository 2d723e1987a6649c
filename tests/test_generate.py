"""hmas_mj.experiments.generate: layered-ring teams, their graph, obstacles, the committed swarm files and the command."""

from __future__ import annotations

import argparse
import math
import shlex
from collections import deque
from pathlib import Path
from typing import Any

import pytest

from conftest import ROOT
from hmas_mj.config.scenario import LEADER, Scenario
from hmas_mj.errors import ScenarioError
from hmas_mj.experiments import generate as gen
from hmas_mj.loading import load_scenario, parse_scenario
from hmas_mj.sim.runner import Simulation

SWARMS = {"swarm_16": (8, 8), "swarm_64": (32, 32), "swarm_256": (128, 128)}
SIZES = [(8, 8), (32, 32), (128, 128), (5, 0), (0, 7), (3, 20)]


def _scenario(uavs: int, ugvs: int, **kw: Any) -> Scenario:
    return parse_scenario(gen.generate(uavs, ugvs, **kw), source=f"generate({uavs}, {ugvs})")


def _reachable(edges: list[list[str]]) -> set[str]:
    out: dict[str, list[str]] = {}
    for a, b in edges:
        out.setdefault(a, []).append(b)
    seen, queue = {LEADER}, deque([LEADER])
    while queue:
        for b in out.get(queue.popleft(), []):
            if b not in seen:
                seen.add(b)
                queue.append(b)
    return seen


def _reference0(sc: Scenario, i: int) -> tuple[float, float]:
    a = sc.agents[i]
    x0, y0 = sc.leader.initial_state[:2]
    r = sc.formation_radius(a)
    return x0 + r * math.sin(a.phase), y0 + r * math.cos(a.phase)


def _centre_distance(o: Any, b: float, w: float, t: float) -> float:
    """[m] from obstacle o to the leader (the formation's centre) at time t."""
    m = o.motion
    return math.dist(
        (m.start[0] + m.velocity[0] * t, m.start[1] + m.velocity[1] * t),
        (b * math.sin(w * t), b * math.cos(w * t)),
    )


def _close(a: Any, b: Any, path: str = "") -> None:
    """Equal data, floats to 1e-9 (the files hold what generate() gives, up to the last digits)."""
    assert type(a) is type(b), f"{path}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        assert list(a) == list(b), f"{path}: keys {list(a)} vs {list(b)}"
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), f"{path}: {len(a)} vs {len(b)} entries"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), f"{path}: {a} vs {b}"
    else:
        assert a == b, f"{path}: {a!r} vs {b!r}"


def _args(tmp_path: Path, **kw: Any) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    gen.add_parser(parser.add_subparsers(dest="command"))
    words = ["generate", "--uavs", "2", "--ugvs", "2", "--out", str(tmp_path / "team.toml")]
    for k, v in kw.items():
        words += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return parser.parse_args(words)


# ---- layout ------------------------------------------------------------------------------------------


def test_ring_capacities_are_the_densest_with_chords_at_least_the_spacing():
    caps = [gen.ring_capacity(k, 5.0) for k in range(7)]
    assert caps == [6, 12, 18, 25, 31, 37, 43]
    for k, c in enumerate(caps):
        r = (k + 1) * 5.0
        assert 2 * r * math.sin(math.pi / c) >= 5.0 - 1e-9
        assert 2 * r * math.sin(math.pi / (c + 1)) < 5.0


@pytest.mark.parametrize("n", [1, 2, 6, 7, 8, 18, 19, 32, 128, 200])
def test_ring_counts_fill_the_fewest_rings_evenly(n):
    counts = gen.ring_counts(n, 5.0)
    caps = [gen.ring_capacity(k, 5.0) for k in range(len(counts))]
    assert sum(counts) == n
    assert all(0 < c <= cap for c, cap in zip(counts, caps, strict=True))
    assert sum(caps[:-1]) < n <= sum(caps)  # no ring more than needed


@pytest.mark.parametrize("uavs, ugvs", SIZES)
def test_generated_team_validates_with_the_right_counts_and_kinds(uavs, ugvs):
    sc = _scenario(uavs, ugvs)
    kinds = [a.kind for a in sc.agents]
    assert kinds == ["uav"] * uavs + ["ugv"] * ugvs
    assert sc.agent_names == tuple(
        [f"uav{i + 1}" for i in range(uavs)] + [f"ugv{i + 1}" for i in range(ugvs)]
    )
    assert all(a.drive == "diff" for a in sc.agents if a.kind == "ugv")
    assert sc.run.name == f"swarm_{uavs + ugvs}"
    assert (sc.output.rrd, sc.output.figures, sc.output.video) == (False, False, False)
    assert sc.observer.kind == "distributed" and sc.privacy.scheme == "periodic"
    assert sc.privacy.scales is None


@pytest.mark.parametrize("uavs, ugvs", SIZES)
def test_references_keep_the_spacing_and_initial_positions_the_safe_distance(uavs, ugvs):
    sc = _scenario(uavs, ugvs)
    s, D = gen.SPACING, sc.controller.safe_distance_agents
    refs = [_reference0(sc, i) for i in range(len(sc.agents))]
    for i, a in enumerate(sc.agents):
        d_ref = math.dist(refs[i], a.initial_position)
        assert 0.0 < d_ref <= gen.OFFSET_FRACTION * (s - D) + 1e-3  # near, not at, the reference
        for j in range(i):
            if sc.agents[j].kind != a.kind:
                continue
            assert math.dist(refs[i], refs[j]) >= s - 1e-9, (a.name, sc.agents[j].name)
            assert math.dist(a.initial_position, sc.agents[j].initial_position) >= 0.8 * s + 0.2 * D - 1e-3


def test_motion_stays_well_inside_the_input_limits():
    for (uavs, ugvs), (b, w) in zip(
        SWARMS.values(), [(10.0, 0.07), (15.0, 0.05), (30.0, 0.025)], strict=True
    ):
        sc = _scenario(uavs, ugvs)
        assert (sc.leader.radius, sc.leader.omega, sc.formation.omega) == (b, w, w)
        R = max(sc.formation_radius(a) for a in sc.agents)
        assert w * (sc.leader.radius + R) <= gen.MAX_SPEED + 1e-9  # fastest reference speed [m/s]
        assert w * w * (sc.leader.radius + R) < 0.2  # its acceleration [m/s^2], a UGV gives ~2.7


# ---- graph -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("uavs, ugvs", SIZES)
def test_every_agent_is_reachable_from_the_leader(uavs, ugvs):
    raw = gen.generate(uavs, ugvs)
    names = {a["name"] for a in raw["agents"]}
    assert _reachable(raw["graph"]["edges"]) == names | {LEADER}


def test_edges_grow_linearly_with_the_team():
    for uavs, ugvs in SWARMS.values():
        raw = gen.generate(uavs, ugvs)
        edges = raw["graph"]["edges"]
        n = uavs + ugvs
        assert len(edges) <= 3 * n + 6
        assert sum(e[0] == LEADER for e in edges) <= 4
        receives: dict[str, int] = {}
        for _, b in edges:
            receives[b] = receives.get(b, 0) + 1
        assert max(receives.values()) <= 4 and min(receives.values()) >= 1


# ---- obstacles ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("uavs, ugvs", SIZES)
def test_obstacles_start_outside_the_team_and_cross_it(uavs, ugvs):
    sc = _scenario(uavs, ugvs)
    n = uavs + ugvs
    assert len(sc.obstacles) == max(1, n // 32)
    lo, hi = gen.OBSTACLE_SPEEDS
    leader0 = sc.leader.initial_state[:2]
    R = max(sc.formation_radius(a) for a in sc.agents)
    b, w = sc.leader.radius, sc.leader.omega
    for o in sc.obstacles:
        assert o.motion.kind == "line"
        assert o.layer in (("both", "ground", "air") if uavs and ugvs else ("air",) if uavs else ("ground",))
        v = o.motion.velocity
        assert lo - 0.01 <= math.hypot(*v) <= hi + 0.01
        clear = o.radius + sc.controller.obstacle_margin + gen.EXTENT_BOUND
        assert math.dist(o.motion.start, leader0) >= R + clear + gen.OBSTACLE_START_GAP - 1e-6
        for a in sc.agents:
            assert math.dist(o.motion.start, a.initial_position) > clear + gen.OBSTACLE_START_GAP - 0.5
        t_c = min(range(int(sc.run.duration) + 1), key=lambda t: _centre_distance(o, b, w, t))
        rel = math.hypot(v[0] - b * w * math.cos(w * t_c), v[1] + b * w * math.sin(w * t_c))
        assert rel >= lo - 0.05  # through the team, not drifting along with it
        # Its closest approach to the formation's centre lies inside the outer ring, during the run.
        closest = min(_centre_distance(o, b, w, 0.1 * k) for k in range(int(sc.run.duration * 10) + 1))
        assert closest < 0.5 * R + 0.2


def test_obstacle_count_option_and_short_runs():
    assert "obstacles" not in gen.generate(4, 4, obstacles=0)
    assert len(gen.generate(4, 4, obstacles=3)["obstacles"]) == 3
    with pytest.raises(ScenarioError, match=r"duration: in 5 s an obstacle .* obstacles = 0"):
        gen.generate(4, 4, duration=5.0)
    assert _scenario(4, 4, duration=5.0, obstacles=0).run.duration == 5.0


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"uavs": -1, "ugvs": 2}, r"uavs: expected a whole number >= 0, got -1"),
        ({"uavs": 0, "ugvs": 0}, r"at least one agent"),
        ({"uavs": 2, "ugvs": 2, "obstacles": -1}, r"obstacles: expected a whole number >= 0"),
        ({"uavs": 2, "ugvs": 2, "spacing": 2.0}, r"spacing: 2.0 m must exceed .*safe_distance_agents"),
        ({"uavs": 0, "ugvs": 400}, r"ugvs: .* past the arena floor"),
    ],
)
def test_bad_input_raises_a_clear_error(kw, message):
    with pytest.raises(ScenarioError, match=message):
        gen.generate(kw.pop("uavs"), kw.pop("ugvs"), **kw)


# ---- files -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SWARMS)
def test_committed_swarm_files_are_what_the_generator_makes(name):
    path = ROOT / "scenarios" / f"{name}.toml"
    uavs, ugvs = SWARMS[name]
    command = f"hmas-mj generate --uavs {uavs} --ugvs {ugvs} --out scenarios/{name}.toml"
    assert command in path.read_text().splitlines()[0]
    _close(gen.read_scenario_data(path), gen.generate(uavs, ugvs), name)
    assert len(load_scenario(path).agents) == uavs + ugvs


def test_write_scenario_round_trips_and_rejects_invalid_data(tmp_path):
    raw = gen.generate(3, 3, name="small")
    path = gen.write_scenario(raw, tmp_path / "sub" / "small.toml", header="line one\nline two")
    text = path.read_text()
    assert text.startswith("# line one\n# line two\n")
    assert gen.read_scenario_data(path) == raw
    assert load_scenario(path).run.name == "small"
    raw["agents"][1]["initial_position"] = raw["agents"][0]["initial_position"]
    bad = tmp_path / "bad.toml"
    with pytest.raises(ScenarioError, match=rf"{bad}: the generated scenario does not validate: agents\[1\]"):
        gen.write_scenario(raw, bad)
    assert list(tmp_path.iterdir()) == [tmp_path / "sub"]  # nothing left behind, no temporary file


def test_command_writes_the_file_with_its_command_line(tmp_path, capsys):
    args = _args(tmp_path, seed=3, obstacles=2)
    assert gen.command(args) == 0
    out = capsys.readouterr().out
    path = tmp_path / "team.toml"
    assert out.startswith(f"{path}: 2 UAVs on 1 rings") and "2 obstacles" in out
    first = path.read_text().splitlines()[0]
    cmd = first.split("`")[1]
    assert cmd == shlex.join(
        [
            "hmas-mj",
            "generate",
            "--uavs",
            "2",
            "--ugvs",
            "2",
            "--out",
            str(path),
            "--seed",
            "3",
            "--obstacles",
            "2",
        ]
    )
    assert gen.read_scenario_data(path) == gen.generate(2, 2, seed=3, obstacles=2)
    assert load_scenario(path).run.seed == 3


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"uavs": -2}, "uavs: expected a whole number >= 0, got -2"),
        ({"uavs": 0, "ugvs": 0}, "a team needs at least one agent"),
        ({"duration": 0.005, "obstacles": 0}, "run.duration: 0.005 s is not a whole number"),
    ],
)
def test_command_rejects_bad_input_and_writes_nothing(tmp_path, capsys, kw, message):
    args = _args(tmp_path)
    for k, v in kw.items():
        setattr(args, k, v)
    assert gen.command(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("hmas-mj generate: error: ") and message in err
    assert list(tmp_path.iterdir()) == []


def test_command_keeps_an_existing_file_unless_forced(tmp_path, capsys):
    path = tmp_path / "team.toml"
    path.write_text("keep me")
    assert gen.command(_args(tmp_path)) == 2
    assert "file exists; pass --force" in capsys.readouterr().err
    assert path.read_text() == "keep me"
    assert gen.command(_args(tmp_path, force=True)) == 0
    assert load_scenario(path).agents[0].name == "uav1"


# ---- a short run -------------------------------------------------------------------------------------


def test_swarm_16_runs_one_second():
    sc = load_scenario(
        ROOT / "scenarios" / "swarm_16.toml", ["run.duration=1.0", "run.eval_window=[0.0,1.0]"]
    )
    result = Simulation(sc).run()
    assert result.completed, result.error
    tr = result.trajectory
    assert tr.steps == 100
