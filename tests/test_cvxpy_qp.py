"""The cvxpy peer of the per-agent QP: same answers as ProxSuite on identical batches, and the comparison."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("cvxpy", reason="the bench extra is not installed (pip install 'hmas-mj[bench]')")

from conftest import PAPER, assemble, make_scenario  # noqa: E402
from hmas_mj.control.qp import QP_FAILED, QP_FALLBACK, QP_SOLVED, AgentQp, QpBatch  # noqa: E402
from hmas_mj.experiments import cvxpy_qp  # noqa: E402
from hmas_mj.experiments.cvxpy_qp import (  # noqa: E402
    CvxpyAgentQp,
    MissingExtraError,
    capture_batches,
    compare,
    use_cvxpy,
)
from hmas_mj.sim.runner import Simulation  # noqa: E402

TOL = 1e-4  # two solvers, two tolerances (ProxSuite eps_abs 1e-6; OSQP 1e-5 then polished)


def _random_batch(seed: int, n: int = 5, rows_per_agent: int = 3) -> tuple[QpBatch, np.ndarray]:
    """Well-posed QPs: every barrier row holds with margin at a point well inside the box."""
    rng = np.random.default_rng(seed)
    is_uav = rng.random(n) < 0.5
    u_max = rng.uniform(1.0, 15.0, n)
    row_agent = np.repeat(np.arange(n), rows_per_agent)
    x0 = rng.uniform(-0.5, 0.5, (n, 2)) * u_max[:, None]
    row_a = rng.normal(size=(row_agent.size, 2)) * rng.uniform(0.1, 100.0, (row_agent.size, 1))
    row_b = np.einsum("mk,mk->m", row_a, x0[row_agent]) + rng.uniform(0.0, 1.0, row_agent.size)
    tilt_a = rng.normal(size=(n, 4, 2))
    tilt_b = np.einsum("nrk,nk->nr", tilt_a, x0) + rng.uniform(0.0, 1.0, (n, 4))
    clf_a = rng.normal(size=(n, 2)) * rng.uniform(0.1, 300.0, (n, 1))
    clf_b = rng.normal(size=n) * 50.0
    u_ref = rng.uniform(-2.0, 2.0, (n, 2)) * u_max[:, None]  # often outside a row or the box
    batch = assemble(1.0, 1000.0, u_ref, clf_a, clf_b, row_agent, row_a, row_b, tilt_a, tilt_b, is_uav, u_max)
    return batch, u_ref


def _both(batch: QpBatch, i: int, u_ref: np.ndarray, fallback: bool = True):  # noqa: ANN202
    cap = int(batch.capacity[i])
    return (
        AgentQp(cap).solve(batch, i, u_ref[i], fallback=fallback),
        CvxpyAgentQp(cap).solve(batch, i, u_ref[i], fallback=fallback),
    )


def test_random_well_posed_batches_agree_with_proxsuite() -> None:
    binding = 0
    for seed in range(8):
        batch, u_ref = _random_batch(seed)
        for i in range(u_ref.shape[0]):
            ours, theirs = _both(batch, i, u_ref)
            assert ours.status == theirs.status == QP_SOLVED, (seed, i)
            assert theirs.u == pytest.approx(ours.u, abs=TOL), (seed, i)
            assert theirs.slack == pytest.approx(ours.slack, abs=TOL), (seed, i)
            assert theirs.active_barriers == ours.active_barriers, (seed, i)
            binding += ours.active_barriers > 0
    assert binding >= 5  # the draw does exercise binding barrier rows


@pytest.fixture(scope="module")
def captured() -> list[tuple[QpBatch, np.ndarray]]:
    """Batches of the paper scenario's first 30 steps (ProxSuite for every agent, every 3rd step kept)."""
    return capture_batches(PAPER, 30, every=3)


def test_batches_from_a_real_run_agree_with_proxsuite(captured) -> None:
    """Cold ProxSuite objects (fresh per batch) and cvxpy agree on the paper run's own QPs."""
    at_bound = 0
    for batch, u_ref in captured:
        for i in range(u_ref.shape[0]):
            ours, theirs = _both(batch, i, u_ref)
            assert ours.status == theirs.status == QP_SOLVED
            assert theirs.u == pytest.approx(ours.u, abs=TOL)
            at_bound += bool(np.any(np.abs(theirs.u) >= batch.ub[i, 0] * (1 - 1e-6)))
    assert len(captured) == 10 and at_bound > 0  # the window has inputs on the box bound


def test_kept_proxsuite_objects_agree_with_cvxpy_on_a_real_run(captured) -> None:
    """The controller's use: one kept AgentQp per agent, fed the batches in step order.

    With ProxSuite 0.8's warm start (WARM_START_WITH_PREVIOUS_RESULT) this failed: answers stopped about
    0.3% inside an active box bound after update(); the solvers now start cold (see hmas_mj.control.qp).
    """
    capacity = captured[0][0].capacity
    kept = [AgentQp(int(r)) for r in capacity]
    worst = 0.0
    for batch, u_ref in captured:
        for i in range(capacity.size):
            ours = kept[i].solve(batch, i, u_ref[i])
            theirs = CvxpyAgentQp(int(capacity[i])).solve(batch, i, u_ref[i])
            worst = max(worst, float(np.abs(ours.u - theirs.u).max()))
    assert worst <= TOL


