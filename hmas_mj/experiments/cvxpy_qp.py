"""The peer comparison: the same per-agent QP solved the way a typical research script does, with cvxpy.

:class:`CvxpyAgentQp` has the interface of :class:`hmas_mj.control.qp.AgentQp` but builds a fresh ``cp.Problem``
from the batch row at every call and solves it with cvxpy's default QP solver (no kept objects, no warm
start, no parameters): the cost such a script pays per agent and step. The problem is the one ProxSuite
gets, row for row:

    min  1/2 x^T H x + g_i^T x                 x = (u_1, u_2, delta)
    s.t. C_i x <= u_i                           every row of the agent's capacity, the neutral 0 <= 1 rows
                                                included (a script passes its constraint matrix as built)
         lb_i <= x <= ub_i                      finite bounds only (delta has no upper bound)

and, when cvxpy reports it infeasible, the softened fallback of :mod:`hmas_mj.control.qp` (one slack sigma >= 0 of
weight ``SOFT_WEIGHT`` on every barrier and tilt row), then the clipped reference input.

:func:`use_cvxpy` puts these objects into a :class:`hmas_mj.control.controller.QpController`; :func:`compare` runs
a scenario three ways in one process (shipped, ProxSuite for every agent every step, cvxpy for every agent
every step) and reports the controller time per step, the ratios and how well the answers agree.

cvxpy is an optional dependency (the ``bench`` extra); it is imported on first use.
"""

from __future__ import annotations

import gc
import time
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from hmas_mj.control.qp import (
    _BIG,
    QP_FAILED,
    QP_FALLBACK,
    QP_SOLVED,
    AgentQp,
    QpBatch,
    QpLayout,
    QpResult,
    softened_problem,
)
from hmas_mj.errors import HmasError
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

_NO_BOUND = 1e19  # bounds at or beyond this are "none" (the batch writes 1e20)
_DUAL_ACTIVE = 1e-6  # a row with a larger multiplier counts as binding (OSQP's duals are ~1e-5 accurate)
_OK = ("optimal", "optimal_inaccurate")  # what a typical script accepts from prob.status

_cp: ModuleType | None = None


class MissingExtraError(HmasError, ImportError):
    """An optional dependency of the package is not installed."""


def _cvxpy() -> ModuleType:
    """cvxpy, imported on first use."""
    global _cp
    if _cp is None:
        try:
            import cvxpy
        except ImportError:
            raise MissingExtraError(
                "the cvxpy comparison needs cvxpy: pip install 'hmas-mj[bench]'"
            ) from None
        _cp = cvxpy
    return _cp


def cvxpy_info() -> dict[str, str]:
    """cvxpy's version and the solver it picks by default for the agents' QPs."""
    cp = _cvxpy()
    x = cp.Variable(3)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(x - 2.0)), [x[:2] <= 1.0, x[2] >= 0.0])
    prob.solve()
    return {"cvxpy_version": cp.__version__, "solver": prob.solver_stats.solver_name}


