"""A plug-in mask scheme: a constant offset per sender, drawn from the group key, that every receiver
knows and subtracts.

The team decodes every message exactly (the observer runs as without masks), while an outsider who reads
a link without the key sees each value shifted by an unknown constant. It hides where the team is, not
how it moves: an eavesdropper that fits the leader's modes, or takes differences, removes a constant.
Name it in a scenario,

    [privacy]
    scheme = "examples.keyed_offset:KeyedOffset"

and the channel builds it from the same :class:`hmas_mj.cyber.masks.MaskContext` as the built-in schemes
(mu, the scales, the key's random stream, ...), asking it every step for ``masks`` and
``decode_offsets`` (the :class:`hmas_mj.cyber.masks.MaskScheme` protocol). The offset's size is a
parameter of its own (a plain typed field of its ``Params``, checked as a number):

    [privacy.scheme_params]
    scale = 2.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class KeyedOffset:
    """delta_j = d for every sender: one keyed offset with mu's norm per position and velocity pair.

    Receivers subtract their own mask (the channel's decoding rule, errata 20); with one offset for the
    whole team that is exactly what the sender added, so the team decodes without residual.
    """

    @dataclass(frozen=True)
    class Params:
        scale: float = 1.0  # the offset's norm, in multiples of mu's per position and velocity pair

    def __init__(self, ctx, params: Params = Params()) -> None:  # noqa: ANN001, B008 - MaskContext
        self.n = ctx.n
        a, b = ctx.key_rng.uniform(0.0, 2 * np.pi, size=2)
        r_p, r_v = params.scale * np.hypot(ctx.mu[0], ctx.mu[1]), params.scale * np.hypot(ctx.mu[2], ctx.mu[3])
        d = np.array([r_p * np.cos(a), r_p * np.sin(a), r_v * np.cos(b), r_v * np.sin(b)])
        self.offset = np.broadcast_to(d, (ctx.n + 1, 4)).copy()  # (N + 1, 4), the leader's row first

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.offset, np.zeros(self.n, dtype=bool)

    def decode_offsets(self, t: float) -> np.ndarray:
        return self.offset
