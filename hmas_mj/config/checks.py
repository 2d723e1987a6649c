"""Value checks for scenario keys: each takes the raw TOML value and returns it converted, or raises
:class:`CheckError` saying what is allowed (the loader adds the file and the key path)."""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Any


class CheckError(Exception):
    """A value failed its check; ``args[0]`` says what is allowed."""


Check = Callable[[Any], Any]


# Every number of a scenario is a physical quantity, a gain or a tolerance of this testbed: none needs a
# magnitude beyond 1e9 or a positive value under 1e-9, and such values (1e300, 1e-300) overflow the design
# or the solver instead of meaning anything.
MAX_MAGNITUDE = 1e9
MIN_POSITIVE = 1e-9
MAX_STEPS = 2_000_000  # control steps per run (5.6 h at 100 Hz): the trajectory is kept in memory


def number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CheckError(f"expected a number, got {show(v)}")
    if not math.isfinite(v):
        raise CheckError(f"expected a finite number, got {v}")
    if abs(v) > MAX_MAGNITUDE:
        raise CheckError(f"expected a number of magnitude at most {MAX_MAGNITUDE:g}, got {show(v)}")
    return float(v)


def positive(v: Any) -> float:
    x = number(v)
    if x <= 0:
        raise CheckError(f"expected a positive number, got {show(v)}")
    if x < MIN_POSITIVE:
        raise CheckError(f"expected a positive number of at least {MIN_POSITIVE:g}, got {show(v)}")
    return x


def integer(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise CheckError(f"expected an integer, got {show(v)}")
    return v


def within(convert: Callable[[Any], Any], ok: Callable[[Any], bool], expected: str) -> Callable[[Any], Any]:
    """A checker: ``convert`` the value, then refuse it unless ``ok``, saying what was ``expected``."""

    def check(v: Any) -> Any:
        x = convert(v)
        if not ok(x):
            raise CheckError(f"expected {expected}, got {show(v)}")
        return x

    return check


nonneg = within(number, lambda x: x >= 0, "a number >= 0")
probability = within(number, lambda x: 0.0 <= x < 1.0, "a probability in [0, 1)")


def link_pair(v: Any) -> tuple[str, str]:
    if not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, str) for x in v):
        raise CheckError(f'expected [sender, receiver], two names as in ["leader", "uav1"], got {show(v)}')
    return (v[0], v[1])


positive_probability = within(number, lambda x: 0.0 < x <= 1.0, "a probability in (0, 1]")
angle_deg = within(number, lambda x: 0.0 <= x <= 180.0, "an angle in [0, 180] degrees")
nonneg_int = within(integer, lambda x: x >= 0, "an integer >= 0")
positive_int = within(integer, lambda x: x > 0, "a positive integer")


def auto_or(check: Check, what: str) -> Check:
    """``check``, or the string "auto" (resolved later by whoever reads the key)."""

    def wrapped(v: Any) -> Any:
        if v == "auto":
            return v
        try:
            return check(v)
        except CheckError:
            raise CheckError(f'expected "auto" or {what}, got {show(v)}') from None

    return wrapped


def scale_list(v: Any) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise CheckError(
            f"expected a list of positive numbers (leader first, then each agent), got {show(v)}"
        )
    return tuple(positive(x) for x in v)


def boolean(v: Any) -> bool:
    if not isinstance(v, bool):
        raise CheckError(f"expected true or false, got {show(v)}")
    return v


def text(v: Any) -> str:
    if not isinstance(v, str):
        raise CheckError(f"expected a string, got {show(v)}")
    return v


def identifier(v: Any) -> str:
    s = text(v)
    if not s or not all(c.isalnum() or c in "_-" for c in s):
        raise CheckError(f"expected a name of letters, digits, '_' or '-', got {show(v)}")
    return s


def fraction_below_one(v: Any) -> float:
    x = nonneg(v)
    if x >= 1.0:
        raise CheckError(f"expected a number in [0, 1), got {show(v)}")
    return x


def name_list(v: Any) -> tuple[str, ...]:
    if not isinstance(v, list):
        raise CheckError(f"expected a list of names, got {show(v)}")
    out = tuple(identifier(x) for x in v)
    if len(set(out)) < len(out):
        raise CheckError(f"expected distinct names, got {show(v)}")
    return out


IMPORT_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*$")


def builtin_or_import(options: Sequence[str]) -> Check:
    """A built-in name, or a plug-in's import path ``package.module:Name`` (imported when the run is
    built)."""

    def check(v: Any) -> str:
        if v in options or (isinstance(v, str) and IMPORT_PATH.match(v)):
            return v
        raise CheckError(
            f"expected one of {', '.join(repr(o) for o in options)} or an import path "
            f"'package.module:Name', got {show(v)}"
        )

    return check


def one_of(options: Sequence[str]) -> Check:
    def check(v: Any) -> str:
        if v not in options:
            raise CheckError(f"expected one of {', '.join(repr(o) for o in options)}, got {show(v)}")
        return v

    return check


def vector(n: int, item: Check = number) -> Check:
    def check(v: Any) -> tuple:
        if not isinstance(v, list) or len(v) != n:
            raise CheckError(f"expected a list of {n} numbers, got {show(v)}")
        try:
            return tuple(item(x) for x in v)
        except CheckError as e:
            raise CheckError(f"in {show(v)}: {e.args[0]}") from None

    return check


def options_list(options: Sequence[str], plugins: bool = False) -> Check:
    """A non-empty list of distinct values from ``options`` (or, with ``plugins``, import paths)."""

    def allowed(x: Any) -> bool:
        return x in options or (plugins and isinstance(x, str) and bool(IMPORT_PATH.match(x)))

    def check(v: Any) -> tuple[str, ...]:
        if not isinstance(v, list) or not v or not all(allowed(x) for x in v) or len(set(v)) < len(v):
            extra = " or import paths 'package.module:Name'" if plugins else ""
            raise CheckError(
                f"expected a non-empty list of distinct values from {', '.join(repr(o) for o in options)}"
                f"{extra}, got {show(v)}"
            )
        return tuple(v)

    return check


def point_list(v: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list) or len(v) < 2:
        raise CheckError(f"expected a list of at least two [x, y] points, got {show(v)}")
    return tuple(vector(2)(p) for p in v)


def show(v: Any) -> str:
    text = repr(v) if not isinstance(v, str) else f"'{v}'"
    return text if len(text) < 80 else text[:77] + "..."


def table_of_values(v: Any) -> dict[str, Any]:
    """A TOML table (a plug-in's parameters, checked later by the plug-in's own ``Params``)."""
    if not isinstance(v, dict) or not all(isinstance(k, str) for k in v):
        raise CheckError(f"expected a table of parameters, such as {{ window = 5.0 }}, got {show(v)}")
    return dict(v)


def tables_by_name(v: Any) -> dict[str, dict[str, Any]]:
    """A table of tables, each named by a plug-in's class name."""
    if not isinstance(v, dict) or not all(isinstance(x, dict) for x in v.values()):
        raise CheckError(f"expected a table of parameter tables by plug-in name, such as "
                         f"{{ AlignedMean = {{ window = 5.0 }} }}, got {show(v)}")  # fmt: skip
    return {k: table_of_values(x) for k, x in v.items()}


def raw(v: Any) -> Any:
    """A value checked by the loader's own rules (a table within the table, the graph's edges)."""
    return v
