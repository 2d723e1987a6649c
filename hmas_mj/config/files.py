"""Where the shipped MJCF models and scenario files are: inside the installed package (the wheel
force-includes them as ``hmas_mj/models`` and ``hmas_mj/scenarios``) or beside it in a source checkout."""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent.parent


def _shipped(name: str) -> Path:
    inside = _PACKAGE / name
    return inside if inside.is_dir() else _PACKAGE.parent / name


MODELS_DIR = _shipped("models")
SCENARIOS_DIR = _shipped("scenarios")
