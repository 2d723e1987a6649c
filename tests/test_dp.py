"""The ``dp`` scheme: its accounting against a Monte Carlo privacy loss, and its runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from conftest import paper_raw
from hmas_mj.control.dynamics import leader_matrices
from hmas_mj.cyber.masks.dp import epsilon_of, loss_sum, rho_for
from hmas_mj.errors import ScenarioError
from hmas_mj.loading import parse_scenario
from hmas_mj.sim.runner import Simulation

DT, OMEGA, GAIN = 0.01, 0.07, 1.5


def test_zcdp_conversion_matches_its_closed_form_and_its_inverse() -> None:
    # Bun and Steinke: rho-zCDP gives (rho + 2 sqrt(rho ln(1/delta)), delta)-DP
    assert epsilon_of(0.5, 1e-5) == pytest.approx(0.5 + 2 * math.sqrt(0.5 * math.log(1e5)), rel=1e-15)
    for eps in (0.1, 1.0, 10.0):
        assert epsilon_of(rho_for(eps, 1e-6), 1e-6) == pytest.approx(eps, rel=1e-12)


@pytest.mark.slow
def test_privacy_loss_of_two_adjacent_initial_estimates_matches_the_accounting_by_monte_carlo() -> None:
    """Two agents that hear the leader and each other, noise sigma0 q^k on every message. The privacy loss
    L = log p(m | x_1(0)) / p(m | x_1(0) + Delta e) of the whole message sequence, computed from its
    definition (each world's observer run on the messages heard, the density of each message given the
    past), is Gaussian with mean rho; the module's rho counts only agent 1's own decay a_1^k. Counting the
    network's (agent 2's estimate moves with agent 1's) would be larger: the test tells them apart."""
    A, _ = leader_matrices(OMEGA)
    phi = scipy.linalg.expm(A * DT)
    ins = {1: (0, 2), 2: (0, 1)}
    a = {i: math.exp(-GAIN * len(v) * DT) for i, v in ins.items()}
    K, delta_x, decay, sigma0 = 300, 0.5, 1.0, 0.8
    q = math.exp(-decay * DT)
    rho = delta_x**2 / (2 * sigma0**2) * loss_sum(np.array([a[1]]), q, K)
    scale = np.array([1.0, 1.0, OMEGA, OMEGA])  # the noise in |(p, v / omega)|
    shift = np.array([delta_x, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(7)
    losses = []
    for _ in range(400):
        eta = np.array([0.0, 10.0, 0.7, 0.0])
        true = {1: np.array([0.2, 9.6, 0.7, 0.0]), 2: np.array([-0.1, 10.3, 0.7, 0.02])}
        alt = {1: true[1] + shift, 2: true[2].copy()}  # the adjacent world's estimates, on the same messages
        L = 0.0
        for k in range(K):
            sigma = sigma0 * q**k * scale
            m = {0: eta, **{i: true[i] + rng.normal(size=4) * sigma for i in (1, 2)}}
            for i in (1, 2):  # the density of m_i(k) given the past in each world
                L += np.sum(((m[i] - alt[i]) ** 2 - (m[i] - true[i]) ** 2) / (2 * sigma**2))
            for world in (true, alt):
                for i in (1, 2):
                    mbar = np.mean([m[j] for j in ins[i]], axis=0)
                    world[i] = phi @ (mbar + a[i] * (world[i] - mbar))
            eta = phi @ eta
        losses.append(L)
    losses = np.array(losses)
    sem = math.sqrt(2 * rho / losses.size)
    assert abs(losses.mean() - rho) < 4 * sem
    assert losses.var() == pytest.approx(2 * rho, rel=0.25)


def _raw(**privacy: object) -> dict:
    raw = paper_raw()
    raw["run"].update(duration=6.0, eval_window=[0.0, 6.0])
    raw["privacy"] = {"scheme": "dp", "tapped": ["ugv4"], **privacy}
    raw["output"] = {"rrd": False}
    return raw


def test_dp_runs_report_the_epsilon_computed_from_the_noise_and_add_it_to_agents_only() -> None:
    from hmas_mj.analysis.metrics import compute_metrics

    sim = Simulation(parse_scenario(_raw(dp_epsilon=2.0, dp_decay=0.5)))
    masker = sim.channel.masker
    # sigma0 from the budget: Delta sqrt(S / (2 rho)), S over the run's steps with the agents' in-degrees
    degrees = np.bincount(sim.channel.receiver - 1, minlength=6)
    S = loss_sum(np.exp(-GAIN * degrees * DT), math.exp(-0.5 * DT), masker.accounting["steps"])
    assert masker.sigma0 == pytest.approx(0.5 * math.sqrt(S / (2 * rho_for(2.0, 1e-5))), rel=1e-12)
    m = compute_metrics(sim.run())
    assert m["privacy"]["dp"]["epsilon"] == pytest.approx(2.0, rel=1e-9)
    tr = sim.trajectory.arrays()
    noise = tr["wire_sent"][:, 1:] - tr["estimates"]
    assert np.array_equal(tr["wire_sent"][:, 0], tr["leader"])  # the leader adds nothing
    # the noise decays at dp_decay: its size over 1 s windows falls by about exp(-0.5) each second
    size = [np.sqrt(np.mean(noise[k : k + 100, :, :2] ** 2)) for k in (0, 100, 200, 300)]
    ratios = np.array(size[1:]) / np.array(size[:-1])
    np.testing.assert_allclose(ratios, math.exp(-0.5), rtol=0.15)


def test_a_decay_the_observer_cannot_outpace_is_refused() -> None:
    with pytest.raises(ScenarioError, match="dp_decay"):
        Simulation(parse_scenario(_raw(dp_decay=3.0)))  # the slowest agent hears 2: k d = 3 /s
