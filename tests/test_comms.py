"""Masks, decoding, packet loss, the distributed observer and the eavesdropper."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from conftest import PAPER, paper_raw
from hmas_mj.control.dynamics import leader_matrices, transition
from hmas_mj.cyber.comms import PAPER_SCALES, Channel
from hmas_mj.cyber.masks.bumps import bump, periodic_bump
from hmas_mj.loading import load_scenario, parse_scenario
from hmas_mj.sim.runner import Simulation


def _derivatives(f, t: float, h: float, order: int = 4) -> list[float]:
    """f and its first ``order`` derivatives at t by central finite differences of step h."""
    out = [float(f(t))]
    for k in range(1, order + 1):
        # k-th central difference: sum_m (-1)^m C(k, m) f(t + (k/2 - m) h) / h^k
        from math import comb

        out.append(sum((-1) ** m * comb(k, m) * float(f(t + (k / 2 - m) * h)) for m in range(k + 1)) / h**k)
    return out


def test_bump_and_its_first_four_derivatives_vanish_at_the_window_edges() -> None:
    t0, t1, s = 2.0, 11.0, 0.02

    def f(t: float) -> float:
        return float(bump(t, t0, t1, s))

    for edge in (t0, t1):
        for t in (edge - 1e-3, edge, edge + 1e-3):
            for k, d in enumerate(_derivatives(f, t, 1e-4)):
                assert abs(d) < 1e-12, f"derivative {k} at t = {t}"
    # The same finite differences see the bump's slopes inside the window (so the check can fail).
    assert all(abs(d) > 1e-3 for d in _derivatives(f, t0 + 0.3, 1e-3)[1:])
    # Its peak, at the midpoint, is exp(-4 s) (errata 19).
    assert bump(6.5, t0, t1, s) == pytest.approx(np.exp(-4 * s))
    t = np.linspace(t0, t1, 20001)
    assert bump(t, t0, t1, s).max() <= np.exp(-4 * s) + 1e-12


def test_mask_never_exceeds_its_amplitude() -> None:
    raw = paper_raw()
    raw["privacy"] = {"scheme": "periodic"}
    ch = _channel(raw)
    for t in np.linspace(0, 60, 601):
        delta, _ = ch.masks(t, np.full(6, np.inf))
        assert np.all(np.abs(delta) <= ch.scales[:, None] * ch.mu + 1e-12)
        assert np.all(np.linalg.norm(delta, axis=1) <= np.linalg.norm(ch.scales[:, None] * ch.mu, axis=1))


def _channel(raw: dict, clocks: np.ndarray | None = None) -> Channel:
    sc = parse_scenario(raw)
    A, _ = leader_matrices(sc.leader.omega)
    clocks = np.zeros(len(sc.agents) + 1) if clocks is None else clocks
    return Channel(sc, np.random.default_rng(0), np.random.default_rng(1), clocks, transition(A, 0.01))


def test_equal_masks_and_synchronous_clocks_cancel_exactly() -> None:
    raw = paper_raw()
    raw["privacy"] = {"scheme": "periodic", "scales": [1.0] * 7}
    ch = _channel(raw)
    rng = np.random.default_rng(2)
    eta, est = rng.normal(size=4), rng.normal(size=(6, 4))
    for t in (3.3, 14.1, 27.9):
        msg = ch.step(t, eta, est, np.full(6, np.inf))
        assert np.abs(msg.masks).max() > 0.5  # inside a window: the messages are masked
        clean = np.vstack([eta, est])[ch.sender]
        # The same mask added and subtracted: exact up to the rounding of one addition.
        assert np.abs(msg.decoded - clean).max() <= 4 * np.finfo(float).eps * max(1.0, np.abs(msg.sent).max())


def test_per_sender_scales_leave_the_residual_c_j_minus_c_i_mu_b() -> None:
    raw = paper_raw()
    raw["privacy"] = {"scheme": "periodic"}  # the paper's scales 0.85, 1.15, ...
    ch = _channel(raw)
    eta, est = np.zeros(4), np.zeros((6, 4))
    t = 4.2
    msg = ch.step(t, eta, est, np.full(6, np.inf))
    b = periodic_bump(t, 10.0, 9.0, 0.02)
    expected = (ch.scales[ch.sender] - ch.scales[ch.receiver])[:, None] * ch.mu * b
    assert msg.decoded == pytest.approx(expected, abs=1e-12)


def test_clock_offsets_leave_a_bounded_residual() -> None:
    """(37): with the receivers' clocks off by up to tau the residual stays within |c_j mu| + |c_i mu|,
    and shrinks with tau (the bump is smooth: Lipschitz)."""
    raw = paper_raw()
    raw["privacy"] = {"scheme": "periodic", "scales": [1.0] * 7}
    peaks = []
    for tau in (0.05, 0.2):
        clocks = np.concatenate([[0.0], np.linspace(-tau, tau, 6)])
        ch = _channel(raw, clocks)
        res = []
        for t in np.arange(0.0, 30.0, 0.01):
            msg = ch.step(t, np.zeros(4), np.zeros((6, 4)), np.full(6, np.inf))
            res.append(np.abs(msg.decoded).max())
        peaks.append(max(res))
        assert peaks[-1] <= 2 * ch.mu.max()
    assert 0 < peaks[0] < peaks[1]


def test_packet_loss_rates_match_their_settings() -> None:
    raw = paper_raw()
    raw["comms"] = {"loss_leader": 0.05, "loss_follower": 0.15}
    ch = _channel(raw)
    lost = np.array(
        [ch.step(0.01 * k, np.zeros(4), np.zeros((6, 4)), np.full(6, np.inf)).lost for k in range(20001)]
    )[1:]
    leader = ch.sender == 0
    n_l, n_f = lost[:, leader].size, lost[:, ~leader].size
    for rate, sample, n in ((0.05, lost[:, leader], n_l), (0.15, lost[:, ~leader], n_f)):
        sigma = np.sqrt(rate * (1 - rate) / n)
        assert abs(sample.mean() - rate) < 4 * sigma  # a 4-sigma band: fails by chance once in 16000


def test_observer_error_matrix_is_hurwitz_and_the_error_converges_at_its_rate() -> None:
    sc = load_scenario(
        PAPER,
        ["observer.kind=distributed", "privacy.scheme=none", "run.duration=40", "run.eval_window=[0.0,40.0]"],
    )
    sim = Simulation(sc)
    H = sim.observer.error_matrix()
    slowest = np.linalg.eigvals(H).real.max()
    assert slowest < 0  # Assumption 3 and k > 0 (errata 7)
    L1 = sim.observer.laplacian()
    assert np.linalg.eigvals(L1).real.min() == pytest.approx(0.198, abs=1e-3)  # errata 5
    tr = sim.run().trajectory.arrays()
    e = (tr["estimates"] - tr["leader"][:, None, :]).reshape(len(tr["time"]), -1)
    assert np.linalg.norm(e[-1]) < 1e-4 * np.linalg.norm(e[0])
    # The error follows exp(H t) e(0) of (38) (the step-wise discretisation drifts by about 0.5% per s).
    for k in (500, 1000, 2000):
        predicted = scipy.linalg.expm(H * k * sim.dt) @ e[0]
        assert np.linalg.norm(e[k] - predicted) <= 0.1 * np.linalg.norm(predicted)


def test_observer_error_stays_bounded_under_masks_and_loss() -> None:
    sc = load_scenario(
        PAPER,
        [
            "observer.kind=distributed",
            "privacy.scheme=ipp",
            "comms.loss_leader=0.05",
            "comms.loss_follower=0.15",
            "run.duration=60",
            "run.eval_window=[20.0,60.0]",
        ],
    )
    tr = Simulation(sc).run().trajectory.arrays()
    err = np.linalg.norm(tr["estimates"][:, :, :2] - tr["leader"][:, None, :2], axis=2)
    assert err[2000:].max() < 1.0  # masks of 0.87-1.2 m do not accumulate


def test_what_the_eavesdropper_reads_is_the_private_value_plus_the_printed_mask() -> None:
    """On ugv4's link, message - private value is exactly scale_4 mu b_P(t), with b_P the bump (6) of
    sharpness r = sharpness L^2 on the windows [mP, mP + window] (written out here, not taken from comms)."""
    over = ["privacy.scheme=periodic", "run.duration=12", "run.eval_window=[0.0,12.0]", "output.rrd=false"]
    sc = load_scenario(PAPER.parent / "privacy_agent4.toml", over)
    tr = Simulation(sc).run().trajectory.arrays()
    t, p = tr["time"], sc.privacy
    seen = tr["eavesdrop_message"] - tr["eavesdrop_private"]
    local, L = np.mod(t, p.period), p.window
    inside = (local > 0) & (local < L)
    b = np.zeros_like(t)
    b[inside] = np.exp(p.sharpness * L * L / ((0.0 - local[inside]) * (L - local[inside])))
    mu = np.array([p.amplitude[0], p.amplitude[0], p.amplitude[1], p.amplitude[1]])
    expected = PAPER_SCALES[4] * mu * b[:, None]
    assert np.abs(expected).max() > 0.9  # the window's peak is in the run
    assert np.allclose(seen, expected, rtol=0, atol=1e-12)


def test_paper_table_i_is_reproduced() -> None:
    """Eavesdropper on agent 4, steps 2500-7501: the paper's 1.2177, 0.3463, 1.3559, 3.52."""
    from hmas_mj.analysis.metrics import compute_metrics

    sc = load_scenario(
        PAPER.parent / "privacy_agent4.toml", ["run.duration=76", "run.eval_window=[25.0,75.0]"]
    )
    m = compute_metrics(Simulation(sc).run())
    p = m["privacy"]["against_private"]
    assert p["privacy_gain"] >= 3.0
    assert p["attacker_rmse"] == pytest.approx(1.2177, rel=0.1)
    assert p["neighbour_rmse"] == pytest.approx(0.3463, rel=0.1)
    assert p["attacker_max"] == pytest.approx(1.3559, rel=0.05)
    # The eavesdropper family on the same run: the naive one is the table's attacker; the calibrated
    # periodic windows fall to an attacker that reads the public schedule or fits the bump family
    # (measured: gain 0.52 and 0.49 against ugv4's weakest receiver; the legitimate receivers do worse
    # than the attacker).
    e = m["privacy"]["eavesdroppers"]
    assert e["tapped"] == ["ugv4"]
    assert e["attackers"]["naive"]["attacker_rmse"]["ugv4"] == pytest.approx(p["attacker_rmse"], rel=1e-12)
    assert set(e["neighbour_rmse"]["ugv4"]) == {"uav3", "uav5"}  # every receiver of ugv4
    for att in ("gap", "shape_fit"):
        assert e["attackers"][att]["min_privacy_gain"] < 1.0


