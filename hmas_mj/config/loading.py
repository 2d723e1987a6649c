"""Reading scenario files: TOML, a file's ``base`` (inheritance), ``--set`` overrides, and the notes that
say what loading decided on the user's behalf. Validation itself is :func:`parse_scenario`'s.

This returns the scenario *as written*: random ``[encounters]`` and ``encounter`` motions are turned
into obstacles when the scene is composed (:func:`hmas_mj.sim.encounters.resolve_encounters`); the
package's public :func:`hmas_mj.load_scenario` does both.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hmas_mj.config.checks import show
from hmas_mj.config.controller import ControllerConfig
from hmas_mj.config.fields import join
from hmas_mj.config.physics import SensingConfig
from hmas_mj.config.scenario import Scenario, validate
from hmas_mj.errors import ScenarioError


def read_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read, override and validate a scenario file (as written: encounters not drawn yet).

    Args:
        path: the TOML file.
        overrides: ``dotted.key=value`` strings; the value is parsed as a TOML value, and a bare word that
            is not valid TOML is taken as a string. List items are addressed by index (``agents.0.phase``).

    Raises:
        ScenarioError: the file is missing or unreadable, an override is malformed, or any key is bad.
    """
    path = Path(path)
    raw = _read_with_base(path, ())
    for item in overrides:
        apply_override(raw, item, source=str(path))
    notes = _window_follows_duration(raw, overrides)
    sc = validate(raw, source=str(path))
    notes += _sensing_notes(sc.sensing) + _controller_notes(sc.controller)
    return dataclasses.replace(sc, notes=notes, overrides=tuple(overrides)) if notes or overrides else sc


def _sensing_notes(s: SensingConfig) -> tuple[str, ...]:
    """What exact sensing makes of the filter's keys (nothing to filter), said."""
    if not s.exact:
        return ()
    out = []
    if s.neighbours == "measured":
        out.append(
            'sensing.neighbours = "measured" with exact sensing (noise_std = latency = 0, no range): the '
            "neighbours' states are used as broadcast; set one of them to measure the neighbours"
        )
    default = SensingConfig()
    filter_keys = ("filter", "process_noise", "margin_sigmas", "robust", "accel_bound", "coast_sigma_max")
    moot = [k for k in filter_keys
            if getattr(s, k) != getattr(default, k)]  # fmt: skip
    if moot:
        out.append(
            f"sensing.{', sensing.'.join(moot)} set with exact sensing (noise_std = latency = 0, no range): "
            "no filter runs and no margin is added; set one of those to use them"
        )
    return tuple(out)


def _controller_notes(c: ControllerConfig) -> tuple[str, ...]:
    """A reverse yaw-rate limit asked for where no yaw-rate rows exist, said."""
    if c.yaw_rate_reverse_speed > 0 and not (
        c.yaw_rate_max > 0 and c.wheel_torque_rows and c.barrier_limits == "platform"
    ):
        return (
            "controller.yaw_rate_reverse_speed has no effect: it scales the yaw-rate rows, which need "
            'yaw_rate_max > 0, wheel_torque_rows = true and barrier_limits = "platform"',
        )
    return ()


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read scenario file: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"{path}: not a text file in UTF-8 (byte {e.start}: {e.object[e.start : e.start + 1]!r}); "
            f"a scenario is a TOML text file"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None


def _read_with_base(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """A scenario file with its ``base`` resolved: the base file (relative to this one's folder, itself
    possibly with a base) and this file's keys on top. Tables merge key by key; any other value, arrays
    of tables ([[agents]], [[obstacles]]) included, replaces the base's whole."""
    raw = _read_toml(path)
    if "base" not in raw:
        return raw
    name = raw.pop("base")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{path}: base: expected the file name of a scenario, got {show(name)}")
    base = (path.parent / name).resolve()
    if base in chain or base == path.resolve():
        loop = " -> ".join(str(p) for p in (*chain, path.resolve(), base))
        raise ScenarioError(f"{path}: base: '{name}' includes itself ({loop})")
    try:
        under = _read_with_base(base, (*chain, path.resolve()))
    except ScenarioError as e:
        raise ScenarioError(f"{path}: base '{name}': {e}") from None
    return _merge(under, raw)


def _merge(under: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(under)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _window_follows_duration(raw: dict[str, Any], overrides: Sequence[str]) -> tuple[str, ...]:
    """The rule for ``--set run.duration=D`` without ``--set run.eval_window``: a file's eval_window that
    ends after D is dropped, so the default [min(25, D / 4), D] applies (returns the note saying so)."""
    keys = {item.partition("=")[0].strip() for item in overrides}
    run = raw.get("run")
    if "run.duration" not in keys or "run.eval_window" in keys or not isinstance(run, dict):
        return ()
    window, d = run.get("eval_window"), run.get("duration")
    numbers = isinstance(window, list) and len(window) == 2 and all(_is_real(x) for x in (*window, d))
    if not numbers or not 0 < d < window[1] or not math.isfinite(d):
        return ()  # nothing to follow, or left to validation to refuse
    del run["eval_window"]
    return (
        f"run.eval_window {list(window)} of the file ends after run.duration = {d:g} s (--set); the window "
        f"follows the default rule [min(25, duration / 4), duration] = [{min(25.0, 0.25 * d):g}, {d:g}] "
        f"(--set run.eval_window=[T0,T1] to choose another)",
    )


def _is_real(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def apply_override(raw: dict[str, Any], item: str, source: str = "--set") -> None:
    """Apply one ``dotted.key=value`` override to raw scenario data in place."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"{source}: --set '{item}': expected dotted.key=value")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    parts = key.split(".")
    node: Any = raw
    walked = ""
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(
                    f"{source}: --set {key}: '{walked}' has {len(node)} entries; "
                    f"use an index from 0 to {len(node) - 1}"
                )
            idx = int(part)
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise ScenarioError(f"{source}: --set {key}: '{walked}' is a value, not a table")
        walked = join(walked, part)
