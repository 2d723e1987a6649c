"""The eavesdropper family on synthetic streams with known masks, against closed forms and numpy's lstsq."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hmas_mj.control.dynamics import leader_matrices, transition
from hmas_mj.cyber.eavesdroppers import (
    ATTACKERS,
    Colluding,
    Gap,
    ModelFit,
    PublicKnowledge,
    ShapeFit,
    make_attacker,
)
from hmas_mj.cyber.masks.bumps import periodic_bump

DT = 0.01
OMEGA = 0.05  # the paper's leader
T = 4000  # 40 s
PERIOD, WINDOW, SHARP = 10.0, 9.0, 0.02
MU = np.array([0.87, 0.87, 0.06, 0.06])


def _public(phase: float | None = 0.0) -> PublicKnowledge:
    A, _ = leader_matrices(OMEGA)
    return PublicKnowledge(
        DT, A, "periodic", "bump", SHARP, WINDOW, PERIOD, phase, 0.0, None, ((2, 1), (3, 1))
    )


def _leader_stream(x0: tuple[float, ...] = (3.0, -2.0, 0.4, 0.1)) -> np.ndarray:
    """A private value exactly in the leader's span: x_k = Phi^k x0."""
    A, _ = leader_matrices(OMEGA)
    phi = transition(A, DT)
    x = np.empty((T, 4))
    x[0] = x0
    for k in range(1, T):
        x[k] = phi @ x[k - 1]
    return x


def _mask(scale: float = 1.1, shift: float = 0.0) -> np.ndarray:
    t = np.arange(T) * DT
    return scale * MU * periodic_bump(t - shift, PERIOD, WINDOW, SHARP)[:, None]


def _attackers(public: PublicKnowledge) -> list:
    return [make_attacker(n, public) for n in ATTACKERS]


def _estimate(a, m: np.ndarray) -> np.ndarray:
    return a.estimate_many([m]) if isinstance(a, Colluding) else a.estimate(m)


@pytest.mark.parametrize("name", ATTACKERS)
def test_masks_off_every_eavesdropper_recovers_the_private_value(name: str) -> None:
    x = _leader_stream()
    a = make_attacker(name, _public())
    err = np.abs(_estimate(a, x) - x).max()
    assert err < 1e-8


def test_naive_error_is_the_mask() -> None:
    x, d = _leader_stream(), _mask()
    est = make_attacker("naive", _public()).estimate(x + d)
    np.testing.assert_allclose(est - x, d, atol=1e-12)


def test_gap_with_the_public_schedule_removes_a_periodic_mask() -> None:
    # The bump is zero outside its windows, so the last gap sample carried by Phi is the private value.
    x, d = _leader_stream(), _mask()
    a = Gap(_public())
    clean = a.clean(x + d)
    assert np.abs(d[clean]).max() == 0.0 and clean.mean() > 0.05
    est = a.estimate(x + d)
    first = np.argmax(clean)
    assert np.abs(est[first:] - x[first:]).max() < 1e-8


def test_gap_finds_a_secret_phase_from_the_stream() -> None:
    x, d = _leader_stream(), _mask(shift=3.7)
    a = Gap(_public(phase=None))
    clean = a.clean(x + d)
    late = clean & (np.arange(T) * DT > 2 * PERIOD + 1.0)
    assert late.sum() > 0.05 * T * 0.4
    # what it takes as clean lies in the true gaps, up to a few samples at their edges (where the bump is
    # still under 5% of its peak); the flat top of the bump, which a residual test takes as clean, is not
    masked = np.abs(d[late, 0]) > 1e-9
    assert masked.mean() < 0.1
    assert np.abs(d[late, 0]).max() < 0.05 * np.abs(d[:, 0]).max()


def test_model_fit_error_is_the_least_squares_projection_of_the_mask() -> None:
    # oracle: the explicit stacked least-squares problem solved by numpy
    x, d = _leader_stream(), _mask()
    a = ModelFit(_public(), fit_window=5.0, stride=5)
    est = a.estimate(x + d)
    A, _ = leader_matrices(OMEGA)
    n = int(round(5.0 / (DT * 5)))
    for k in (1200, 2345, 3999):
        rows = [transition(A, -5 * i * DT) for i in range(n)]
        M = np.vstack(rows)
        y = np.concatenate([(x + d)[k - 5 * i] for i in range(n)])
        sol = np.linalg.lstsq(M, y, rcond=None)[0]
        np.testing.assert_allclose(est[k], sol, atol=1e-8)
        assert np.linalg.norm(est[k] - x[k]) > 1e-3  # the bump is not in the span: some of it is left
    # the first steps fit the samples there are: k // 5 + 1 of them (one sample is taken as it is)
    for k in (0, 4, 5, 9, 123, 490, 494):
        cnt = k // 5 + 1
        if cnt == 1:
            assert np.array_equal(est[k], (x + d)[k])
            continue
        M = np.vstack([transition(A, -5 * i * DT) for i in range(cnt)])
        y = np.concatenate([(x + d)[k - 5 * i] for i in range(cnt)])
        np.testing.assert_allclose(est[k], np.linalg.lstsq(M, y, rcond=None)[0], atol=1e-8)