def test_spread_threat_masks_keep_their_size_and_cancel_when_all_open() -> None:
    raw = paper_raw()
    raw["privacy"] = {"scheme": "ipp", "threat_directions": "spread", "scales": [1.0] * 7}
    ch = _channel(raw)
    assert np.linalg.norm(ch.masker.threat_mu, axis=1) == pytest.approx(np.full(6, np.linalg.norm(ch.mu)))
    assert np.abs(ch.masker.threat_mu.sum(axis=0)).max() < 1e-12
    aligned = _channel(paper_raw() | {"privacy": {"scheme": "ipp", "threat_directions": "aligned"}})
    assert np.allclose(aligned.masker.threat_mu, aligned.mu)
    # All six open a window at once at 9.5 s (between periodic windows); at 9.9 s each mask is on, and
    # the spread masks sum to zero.
    ch.masks(9.5, np.zeros(6))
    delta, threat = ch.masks(9.9, np.zeros(6))
    assert threat.all() and np.all(np.linalg.norm(delta[1:], axis=1) > 0.01)
    assert np.abs(delta[1:].sum(axis=0)).max() < 1e-12


def test_zero_mean_threat_shape_has_no_integral_and_no_first_moment() -> None:
    """The threat-window shape: int and int (t - t_mid) vanish over the window, |shape| peaks at the bump's
    peak exp(-4 sharpness), it is zero outside, and a window not yet opened (t0 = -inf) gives zero."""
    from hmas_mj.cyber.masks.bumps import bump, zero_mean_bump

    t = np.linspace(0.0, 10.0, 200001)
    z = zero_mean_bump(t, 3.0, 7.0, 0.02)
    b = bump(t, 3.0, 7.0, 0.02)
    assert abs(np.trapezoid(z, t)) < 1e-6 * np.trapezoid(b, t)
    assert abs(np.trapezoid(z * (t - 5.0), t)) < 1e-6 * np.trapezoid(b, t)
    assert np.abs(z).max() == pytest.approx(np.exp(-4 * 0.02), rel=1e-3)
    assert np.all(z[(t <= 3.0) | (t >= 7.0)] == 0.0)
    assert zero_mean_bump(np.array([1.0]), np.array([-np.inf]), np.array([-np.inf]), 0.02)[0] == 0.0


