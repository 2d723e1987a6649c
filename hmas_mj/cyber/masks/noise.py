"""``noise``: delta_j ~ N(0, diag(noise_std^2)) drawn afresh for every message, in the style of Mo and
Murray's privacy-preserving average consensus (Y. Mo and R. M. Murray, "Privacy preserving average
consensus", IEEE TAC 2017). Their noise is correlated over time and sums to zero; ours is white, the
simpler and more common variant. Nobody subtracts it."""

from __future__ import annotations

import numpy as np

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.none import NoMask


class WhiteNoise(NoMask):
    def __init__(self, ctx: MaskContext):
        super().__init__(ctx)
        sp, sv = ctx.privacy.noise_std
        self.std = np.array([sp, sp, sv, sv])
        self.rng = ctx.noise_rng

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.rng.normal(size=(self.n + 1, 4)) * self.std, np.zeros(self.n, dtype=bool)
