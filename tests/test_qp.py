"""The per-agent QP: closed forms, an independent exact solver, the fast path and the fallback."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from conftest import assemble, make_scenario
from hmas_mj.control.qp import QP_FAILED, QP_FALLBACK, QP_SOLVED, AgentQp, reference_is_optimal


def _batch(
    u_ref, rows_a, rows_b, clf_a=(0.0, 0.0), clf_b=1.0, u_max=15.0, w=(1.0, 1000.0), tilt=None, share=None
):
    rows_a = np.asarray(rows_a, float).reshape(-1, 2)
    rows_b = np.asarray(rows_b, float).reshape(-1)
    is_uav = np.array([tilt is not None])
    tilt_a = np.zeros((1, 4, 2)) if tilt is None else np.asarray(tilt[0], float)[None]
    tilt_b = np.ones((1, 4)) if tilt is None else np.asarray(tilt[1], float)[None]
    batch = assemble(
        w[0],
        w[1],
        np.asarray(u_ref, float)[None],
        np.asarray(clf_a, float)[None],
        np.array([clf_b]),
        np.zeros(len(rows_b), dtype=int),
        rows_a,
        rows_b,
        tilt_a,
        tilt_b,
        is_uav,
        np.array([u_max]),
        None if share is None else np.asarray(share, float),
    )
    return batch, AgentQp(int(batch.capacity[0]))


def exact_qp(H, g, C, u, lb, ub):
    """Strictly convex QP by enumerating active sets (KKT): an oracle independent of ProxSuite."""
    n = H.shape[0]
    A = np.vstack([C, np.eye(n), -np.eye(n)])
    b = np.concatenate([u, ub, -lb])
    keep = np.isfinite(b) & (np.abs(b) < 1e19) & np.any(A != 0, axis=1)
    A, b = A[keep], b[keep]
    best = None
    for k in range(n + 1):
        for act in itertools.combinations(range(len(b)), k):
            Aa = A[list(act)]
            K = np.block([[H, Aa.T], [Aa, np.zeros((k, k))]])
            try:
                sol = np.linalg.solve(K, np.concatenate([-g, b[list(act)]]))
            except np.linalg.LinAlgError:
                continue
            x, lam = sol[:n], sol[n:]
            if np.all(A @ x <= b + 1e-9) and np.all(lam >= -1e-9):
                val = 0.5 * x @ H @ x + g @ x
                if best is None or val < best[1] - 1e-12:
                    best = (x, val)
    return None if best is None else best[0]  # None: infeasible


def test_one_barrier_row_against_its_closed_form() -> None:
    """min |u - u_ref|^2 s.t. a.u <= b, with u_ref outside: the projection u_ref - (a.u_ref - b) a / |a|^2."""
    u_ref = np.array([3.0, -1.0])
    a, b = np.array([2.0, 1.0]), 1.5
    batch, qp = _batch(u_ref, a, b)
    assert not reference_is_optimal(batch, u_ref[None])[0]
    res = qp.solve(batch, 0, u_ref)
    expected = u_ref - (a @ u_ref - b) / (a @ a) * a
    assert res.status == QP_SOLVED
    assert res.u == pytest.approx(expected, abs=1e-5)
    assert res.active_barriers == 1


def test_inactive_rows_return_the_nominal_input() -> None:
    """With no active barrier and no saturation the filter QP returns u_nom to solver tolerance."""
    u_nom = np.array([0.7, -0.4])
    batch, qp = _batch(u_nom, [[1.0, 0.0], [0.0, -1.0]], [5.0, 5.0], clf_a=(0.3, 0.2), clf_b=2.0)
    assert reference_is_optimal(batch, u_nom[None])[0]  # the fast path's exact answer
    res = qp.solve(batch, 0, u_nom)  # and ProxSuite's, called anyway
    assert res.status == QP_SOLVED and res.u == pytest.approx(u_nom, abs=1e-6) and res.slack < 1e-6


@pytest.mark.parametrize("seed", range(12))
def test_proxsuite_matches_an_independent_exact_solution(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 7))
    u_ref = rng.normal(scale=6.0, size=2)
    rows_a = rng.normal(scale=rng.choice([0.01, 1.0, 100.0]), size=(m, 2))  # badly scaled on purpose
    x_feas = rng.uniform(-5, 5, size=2)  # guarantees feasibility
    rows_b = rows_a @ x_feas + np.abs(rng.normal(size=m)) * np.linalg.norm(rows_a, axis=1)
    clf_a = rng.normal(scale=50.0, size=2)
    clf_b = float(rng.normal(scale=20.0))
    tilt = (rng.normal(size=(4, 2)), np.abs(rng.normal(size=4)) * 20 + 1) if seed % 2 else None
    batch, qp = _batch(u_ref, rows_a, rows_b, clf_a, clf_b, u_max=10.0, tilt=tilt)
    res = qp.solve(batch, 0, u_ref)
    r = int(batch.capacity[0])
    x_exact = exact_qp(batch.H, batch.g[0], batch.C[0, :r], batch.u[0, :r], batch.lb[0], batch.ub[0])
    assert res.status == QP_SOLVED
    assert res.u == pytest.approx(x_exact[:2], abs=1e-4)
    assert res.slack == pytest.approx(x_exact[2], abs=1e-4)


def test_infeasible_rows_trigger_the_counted_fallback_never_a_crash() -> None:
    """a.u <= -1 and -a.u <= -1 cannot both hold: the softened QP answers, marked QP_FALLBACK."""
    batch, qp = _batch([0.5, 0.5], [[1.0, 0.0], [-1.0, 0.0]], [-1.0, -1.0])
    res = qp.solve(batch, 0, np.array([0.5, 0.5]))
    assert res.status == QP_FALLBACK
    assert res.u[0] == pytest.approx(0.0, abs=1e-3)  # the least violation splits the two rows evenly
    assert res.soft_slack == pytest.approx(1.0, abs=1e-3)
    # Without the fallback the reference input, clipped, is applied and the step marked failed.
    res_off = qp.solve(batch, 0, np.array([0.5, 0.5]), fallback=False)
    assert res_off.status == QP_FAILED and res_off.soft_slack > res.soft_slack


def test_the_fallback_softens_rows_in_input_units_whatever_their_scale() -> None:
    """200 u_x <= -100 (u_x <= -0.5) against -u_x <= -0.5 (u_x >= 0.5): per unit of sigma each row gives
    the same distance in u, so the least violation is u_x = 0 for both, as with rows of equal norm.
    Softened in raw units the 200-norm row hardly gives (u_x about -0.5) and ProxSuite, with sigma ~ 1e2
    at weight 1e6, ran out of iterations on such rows in the campaign."""
    batch, qp = _batch([0.0, 0.0], [[200.0, 0.0], [-1.0, 0.0]], [-100.0, -0.5])
    res = qp.solve(batch, 0, np.array([0.0, 0.0]))
    assert res.status == QP_FALLBACK
    assert res.u[0] == pytest.approx(0.0, abs=1e-3)
    assert res.soft_slack == pytest.approx(100.0, rel=1e-2)  # reported in the rows' own units: 200 * 0.5


def test_a_pair_row_with_a_larger_share_gives_way_in_the_fallback() -> None:
    """u_x <= -1 (a pair row, share 10 of sigma) against -u_x <= -1 (an obstacle's, share 1): the least
    sigma meets both at 11 sigma = 2, so u_x = -1 + 10 sigma = 9/11 and the obstacle row gives only 2/11
    (shares alike: u_x = 0, each giving 1; ``controller.fallback_pair_share``)."""
    rows = [[1.0, 0.0], [-1.0, 0.0]]
    even, qp = _batch([0.0, 0.0], rows, [-1.0, -1.0])
    assert qp.solve(even, 0, np.zeros(2)).u[0] == pytest.approx(0.0, abs=1e-3)
    batch, qp = _batch([0.0, 0.0], rows, [-1.0, -1.0], share=[10.0, 1.0])
    res = qp.solve(batch, 0, np.zeros(2))
    assert res.status == QP_FALLBACK
    assert res.u[0] == pytest.approx(9.0 / 11.0, abs=1e-3)
    assert res.soft_slack == pytest.approx(20.0 / 11.0, rel=1e-3)  # the pair row's violation, the larger


def test_pair_shares_leave_obstacles_and_pairs_with_an_overridden_agent_at_one() -> None:
    """Agent 0's rows against agent 1, agent 2 and obstacle 0 (index 3 of 3 agents): the pair rows get the
    share, the obstacle row 1; once the backup gate has overridden agent 2 its pair row gets 1 as well (its
    input bypasses its own half of the pair)."""
    from hmas_mj.control.barriers import BarrierRows
    from hmas_mj.control.qp_controller import pair_shares

    z = np.zeros(3, dtype=int)
    rows = BarrierRows(z, np.array([1, 2, 3]), np.ones((3, 2)), np.ones(3), np.ones(3))
    assert pair_shares(rows, 3, 1.0) is None
    np.testing.assert_array_equal(pair_shares(rows, 3, 10.0), [10.0, 10.0, 1.0])
    over = np.array([False, False, True])
    np.testing.assert_array_equal(pair_shares(rows, 3, 10.0, over), [10.0, 1.0, 1.0])
    assert rows.other.tolist() == [1, 2, 3]  # (the rows are not changed)


def test_a_pair_whose_other_agent_was_softened_keeps_share_one() -> None:
    """The controller hands pair_shares every agent that did not hold its half last step: overridden by
    the gate, or its own QP softened (QP_FALLBACK) or failed; a step it solved exactly clears it."""
    from hmas_mj.control.qp_controller import QpController
    from hmas_mj.sim.runner import Simulation

    ugv = {"kind": "ugv", "drive": "diff", "input_limit": 15.0}
    agents = [
        {**ugv, "name": f"ugv{k}", "phase": 2.1 * k, "initial_position": [3.0 * k, 10.0]} for k in range(3)
    ]
    sim = Simulation(make_scenario(agents, controller={"backup_gate": "always"}))
    ctrl = sim.controller
    assert isinstance(ctrl, QpController)
    sim.step()  # no obstacle: every QP solved, nobody overridden
    assert not ctrl._unheld().any()
    ctrl._softened = np.array([QP_SOLVED, QP_FALLBACK, QP_FAILED]) != QP_SOLVED
    ctrl.barriers.overridden = np.array([True, False, False])
    np.testing.assert_array_equal(ctrl._unheld(), [True, True, True])
    sim.step()
    assert not ctrl._unheld().any()


def test_box_bounds_hold_under_saturation() -> None:
    batch, qp = _batch([40.0, -3.0], [[0.0, 1.0]], [10.0], u_max=15.0)
    res = qp.solve(batch, 0, np.array([40.0, -3.0]))
    assert res.u == pytest.approx([15.0, -3.0], abs=1e-5)


def test_backup_input_clears_the_worst_row_not_the_reference() -> None:
    """When no QP answers: of the clipped reference and the box corners -u_max sign(a_r), the one with the
    largest worst-row slack; here an obstacle row pushing +x wins over a reference driving into it."""
    from hmas_mj.control.qp import backup_input

    a = np.array([[1.0, 0.0], [0.0, 0.0]])  # x <= -1 (the agent must move -x), an unused row
    b = np.array([-1.0, 1.0])
    u = backup_input(a, b, np.array([3.0, 0.5]), 2.0)
    np.testing.assert_array_equal(u, [-2.0, -0.0])
    # no barrier rows: the clipped reference
    np.testing.assert_array_equal(backup_input(np.zeros((0, 2)), np.zeros(0), np.array([3.0, -0.5]), 2.0),
                                  [2.0, -0.5])  # fmt: skip
    # a reference already clear of every row is kept
    np.testing.assert_array_equal(
        backup_input(a, np.array([5.0, 1.0]), np.array([0.3, 0.1]), 2.0), [0.3, 0.1]
    )


def _blocked_clf_batch(eps: float, rate_weight: float, u_prev: np.ndarray):
    """Seed 193 of the campaign at 49 s (a diff-drive UGV overtaken by a 4.4 m/s obstacle), reduced to one
    agent: the obstacle's row m.u <= -0.646 blocks the CLF, whose gradient is -m turned by ``eps`` rad;
    the yaw-rate rows keep n.u within [-1.70, 2.05]. Two tilt-row slots carry that band here."""
    from hmas_mj.control.qp import QpLayout

    m = np.array([0.274, -0.962])
    rot = np.array([[np.cos(eps), -np.sin(eps)], [np.sin(eps), np.cos(eps)]])
    n = np.array([0.755, 0.656])
    tilt_a = np.zeros((1, 4, 2))
    tilt_a[0, 0], tilt_a[0, 1] = n, -n
    tilt_b = np.array([[2.05, 1.70, 1.0, 1.0]])
    layout = QpLayout(np.array([1]), np.array([True]))
    batch = layout.fill(
        1.0, 1000.0, np.array([[0.97, -3.26]]), (rot @ -m)[None], np.array([-1.67]), np.array([0]),
        np.array([0]), m[None], np.array([-0.646]), tilt_a, tilt_b, np.array([2.7]), u_prev[None],
        rate_weight,
    )  # fmt: skip
    return batch, AgentQp(int(batch.capacity[0]))


def test_a_rate_weight_keeps_a_blocked_clf_from_throwing_the_input_across_the_band() -> None:
    """The CLF slack's weight (1e3 against 1) turns a 0.2 deg tilt of the CLF gradient off the blocking
    row's normal into a jump from one end of the feasible segment to the other: in the campaign the tilt's
    sign flipped step to step and the input chattered by 3.7 m/s^2 at 100 Hz. Twenty steps of that
    alternation, each fed the last input: without a rate term the input swings across the whole band;
    with rho |u - u_prev|^2 (``controller.input_rate_weight`` = 10) the swing is 2 S / (w1 + 2 rho) for
    the one-step split 2 S / w1, under 1 m/s^2. Oracle for every solve: the exact active-set solution."""
    swing = {}
    for rho in (0.0, 10.0):
        u_prev, seen = np.array([-0.3, 0.6]), []
        for k in range(20):
            batch, qp = _blocked_clf_batch(0.0035 if k % 2 else -0.0035, rho, u_prev)
            u_prev = qp.solve(batch, 0, np.array([0.97, -3.26])).u
            r = int(batch.capacity[0])
            exact = exact_qp(batch.H, batch.g[0], batch.C[0, :r], batch.u[0, :r], batch.lb[0], batch.ub[0])
            np.testing.assert_allclose(u_prev, exact[:2], atol=1e-4)
            seen.append(u_prev)
        swing[rho] = float(np.linalg.norm(seen[-1] - seen[-2]))
    assert swing[0.0] > 3.0 and swing[10.0] < 1.0, swing


def test_a_batch_of_some_agents_holds_their_whole_team_rows_bit_for_bit() -> None:
    """The controller fills the QPs of the agents the fast path left only (``fill(agents=...)``): each
    row j is bit for bit agent agents[j]'s row of the whole team's batch, platform rows, barrier slots,
    shares and the capacity included."""
    from dataclasses import fields

    from hmas_mj.control.qp import QpLayout

    rng = np.random.default_rng(7)
    n, P = 9, 6
    capacity = rng.integers(1, 5, size=n)
    platform = np.array([4, 0, 6, 4, 0, 6, 4, 4, 0])
    layout = QpLayout(capacity, platform)
    row_agent = np.concatenate([np.full(int(c) - int(rng.integers(0, 2)), i) for i, c in enumerate(capacity)])
    row_slot = np.concatenate([np.arange(np.count_nonzero(row_agent == i)) for i in range(n)])
    m = row_agent.size
    args = (
        1.0, 1000.0, rng.normal(size=(n, 2)), rng.normal(scale=30.0, size=(n, 2)), rng.normal(size=n),
        row_agent, row_slot, rng.normal(scale=5.0, size=(m, 2)), rng.normal(size=m),
        rng.normal(size=(n, P, 2)), np.abs(rng.normal(size=(n, P))), rng.uniform(1, 15, size=n),
        rng.normal(size=(n, 2)), 0.3, rng.uniform(0.2, 1.0, size=m),
    )  # fmt: skip
    whole = layout.fill(*args)
    agents = np.array([0, 2, 3, 5, 8])
    some = layout.fill(*args, agents)
    for f in fields(whole):
        a, b = getattr(whole, f.name), getattr(some, f.name)
        want = a if f.name == "H" else a[agents]
        assert want.tobytes() == b.tobytes() and want.shape == b.shape, f.name
    # precondition, not the feature: the chosen agents have platform rows of both kinds and barrier rows
    assert {4, 6} <= set(platform[agents]) and np.isin(row_agent, agents).sum() >= 5


def test_a_row_out_of_the_boxs_reach_is_refused_without_proxsuite_as_proxsuite_would() -> None:
    """out_of_reach against ProxSuite itself: on random problems it is True only where the solver's answer
    (rows and box within _ACCEPT) cannot pass the check, never where a point of the box meets every row."""
    from hmas_mj.control.qp import _Solver, out_of_reach

    rng = np.random.default_rng(3)
    H = np.diag([2.0, 2.0, 20.0])
    lb, ub = np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 1e20])
    refused = 0
    for k in range(200):
        C = rng.normal(size=(4, 3))
        C[:, 2] = np.where(rng.random(4) < 0.5, 0.0, -1.0)  # rows with and without the slack
        C /= np.linalg.norm(C, axis=1)[:, None]
        x_in = rng.uniform(-2.0, 2.0, size=3) * np.array([1.0, 1.0, 0.0])
        noise = rng.normal(scale=3.0, size=4)
        feasible = k % 2 == 0
        u = C @ x_in + (np.abs(noise) if feasible else noise)  # x_in meets every row of a feasible one
        if feasible:
            assert not out_of_reach(C, u, lb, ub)
            continue
        if out_of_reach(C, u, lb, ub):
            refused += 1
            solver = _Solver(3, 4, 1e-6)
            solver.qp.init(H, rng.normal(size=3), None, None, C, solver.lower, u, lb, ub)
            assert not solver._run(C, u, lb, ub)[1]  # ProxSuite's own answer fails the acceptance check
    assert refused > 20, refused


def test_an_out_of_reach_solve_spends_no_iterations_and_leaves_the_next_solve_as_a_failed_one_would() -> None:
    """The solve is skipped (0 iterations), and the next problem's answer is bit for bit the one after
    a real failed solve and its retry: both leave a fresh object set up with the failed problem."""
    from hmas_mj.control import qp as qp_module

    H = np.diag([2.0, 2.0, 20.0])
    lb, ub = np.array([-15.0, -15.0, 0.0]), np.array([15.0, 15.0, 1e20])
    g = np.array([-1.0, 0.5, 0.0])
    C = np.array([[0.6, 0.8, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) / np.array([[1.4142], [1.0], [1.0]])
    bad = np.array([0.2, -47.0, 3.0])  # -u_1 <= -47: u_1 >= 47 against a box of 15
    good = np.array([0.2, 2.0, 3.0])
    answers = []
    for skip in (True, False):
        solver = qp_module._Solver(3, 3, 1e-6)
        solver.solve(H, g, C, good, lb, ub)
        if skip:
            x, ok, iters, _ = solver.solve(H, g, C, bad, lb, ub)
            assert not ok and iters == 0 and solver.out_of_reach == 1 and not np.any(x)
        else:
            real = qp_module.out_of_reach
            qp_module.out_of_reach = lambda *a: False  # the real ProxSuite solve and its retry
            try:
                x, ok, iters, _ = solver.solve(H, g, C, bad, lb, ub)
            finally:
                qp_module.out_of_reach = real
            assert not ok and iters > 0 and solver.retries == 1
        answers.append(solver.solve(H, g + 0.25, C, good, lb, ub))
    (x1, ok1, it1, z1), (x2, ok2, it2, z2) = answers
    assert ok1 and ok2 and it1 == it2 and np.array_equal(x1, x2) and np.array_equal(z1, z2)
