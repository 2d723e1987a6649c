"""The falsifier (hmas_mj.experiments.falsify): the search finds a collision where one exists, every run it
counts is inside the envelope, its folder resumes to the same search, and the worst case reruns alone."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import minimal_raw
from hmas_mj.experiments.falsify import PARAMS, FalsifyError, Request, candidate, falsify, parse_bounds

UGV = [
    {"name": "g", "kind": "ugv", "drive": "holonomic", "initial_position": [0.0, 13.5], "input_limit": 2.0}
]


def _scenario(tmp_path: Path, **controller: object) -> Path:
    import tomli_w

    raw = minimal_raw(UGV, run={"name": "toy", "duration": 30.0, "eval_window": [0.0, 30.0]},
                      controller=controller, output={"rrd": False, "figures": False})  # fmt: skip
    path = tmp_path / "toy.toml"
    path.write_text(tomli_w.dumps(raw))
    return path


def test_a_candidate_is_the_encounter_it_names_with_its_turn(tmp_path: Path) -> None:
    """x in [0, 1]^d maps onto the bounds; the obstacle passes the target's reference ``miss`` aside at
    ``time`` on the encounter line, and before ``time - turn_before`` it came from a heading
    ``turn_angle`` off that line, at the same speed."""
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.obstacles import motion_state

    base = load_scenario(_scenario(tmp_path))
    bounds = parse_bounds(["time=10,20"], base.run.duration)
    req = Request("toy", "", (), bounds, 0, 4, None, "ground", 1.0, None, 5.0)
    x = np.array([0.3, 0.5, 0.25, 0.75, 0.5, 0.5, 0.75, 0.1])  # PARAMS order
    sc, p = candidate(base, req, x)
    assert list(p) == list(PARAMS) and p["speed"] == pytest.approx(2.75) and p["angle"] == pytest.approx(90.0)
    assert p["miss"] == pytest.approx(1.0) and p["time"] == pytest.approx(15.0)
    assert p["turn_angle"] == pytest.approx(45.0) and sc.run.duration == 20.0
    m = sc.obstacles[0].motion
    ref = load_scenario(_scenario(tmp_path))  # the same encounter as a straight line
    line = dict(
        kind="encounter", target="g", speed=p["speed"], angle=p["angle"], miss=p["miss"], time=p["time"]
    )
    from hmas_mj.loading import parse_scenario

    raw = ref.to_dict()
    raw["obstacles"] = [{"name": "o", "layer": "ground", "radius": 1.0, "motion": line}]
    straight = parse_scenario(raw).obstacles[0].motion
    t_turn = p["time"] - p["turn_before"]
    for t in (t_turn + 0.1, p["time"], p["time"] + 3.0):  # on the line after the turn
        np.testing.assert_allclose(motion_state(m, t)[0], motion_state(straight, t)[0], atol=1e-9)
    v_before, v_after = motion_state(m, t_turn - 0.1)[1], motion_state(m, t_turn + 0.1)[1]
    cos = v_before @ v_after / np.linalg.norm(v_before) / np.linalg.norm(v_after)
    assert np.degrees(np.arccos(cos)) == pytest.approx(45.0) and np.linalg.norm(v_before) == pytest.approx(
        2.75
    )


@pytest.mark.slow
def test_the_search_finds_a_collision_of_the_unfiltered_tracker_and_resumes(tmp_path: Path) -> None:
    """controller.kind = nominal has no barrier: within 8 runs the search finds an encounter inside the
    envelope that collides. Every run it made was inside the envelope; a search stopped at 4 runs and
    resumed to 8 equals one run straight to 8; the worst case's file reruns alone to the same margin."""
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    path = _scenario(tmp_path, kind="nominal")
    args = dict(bounds=["time=10,20"], popsize=4, workers=1, tail=4.0)
    full = falsify(path, tmp_path / "full", 8, **args)
    assert full.runs == 8 and full.worst is not None and full.worst["margin"] < -0.5
    ran = [r for r in full.evaluations if r["ran"]]
    assert all(r["verdict"] == "inside" == r["run_verdict"] for r in ran)
    first = falsify(path, tmp_path / "split", 4, **args)
    assert first.runs == 4
    again = falsify(path, tmp_path / "split", 8, **args)
    key = [(r["evaluation"], r["verdict"], r.get("margin")) for r in full.evaluations]
    assert [(r["evaluation"], r["verdict"], r.get("margin")) for r in again.evaluations] == key
    worst = tmp_path / "full" / "worst.toml"
    tomllib.loads(worst.read_text())
    rerun = compute_metrics(Simulation(load_scenario(worst, ["output.rrd=false"])).run())
    assert rerun["worst_safety_margin"] == full.worst["margin"]
    table = (tmp_path / "full" / "progress.csv").read_text().splitlines()
    assert len(table) == 9 and float(table[-1].split(",")[-1]) == full.worst["margin"]
    assert (tmp_path / "full" / "progress.png").stat().st_size > 0


def test_bad_requests_are_refused_before_anything_is_written(tmp_path: Path) -> None:
    path = _scenario(tmp_path)
    with pytest.raises(FalsifyError, match="unknown parameter 'sped'"):
        falsify(path, tmp_path / "a", 4, bounds=["sped=1,2"])
    with pytest.raises(FalsifyError, match=r"--bound time: the closest approach must fall inside the run"):
        falsify(path, tmp_path / "b", 4, bounds=["time=10,40"])
    with pytest.raises(FalsifyError, match="--target 'nobody'"):
        falsify(path, tmp_path / "c", 4, target="nobody")
    assert not any((tmp_path / d).exists() for d in "abc")
    falsify(path, tmp_path / "d", 1, bounds=["time=10,20"], popsize=2, workers=1, tail=2.0)
    with pytest.raises(FalsifyError, match="holds another falsification"):
        falsify(path, tmp_path / "d", 1, bounds=["time=11,20"], popsize=2, workers=1, tail=2.0)
    assert json.loads((tmp_path / "d" / "falsify.json").read_text())["bounds"]["time"] == [10.0, 20.0]
