"""The odd half of the whole fuzz campaign (tests/test_fuzz.py runs the even half): a file of its own, so
that pytest-xdist (--dist loadfile) can give it to another worker."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_fuzz import MUTATIONS, _campaign


@pytest.mark.slow
def test_no_mutation_of_the_odd_half_ends_in_a_traceback_or_hangs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _campaign(MUTATIONS[1::2], tmp_path, capsys)


def test_the_two_halves_are_the_whole_campaign() -> None:
    """Every mutation is in exactly one half (a half that lost some would pass without running them)."""
    even, odd = MUTATIONS[0::2], MUTATIONS[1::2]
    assert len(even) + len(odd) == len(MUTATIONS) and len(MUTATIONS) >= 900
    assert sorted(map(repr, even + odd)) == sorted(map(repr, MUTATIONS))
