"""The ``inversion`` eavesdropper: the target's observer (10) run backwards from its incoming links.

Threat model: the attacker taps the target i's outgoing link and every link into it (its in-neighbours,
from the public graph), without loss, and knows the observer equation (10) with its gain k (the design's
published constant), the control step and A^eta. Receiver i updates its private value exactly over a
step (hmas_mj.cyber.observer), with a = exp(-k d_i dt), Phi = exp(A^eta dt) and wbar the mean of the
in-neighbours' messages as sent:

    x(k+1) = Phi ((1 - a) (wbar(k) - delta'(k)) + a x(k)),    m(k) = x(k) + delta(k),

where delta is what i adds to its message and delta' what it subtracts from every message it receives
(its own periodic or modal mask). Everything in

    r(k) = m(k+1) - Phi ((1 - a) wbar(k) + a m(k)) = delta(k+1) - Phi (a delta(k) + (1 - a) delta'(k))

is on the wire. Two cases, by the scheme's public design:

* **Nobody subtracts** (delta' = 0: ``none``, ``vanishing``, ``permanent``, ``noise``):
  delta(k+1) = a Phi delta(k) + r(k) contracts at the rate a per step, so from any start the mask, and
  x = m - delta, are recovered exactly within a few hundred steps. These schemes hide nothing from this
  attacker.
* **Self-cancelling** (delta' = delta: ``periodic``, ``modal``, ``ipp`` outside its threat windows):
  delta(k+1) = Phi delta(k) + r(k) is marginally stable, so the wire fixes the private trajectory up to
  one trajectory of the leader's model, x(k) = base(k) - Phi^k d0 with d0 (4 numbers) unknown. This is
  the identifiability bound: no attacker on these links can do worse than knowing x up to those 4
  numbers, and nothing on the wire alone determines them. Any one public fact about the mask pins them:
  - where the schedule has gaps (``periodic``, ``ipp``: the mask is zero there, and r vanishes, public
    schedule or not), d0 = -D(k) at any gap sample, and x is exact;
  - otherwise the prior (the robots as watched, :func:`hmas_mj.cyber.eavesdroppers.watched_leader`)
    anchors it: d0 by least squares of base(k) - Phi^k d0 against the watched leader over everything
    heard so far. Its error falls as the prior's errors average out (a few centimetres over 76 s);
  - for ``modal``, the pads' equal norms (the outside reviewers' fit, docs/privacy.md): from the third
    segment start on, d0 and the two norms by least squares (:meth:`Inversion._pads`), exactly to
    rounding on privacy_agent4 (20 keys).

Where only the prior pins the family, :func:`prior_bound` is the Cramer-Rao bound for a white prior,
and the prior anchor reaches it.

The estimate at step k uses messages 0..k only (and the watched leader up to k).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.optimize import least_squares

from hmas_mj.cyber.eavesdroppers import PublicKnowledge

#: the schemes whose receivers subtract their own mask (delta' = delta): the marginal case
SELF_CANCELLING = ("periodic", "ipp", "modal")
#: where nobody subtracts: the contracting case
UNSUBTRACTED = ("none", "vanishing", "permanent", "noise")
#: a residual this small, relative to the stream's size, is rounding: the mask is zero at both ends
ZERO_RESIDUAL = 1e-11
#: [s] how long r must vanish before the attacker takes the stretch for a gap
GAP_RUN = 0.2
#: ``modal``: segment starts before the pad-norm fit replaces the prior's anchor (two equations each
#: against six unknowns; started from the prior's d0, 3 settle on the right one: privacy_agent4, 8 keys)
PADS_NEEDED = 3


def _norms(starts: list[tuple[np.ndarray, np.ndarray]], d0: np.ndarray) -> np.ndarray:
    """The mean position and velocity norms of the pads at the boundaries for this d0 (a start)."""
    v = np.array([phi @ (d0 + Db) for phi, Db in starts])
    return np.array([np.hypot(v[:, 0], v[:, 1]).mean(), np.hypot(v[:, 2], v[:, 3]).mean()])


def _pad_residuals(p: np.ndarray, starts: list[tuple[np.ndarray, np.ndarray]], w: float) -> np.ndarray:
    """|position| - rho_p and (|velocity| - rho_v) / w of every pad start, for p = (d0, rho_p, rho_v)."""
    v = np.array([phi @ (p[:4] + Db) for phi, Db in starts])
    return np.concatenate([np.hypot(v[:, 0], v[:, 1]) - p[4], (np.hypot(v[:, 2], v[:, 3]) - p[5]) / w])


def powers(phi: np.ndarray, steps: int) -> np.ndarray:
    """(steps, 4, 4) Phi^k, k = 0..steps-1, by repeated products (as the observer steps)."""
    psi = np.empty((steps, 4, 4))
    psi[0] = np.eye(4)
    for k in range(1, steps):
        psi[k] = phi @ psi[k - 1]
    return psi


@dataclass
class Inversion:
    """The attacker of the module docstring. ``links(target)`` names the streams it taps, the target's
    first; ``estimate_many(streams, watched)`` returns (T, 4) estimates of the target's private value."""

    public: PublicKnowledge
    name: str = "inversion"

    def links(self, target: int) -> list[int]:
        """The target, then every sender it listens to (the public graph)."""
        return [target, *sorted({a for a, b in self.public.edges if b == target and a != target})]

    def estimate(self, m: np.ndarray) -> np.ndarray:
        """One link alone gives this attacker nothing to invert: the message itself."""
        return np.array(m, dtype=float)

    def estimate_many(self, streams: Sequence[np.ndarray], watched: np.ndarray | None = None) -> np.ndarray:
        pub = self.public
        m = np.asarray(streams[0], float)
        if len(streams) < 2 or pub.observer_gain is None:
            return m.copy()
        wbar = np.mean([np.asarray(s, float) for s in streams[1:]], axis=0)
        a = float(np.exp(-pub.observer_gain * (len(streams) - 1) * pub.dt))
        phi = pub.step
        T = m.shape[0]
        r = m[1:] - ((1.0 - a) * wbar[:-1] + a * m[:-1]) @ phi.T  # (T - 1, 4)
        if pub.scheme not in SELF_CANCELLING:
            # delta(k+1) = a Phi delta(k) + r(k): contracting from delta = 0 (a guess); 1e-16 after ~900 steps
            delta = np.zeros((T, 4))
            step = a * phi
            for k in range(T - 1):
                delta[k + 1] = step @ delta[k] + r[k]
            return m - delta
        # delta(k) = Phi^k (d0 + D(k)), D(k) = sum_{l < k} Phi^-(l+1) r(l)
        psi = powers(phi, T)
        back = np.linalg.solve(psi[1:], r[..., None])[..., 0]  # Phi^-(k+1) r(k)
        D = np.concatenate([np.zeros((1, 4)), np.cumsum(back, axis=0)])
        base = m - np.einsum("kij,kj->ki", psi, D)  # x(k) = base(k) - Phi^k d0
        d0 = self._anchor(m, r, psi, base, D, watched)
        return base - np.einsum("kij,kj->ki", psi, d0)

    def _anchor(self, m: np.ndarray, r: np.ndarray, psi: np.ndarray, base: np.ndarray, D: np.ndarray,
                watched: np.ndarray | None) -> np.ndarray:  # fmt: skip
        """(T, 4) d0 as known at each step: from the last gap sample heard (-D there: every gap gives the
        same d0 until an ipp threat window, which the receivers do not subtract, shifts D), else the
        least-squares fit of the position to the watched leader so far, else zero.

        A gap is where r vanishes for ``GAP_RUN`` seconds: a bump is never a trajectory of the leader's
        model, so inside a window r is not zero, and in a gap (mask zero at both ends of a step) it is,
        to rounding. No schedule is needed: the keyed preset's secret phase does not hide the gaps."""
        T = m.shape[0]
        d0 = np.zeros((T, 4))
        have = np.zeros(T, dtype=bool)
        pub = self.public
        if pub.period and pub.window and pub.window < pub.period:
            scale = max(1.0, float(np.abs(m).max()))
            # at step k: r(k - 1) vanishes
            still = np.concatenate([[False], np.hypot(r[:, 0], r[:, 1]) < ZERO_RESIDUAL * scale])
            n = max(2, int(round(GAP_RUN / pub.dt)))
            run = np.convolve(still.astype(float), np.ones(n), "full")[:T] >= n  # the last n all still
            last = np.maximum.accumulate(np.where(run, np.arange(T), -1))  # the last gap sample so far
            have = last >= 0
            d0[have] = -D[last[have]]
        if watched is not None and not have.all():
            C = psi[:, :2, :]  # (T, 2, 4): the position of Phi^k d0
            y = base[:, :2] - watched
            N = np.cumsum(np.einsum("kai,kaj->kij", C, C), axis=0)
            b = np.cumsum(np.einsum("kai,ka->ki", C, y), axis=0)
            k = np.nonzero(~have)[0]  # (least squares, as lstsq gives it, for every step at once)
            d0[k] = (np.linalg.pinv(N[k], rcond=4 * np.finfo(float).eps) @ b[k][..., None])[..., 0]
        if pub.scheme == "modal" and pub.segment and pub.blend:
            self._pads(D, d0)
        return d0

    def _pads(self, D: np.ndarray, d0: np.ndarray) -> None:
        """``modal``: refine d0 in place from the pads' equal norms, from the third segment start on.

        Each pad starts at a segment boundary t_b as c_i z_b, with |position| = c_i |(mu_1, mu_2)| and
        |velocity| = c_i |(mu_3, mu_4)| for every pad (modal.py); there delta(t_b) = Phi(t_b) (d0 + D_b),
        D_b the (constant) D of the segment that follows. Unknowns: d0 and the two norms, found by least
        squares over the boundaries heard so far (two equations each; from :data:`PADS_NEEDED` on, started
        from the prior's d0, then from the previous fit). The boundaries are the segment length apart
        (public); their phase is the circular mean of |D(k+1) - D(k)| (nonzero only in the
        blends, which end at the boundaries), as heard up to then."""
        pub = self.public
        seg, blend, dt = float(pub.segment), float(pub.blend), pub.dt
        T = D.shape[0]
        w = float(np.sqrt(-pub.leader_dynamics[2, 0])) if pub.leader_dynamics[2, 0] < 0 else 1.0
        # |D(k+1) - D(k)| = |Phi^-(k+1) r(k)|: the blends, symmetric about their centres in the leader's
        # flowed-back frame (|r| itself is not: Phi is no isometry of (p, v), which biased the phase)
        weight = np.linalg.norm(np.diff(D, axis=0), axis=1)
        weight[weight < ZERO_RESIDUAL * max(1.0, float(np.abs(D).max()))] = 0.0  # rounding: no blend
        turn = np.exp(2j * np.pi * ((np.arange(T - 1) + 0.5) * dt + blend / 2) / seg)
        heard = np.cumsum(weight * turn)  # the phase's evidence up to each step
        starts: list[tuple[np.ndarray, np.ndarray]] = []
        blends = np.nonzero(weight > 0.0)[0]
        if not blends.size:
            return
        k_first = int(blends[0]) + int(round(blend / dt))  # the first blend heard to its end
        guess = None
        t_b = None
        while True:
            # the next boundary, one segment after the last (the first: the earliest after -seg / 2), at the
            # phase heard up to when it is used (the first blend's end, or the boundary itself)
            k_b = 0
            for _ in range(2):  # (the phase moves with what is heard up to the boundary: settle it)
                k_use = min(T - 2, max(k_first, k_b))
                phase = (np.angle(heard[k_use]) * seg / (2 * np.pi)) % seg
                want = -0.5 * seg if t_b is None else t_b + seg
                shift = np.ceil((want - phase) / seg) if t_b is None else np.round((want - phase) / seg)
                t_new = phase + shift * seg
                k_b = max(0, int(np.ceil(t_new / dt))) + 1
            t_b = t_new
            if k_b >= T:
                break
            phi_b = scipy.linalg.expm(pub.leader_dynamics * t_b)
            starts.append((phi_b, D[k_b]))
            if len(starts) < PADS_NEEDED:
                continue
            x0 = d0[k_b] if guess is None else guess
            fit = least_squares(_pad_residuals, np.r_[x0, _norms(starts, x0)], args=(starts, w))
            guess = fit.x[:4]
            k_from = max(k_b, k_first)
            k_next = min(T, max(k_from, int(np.ceil((t_b + seg) / dt)) + 1))
            d0[k_from:k_next] = guess


