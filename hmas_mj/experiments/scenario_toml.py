"""Compact TOML for scenario data (what ``hmas-mj generate`` writes): a table per section, arrays on one
line, long lists of pairs a few a line; checked to read back as the data given."""

from __future__ import annotations

import re
import tomllib
from typing import Any

import tomli_w

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
_PAIRS_PER_LINE = 4  # graph edges written per line


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else tomli_w.dumps({k: 0}).partition(" = ")[0]


def _value(v: Any) -> str:
    """One TOML value on one line (tomli_w spells the scalars; it writes every array over many lines)."""
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return tomli_w.dumps({"v": v}).partition(" = ")[2].rstrip("\n")


def _is_pair_list(v: Any) -> bool:
    return isinstance(v, list) and len(v) > _PAIRS_PER_LINE and all(isinstance(x, list) for x in v)


def to_toml(raw: dict[str, Any]) -> str:
    """Compact TOML for scenario data: a table per section, ``[[agents]]`` tables, arrays on one line
    (long lists of pairs, the graph's edges, a few pairs a line). Checked to read back as ``raw``."""
    lines: list[str] = []
    for name, section in raw.items():
        if isinstance(section, list) and all(isinstance(x, dict) for x in section):
            for item in section:
                lines += [f"[[{_key(name)}]]", *(f"{_key(k)} = {_value(v)}" for k, v in item.items()), ""]
            continue
        if not isinstance(section, dict):
            raise TypeError(f"{name}: expected a table or a list of tables, got {type(section).__name__}")
        lines.append(f"[{_key(name)}]")
        for k, v in section.items():
            if _is_pair_list(v):
                lines.append(f"{_key(k)} = [")
                for i in range(0, len(v), _PAIRS_PER_LINE):
                    lines.append("  " + ", ".join(_value(x) for x in v[i : i + _PAIRS_PER_LINE]) + ",")
                lines.append("]")
            else:
                lines.append(f"{_key(k)} = {_value(v)}")
        lines.append("")
    text = "\n".join(lines)
    if tomllib.loads(text) != raw:
        raise ValueError("to_toml: the TOML written does not read back as the data given")
    return text
