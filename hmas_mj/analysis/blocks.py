"""Per-step arrays of big teams taken a block at a time, so that computing a run's metrics adds little to
the memory its recorded arrays already hold (a 256-agent 100 s run: 10 000 steps x 256 agents)."""

from __future__ import annotations

# Elements of one (steps, agents) temporary at a time (8 bytes each: 4 MB).
BLOCK_ELEMENTS = 500_000


def blocks(length: int, width: int) -> list[slice]:
    """Consecutive slices of at most ``BLOCK_ELEMENTS / width`` entries covering ``range(length)``."""
    block = max(1, BLOCK_ELEMENTS // max(1, width))
    return [slice(k, min(k + block, length)) for k in range(0, length, block)]
