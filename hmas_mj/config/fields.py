"""The scenario schema's one source: each key is a dataclass field declared with :func:`key`, which holds its
check, its default and its documentation. The tables the loader validates against, the generated scenario
reference (``docs/scenario_reference.md``) and the fuzz test's key list are all read from these fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hmas_mj.config.checks import Check, CheckError, show
from hmas_mj.errors import ScenarioError

#: the default of a key that must be given
REQUIRED: Any = dataclasses.MISSING


def key(check: Check, default: Any = REQUIRED, doc: str = "", kinds: Mapping[str, bool] | None = None) -> Any:
    """A scenario key: a dataclass field whose metadata holds its ``check`` (raw TOML value -> value or
    :class:`CheckError`), its ``default`` (:data:`REQUIRED`: none) and its ``doc`` (units first, in
    brackets). ``kinds`` (obstacle motions only): the motion kinds the key belongs to, each mapped to
    whether it is required there."""
    meta = {"check": check, "doc": doc, "kinds": dict(kinds or {})}
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    if isinstance(default, dict):  # a table (a plug-in's parameters): each instance gets its own copy
        return dataclasses.field(default_factory=lambda: dict(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True)
class Field:
    """One key of a table as the loader sees it."""

    check: Check
    default: Any = REQUIRED
    doc: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


def table(cls: type, kind: str | None = None) -> dict[str, Field]:
    """The keys of a section's dataclass, in declaration order (with ``kind``: the keys of that obstacle
    motion kind, with that kind's required ones)."""
    out = {}
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if "check" not in meta:
            continue  # not a key of the file (filled in by the loader)
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if kind is not None and meta["kinds"]:
            if kind not in meta["kinds"]:
                continue
            default = REQUIRED if meta["kinds"][kind] else default
        out[f.name] = Field(meta["check"], default, meta["doc"])
    return out


def section(raw: Any, path: str, fields: Mapping[str, Field]) -> dict[str, Any]:
    """Validate one table against its fields: unknown keys, missing keys and bad values raise."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: expected a table, got {show(raw)}")
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ScenarioError(f"{join(path, unknown[0])}: unknown key; allowed keys are {', '.join(fields)}")
    out: dict[str, Any] = {}
    for name, spec in fields.items():
        where = join(path, name)
        if name not in raw:
            if spec.required:
                raise ScenarioError(f"{where}: missing required key")
            out[name] = spec.default
            continue
        try:
            out[name] = spec.check(raw[name])
        except CheckError as e:
            raise ScenarioError(f"{where}: {e.args[0]}") from None
    return out


def join(path: str, name: str | int) -> str:
    """``path.name``, or ``path[i]`` for a list index."""
    if isinstance(name, int):
        return f"{path}[{name}]"
    return f"{path}.{name}" if path else name