def _infeasible() -> tuple[QpBatch, np.ndarray]:
    """One UGV whose two barrier rows contradict: u_1 <= -1 and u_1 >= 1."""
    u_ref = np.array([[0.5, 0.2]])
    batch = assemble(
        1.0,
        1000.0,
        u_ref,
        np.array([[0.3, 0.1]]),
        np.array([2.0]),
        np.array([0, 0]),
        np.array([[1.0, 0.0], [-1.0, 0.0]]),
        np.array([-1.0, -1.0]),
        np.zeros((1, 4, 2)),
        np.ones((1, 4)),
        np.array([False]),
        np.array([5.0]),
    )
    return batch, u_ref


def test_infeasible_rows_fall_back_like_proxsuite() -> None:
    batch, u_ref = _infeasible()
    ours, theirs = _both(batch, 0, u_ref, fallback=True)
    assert ours.status == theirs.status == QP_FALLBACK
    assert theirs.u == pytest.approx(ours.u, abs=1e-3)  # the softened QP (slack weight 1e6)
    assert theirs.soft_slack == pytest.approx(ours.soft_slack, abs=1e-3) and theirs.soft_slack > 0.5
    assert theirs.active_barriers >= 1


def test_a_solve_osqp_gives_up_on_is_retried_with_clarabel() -> None:
    """The fallback's slack weight 1e6 takes OSQP to its iteration limit; Clarabel then answers it."""
    batch, u_ref = _infeasible()
    qp = CvxpyAgentQp(int(batch.capacity[0]))
    res = qp.solve(batch, 0, u_ref[0])
    assert res.status == QP_FALLBACK and qp.retries == 1 and qp.solver_name == "CLARABEL"


def test_infeasible_rows_without_fallback_fail_like_proxsuite() -> None:
    batch, u_ref = _infeasible()
    ours, theirs = _both(batch, 0, u_ref, fallback=False)
    assert ours.status == theirs.status == QP_FAILED
    assert theirs.u == pytest.approx(u_ref[0]) and ours.u == pytest.approx(u_ref[0])


def test_use_cvxpy_swaps_every_agent_qp() -> None:
    sim = Simulation(make_scenario(controller={"kind": "qp"}))
    use_cvxpy(sim.controller)
    assert [type(q) for q in sim.controller.qps] == [CvxpyAgentQp] * 2
    assert [q.capacity for q in sim.controller.qps] == list(sim.controller.layout.capacity)
    sim.step()
    assert np.all(np.isfinite(sim.trajectory.inputs[0]))


def test_use_cvxpy_refuses_the_nominal_controller() -> None:
    sim = Simulation(make_scenario(controller={"kind": "nominal"}))
    with pytest.raises(TypeError, match="controller.kind = 'qp'"):
        use_cvxpy(sim.controller)


def test_missing_cvxpy_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "cvxpy", None)  # import cvxpy -> ImportError
    monkeypatch.setattr(cvxpy_qp, "_cp", None)
    with pytest.raises(MissingExtraError, match=r"needs cvxpy: pip install 'hmas-mj\[bench\]'"):
        CvxpyAgentQp(3)
    assert issubclass(MissingExtraError, ImportError)


def test_compare_reports_every_run_and_positive_ratios() -> None:
    out = compare(PAPER, steps=12, warmup=2, replay_every=4)
    assert out["solver"] and out["cvxpy_version"]
    assert set(out["runs"]) == {"shipped", "proxsuite", "cvxpy"}
    for run in out["runs"].values():
        assert run["median_us"] > 0 and run["mean_us"] > 0 and run["timed_steps"] == 10
        assert run["fallback"] == run["failed"] == 0
    assert out["runs"]["proxsuite"]["qp_solves"] == out["runs"]["cvxpy"]["qp_solves"] == 10 * 6
    assert out["runs"]["shipped"]["qp_solves"] <= 60
    assert out["runs"]["cvxpy"]["clarabel_retries"] == 0  # OSQP answers the run's QPs itself
    for way in ("shipped", "proxsuite"):
        assert out["ratio"][way]["median"] > 0 and out["ratio"][way]["mean"] > 0
    agree = out["agreement"]
    assert agree["first_step_max_du"] < TOL  # identical state at step 0
    replay = agree["replay"]
    assert replay["batches"] == 3 and replay["solves"] == 18
    assert replay["max_du_cold"] < TOL and replay["status_mismatch_cold"] == 0


def test_compare_checks_its_arguments() -> None:
    with pytest.raises(ValueError, match="warmup must be in"):
        compare(PAPER, steps=5, warmup=5)
    with pytest.raises(ValueError, match="replay_every must be >= 0"):
        compare(PAPER, steps=5, warmup=0, replay_every=-1)
