"""Shared helpers: headless GL, the paper scenario, and small scenarios built in code."""

from __future__ import annotations

import copy
import os
import tomllib
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from hmas_mj.config.scenario import Scenario, parse_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_formation.toml"


def paper_raw() -> dict[str, Any]:
    """The paper scenario as raw TOML data (a fresh copy each call)."""
    return tomllib.loads(PAPER.read_text())


def minimal_raw(agents: list[dict[str, Any]] | None = None, **sections: Any) -> dict[str, Any]:
    """A small valid scenario: by default one UAV and one UGV pinned by the leader."""
    agents = agents or [
        {"name": "uav1", "kind": "uav", "initial_position": [0.0, 13.5]},
        {"name": "ugv1", "kind": "ugv", "initial_position": [0.0, 13.5]},
    ]
    names = [a["name"] for a in agents]
    edges = [["leader", n] for n in names]
    edges += [[a, b] for a in names for b in names if a != b]
    raw: dict[str, Any] = {
        "run": {"name": "test", "duration": 2.0, "eval_window": [0.0, 2.0]},
        "agents": copy.deepcopy(agents),
        "graph": {"edges": edges},
    }
    for key, value in sections.items():
        raw.setdefault(key, {})
        if isinstance(value, dict):
            raw[key].update(value)
        else:
            raw[key] = value
    return raw


def default_sigint() -> None:
    """``preexec_fn`` for a child that must see Ctrl-C: a shell's background job inherits SIGINT ignored,
    and Python then installs no KeyboardInterrupt handler (CI started in the background would fail)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def make_scenario(agents: list[dict[str, Any]] | None = None, **sections: Any) -> Scenario:
    return parse_scenario(minimal_raw(agents, **sections), source="test")


@pytest.fixture
def paper_path() -> Path:
    return PAPER