class CvxpyAgentQp:
    """One agent's QP through cvxpy: a new ``cp.Problem`` per call, cvxpy's default solver.

    A solve that ends neither optimal nor infeasible (OSQP's iteration limit, an inaccurate answer; seen
    on the fallback, whose slack weight 1e6 is hard for a first-order method) is retried once with
    Clarabel, the interior-point solver cvxpy ships with, as a careful script would.

    Args:
        capacity: rows of the agent's QP (its row count in the :class:`hmas_mj.control.qp.QpLayout`).

    Attributes:
        solver_name: the solver that gave the last answer.
        retries: solves retried with Clarabel.
    """

    def __init__(self, capacity: int):
        _cvxpy()
        self.capacity = capacity
        self.solver_name = ""
        self.retries = 0

    def _solve(
        self, H: np.ndarray, g: np.ndarray, C: np.ndarray, u: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> tuple[np.ndarray | None, np.ndarray | None, int, float]:
        """Build and solve min 1/2 x^T H x + g^T x, C x <= u, lb <= x <= ub (finite bounds).

        Returns x (None unless cvxpy reports it optimal), the rows' multipliers, the solver's iterations
        and the wall time of ``prob.solve`` [us] (both attempts when retried).
        """
        cp = _cvxpy()
        x = cp.Variable(H.shape[0])
        rows = C @ x <= u
        lo, hi = lb > -_NO_BOUND, ub < _NO_BOUND
        constraints = [rows, x[lo] >= lb[lo], x[hi] <= ub[hi]]
        prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, H) + g @ x), constraints)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "Solution may be inaccurate": handled below
            iters = self._attempt(prob, None)
            if prob.status not in ("optimal", "infeasible"):
                self.retries += 1
                iters += self._attempt(prob, cp.CLARABEL)
        spent = (time.perf_counter() - t0) * 1e6
        if prob.status not in _OK or x.value is None:
            return None, None, iters, spent
        return np.asarray(x.value, float), np.asarray(rows.dual_value, float), iters, spent

    def _attempt(self, prob: Any, solver: str | None) -> int:
        """One ``prob.solve`` (cvxpy's choice when ``solver`` is None); the solver's iterations."""
        cp = _cvxpy()
        try:
            prob.solve(solver=solver)
        except cp.error.SolverError:
            return 0
        self.solver_name = prob.solver_stats.solver_name
        return int(prob.solver_stats.num_iters or 0)

    def solve(self, batch: QpBatch, i: int, u_ref: np.ndarray, fallback: bool = True) -> QpResult:
        """Solve agent i's QP of the batch (and its fallback if cvxpy reports it infeasible)."""
        r = self.capacity
        C, u, lb, ub = batch.C[i, :r], batch.u[i, :r], batch.lb[i], batch.ub[i]
        bar = batch.barrier[i, :r]
        x, z, iters, spent = self._solve(batch.H, batch.g[i], C, u, lb, ub)
        if x is not None:
            active = int(np.count_nonzero(z[bar] > _DUAL_ACTIVE))
            return QpResult(x[:2].copy(), QP_SOLVED, iters, float(x[2]), 0.0, active, spent)
        soft = softened_problem(batch, i, r)
        raw_a, raw_b, soft_rows = batch.raw_a[i, :r], batch.raw_b[i, :r], soft.rows
        u_max = ub[0]
        if fallback:
            ubs = np.where(soft.ub >= _BIG, np.inf, soft.ub)  # cvxpy wants no bound, not 1e20
            xs, zs, iters_s, spent_s = self._solve(soft.H, soft.g, soft.C, soft.u, soft.lb, ubs)
            spent += spent_s
            if xs is not None:
                uu = np.clip(xs[:2], -u_max, u_max)
                violation = float(np.max(raw_a[soft_rows] @ uu - raw_b[soft_rows], initial=0.0))
                active = max(int(np.count_nonzero(zs[bar] > _DUAL_ACTIVE)), 1)
                return QpResult(uu, QP_FALLBACK, iters + iters_s, float(xs[2]), violation, active, spent)
        uu = np.clip(u_ref, -u_max, u_max)
        violation = float(np.max(raw_a[soft_rows] @ uu - raw_b[soft_rows], initial=0.0))
        return QpResult(uu, QP_FAILED, iters, 0.0, violation, 1, spent)


def use_cvxpy(controller: Any) -> None:
    """Swap a :class:`hmas_mj.control.controller.QpController`'s per-agent QP objects for :class:`CvxpyAgentQp`.

    Raises:
        TypeError: the controller has no per-agent QPs (``controller.kind = "nominal"``).
        MissingExtraError: cvxpy is not installed.
    """
    if not hasattr(controller, "qps") or not hasattr(controller, "layout"):
        raise TypeError(
            f"use_cvxpy needs the QP controller (controller.kind = 'qp'), not {type(controller).__name__}"
        )
    controller.qps = [CvxpyAgentQp(int(r)) for r in controller.layout.capacity]


# ---- the comparison ---------------------------------------------------------------------------------


class _CapturingLayout:
    """A :class:`hmas_mj.control.qp.QpLayout` that keeps every batch it fills, with its u_ref (for the replay)."""

    def __init__(self, layout: QpLayout, every: int):
        self.layout, self.every = layout, every
        self.calls = 0
        self.kept: list[tuple[QpBatch, np.ndarray]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.layout, name)

    def fill(self, w1: float, w2: float, u_ref: np.ndarray, *rest: np.ndarray) -> QpBatch:
        batch = self.layout.fill(w1, w2, u_ref, *rest)
        if self.calls % self.every == 0:
            self.kept.append((batch, u_ref.copy()))
        self.calls += 1
        return batch


