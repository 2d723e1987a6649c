"""``permanent``: delta_j = c_j mu, a constant offset nobody subtracts (the irreversible leakage the paper
criticises: receivers converge to a biased value)."""

from __future__ import annotations

import numpy as np

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.none import NoMask


class Permanent(NoMask):
    def __init__(self, ctx: MaskContext):
        super().__init__(ctx)
        self.offset = ctx.scales[:, None] * ctx.mu

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.offset, np.zeros(self.n, dtype=bool)
