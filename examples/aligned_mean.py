"""A plug-in eavesdropper: the mean of the last window of messages, each carried to now by the leader's
public dynamics, mean_i Phi^i m_(k-i).

A model-consistent stream (the private value itself moves as Phi says) comes out unchanged, while a mask
whose time integral over the window vanishes (the zero-mean threat windows, a keyed pad that changes
sign) is averaged away; the printed bump, positive throughout, is not. Name it in a scenario,

    [privacy]
    attackers = ["naive", "gap", "examples.aligned_mean:AlignedMean"]

and metrics.json's ``privacy.eavesdroppers.attackers`` reports it beside the built-in ones. It is built
from :class:`hmas_mj.cyber.eavesdroppers.PublicKnowledge` alone, like them. Its window is a parameter of
its own, checked by its ``Params``:

    [privacy.attacker_params.AlignedMean]
    window = 5.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from hmas_mj.config.checks import positive
from hmas_mj.config.fields import key


class AlignedMean:
    """Causal mean over ``window`` seconds [s] of the tapped messages aligned with Phi = exp(A^eta dt)."""

    @dataclass(frozen=True)
    class Params:
        window: float = key(positive, 10.0, "[s] how far back the mean reaches")

    def __init__(self, public, params: Params = Params()) -> None:  # noqa: ANN001, B008 - PublicKnowledge
        self.phi = scipy.linalg.expm(np.asarray(public.leader_dynamics) * public.dt)
        self.window = params.window
        self.n = max(1, round(params.window / public.dt))

    def estimate(self, m: np.ndarray) -> np.ndarray:
        m = np.asarray(m, dtype=float)
        phi, n = self.phi, self.n
        phi_n = np.linalg.matrix_power(phi, n)
        out = np.empty_like(m)
        s = np.zeros(4)  # sum over the window of Phi^i m_(k-i)
        for k in range(m.shape[0]):
            s = phi @ s + m[k]
            if k >= n:
                s -= phi_n @ m[k - n]  # the message that left the window, carried n steps
            out[k] = s / min(k + 1, n)
        return out