def _simulate(
    path: str | Path, steps: int, fast_path: bool, cvxpy: bool, capture: int = 0
) -> tuple[Simulation, list[tuple[QpBatch, np.ndarray]]]:
    """``steps`` control steps of a fresh Simulation; every ``capture``-th step's batch kept (0: none).
    ``fast_path = False`` turns off both exact paths (the fast path and the active sets): every agent's QP
    then goes to the solver under test."""
    exact = [] if fast_path else ["controller.qp_active_sets=0"]
    sc = load_scenario(path, [f"controller.qp_fast_path={str(fast_path).lower()}", *exact])
    if sc.controller.kind != "qp":
        raise ValueError(f"{path}: the comparison needs controller.kind = 'qp', not {sc.controller.kind!r}")
    if steps > sc.run.n_steps:
        raise ValueError(f"{path}: {steps} steps asked, the scenario has {sc.run.n_steps}")
    sim = Simulation(sc)
    if cvxpy:
        use_cvxpy(sim.controller)
    capturing = None
    if capture:
        capturing = _CapturingLayout(sim.controller.layout, capture)
        sim.controller.layout = capturing
    gc.collect()
    for _ in range(steps):
        sim.step()
    return sim, capturing.kept if capturing is not None else []


def capture_batches(
    scenario_path: str | Path, steps: int, every: int = 1
) -> list[tuple[QpBatch, np.ndarray]]:
    """The QP batches (and u_ref) of every ``every``-th step of a run with ProxSuite for every agent.

    The run has ``controller.qp_fast_path = false`` and ``qp_active_sets = 0``, so every step fills a batch.
    """
    return _simulate(scenario_path, steps, fast_path=False, cvxpy=False, capture=every)[1]


def _figures(sim: Simulation, warmup: int) -> dict[str, Any]:
    """Controller time per step and what the QPs did, over the steps after ``warmup``."""
    tr = {k: v[warmup:] for k, v in sim.trajectory.arrays().items()}
    ctrl = tr["controller_time_us"]
    solved = tr["qp_solve_time_us"] > 0  # a fast-path agent has no solver time
    u_max = sim.effective_input_limits()
    # "Near" the bound: within 1 % of it (a solve that stops short of an active bound still counts).
    near = np.abs(tr["inputs"]) >= u_max[None, :, None] * (1 - 1e-2)
    return {
        "median_us": float(np.median(ctrl)),
        "mean_us": float(np.mean(ctrl)),
        "timed_steps": int(ctrl.size),
        "qp_solves": int(solved.sum()),
        "steps_with_a_solve": int(solved.any(axis=1).sum()),
        "solver_us_per_solve": float(tr["qp_solve_time_us"][solved].mean()) if solved.any() else 0.0,
        "fallback": int(np.count_nonzero(tr["qp_status"] == QP_FALLBACK)),
        "failed": int(np.count_nonzero(tr["qp_status"] == QP_FAILED)),
        "clf_slack_positive": int(np.count_nonzero(tr["qp_slack"] > 1e-6)),
        "barrier_active": int(np.count_nonzero(tr["barrier_active"] > 0)),
        "inputs_near_bound": int(np.count_nonzero(near.any(axis=2))),
    }


def _replay(kept: list[tuple[QpBatch, np.ndarray]], fallback: bool) -> dict[str, Any]:
    """Solve kept batches with cvxpy and with ProxSuite two ways, on identical data.

    ``warm``: one kept, warm-started :class:`hmas_mj.control.qp.AgentQp` per agent fed the batches in step order
    (as the controller uses it); ``cold``: a fresh :class:`hmas_mj.control.qp.AgentQp` per batch.
    """
    out: dict[str, Any] = {"batches": len(kept), "solves": 0}
    for name in ("warm", "cold"):
        out[f"max_du_{name}"] = 0.0
        out[f"status_mismatch_{name}"] = 0
    if not kept:
        return out
    capacity = kept[0][0].capacity
    warm = [AgentQp(int(r)) for r in capacity]
    theirs = [CvxpyAgentQp(int(r)) for r in capacity]
    for batch, u_ref in kept:
        for i in range(capacity.size):
            ref = theirs[i].solve(batch, i, u_ref[i], fallback=fallback)
            for name, res in (
                ("warm", warm[i].solve(batch, i, u_ref[i], fallback=fallback)),
                ("cold", AgentQp(int(capacity[i])).solve(batch, i, u_ref[i], fallback=fallback)),
            ):
                out[f"max_du_{name}"] = max(out[f"max_du_{name}"], float(np.abs(res.u - ref.u).max()))
                out[f"status_mismatch_{name}"] += int(res.status != ref.status)
            out["solves"] += 1
    return out


