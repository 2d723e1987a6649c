"""Every shipped scenario's trajectory is bit-identical to the one recorded in tests/golden/ (issue 14: the
package may be reorganised, the simulation must not change), and its main metrics agree to
``record.METRICS_RTOL`` (issue 16: a faster step must not move them). See tests/golden/record.py.

Bits are compared where the packages they depend on (MuJoCo, numpy, scipy, ProxSuite) are the versions
the recording was made with and numpy dispatches to the same SIMD level (one recording per level:
``trajectories.json`` for AVX2, ``trajectories-X86_V4.json`` for AVX-512); elsewhere (the pins allow minor
updates; another CPU rounds differently) the physical state arrays' sum, sum of magnitudes and largest
magnitude must agree to ``record.STATE_RTOL`` instead, and the test says so.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))
import record  # noqa: E402 - tests/golden/record.py

# the recording made at this machine's SIMD level where there is one (tests/golden/record.py)
GOLDEN = json.loads(record.file_for(record.versions()["numpy_simd"]).read_text())


def test_every_shipped_scenario_has_a_golden_run() -> None:
    shipped = {p.name for p in (record.ROOT / "scenarios").glob("*.toml")}
    assert shipped == set(GOLDEN) - {"versions"} == set(record.RUNS)


#: the goldens over 3 s each go to the slow tier; the fast tier keeps a short smoke of each layer
SLOW_GOLDENS = {"swarm_256.toml", "swarm_64.toml", "obstacle_medium_speed_cutin.toml",
                "obstacle_low_speed_crossing.toml", "obstacle_high_speed_headon.toml",
                "heterogeneous_team.toml", "encounter_campaign.toml"}  # fmt: skip


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_GOLDENS else n for n in sorted(record.RUNS)]
)
def test_trajectory_is_bit_identical_to_the_recorded_one(name: str) -> None:
    want = GOLDEN[name]
    assert want["overrides"] == record.RUNS[name]
    sha, stats, metrics = record.digests(name)
    assert set(sha) == set(want["sha256"]), "the trajectory's arrays changed"
    assert set(metrics) == set(want["metrics"])
    if record.versions() == GOLDEN["versions"]:
        changed = sorted(k for k in sha if want["sha256"][k] != sha[k])
        assert not changed, f"{name}: arrays differ bit for bit from the recording: {changed}"
        for k, v in metrics.items():
            was = want["metrics"][k]
            rtol = record.METRICS_RTOL
            near = v is not None and was is not None and v == pytest.approx(was, rel=rtol, abs=0)
            same = near or v == was
            assert same, f"{name}: {k} changed from {was} to {v}"
        return
    warnings.warn(
        f"{record.versions()} differ from the recording's {GOLDEN['versions']}: comparing the state to "
        f"{record.STATE_RTOL:g}, not bit for bit",
        stacklevel=1,
    )
    for k in record.STATE:
        got = stats[k]
        assert got == pytest.approx(want["stats"][k], rel=record.STATE_RTOL, abs=1e-9), f"{name}: {k} changed"
    for k in record.PHYSICAL_METRICS:
        got, was = metrics[k], want["metrics"][k]
        assert (got is None) == (was is None), f"{name}: {k} changed"
        if got is not None:
            assert got == pytest.approx(was, rel=record.STATE_RTOL, abs=1e-9), f"{name}: {k} changed"
