"""What the compiled team kernels share (:mod:`hmas_mj.sim.physics_step`, :mod:`hmas_mj.sim.team_sensing`):
which platform groups they know, and the per-group index and parameter arrays packed into one contiguous
array for the whole team (groups in order, vehicles in order within each)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hmas_mj.sim.platforms import DiffUgvGroup, HolonomicUgvGroup, PlatformGroup, UavGroup

# the groups whose per-step work the compiled kernels do (rigid UAVs run their numpy loops instead)
COMPILED_GROUPS = (UavGroup, DiffUgvGroup, HolonomicUgvGroup)


def compiled(groups: Sequence[PlatformGroup]) -> bool:
    """Whether every group is one the compiled kernels know."""
    return all(type(g) in COMPILED_GROUPS for g in groups)


def int_pack(parts: Sequence[np.ndarray], width: int) -> np.ndarray:
    """The parts as one contiguous (n, width) int64 array ((0, width) for none)."""
    if not parts:
        return np.zeros((0, width), np.int64)
    return np.ascontiguousarray(np.concatenate([np.asarray(p, np.int64).reshape(-1, width) for p in parts]))


def float_pack(parts: Sequence[np.ndarray], width: int) -> np.ndarray:
    """The parts as one contiguous (n, width) float64 array ((0, width) for none)."""
    if not parts:
        return np.zeros((0, width))
    return np.ascontiguousarray(np.concatenate([np.asarray(p, float).reshape(-1, width) for p in parts]))
