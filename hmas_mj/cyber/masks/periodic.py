"""``periodic``: delta_j(t) = c_j mu b_P(t + tau_j), the bump (6) over the periodic windows
(mP + phase, mP + phase + W) shared by the legitimate agents. A receiver decodes during its own window by
subtracting the periodic mask it generates itself, delta'_i = c_i mu b_P(t + tau_i) (errata 20)."""

from __future__ import annotations

import numpy as np

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.bumps import MIN_PEAK, periodic_mask, zero_mean_constants
from hmas_mj.errors import DesignError


class Periodic:
    def __init__(self, ctx: MaskContext):
        self.n = ctx.n
        self.p = ctx.privacy
        self.scales, self.mu, self.tau = ctx.scales, ctx.mu, ctx.tau
        self.phase, self.sharpness = ctx.phase, ctx.sharpness
        self._last_t, self._last = np.nan, np.zeros((0, 4))  # (nan != any t: nothing kept yet)
        _check_sharpness(self.sharpness, ctx.source)

    def periodic_masks(self, t: float) -> np.ndarray:
        """(n + 1, 4) c_j mu b_P(t + tau_j) (compiled: :func:`hmas_mj.cyber.masks.bumps.periodic_mask`).

        A fresh array each call (callers add to it); the masks of the last t are kept, since a step asks
        for them twice (to send and to decode)."""
        if t != self._last_t:
            p = self.p
            self._last = periodic_mask(
                t, self.scales, self.mu, self.tau, self.phase, p.period, p.window, self.sharpness
            )
            self._last_t = t
        return self._last.copy()

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.periodic_masks(t), np.zeros(self.n, dtype=bool)

    def decode_offsets(self, t: float) -> np.ndarray:
        return self.periodic_masks(t)


def _check_sharpness(sharpness: float, source: str) -> None:
    """Refuse a sharpness whose bump (6) has no finite, non-zero peak (the mask would be 0 or NaN)."""
    peak = float(np.exp(-4 * sharpness))  # the bump's largest value, on a window of any length
    with np.errstate(all="ignore"):
        c, scale = zero_mean_constants(sharpness)
    if not (peak > MIN_PEAK and np.isfinite(c) and np.isfinite(scale)):
        raise DesignError(
            f"{source}: privacy.sharpness = {sharpness:g} gives masks whose peak "
            f"exp(-4 sharpness) = {peak:.3g} is below {MIN_PEAK:g} of privacy.amplitude: the masks "
            f"would vanish; the paper uses 0.02, and sharpness <= {-np.log(MIN_PEAK) / 4:.3g} keeps a mask"
        )
