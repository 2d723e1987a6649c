"""``pad_fit``: an offline eavesdropper on ONE link against ``modal``, the outside reviewers' first attack.

Threat model: the attacker taps only the target i's outgoing link and reads the whole record (offline:
its estimate at step k uses every message, so it is not in the causal family of
:data:`hmas_mj.config.scenario.ATTACKERS`). It knows what docs/privacy.md makes public: the graph, the
observer (10) with its gain, A^eta, and modal's structure: every sender adds c_j S(t) with one pad S
that is a leader-model trajectory on each ``segment`` (boundaries at multiples of it, the clocks'
offsets taken as zero), blended into the next over the last ``blend`` seconds, and every receiver
subtracts its own c_i S.

Given the scales c, everything on the wire is linear in the unknowns theta = (the leader's initial
state, every agent's initial estimate, every pad): the attacker simulates the whole observer network
once per unknown (a batch, :func:`responses`) and fits theta to the tapped stream by least squares. It
fits the scales by Gauss-Newton on that residual (variable projection; the common factor of the scales
is fixed by c_0 = 1). On ``privacy_agent4.toml`` the residual falls to rounding within four
iterations.

The fit still leaves the same 4-number family as the inversion attacker (hmas_mj.cyber.inversion): the
private value x_i + c_i u(t) with the pad S - u(t), for any leader-model trajectory u, gives the same
wire. So it hands its mask estimate c_i S to the inversion's anchor, which pins the family by the
pads' equal norms (or the prior).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from hmas_mj.cyber.eavesdroppers import PublicKnowledge
from hmas_mj.cyber.inversion import Inversion, powers
from hmas_mj.cyber.masks.bumps import smooth_step

#: Gauss-Newton steps on the scales, and the finite-difference step [-]
ITERATIONS = 6
STEP = 1e-4


def pad_basis(pub: PublicKnowledge, T: int) -> np.ndarray:
    """(T, 4, 4 M) S(k) as a linear map of the M stacked pads (modal.py's pad, the clocks at zero)."""
    seg, blend, dt = float(pub.segment), float(pub.blend), pub.dt
    t = np.arange(T) * dt
    m = np.floor(t / seg + 1e-9).astype(int)
    into = t - m * seg
    M = int(m.max()) + 2
    flow = np.stack([scipy.linalg.expm(pub.leader_dynamics * s) for s in into])
    flow_next = np.stack([scipy.linalg.expm(pub.leader_dynamics * (s - seg)) for s in into])
    w = smooth_step((into - (seg - blend)) / blend)
    B = np.zeros((T, 4, 4 * M))
    for k in range(T):
        B[k, :, 4 * m[k] : 4 * m[k] + 4] = (1.0 - w[k]) * flow[k]
        if w[k] > 0.0:
            B[k, :, 4 * m[k] + 4 : 4 * m[k] + 8] = w[k] * flow_next[k]
    return B


def responses(pub: PublicKnowledge, n: int, basis: np.ndarray, c: np.ndarray, target: int) -> np.ndarray:
    """(T, 4, P) the target's message as a linear map of theta = (eta(0), x_1(0)..x_n(0), pads) for the
    scales c (n + 1,), by running the observer's exact update on a batch of unit unknowns."""
    T, _, Q = basis.shape
    P = 4 + 4 * n + Q
    ins = [[a for a, b in pub.edges if b == i] for i in range(n + 1)]
    W = np.zeros((n + 1, n + 1))
    for i in range(1, n + 1):
        W[i, ins[i]] = 1.0 / len(ins[i])
    a = np.array([0.0] + [np.exp(-pub.observer_gain * len(ins[i]) * pub.dt) for i in range(1, n + 1)])
    phi = pub.step
    X = np.zeros((n + 1, 4, P))
    for j in range(n + 1):
        X[j, :, 4 * j : 4 * j + 4] = np.eye(4)
    out = np.empty((T, 4, P))
    S = np.zeros((4, P))
    for k in range(T):
        S[:, 4 + 4 * n :] = basis[k]
        msg = X + c[:, None, None] * S[None]
        out[k] = msg[target]
        mbar = np.einsum("ij,jap->iap", W, msg) - c[:, None, None] * S[None]
        nxt = np.einsum("ab,ibp->iap", phi, (1.0 - a)[:, None, None] * mbar + a[:, None, None] * X)
        nxt[0] = phi @ X[0]  # the leader follows its model
        X = nxt
    return out


@dataclass
class PadFit:
    """The attacker of the module docstring."""

    public: PublicKnowledge
    name: str = "pad_fit"

    def estimate_offline(
        self, m: np.ndarray, target: int, n: int, watched: np.ndarray | None = None
    ) -> np.ndarray:
        """(T, 4) estimates of agent ``target``'s private value (n agents) from its whole stream m."""
        pub = self.public
        m = np.asarray(m, float)
        T = m.shape[0]
        basis = pad_basis(pub, T)
        c = np.ones(n + 1)

        def fit(cv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            R = responses(pub, n, basis, cv, target).reshape(-1, 4 + 4 * n + basis.shape[2])
            theta = np.linalg.lstsq(R, m.reshape(-1), rcond=None)[0]
            return theta, m.reshape(-1) - R @ theta

        theta, r = fit(c)
        for _ in range(ITERATIONS):
            J = np.empty((r.size, n))
            for j in range(1, n + 1):
                cv = c.copy()
                cv[j] += STEP
                J[:, j - 1] = (fit(cv)[1] - r) / STEP
            c[1:] += np.linalg.lstsq(J, -r, rcond=None)[0]
            theta, r = fit(c)
        mask = c[target] * np.einsum("kaq,q->ka", basis, theta[4 + 4 * n :])  # c_i S, up to the family
        return _anchored(pub, m, mask, watched)


def _anchored(
    pub: PublicKnowledge, m: np.ndarray, mask: np.ndarray, watched: np.ndarray | None
) -> np.ndarray:
    """x = m - mask, with the 4-number family pinned as the inversion pins it: D(k) = Phi^-k mask(k)."""
    psi = powers(pub.step, m.shape[0])  # (Phi computed once: PublicKnowledge.step is an expm each call)
    D = np.linalg.solve(psi, mask[..., None])[..., 0]
    base = m - mask
    r = np.diff(D, axis=0)  # (read only by the gap anchor, which modal has no use for)
    d0 = Inversion(pub)._anchor(m, r, psi, base, D, watched)
    return base - np.einsum("kij,kj->ki", psi, d0)
