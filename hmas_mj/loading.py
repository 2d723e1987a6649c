"""The public way in: a scenario file (or its data) to a validated scenario whose encounters are drawn,
ready for :class:`hmas_mj.Simulation`. Validation is :mod:`hmas_mj.config`'s; the draw is the scene's
(:func:`hmas_mj.sim.encounters.resolve_encounters`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hmas_mj.config.loading import read_scenario
from hmas_mj.config.scenario import Scenario, validate
from hmas_mj.sim.encounters import resolve_encounters


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """:func:`hmas_mj.config.loading.read_scenario` (a file, its ``base`` and ``--set`` ``overrides``,
    validated; a ScenarioError names the file and the key), with its encounters drawn."""
    return resolve_encounters(read_scenario(path, overrides))


def parse_scenario(raw: Mapping[str, Any], source: str = "<memory>") -> Scenario:
    """Validate raw scenario data (as read from TOML, without ``base``) and draw its encounters."""
    return resolve_encounters(validate(raw, source))
