"""``vanishing``: delta_j(t) = c_j mu exp(-decay t), a decaying offset that nobody subtracts, in the style
of Altafini's dynamical privacy masks (C. Altafini, "A dynamical approach to privacy preserving average
consensus", CDC 2019), which protect the initial state and vanish so consensus is exact."""

from __future__ import annotations

import numpy as np

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.none import NoMask


class Vanishing(NoMask):
    def __init__(self, ctx: MaskContext):
        super().__init__(ctx)
        self.scales, self.mu, self.decay = ctx.scales, ctx.mu, ctx.privacy.decay

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.scales[:, None] * self.mu * np.exp(-self.decay * t), np.zeros(self.n, dtype=bool)
