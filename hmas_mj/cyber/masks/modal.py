"""``modal`` (ours, docs/privacy.md): delta_j(t) = c_j S(t), S a keyed pad in the span of the leader's modes.

On each ``segment`` of local time S(t) = exp(A^eta (t - t_m)) z_m, with z_m drawn from ``key`` (position
and velocity parts of the norms of mu's pairs, in keyed directions), changing smoothly to the next pad
over the last ``blend`` seconds of the segment. Always on (no gaps), and between blends a trajectory of
the leader's own model: a fit to the leader's modes, or a test of the model, cannot tell it from the
private value. Receivers know the pads (the group key) and subtract their own c_i S(t + tau_i); the
residual is (c_j - c_i) S.
"""

from __future__ import annotations

import numpy as np

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.bumps import smooth_step
from hmas_mj.cyber.masks.none import NoMask


class Modal(NoMask):
    def __init__(self, ctx: MaskContext):
        super().__init__(ctx)
        p = ctx.privacy
        self.segment, self.blend = p.segment, p.blend
        self.scales, self.tau, self.omega = ctx.scales, ctx.tau, ctx.omega
        # One pad per segment of local time (a few spare for the clocks). Each pad has the norm of mu per
        # pair (position, velocity) and a keyed direction per pair: every key masks as much, and none
        # reveals more through its size.
        n_seg = int(np.ceil(ctx.horizon / p.segment)) + 3
        ang = ctx.key_rng.uniform(0.0, 2 * np.pi, size=(n_seg, 2))
        mu = ctx.mu
        r_p, r_v = np.hypot(mu[0], mu[1]), np.hypot(mu[2], mu[3])
        # (the same expressions as before the move: strided and contiguous cos may differ in the last bit)
        pos = [r_p * np.cos(ang[:, 0]), r_p * np.sin(ang[:, 0])]
        self.pads = np.stack([*pos, r_v * np.cos(ang[:, 1]), r_v * np.sin(ang[:, 1])], axis=1)

    def _leader_flow(self, z: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(n, 4) exp(A^eta s_i) z_i for the leader's harmonic model, in closed form."""
        w = self.omega
        c, sn = np.cos(w * s)[:, None], np.sin(w * s)[:, None]
        pos, vel = z[:, :2], z[:, 2:]
        return np.hstack([c * pos + sn / w * vel, -w * sn * pos + c * vel])

    def pad(self, t_local: np.ndarray) -> np.ndarray:
        """(n, 4) S at the local times t_local."""
        seg, blend = self.segment, self.blend
        tl = np.asarray(t_local, float) + seg  # shifted so a negative clock offset stays in pad 0
        m = np.floor(tl / seg).astype(int)
        into = tl - m * seg
        out = self._leader_flow(self.pads[m], into)
        x = (into - (seg - blend)) / blend  # 0..1 over the blend
        mix = x > 0
        if mix.any():
            nxt = self._leader_flow(self.pads[m[mix] + 1], into[mix] - seg)
            w = smooth_step(x[mix])[:, None]
            out[mix] = (1 - w) * out[mix] + w * nxt
        return out

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.decode_offsets(t), np.zeros(self.n, dtype=bool)

    def decode_offsets(self, t: float) -> np.ndarray:
        return self.scales[:, None] * self.pad(t + self.tau)
