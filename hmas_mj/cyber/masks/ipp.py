"""``ipp``, the paper's intermittent privacy-preserving mechanism: delta_j(t) = c_j mu (b_P(t + tau_j) +
b_T,j(t)). b_P is ``periodic``'s bump; b_T,j is agent j's local threat-triggered window of length
``threat_window``, opened when its smallest barrier value h falls below h0 = ``threat_threshold`` outside
a periodic window. Receivers subtract nothing for threat windows (they cannot know them).

Threat-window mask vectors per agent: mu itself (``threat_directions = "aligned"``), or mu's position and
velocity pairs turned by 2 pi (j - 1) / N (``"spread"``), so that windows open at the same time (an
obstacle inside the formation is near everyone) cancel instead of adding up. ``threat_shape =
"zero_mean"`` uses :func:`hmas_mj.cyber.masks.bumps.zero_mean_bump` for them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.bumps import bump_at, zero_mean_at, zero_mean_constants
from hmas_mj.cyber.masks.periodic import Periodic


class Ipp(Periodic):
    def __init__(self, ctx: MaskContext):
        super().__init__(ctx)
        n, mu = self.n, self.mu
        if self.p.threat_directions == "spread" and n > 1:
            ang = 2 * np.pi * np.arange(n) / n
            c, s_ = np.cos(ang), np.sin(ang)
            mp, mv = mu[0], mu[2]
            self.threat_mu = np.stack([mp * (c - s_), mp * (s_ + c), mv * (c - s_), mv * (s_ + c)], axis=1)
        else:
            self.threat_mu = np.broadcast_to(mu, (n, 4)).copy()
        self.threat_start = np.full(n, -np.inf)
        zero_mean = self.p.threat_shape == "zero_mean"
        self._shape = (zero_mean, float(self.sharpness), *zero_mean_constants(self.sharpness))

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        delta = self.periodic_masks(t)
        threat = threat_windows(
            t, delta, self.tau, self.phase, (p.period, p.window), self.threat_start, p.threat_window, min_h,
            p.threat_threshold, self.scales, self.threat_mu, self._shape,
        )  # fmt: skip
        return delta, threat


@njit(cache=True, nogil=True)
def threat_windows(t, delta, tau, phase, periodic, start, length, min_h, threshold, scales, threat_mu, shape):  # noqa: ANN001, ANN201
    """Open agent j's threat window at t when its smallest barrier value is under ``threshold`` outside its
    periodic window (local time t + tau_j - phase in (mP, mP + W)) and its last threat window has closed;
    add c_j mu_j b_T,j(t) to its mask ``delta[j]`` in place. ``start`` (N,) holds each window's opening time
    (updated here), ``shape`` = (zero-mean shape or the bump (6), sharpness, its constants c, scale).
    Returns (N,) whether each agent's threat window is open."""
    period, window = periodic
    zero_mean, sharpness, c, scale = shape
    n = start.shape[0]
    threat = np.empty(n, np.bool_)
    for j in range(n):
        ph = (t + tau[j + 1] - phase) % period
        quiet = not (ph > 0 and ph < window)
        if quiet and t >= start[j] + length and min_h[j] < threshold:
            start[j] = t
        threat[j] = t < start[j] + length
        t0, t1 = start[j], start[j] + length
        bt = zero_mean_at(t, t0, t1, sharpness, c, scale) if zero_mean else bump_at(t, t0, t1, sharpness)
        for k in range(delta.shape[1]):
            delta[j + 1, k] += scales[j + 1] * threat_mu[j, k] * bt
    return threat