def compare(
    scenario_path: str | Path, steps: int = 300, warmup: int = 10, replay_every: int = 10
) -> dict[str, Any]:
    """The scenario's controller three ways in one process, each from a fresh Simulation.

    * ``shipped``: as configured, with the exact fast path and the active sets on.
    * ``proxsuite``: both exact paths off (``qp_fast_path = false``, ``qp_active_sets = 0``), a ProxSuite
      solve per agent and step.
    * ``cvxpy``: both off and every agent's QP through :class:`CvxpyAgentQp`.

    Args:
        scenario_path: a scenario with ``controller.kind = "qp"`` (e.g. ``scenarios/paper_formation.toml``).
        steps: control steps to run (from t = 0).
        warmup: first steps left out of the timing (first-call costs of ProxSuite and cvxpy).
        replay_every: every how many steps a QP batch of the cvxpy run is kept and solved again by both
            solvers on identical data (0: none).

    Returns:
        A dict:

        * ``cvxpy_version``, ``solver`` (cvxpy's default for these QPs), ``scenario``, ``steps``,
          ``warmup``;
        * ``runs[way]``: median and mean controller time per step [us], agent QP solves, fallbacks,
          agent-steps with positive CLF slack, with a binding barrier, with an input near its bound;
        * ``ratio[way][stat]``: the cvxpy run's time over that way's (``median``, ``mean``);
        * ``agreement``: ``first_step_max_du`` (inputs of the proxsuite and cvxpy runs at step 0, from
          identical states), ``run_max_du`` (the same over the run, where the trajectories drift apart),
          ``replay`` (on the kept batches: the largest |du| between cvxpy and ProxSuite, warm-started in
          step order as in the controller and cold, and the status mismatches).
    """
    if not 0 <= warmup < steps:
        raise ValueError(f"warmup must be in [0, steps): got warmup={warmup}, steps={steps}")
    if replay_every < 0:
        raise ValueError(f"replay_every must be >= 0 (0: no replay), got {replay_every}")
    info = cvxpy_info()
    fallback = load_scenario(scenario_path).controller.fallback
    runs, inputs = {}, {}
    kept: list[tuple[QpBatch, np.ndarray]] = []
    for name, fast, cvx in (("shipped", True, False), ("proxsuite", False, False), ("cvxpy", False, True)):
        sim, got = _simulate(scenario_path, steps, fast, cvx, capture=replay_every if cvx else 0)
        runs[name], inputs[name] = _figures(sim, warmup), sim.trajectory.inputs[:steps].copy()
        kept += got
        if cvx:
            runs[name]["clarabel_retries"] = sum(q.retries for q in sim.controller.qps)
        del sim
    du = np.abs(inputs["proxsuite"] - inputs["cvxpy"]).max(axis=(1, 2))
    ratio = {
        name: {stat: runs["cvxpy"][f"{stat}_us"] / runs[name][f"{stat}_us"] for stat in ("median", "mean")}
        for name in ("shipped", "proxsuite")
    }
    return {
        **info,
        "scenario": str(scenario_path),
        "steps": steps,
        "warmup": warmup,
        "runs": runs,
        "ratio": ratio,
        "agreement": {
            "first_step_max_du": float(du[0]),
            "first_10_steps_max_du": float(du[:10].max()),
            "run_max_du": float(du.max()),
            "replay": _replay(kept, fallback),
        },
    }


__all__ = ["CvxpyAgentQp", "MissingExtraError", "capture_batches", "compare", "cvxpy_info", "use_cvxpy"]