def test_modal_pads_follow_the_leader_model_between_blends_and_decode_to_c_j_minus_c_i() -> None:
    raw = paper_raw()
    raw["privacy"] = {"scheme": "modal", "preset": "keyed", "key": 3, "segment": 10.0, "blend": 2.0}
    ch = _channel(raw)
    A, _ = leader_matrices(raw["leader"]["omega"])
    phi = transition(A, 0.01)
    t = np.arange(0.0, 40.0, 0.01)
    S = ch.masker.pad(t)
    # Inside a segment, before its blend, one step of the pad is one step of the leader's model.
    phase = t % 10.0
    inner = (phase > 0.02) & (phase < 7.98)
    step = S[1:] - S[:-1] @ phi.T
    assert np.abs(step[inner[1:] & inner[:-1]]).max() < 1e-12
    # ... and it changes pads smoothly: no jump at a segment's end, and a real change across the blend.
    assert np.abs(np.diff(S, axis=0)).max() < 0.05
    pads = ch.masker.pads
    assert np.linalg.norm(S[1000] - phi @ S[999]) < 1e-12 and not np.allclose(pads[1], pads[2])
    # The pads have mu's norm per pair in keyed directions; receivers are left (c_j - c_i) S.
    r_p = np.hypot(ch.mu[0], ch.mu[1])
    np.testing.assert_allclose(np.hypot(ch.masker.pads[:, 0], ch.masker.pads[:, 1]), r_p)
    msg = ch.step(12.34, np.zeros(4), np.zeros((6, 4)), np.full(6, np.inf))
    expected = (ch.scales[ch.sender] - ch.scales[ch.receiver])[:, None] * ch.masker.pad(np.array([12.34]))
    np.testing.assert_allclose(msg.decoded, expected, atol=1e-12)