def test_shape_fit_removes_a_mask_of_its_family() -> None:
    x, d = _leader_stream(), _mask(scale=0.9)
    a = ShapeFit(_public())
    est = a.estimate(x + d)
    start = int(round(a.fit_window / DT))
    assert a.fits > 0
    assert np.abs(est[start:] - x[start:]).max() < 1e-6
    # and a naive reading of the same stream is off by the mask
    assert np.abs(d[start:]).max() > 0.5


def test_colluding_uses_whichever_tapped_sender_is_clean() -> None:
    # Two senders follow the same leader; their windows have secret phases 5 s apart, so each one's gap
    # falls inside the other's window: the target's stream is carried from the other's gaps too.
    x = _leader_stream()
    pub = _public(phase=None)
    d1, d2 = _mask(), _mask(shift=5.0)
    est = Colluding(pub, k=2).estimate_many([x + d1, x + d2])
    naive = np.linalg.norm((d1)[:, :2], axis=1)
    err = np.linalg.norm((est - x)[:, :2], axis=1)
    late = np.arange(T) * DT > 2 * PERIOD + 1.0  # the phases are found after two periods
    assert np.sqrt(np.mean(err[late] ** 2)) < 0.2 * np.sqrt(np.mean(naive[late] ** 2))
    # where only the other sender is clean, the estimate is its message
    gap = Gap(pub)
    only_other = gap.clean(x + d2) & ~gap.clean(x + d1)
    assert only_other.sum() > 50
    np.testing.assert_array_equal(est[only_other], (x + d2)[only_other])


@pytest.mark.parametrize("name", ATTACKERS)
def test_eavesdroppers_are_causal(name: str) -> None:
    x, d = _leader_stream(), _mask()
    m = x + d
    a = make_attacker(name, _public())
    k = 2500
    other = m.copy()
    other[k + 1 :] += np.random.default_rng(0).normal(size=other[k + 1 :].shape)
    np.testing.assert_array_equal(
        _estimate(a, m)[: k + 1], _estimate(make_attacker(name, _public()), other)[: k + 1]
    )


def _walk(obj, seen=None):
    """Every object reachable from obj through dataclass fields, attributes, containers."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return
    seen.add(id(obj))
    yield obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        children = [getattr(obj, f.name) for f in dataclasses.fields(obj)]
        children += list(vars(obj).values())
    elif isinstance(obj, dict):
        children = list(obj.keys()) + list(obj.values())
    elif isinstance(obj, (list, tuple, set, frozenset)):
        children = list(obj)
    elif hasattr(obj, "__dict__") and not isinstance(obj, type):
        children = list(vars(obj).values())
    else:
        children = []
    for c in children:
        yield from _walk(c, seen)


def test_no_eavesdropper_can_reach_a_key_or_the_channel() -> None:
    from hmas_mj.cyber.eavesdroppers import public_knowledge
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    sc = load_scenario(
        "scenarios/privacy_agent4.toml",
        ["run.duration=0.1", "run.eval_window=[0.0, 0.1]", "output.rrd=false"],
    )
    sim = Simulation(sc)
    pub = public_knowledge(sc)
    allowed = (int, float, str, bool, type(None), tuple, np.ndarray, PublicKnowledge)
    for a in _attackers(pub):
        for o in _walk(a):
            assert isinstance(o, allowed) or o is a, (a.name, type(o))
            if isinstance(o, np.ndarray):
                # nothing the channel keeps secret: the scales, the clocks, the threat directions
                for secret in (sim.channel.scales, sim.channel.tau, sim.channel.masker.threat_mu):
                    assert o.shape != secret.shape or not np.array_equal(o, secret)


@pytest.mark.parametrize("zero_mean", [False, True])
def test_the_shape_fits_compiled_grids_are_the_numpy_formulas_bit_for_bit(zero_mean: bool) -> None:
    from hmas_mj.cyber.masks.bumps import (
        bump, bump_grid, bump_train_grid, zero_mean_bump, zero_mean_constants,
    )  # fmt: skip

    shape = zero_mean_bump if zero_mean else bump
    rng = np.random.default_rng(3)
    for _ in range(20):
        s = float(rng.choice([0.01, 0.02, 0.04]))
        consts = zero_mean_constants(s) if zero_mean else (0.0, 1.0)
        t = 50.0 - 0.1 * np.arange(int(rng.integers(3, 40))) + rng.uniform(0, 0.1)
        length = float(rng.choice([2.0, 4.0, 9.0]))
        t0 = np.arange(t[-1] - length - 1.0, t[0], 0.2)
        want = shape(t[None, :], t0[:, None], t0[:, None] + length, s)
        got = bump_grid(t, t0, length, s, zero_mean, *consts)
        assert want.any() and np.array_equal(got, want)
        period, window = float(rng.uniform(5, 20)), float(rng.uniform(1, 4))
        ph = np.arange(0.0, period, 0.2)
        local = t[None, :] - ph[:, None]
        start = np.floor(local / period) * period
        want = shape(local, start, start + window, s)
        got = bump_train_grid(t, ph, period, window, s, zero_mean, *consts)
        assert np.array_equal(got, want)
