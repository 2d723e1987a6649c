"""The exact active-set path: against an independent exact solver, ProxSuite, and in the controller."""

from __future__ import annotations

import numpy as np
import pytest
from test_qp import _batch, exact_qp

from conftest import ROOT
from hmas_mj.control.active_set import solve_active_sets, solve_active_sets_compiled
from hmas_mj.control.qp import AgentQp, QpBatch


def _random_problem(seed: int) -> tuple[QpBatch, np.ndarray | None]:
    """A QP of the controller's shape (CLF row, barrier rows, optionally tilt rows, the box) and its
    optimum by full enumeration (None: infeasible, the tilt rows may exclude the barrier rows' point)."""
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 7))
    u_ref = rng.normal(scale=6.0, size=2)
    rows_a = rng.normal(scale=rng.choice([0.01, 1.0, 100.0]), size=(m, 2))
    x_feas = rng.uniform(-5, 5, size=2)
    rows_b = rows_a @ x_feas + np.abs(rng.normal(size=m)) * np.linalg.norm(rows_a, axis=1)
    clf_a = rng.normal(scale=50.0, size=2)
    clf_b = float(rng.normal(scale=20.0))
    tilt = (rng.normal(size=(4, 2)), np.abs(rng.normal(size=4)) * 20 + 1) if seed % 2 else None
    batch, _ = _batch(u_ref, rows_a, rows_b, clf_a, clf_b, u_max=10.0, tilt=tilt)
    r = int(batch.capacity[0])
    x = exact_qp(batch.H, batch.g[0], batch.C[0, :r], batch.u[0, :r], batch.lb[0], batch.ub[0])
    return batch, x


def test_every_answer_is_the_exact_optimum_and_most_problems_get_one() -> None:
    """Whatever it answers is the optimum of the full enumeration (to rounding); and the guesses reach
    the optimum of nearly every random problem (those it misses go to ProxSuite, never a wrong answer)."""
    solved = feasible = 0
    for seed in range(60):
        batch, x_exact = _random_problem(seed)
        ok, x, _ = solve_active_sets(batch, np.array([0]))
        if x_exact is None:
            assert not ok[0]
            continue
        feasible += 1
        if ok[0]:
            solved += 1
            np.testing.assert_allclose(x[0], x_exact, atol=1e-9)
    # Random rows of mixed scale are harder than a run's (there the path answered 3130 of the cut-in's
    # 3136 feasible QPs): at least nine in ten here; a broken guess or KKT test answers far fewer.
    assert feasible >= 40 and solved >= 0.9 * feasible


def test_an_infeasible_qp_gets_no_answer() -> None:
    """Two barrier rows that no input meets: no guess passes the KKT test, so ProxSuite and the fallback
    keep the case."""
    batch, _ = _batch(np.zeros(2), [[1.0, 0.0], [-1.0, 0.0]], [-1.0, -1.0])
    ok, _, _ = solve_active_sets(batch, np.array([0]))
    assert not ok[0]


def test_agents_solved_together_get_the_answers_they_get_alone() -> None:
    """The vectorised path couples nothing: a batch of agents gives each the bits it gets on its own."""
    problems = [_random_problem(seed)[0] for seed in range(8)]
    batch = _stacked(problems)
    ok, x, active = solve_active_sets(batch, np.arange(len(problems)))
    for i, p in enumerate(problems):
        ok1, x1, active1 = solve_active_sets(p, np.array([0]))
        assert ok[i] == ok1[0] and active[i] == active1[0]
        if ok1[0]:
            np.testing.assert_array_equal(x[i], x1[0])


def _stacked(problems: list[QpBatch]) -> QpBatch:
    """One batch of the problems' single agents, padded to the most rows (unused rows 0 <= 1)."""
    R = max(p.C.shape[1] for p in problems)

    def pad(arr: np.ndarray, fill: float) -> np.ndarray:
        out = np.full((arr.shape[0], R, *arr.shape[2:]), fill)
        out[:, : arr.shape[1]] = arr
        return out

    return QpBatch(
        problems[0].H,
        np.concatenate([p.g for p in problems]),
        np.concatenate([pad(p.C, 0.0) for p in problems]),
        np.concatenate([pad(p.u, 1.0) for p in problems]),
        np.concatenate([p.lb for p in problems]),
        np.concatenate([p.ub for p in problems]),
        np.concatenate([pad(p.barrier, False).astype(bool) for p in problems]),
        np.concatenate([p.capacity for p in problems]),
        np.concatenate([pad(p.raw_a, 0.0) for p in problems]),
        np.concatenate([pad(p.raw_b, 1.0) for p in problems]),
    )


def _awkward_problems() -> list[QpBatch]:
    """Problems that probe the last bits: the paper objective's u_ref = 0 (g = -0.0), a barrier row given
    twice (singular pairs and triples), a row parallel to the CLF row, rows of 1e-6 and 1e6 scale, a
    zero row, the box binding at once, and answers that are signed zeros."""
    out = []
    for seed in range(40):
        rng = np.random.default_rng(1000 + seed)
        row = rng.normal(size=2)
        rows_a = np.array([row, row, rng.normal(size=2) * 1e-6, rng.normal(size=2) * 1e6, [0.0, 0.0]])
        rows_b = np.array([-1.0, -1.0, rng.normal() * 1e-6, rng.normal() * 1e6, 1.0]) * rng.uniform(0, 3)
        clf_a = row * rng.uniform(0.5, 2.0)
        u_ref = np.zeros(2) if seed % 2 else rng.normal(scale=30.0, size=2)
        tilt = (rng.normal(size=(4, 2)), np.abs(rng.normal(size=4)) * 5) if seed % 3 == 0 else None
        clf_b = float(rng.normal(scale=5.0))
        out.append(_batch(u_ref, rows_a, rows_b, clf_a, clf_b, u_max=4.0, tilt=tilt)[0])
    for seed in range(4):  # u_ref = 0 on a CLF row through the origin: the answer is a signed zero
        rng = np.random.default_rng(2000 + seed)
        rows_a = rng.normal(size=(3, 2))
        rows_b, clf_a = np.abs(rng.normal(size=3)), np.abs(rng.normal(size=2))
        out.append(_batch(np.zeros(2), rows_a, rows_b, clf_a, 0.0)[0])
    return out


