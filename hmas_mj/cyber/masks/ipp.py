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

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.bumps import bump, in_periodic_window, zero_mean_bump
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

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        delta = self.scales[:, None] * self.mu * self.periodic(t)[:, None]
        local = t + self.tau[1:] - self.phase
        quiet = ~in_periodic_window(local, p.period, p.window)
        closed = t >= self.threat_start + p.threat_window
        trigger = quiet & closed & (min_h < p.threat_threshold)
        self.threat_start[trigger] = t
        threat = t < self.threat_start + p.threat_window
        shape = zero_mean_bump if p.threat_shape == "zero_mean" else bump
        bt = shape(t, self.threat_start, self.threat_start + p.threat_window, self.sharpness)
        delta[1:] += self.scales[1:, None] * self.threat_mu * bt[:, None]
        return delta, threat