def test_keyed_preset_draws_the_mask_parameters_from_the_key_alone() -> None:
    raw = paper_raw()
    raw["privacy"] = {"scheme": "periodic", "preset": "keyed", "key": 7, "scale_spread": 0.1}
    a = _channel(raw)
    raw["run"]["seed"] = 99  # another run seed: the same masks
    b = _channel(raw)
    assert np.array_equal(a.scales, b.scales) and a.phase == b.phase and a.sharpness == b.sharpness
    assert np.all(np.abs(a.scales - 1.0) <= 0.1) and len(set(a.scales.round(12))) == 7
    raw["privacy"]["key"] = 8
    c = _channel(raw)
    assert not np.array_equal(a.scales, c.scales) and a.phase != c.phase
    # the keyed windows start at the key's phase: the mask is zero just before it, on just after
    before = a.masks(a.phase - 0.5, np.full(6, np.inf))[0]
    after = a.masks(a.phase + 4.5, np.full(6, np.inf))[0]
    assert np.abs(before).max() == 0.0 and np.abs(after).max() > 0.5
    # the paper preset keeps the calibrated constants (errata 20)
    raw["privacy"] = {"scheme": "periodic"}
    assert np.array_equal(_channel(raw).scales, np.array([1.0, 0.85, 1.15, 0.86, 1.2, 0.8, 1.1]))


def test_the_compiled_link_step_and_observer_step_are_their_numpy_forms_bit_for_bit() -> None:
    from hmas_mj.cyber.comms import deliver
    from hmas_mj.cyber.observer import observer_step

    rng = np.random.default_rng(11)
    A, _ = leader_matrices(0.05)
    for n in list(range(2, 13)) + [64]:
        edges = int(rng.integers(2, 3 * n))
        sender = rng.integers(0, n + 1, edges)
        receiver = rng.integers(1, n + 1, edges)
        sent, offsets = rng.normal(size=(n + 1, 4)), rng.normal(size=(n + 1, 4))
        held = rng.normal(size=(edges, 4))
        lost = rng.random(edges) < 0.4
        for hold in (transition(A, 0.01), np.eye(4)):
            want = np.where(~lost[:, None], sent[sender] - offsets[receiver], held @ hold.T)
            got = np.empty((edges, 4))
            deliver(sent, offsets, sender, receiver, lost, held, hold, got)
            assert np.array_equal(got, want)
        # the observer: receivers 0-based, every agent with an incoming edge
        index = np.concatenate([np.arange(n), rng.integers(0, n, edges)])
        decoded = rng.normal(size=(index.size, 4))
        degree = np.bincount(index, minlength=n).astype(float)
        eta_hat, k, E = rng.normal(size=(n, 4)), 1.7, transition(A, 0.01)
        decay = np.exp(-k * degree * 0.01)[:, None]
        total = np.zeros((n, 4))
        np.add.at(total, index, decoded)
        want_eps = -k * (degree[:, None] * eta_hat - total)
        mean = total / degree[:, None]
        want_new = (mean + decay * (eta_hat - mean)) @ E.T
        eps, new = np.empty((n, 4)), np.empty((n, 4))
        observer_step(index, decoded, degree, eta_hat, k, decay, E, eps, new)
        assert np.array_equal(eps, want_eps) and np.array_equal(new, want_new)