def test_the_compiled_path_gives_the_numpy_path_bit_for_bit() -> None:
    """The compiled active-set path (the controller's) against the numpy formula it was written from, on
    random and awkward problems, one agent at a time and stacked, every max_active: the same answers,
    the same active counts and the same bits of x, signed zeros included."""
    from hmas_mj.control.active_set import einsum_order

    if einsum_order() is None:
        pytest.skip("numpy's einsum sums in an order the kernel does not mirror: the numpy path runs here")
    problems = [_random_problem(seed)[0] for seed in range(120)] + _awkward_problems()
    answered = {1: 0, 2: 0, 3: 0}
    for max_active in answered:
        for p in problems:
            want, got = (
                solve_active_sets(p, np.array([0]), max_active),
                solve_active_sets_compiled(p, np.array([0]), max_active),
            )
            assert np.array_equal(want[0], got[0]) and np.array_equal(want[2], got[2])
            assert want[1].tobytes() == got[1].tobytes()
            answered[max_active] += int(want[0][0])
        stacked = _stacked(problems[:60])
        agents = np.arange(0, 60, 2)[::-1]  # a subset, out of order
        want, got = (
            solve_active_sets(stacked, agents, max_active),
            solve_active_sets_compiled(stacked, agents, max_active),
        )
        assert np.array_equal(want[0], got[0]) and np.array_equal(want[2], got[2])
        assert want[1].tobytes() == got[1].tobytes()
    # precondition, not the feature: problems answered by singles, and more with pairs, then triples
    assert 0 < answered[1] < answered[2] < answered[3]


def test_in_the_controller_it_replaces_proxsuite_and_matches_it_within_its_tolerance() -> None:
    """The cut-in's first 45 s: every QP the path answers is also sent to ProxSuite. Both answers are
    feasible, and the path's objective is never above ProxSuite's beyond what ProxSuite's row tolerance
    (1e-5) is worth (4.5e-5 here). The path's answers lie on their active rows; ProxSuite's sit up to
    about 1e-3 inside them at eps_abs 1e-6 (an input up to 5.5e-3 away, an objective up to 0.01 higher).
    And the path takes those solves off ProxSuite."""
    import hmas_mj.control.active_set as active_set_module
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    path = ROOT / "scenarios" / "obstacle_medium_speed_cutin.toml"
    sc = load_scenario(path, ["run.duration=45", "output.rrd=false", "output.figures=false"])
    sim = Simulation(sc)
    checked, worst, gain = 0, 0.0, np.inf

    def probe(batch: QpBatch, agents: np.ndarray, max_active: int = 3):  # noqa: ANN202 - the probe
        nonlocal checked, worst, gain
        done, x, active = solve_active_sets_compiled(batch, agents, max_active)
        for j in np.nonzero(done)[0]:
            i = int(agents[j])  # the batch's row (the controller fills the unsettled agents' rows only)
            qp = AgentQp(int(batch.capacity[i]), sc.controller.qp_tolerance)
            res = qp.solve(batch, i, -batch.g[i, :2] / batch.H[0, 0])
            assert res.status == 0  # the path answered only feasible QPs
            xp = np.array([*res.u, res.slack])
            for z in (x[j], xp):  # both feasible: rows (unused ones 0 <= 1) and box
                assert (batch.C[i] @ z - batch.u[i]).max() <= 1e-5
                assert np.all(z >= batch.lb[i] - 1e-5) and np.all(z <= batch.ub[i] + 1e-5)
            f = [0.5 * z @ batch.H @ z + batch.g[i] @ z for z in (x[j], xp)]
            gain = min(gain, f[1] - f[0])
            checked += 1
            worst = max(worst, float(np.abs(res.u - x[j, :2]).max()))
        return done, x, active

    active_set_module.solve_active_sets_compiled = probe  # answer_exactly looks it up at each call
    try:
        result = sim.run()
    finally:
        active_set_module.solve_active_sets_compiled = solve_active_sets_compiled
    assert checked > 100
    # the exact answer is never worse than ProxSuite's, up to what ProxSuite gains by sitting up to 1e-5
    # outside a row (4.5e-5 measured)
    assert gain >= -1e-4
    assert worst < 1e-2
    assert result.extra["qp_active_set_solves"] == checked
    assert np.count_nonzero(result.trajectory.qp_solve_time_us > 0) < 0.05 * checked


def test_the_warm_up_compiles_the_kernel_the_controller_then_calls() -> None:
    """The first step compiles the active-set kernel (``warm_up``) with the very argument types the
    controller passes later, so a fresh install does not compile it again at its first QP, mid-run."""
    from hmas_mj.control import active_set
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    if active_set.einsum_order() is None:
        pytest.skip("numpy's einsum sums in an order the kernel does not mirror: the numpy path runs here")
    active_set.warm_up()
    compiled = set(active_set._active_sets.signatures)
    path = ROOT / "scenarios" / "obstacle_medium_speed_cutin.toml"
    result = Simulation(load_scenario(path, ["run.duration=25", "output.rrd=false"])).run()
    assert result.extra["qp_active_set_solves"] > 0  # precondition: the kernel ran in the run
    assert set(active_set._active_sets.signatures) == compiled
