"""The ``inversion`` eavesdropper against synthetic streams of the observer (10), where the answer is known.

A four-node network (the leader and three agents on a ring) is run with the observer's exact update and
a mask per sender, written here from the equations, not through the channel: the private values x_j and
every message m_j are then known exactly, and each test states what the theory in hmas_mj.cyber.inversion
says the attacker can or cannot recover.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from hmas_mj.control.dynamics import leader_matrices
from hmas_mj.cyber.eavesdroppers import PublicKnowledge
from hmas_mj.cyber.inversion import Inversion
from hmas_mj.cyber.masks.bumps import periodic_bump

DT, OMEGA, GAIN, T = 0.01, 0.07, 1.5, 4000
A, _ = leader_matrices(OMEGA)
PHI = scipy.linalg.expm(A * DT)
EDGES = ((0, 1), (1, 2), (2, 1), (2, 3), (3, 2), (3, 1), (1, 3))  # 1 hears the leader, 2 and 3 each other
MU = np.array([0.6, 0.6, 0.04, 0.04])


def _network(add, subtract, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(T, 4, 4) sent messages m_j (j = 0 the leader) and (T, 3, 4) private values x_j of the observer
    (10) advanced exactly, with ``add(k, j)`` the mask sender j adds at step k and ``subtract(k, i)`` what
    receiver i removes from each message it hears; ``start`` (3, 4) moves the agents' initial estimates."""
    eta = np.array([0.0, 10.0, 0.7, 0.0])
    x = np.array([[0.3, 9.5, 0.6, 0.1], [-0.4, 10.6, 0.8, -0.1], [0.2, 10.2, 0.65, 0.05]])
    if start is not None:
        x = x + start
    sent, private = np.empty((T, 4, 4)), np.empty((T, 3, 4))
    for k in range(T):
        private[k] = x
        sent[k, 0] = eta + add(k, 0)
        sent[k, 1:] = x + np.array([add(k, j) for j in (1, 2, 3)])
        nxt = np.empty_like(x)
        for i in (1, 2, 3):
            ins = [a for a, b in EDGES if b == i]
            mbar = np.mean([sent[k, a] for a in ins], axis=0) - subtract(k, i)
            a_ = np.exp(-GAIN * len(ins) * DT)
            nxt[i - 1] = PHI @ (mbar + a_ * (x[i - 1] - mbar))
        x, eta = nxt, PHI @ eta
    return sent, private


def _public(scheme: str, **kw) -> PublicKnowledge:
    return PublicKnowledge(DT, A, scheme, edges=EDGES, observer_gain=GAIN, **kw)


def _attack(pub: PublicKnowledge, sent: np.ndarray, target: int, watched=None) -> np.ndarray:
    inv = Inversion(pub)
    return inv.estimate_many([sent[:, j] for j in inv.links(target)], watched)


def test_an_unsubtracted_mask_is_removed_exactly_whatever_it_is() -> None:
    rng = np.random.default_rng(3)
    noise = rng.normal(size=(T, 4, 4)) * MU  # fresh every message, as the noise scheme draws it
    sent, private = _network(lambda k, j: noise[k, j], lambda k, i: np.zeros(4))
    for target in (1, 2, 3):
        est = _attack(_public("noise"), sent, target)
        err = np.abs(est - private[:, target - 1])[1000:]
        assert err.max() < 1e-9  # exact after the contraction a^k has run out
        assert np.abs(sent[1000:, target] - private[1000:, target - 1]).max() > 0.5  # (the mask is there)


def _periodic(k: int, j: int, scale=(1.0, 0.9, 1.1, 1.05)) -> np.ndarray:
    return scale[j] * MU * float(periodic_bump(np.array([k * DT - 0.37]), 10.0, 9.0, 0.02)[0])


def test_a_self_cancelling_mask_with_gaps_is_removed_exactly_after_the_first_gap() -> None:
    # periodic: receivers subtract their own mask. The schedule's phase (0.37 s) is not public here.
    sent, private = _network(_periodic, lambda k, i: _periodic(k, i))
    pub = _public("periodic", window=9.0, period=10.0)
    for target in (1, 2, 3):
        est = _attack(pub, sent, target)
        after = slice(int(10.6 / DT), None)  # the first gap is (9.37, 10.37) s
        assert np.abs(est - private[:, target - 1])[after].max() < 1e-8


