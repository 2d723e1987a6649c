"""Every shipped scenario's trajectory is bit-identical to the one recorded in tests/golden/ (issue 14: the
package may be reorganised, the simulation must not change). See tests/golden/record.py."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))
import record  # noqa: E402 - tests/golden/record.py

GOLDEN = json.loads(record.FILE.read_text())


def test_every_shipped_scenario_has_a_golden_run() -> None:
    shipped = {p.name for p in (record.ROOT / "scenarios").glob("*.toml")}
    assert shipped == set(GOLDEN) == set(record.RUNS)


@pytest.mark.parametrize("name", sorted(record.RUNS))
def test_trajectory_is_bit_identical_to_the_recorded_one(name: str) -> None:
    want = GOLDEN[name]
    assert want["overrides"] == record.RUNS[name]
    got = record.digests(name)
    changed = sorted(k for k in set(want["sha256"]) | set(got) if want["sha256"].get(k) != got.get(k))
    assert not changed, f"{name}: arrays differ from the recording: {changed}"
