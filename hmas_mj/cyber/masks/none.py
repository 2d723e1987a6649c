"""``none``: no mask, delta = 0 (the baseline every privacy figure is compared with)."""

from __future__ import annotations

import numpy as np

from hmas_mj.cyber.masks import MaskContext


class NoMask:
    def __init__(self, ctx: MaskContext):
        self.n = ctx.n

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros((self.n + 1, 4)), np.zeros(self.n, dtype=bool)

    def decode_offsets(self, t: float) -> np.ndarray:
        return np.zeros((self.n + 1, 4))
