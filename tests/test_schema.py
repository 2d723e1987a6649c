"""The scenario schema is written once (the section dataclasses' fields): the reference page, the loader's
tables and `validate --print` are read from it, and config/ is a leaf (tests/test_layers.py)."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from conftest import PAPER, ROOT
from hmas_mj.config import reference
from hmas_mj.config.loading import read_scenario
from hmas_mj.config.scenario import SECTIONS, fields_of, validate
from hmas_mj.errors import ScenarioError
from hmas_mj.loading import load_scenario

PAGE = ROOT / "docs" / "scenario_reference.md"


def test_the_reference_page_is_what_the_schema_gives() -> None:
    """A key added, removed or re-documented without regenerating the page fails here."""
    assert PAGE.read_text() == reference.render(), (
        "docs/scenario_reference.md is stale: python -m hmas_mj.config.reference --write docs/scenario_reference.md"
    )


def test_every_key_is_documented_and_on_the_page() -> None:
    page = PAGE.read_text()
    for path in SECTIONS:
        kinds = ("static", "line", "waypoints", "circle", "encounter") if path == "obstacles.motion" else (None,)
        for kind in kinds:
            for name, f in fields_of(path, kind).items():
                if name == "kind" and kind is not None:
                    continue
                assert f.doc, f"{path}.{name} has no doc"
                assert f"| `{name}` |" in page, f"{path}.{name} is not on the reference page"


def test_each_default_is_what_a_file_without_the_key_gets() -> None:
    """The defaults the loader fills in are the dataclass defaults (one source): a paper scenario with its
    [sensing] and [comms] removed gets every such field at the declared default."""
    raw = tomllib.loads(PAPER.read_text())
    raw.pop("sensing", None)
    raw.pop("comms", None)
    sc = validate(raw, "paper")
    for section in ("sensing", "comms"):
        got = getattr(sc, section)
        for f in dataclasses.fields(type(got)):
            assert getattr(got, f.name) == f.default, (section, f.name)


def test_print_round_trips_through_the_schema(tmp_path) -> None:
    """`validate --print` (Scenario.to_toml) gives a file that validates to the same scenario, encounters
    drawn included: every key it writes is one the schema accepts."""
    sc = load_scenario(ROOT / "scenarios" / "encounter_campaign.toml", ["run.seed=7"])
    path = tmp_path / "again.toml"
    path.write_text(sc.to_toml())
    again = load_scenario(path)
    assert again == sc


def test_config_alone_leaves_encounters_undrawn() -> None:
    """config/ validates without the reference trajectory: the draw is the scene's (hmas_mj.sim.encounters)."""
    written = read_scenario(ROOT / "scenarios" / "encounter_campaign.toml", ["run.seed=7"])
    assert written.encounters is not None and not written.resolved
    drawn = load_scenario(ROOT / "scenarios" / "encounter_campaign.toml", ["run.seed=7"])
    assert drawn.encounters is None and drawn.resolved and len(drawn.obstacles) >= 1
    assert all(o.motion.start is not None for o in drawn.obstacles)


def test_an_encounter_target_is_checked_by_the_config() -> None:
    raw = tomllib.loads(PAPER.read_text())
    raw["obstacles"] = [{"name": "o", "layer": "both", "radius": 1.0,
                         "motion": {"kind": "encounter", "target": "ghost", "speed": 2.0, "angle": 90.0, "time": 40.0}}]  # fmt: skip
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.motion\.target: unknown agent 'ghost'"):
        validate(raw, "x.toml")