def prior_bound(public: PublicKnowledge, steps: int, sigma: float) -> np.ndarray:
    """(steps,) the Cramer-Rao bound [m] on the position error of any unbiased estimate of the private
    value at step k, from the wire and a prior that sees it with white noise of ``sigma`` [m] per axis,
    where nothing but the prior pins the leader-model family (a self-cancelling mask without gaps or
    pad structure). The wire fixes x(k) = base(k) - Phi^k d0, so the prior's samples up to k are a
    linear-Gaussian measurement of d0: J_k = sum_{l <= k} (C Phi^l)^T (C Phi^l) / sigma^2, and the bound
    is sqrt(trace(C Phi^k J_k^-1 (C Phi^k)^T)); inf while J_k is singular. The inversion's prior anchor
    (least squares) is efficient for this model: it reaches the bound (tests/test_inversion.py)."""
    C = powers(public.step, steps)[:, :2, :]
    J = np.cumsum(np.einsum("kai,kaj->kij", C, C), axis=0) / sigma**2
    out = np.full(steps, np.inf)
    ok = np.linalg.cond(J) < 1e12  # (the first two samples leave d0's velocity part unseen)
    cov = np.einsum("kai,kij,kbj->kab", C[ok], np.linalg.inv(J[ok]), C[ok])
    out[ok] = np.sqrt(np.trace(cov, axis1=1, axis2=2))
    return out