def test_a_self_cancelling_model_trajectory_mask_is_not_identifiable_from_the_wire() -> None:
    """delta_j = c_j Phi^k z (one pad forever) and receivers subtract their own: the private values x and
    x + (one leader-model trajectory) give the same wire bit for bit, so no attacker can tell them apart.
    The inversion's error is then what anchors it: zero anchor, the mask; the watched leader, its error."""
    z = np.array([0.5, -0.4, 0.03, 0.02])
    pad = np.array([np.linalg.matrix_power(PHI, k) @ z for k in range(T)])
    c = (1.0, 0.9, 1.1, 1.05)
    sent, private = _network(lambda k, j: c[j] * pad[k], lambda k, i: c[i] * pad[k])
    # A second world: the same wire from other private values (x shifted by a model trajectory and the
    # masks by minus it) is consistent with every equation the attacker knows: the wire is the same.
    shift = np.array([np.linalg.matrix_power(PHI, k) @ np.array([0.2, 0.1, 0.0, 0.01]) for k in range(T)])
    sent2, private2 = _network(
        lambda k, j: c[j] * pad[k] - (shift[k] if j == 1 else 0.0),
        lambda k, i: c[i] * pad[k] - (shift[k] if i == 1 else 0.0),
        start=np.array([shift[0], np.zeros(4), np.zeros(4)]),
    )
    # (world 2: node 1 adds and removes pad - shift; its private value moves by the shift, its wire not)
    assert np.abs(private2[:, 0] - private[:, 0] - shift).max() < 1e-9
    assert np.abs(sent2[:, 1] - sent[:, 1]).max() < 1e-9
    pub = _public("modal")  # no segment: nothing pins d0
    est = _attack(pub, sent, 1)
    err = np.hypot(*(est - private[:, 0])[:, :2].T)
    assert err[2000:].min() > 0.3  # the pad's size: the wire alone does not determine it
    # A prior anchors it: the leader plus 5 cm of white noise. The private value is not the leader (the
    # scales' spread leaks the pad into it, a few cm): the fit removes the noise, not that bias.
    eta = np.array([np.linalg.matrix_power(PHI, k) @ np.array([0.0, 10.0, 0.7, 0.0]) for k in range(T)])
    watched = eta[:, :2] + np.random.default_rng(0).normal(scale=0.05, size=(T, 2))
    est = _attack(pub, sent, 1, watched)
    late = slice(T // 2, None)
    err = np.sqrt(np.mean(np.sum((est - private[:, 0])[late, :2] ** 2, axis=1)))
    prior = np.sqrt(np.mean(np.sum((watched - private[:, 0, :2])[late] ** 2, axis=1)))
    bias = np.sqrt(np.mean(np.sum((eta - private[:, 0])[late, :2] ** 2, axis=1)))
    assert err < 0.5 * prior and err < 2 * bias


@pytest.mark.parametrize("target", [1, 2, 3])
def test_the_inversion_is_causal(target: int) -> None:
    rng = np.random.default_rng(1)
    noise = rng.normal(size=(T, 4, 4)) * MU
    sent, _ = _network(lambda k, j: noise[k, j], lambda k, i: np.zeros(4))
    pub = _public("noise")
    est = _attack(pub, sent, target)
    cut = 2500
    changed = sent.copy()
    changed[cut:] += 5.0
    assert np.array_equal(_attack(pub, changed, target)[:cut], est[:cut])


def _pads(seed: int, seg: float = 10.0, blend: float = 2.0) -> np.ndarray:
    """(T, 4) a modal-like pad: per segment a leader-model trajectory from a pad of fixed position and
    velocity norms in a random direction, blended smoothly into the next over the segment's last 2 s."""
    from hmas_mj.cyber.masks.bumps import smooth_step

    ang = np.random.default_rng(seed).uniform(0, 2 * np.pi, size=(8, 2))
    z = np.stack([0.8 * np.cos(ang[:, 0]), 0.8 * np.sin(ang[:, 0]), 0.06 * np.cos(ang[:, 1]),
                  0.06 * np.sin(ang[:, 1])], axis=1)  # fmt: skip
    out = np.empty((T, 4))
    for k in range(T):
        t = k * DT
        m = int(t // seg)
        s = t - m * seg
        out[k] = scipy.linalg.expm(A * s) @ z[m]
        if s > seg - blend:
            w = float(smooth_step(np.array([(s - (seg - blend)) / blend]))[0])
            out[k] = (1 - w) * out[k] + w * (scipy.linalg.expm(A * (s - seg)) @ z[m + 1])
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_modal_pads_equal_norms_pin_the_private_value_from_the_third_segment(seed: int) -> None:
    pad = _pads(seed)
    c = (1.0, 0.93, 1.08, 1.02)
    sent, private = _network(lambda k, j: c[j] * pad[k], lambda k, i: c[i] * pad[k])
    eta = np.array([np.linalg.matrix_power(PHI, k) @ np.array([0.0, 10.0, 0.7, 0.0]) for k in range(T)])
    pub = _public("modal", segment=10.0, blend=2.0)
    for target in (1, 3):
        est = _attack(pub, sent, target, eta[:, :2])
        err = np.hypot(*(est - private[:, target - 1])[:, :2].T)
        assert err[int(21 / DT) :].max() < 1e-3  # boundaries at 0, 10, 20 s heard
        assert err[: int(9 / DT)].max() > 1e-2  # before: the prior's anchor only


@pytest.mark.slow
def test_one_link_pad_fit_recovers_a_modal_private_value_offline() -> None:
    """pad_fit reads the target's own link only: the network's response to (scales, initial states,
    pads) fitted to that one stream, then pinned by the pads' equal norms from the third segment."""
    from hmas_mj.cyber.pad_fit import PadFit

    pad = _pads(2)
    c = (1.0, 0.93, 1.08, 1.02)
    sent, private = _network(lambda k, j: c[j] * pad[k], lambda k, i: c[i] * pad[k])
    eta = np.array([np.linalg.matrix_power(PHI, k) @ np.array([0.0, 10.0, 0.7, 0.0]) for k in range(T)])
    pub = _public("modal", segment=10.0, blend=2.0)
    for target in (2, 3):
        est = PadFit(pub).estimate_offline(sent[:, target], target, 3, eta[:, :2])
        err = np.hypot(*(est - private[:, target - 1])[:, :2].T)
        assert err[int(21 / DT) :].max() < 1e-6
        # one link without the fit: the message is off by the pad
        assert np.hypot(*(sent[:, target] - private[:, target - 1])[:, :2].T)[int(21 / DT) :].min() > 0.1


@pytest.mark.slow
def test_the_prior_anchor_reaches_the_cramer_rao_bound_by_monte_carlo() -> None:
    """Where nothing but the prior pins the family (one pad forever), the inversion's least-squares anchor
    is efficient: its RMSE over noise draws matches prior_bound at every step checked."""
    from hmas_mj.cyber.inversion import prior_bound

    z = np.array([0.5, -0.4, 0.03, 0.02])
    pad = np.array([np.linalg.matrix_power(PHI, k) @ z for k in range(T)])
    c = (1.0, 0.9, 1.1, 1.05)
    sent, private = _network(lambda k, j: c[j] * pad[k], lambda k, i: c[i] * pad[k])
    pub = _public("modal")
    sigma = 0.05
    bound = prior_bound(pub, T, sigma)
    rng = np.random.default_rng(11)
    checks = np.array([400, 1500, T - 1])
    errs = []
    for _ in range(200):
        watched = private[:, 0, :2] + rng.normal(scale=sigma, size=(T, 2))  # an unbiased white prior
        est = _attack(pub, sent, 1, watched)
        errs.append(np.sum((est - private[:, 0])[checks, :2] ** 2, axis=1))
    rmse = np.sqrt(np.mean(errs, axis=0))
    np.testing.assert_allclose(rmse, bound[checks], rtol=0.15)
    assert bound[T - 1] < bound[400] < sigma  # the run averages the prior's noise down
