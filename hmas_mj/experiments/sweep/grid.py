"""The sweep grid: ``--grid KEY=V1,V2`` specs parsed into points (dotted key -> value text)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

from hmas_mj.experiments.sweep.errors import SweepError

# Keys a sweep sets itself: seeds come from --seeds, recording and video from --keep.
_RESERVED = {
    "run.seed": "set seeds with --seeds and --seed-start",
    "output.rrd": "use --keep rrd to keep the Rerun recordings",
    "output.video": "use --keep video to render each run's video",
    "output.figures": "sweeps write no per-run figures (--keep trajectory, then `hmas-mj figures` a run)",
}


def _split_top(text: str, sep: str) -> list[str]:
    """Split ``text`` on ``sep`` outside brackets, braces and quotes (TOML lists hold commas)."""
    parts: list[str] = []
    depth, quote, start = 0, "", 0
    for i, c in enumerate(text):
        if quote:
            if c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
            if depth < 0:
                raise ValueError(f"unbalanced '{c}' in '{text}'")
        elif c == sep and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    if depth or quote:
        raise ValueError(f"unclosed {'quote' if quote else 'bracket'} in '{text}'")
    parts.append(text[start:].strip())
    return parts


def _check_key(key: str, where: str) -> None:
    if not key or any(not part.strip() for part in key.split(".")) or key != key.strip():
        raise SweepError(f"{where}: '{key}' is not a dotted scenario key such as comms.loss_follower")
    if key in _RESERVED:
        raise SweepError(f"{where}: {key} cannot be swept or set here; {_RESERVED[key]}")


def _expand(key: str, values: Sequence[str], where: str) -> list[dict[str, str]]:
    """One grid axis as a list of override sets: a linked key ``k1+k2`` gives two overrides per value."""
    keys = key.split("+")
    for k in keys:
        _check_key(k, where)
    if len(set(keys)) < len(keys):
        raise SweepError(f"{where}: a key is linked with itself in '{key}'")
    if not values:
        raise SweepError(f"{where}: no values for {key}")
    out: list[dict[str, str]] = []
    for v in values:
        if not isinstance(v, str) or not v.strip():
            raise SweepError(f"{where}: empty value in the values of {key}")
        try:
            parts = _split_top(v, ":") if len(keys) > 1 else [v.strip()]
        except ValueError as e:
            raise SweepError(f"{where}: {e}") from None
        if len(parts) != len(keys) or not all(parts):
            raise SweepError(
                f"{where}: value '{v}' of the linked keys {key} needs {len(keys)} non-empty parts "
                f"separated by ':' (e.g. {':'.join(['0.01'] * len(keys))})"
            )
        out.append(dict(zip(keys, parts, strict=True)))
    if len({tuple(d.values()) for d in out}) < len(out):
        raise SweepError(f"{where}: repeated value in the values of {key}")
    return out


def parse_grid(specs: Sequence[str]) -> dict[str, list[str]]:
    """Parse ``--grid`` specs into ``{key: [value text, ...]}``, in the order given.

    ``key=v1,v2,...`` sweeps one scenario key; values are TOML values (as for ``--set``), split on commas
    outside brackets, so ``run.eval_window=[0.0,5.0],[5.0,10.0]`` has two values. Keys that move together
    are joined with ``+`` and their values with ``:``: ``comms.loss_leader+comms.loss_follower=0:0,0.01:0.05``
    is two points, not four. The result keeps a linked key as ``"k1+k2"`` with values ``"a1:a2"``;
    :func:`grid_points` expands it into one override per key.

    Raises:
        SweepError: a malformed spec, an empty value, a linked value with the wrong number of parts, or a
            key given twice (also inside linked keys).
    """
    grid: dict[str, list[str]] = {}
    seen: dict[str, str] = {}
    for spec in specs:
        where = f"--grid '{spec}'"
        key, sep, text = spec.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            raise SweepError(
                f"{where}: expected KEY=V1,V2,... (or KEY1+KEY2=A1:A2,B1:B2 for keys that move together)"
            )
        keys = [k.strip() for k in key.split("+")]
        key = "+".join(keys)
        for k in keys:
            if k in seen:
                raise SweepError(f"{where}: {k} is already swept by --grid '{seen[k]}'")
            seen[k] = spec
        try:
            values = _split_top(text, ",")
        except ValueError as e:
            raise SweepError(f"{where}: {e}") from None
        _expand(key, values, where)  # checks the values now, so the error names this spec
        grid[key] = values
    return grid


def grid_points(grid: Mapping[str, Sequence[str]]) -> list[dict[str, str]]:
    """The cross product of the grid's axes, first key slowest: one ``{dotted key: value text}`` per point.

    A linked key ``"k1+k2"`` with values ``"a1:a2"`` contributes ``{"k1": "a1", "k2": "a2"}``. An empty grid
    is one point with no overrides (a sweep over seeds only).

    Raises:
        SweepError: as :func:`parse_grid`, for a grid built by hand.
    """
    axes = [_expand(key, list(values), f"grid key {key}") for key, values in grid.items()]
    seen: set[str] = set()
    for axis in axes:
        for k in axis[0]:
            if k in seen:
                raise SweepError(f"grid: {k} is swept twice")
            seen.add(k)
    points = []
    for combo in itertools.product(*axes):
        point: dict[str, str] = {}
        for part in combo:
            point.update(part)
        points.append(point)
    return points
