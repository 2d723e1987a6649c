"""The QP controller end to end: the CLF row, the obstacle scenarios, and what each addition prevents."""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, make_scenario
from hmas_mj.analysis.metrics import compute_metrics
from hmas_mj.control.controller import QpController, clf_rate_bound
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

SCEN = ROOT / "scenarios"
PAPER_TABLE_III = json.loads((ROOT / "hmas_mj" / "experiments" / "paper_tables.json").read_text())[
    "table_III_dynamic_obstacles"
]


@cache
def _run(path: Path, *overrides: str) -> tuple[dict, dict]:
    result = Simulation(load_scenario(path, list(overrides))).run()
    return compute_metrics(result), result.trajectory.arrays()


def test_auto_clf_rate_lets_the_lqr_input_meet_the_clf_row() -> None:
    """With beta under lambda_min(Q + K^T R K) / lambda_max(P), u_nom satisfies the CLF row without slack."""
    sim = Simulation(load_scenario(SCEN / "paper_formation.toml"))
    ctrl = sim.controller
    assert isinstance(ctrl, QpController)
    rng = np.random.default_rng(0)
    for law, beta in zip(ctrl.tracker.laws, ctrl.tracker.clf_rates, strict=True):
        d = law.design
        assert 0 < beta < clf_rate_bound(d)
        for _ in range(50):
            chi = rng.normal(size=d.A_chi.shape[0])
            zeta = rng.normal(size=6)
            u_nom = d.K @ chi + d.U @ zeta
            lhs = 2 * chi @ law.PB @ u_nom
            rhs = -chi @ law.M_clf @ chi + 2 * chi @ law.PB @ (d.U @ zeta)
            assert lhs <= rhs + 1e-9 * abs(rhs)


OBSTACLE_SCENARIOS = ["low_speed_crossing", "medium_speed_cutin", "high_speed_headon"]


@pytest.mark.slow
@pytest.mark.parametrize("name", OBSTACLE_SCENARIOS)
def test_obstacle_scenarios_are_safe_and_track(name: str) -> None:
    m, tr = _run(SCEN / f"obstacle_{name}.toml")
    assert m["observer"] == "distributed" and m["privacy"]["scheme"] == "ipp"  # the full cyber layer
    assert m["completed"] and m["safety_violations"] == 0
    assert m["worst_safety_margin"] > -0.01  # the discrete-time tolerance
    # Every solve answered; infeasible steps (the softened fallback) are allowed: the braking-distance rows
    # count on a quarter of the limits, so a fast head-on is "infeasible" for them long before it is unsafe.
    assert m["qp"]["failed_solves"] == 0
    assert m["observer_rmse"] <= 0.30
    paper = PAPER_TABLE_III[name]["avg_formation_error_m"]
    assert m["formation_error_mean"] <= paper
    for agent, umax in m["effective_input_limit"].items():
        assert m["max_input"][agent] <= umax * (1 + 1e-6)  # the QP's output, before clipping


@pytest.mark.slow
@pytest.mark.parametrize("name", OBSTACLE_SCENARIOS)
def test_obstacle_scenarios_collide_without_barriers(name: str) -> None:
    m, _ = _run(SCEN / f"obstacle_{name}.toml", "controller.kind=nominal")
    assert m["safety_violations"] > 0 and m["min_distance_obstacle"] < 1.0


@pytest.mark.slow
def test_anti_windup_prevents_divergence_after_an_encounter() -> None:
    # The error clamp also freezes z (and bounds the transient): switch it off to see the anti-windup's
    # own effect.
    on, _ = _run(SCEN / "obstacle_low_speed_crossing.toml", "controller.error_clamp=0")
    off, _ = _run(
        SCEN / "obstacle_low_speed_crossing.toml", "controller.error_clamp=0", "controller.anti_windup=false"
    )
    assert on["safety_violations"] == 0 and on["formation_rmse"] < 2.0
    # Measured (full cyber layer): without it the internal models wind up and the team flies apart
    # (formation RMSE 275 m; with it under 1 m). Flying apart also ends the encounters, so whether a
    # collision happens on the way is incidental (1444 unsafe steps with yaw_rate_max 1.5, none with 2.5):
    # the test holds the divergence.
    assert off["formation_rmse"] > 10 * on["formation_rmse"]


def test_tilt_limit_keeps_the_uav_under_its_tilt() -> None:
    agent = [{"name": "a", "kind": "uav", "initial_position": [6.0, 13.5]}]  # 6 m off its reference
    tilts = {}
    for on in (True, False):
        sc = make_scenario(
            agent,
            run={"duration": 8.0, "eval_window": [0.0, 8.0]},
            controller={"tilt_limit": on, "lqr_input_weight": 1.0},
        )
        tr = Simulation(sc).run().trajectory.arrays()
        tilts[on] = float(np.abs(tr["attitudes"]).max())
    assert tilts[True] <= 0.35 + 0.01  # tilt_max, up to the discrete-time step
    assert tilts[False] > 0.35


def _exact_head_on(head_on: bool, *extra: str) -> dict:
    """An obstacle at 5 m/s flying exactly against pair 1/2's reference, meeting it at t = 25 s."""
    w, b, bf, T = 0.07, 10.0, 3.5, 25.0
    r = np.array([(b + bf) * math.sin(w * T), (b + bf) * math.cos(w * T)])
    v = (b + bf) * w * np.array([math.cos(w * T), -math.sin(w * T)])
    vo = -5.0 * v / np.linalg.norm(v)
    start = r - vo * T
    x0, y0, vx, vy = (float(c) for c in (*start, *vo))
    motion = f'{{ kind = "line", start = [{x0!r}, {y0!r}], velocity = [{vx!r}, {vy!r}] }}'
    m, _ = _run(
        SCEN / "obstacle_high_speed_headon.toml",
        "run.duration=35",
        "run.eval_window=[0.0,35.0]",
        f"obstacles.0.motion={motion}",
        f"controller.head_on={str(head_on).lower()}",
        *extra,
    )
    return m


@pytest.mark.slow
def test_head_on_handling_resolves_the_exact_head_on_deadlock() -> None:
    """Errata 18's deadlock is the squared-distance barrier's (it pushes only along the line of sight):
    with the UGVs on that barrier too, the handling is what makes the exact head-on safe. (With the default
    braking-distance rows the UGV brakes early enough without it; see docs/physical_layer.md.) The backup
    gate is off: it looks seconds ahead and would save the UGV without the handling."""
    squared = ("controller.ugv_barrier=squared", "controller.backup_gate=off")
    on, off = _exact_head_on(True, *squared), _exact_head_on(False, *squared)
    assert on["safety_violations"] == 0 and on["qp"]["infeasible_steps"] == 0
    assert off["safety_violations"] > 0 and off["qp"]["infeasible_steps"] > 0


@pytest.mark.slow
def test_a_barrier_that_ignores_the_platform_limit_collides() -> None:
    """The exact head-on against the diff-drive UGV: the QP planning with the scenario's input_limit (15)
    instead of the 2.7 m/s^2 the vehicle delivers (barrier_limits = "scenario": the box, the shares and the
    braking-distance rows all from 15, no wheel-torque rows) asks for more than the platform applies, is
    clipped, and the obstacle comes inside the safe distance; the default plans with the real limit. Both
    with the backup gate off (the barrier alone); with it (the default) the gate, which plans its backups
    with what the platform delivers, catches the weakened barrier and overrides it."""
    off = "controller.backup_gate=off"
    weak = _exact_head_on(True, "controller.barrier_limits=scenario", off)
    ok = _exact_head_on(True, off)
    assert weak["input_clipped_steps_total"] > 0
    assert weak["safety_violations"] > 0 and weak["worst_obstacle_margin"] < -0.1
    assert ok["safety_violations"] == 0 and ok["worst_obstacle_margin"] > 0
    caught = _exact_head_on(True, "controller.barrier_limits=scenario")
    assert caught["safety_violations"] == 0 and caught["qp"]["backup_gate"]["overrides"] > 0


def test_an_unavoidable_obstacle_is_counted_not_a_crash() -> None:
    """An obstacle that starts on top of an agent: Assumption 4 fails; the fallback acts and is counted."""
    agents = [{"name": "a", "kind": "ugv", "drive": "holonomic", "initial_position": [0.0, 13.5]}]
    obstacle = [
        {
            "name": "o",
            "layer": "ground",
            "radius": 1.0,
            "motion": {"kind": "line", "start": [0.5, 13.5], "velocity": [0.0, 0.0]},
            "start_inside": True,  # on purpose: refused otherwise
        }
    ]
    sc = make_scenario(agents, obstacles=obstacle, run={"duration": 3.0, "eval_window": [0.0, 3.0]})
    result = Simulation(sc).run()
    m = compute_metrics(result)
    assert result.completed
    assert m["qp"]["infeasible_steps"] > 0 and m["qp"]["fallback_solves"] > 0
    tr = result.trajectory.arrays()
    assert np.all(np.abs(tr["u_qp"]) <= 15.0 * (1 + 1e-6))  # the fallback's own output, before clipping
    # The fallback pushes away: the distance grows from its start.
    d = np.linalg.norm(tr["positions"][:, 0, :2] - tr["obstacle_positions"][:, 0, :2], axis=1)
    assert d[-1] > d[0] + 1.0


@pytest.mark.parametrize("name", OBSTACLE_SCENARIOS)
def test_obstacle_meets_a_converged_formation_near_45_s_within_1_m(name: str) -> None:
    """Each scenario's obstacle passes within 1 m of some agent's reference, closest around t = 45 s."""
    sc = load_scenario(SCEN / f"obstacle_{name}.toml")
    from hmas_mj.sim.obstacles import motion_state

    t = np.arange(0.0, sc.run.duration, 0.01)
    b, w, bf, wf = sc.leader.radius, sc.leader.omega, sc.formation.radius, sc.formation.omega
    best = (np.inf, None)
    for a in sc.agents:
        ref = np.stack(
            [
                b * np.sin(w * t) + bf * np.sin(wf * t + a.phase),
                b * np.cos(w * t) + bf * np.cos(wf * t + a.phase),
            ],
            axis=1,
        )
        obs = np.array([motion_state(sc.obstacles[0].motion, ti)[0] for ti in t])
        d = np.linalg.norm(ref - obs, axis=1)
        k = int(np.argmin(d))
        if d[k] < best[0]:
            best = (float(d[k]), float(t[k]))
    miss, when = best
    assert miss <= 1.0 and 40.0 <= when <= 50.0, best


@pytest.mark.slow
def test_raw_row_precheck_never_claims_more_than_the_exact_test() -> None:
    """An agent the cheap pre-check passes is one the scaled-row optimality test passes too."""
    from hmas_mj.control.qp import reference_is_optimal
    from hmas_mj.control.qp_controller import fast_path_passes
    from hmas_mj.sim.runner import StepSnapshot

    sim = Simulation(load_scenario(SCEN / "obstacle_low_speed_crossing.toml"))
    for _ in range(4400):  # into the encounter: barrier rows in range
        sim.step()
    snap = StepSnapshot(k=sim.k, t=sim.k * sim.dt, eta=sim.eta, f=sim.f)
    sim._read_state(snap)
    c = sim.controller
    rows = c.barrier_rows(snap.sensing)
    tilt_a, tilt_b = c.tilt_rows(snap.sensing)
    rng = np.random.default_rng(5)
    agree = 0
    for _ in range(300):
        u_ref = rng.normal(scale=2.0, size=(6, 2))
        clf_a, clf_b = rng.normal(size=(6, 2)), rng.normal(size=6)
        cheap = fast_path_passes(c.u_max, u_ref, clf_a, clf_b, rows, tilt_a, tilt_b)
        batch = c.layout.fill(
            1.0, 1000.0, u_ref, clf_a, clf_b, rows.agent, rows.slot, rows.a, rows.b, tilt_a, tilt_b, c.u_max
        )
        exact = reference_is_optimal(batch, u_ref)
        assert np.all(exact[cheap])
        agree += int(np.sum(cheap == exact))
    assert agree > 0.95 * 300 * 6  # and it is not so conservative that it sends everything to ProxSuite


@pytest.mark.slow
def test_rows_entering_range_with_negative_psi_are_counted() -> None:
    """Errata 17: slow obstacle poles meet a 5 m/s obstacle at sensing range with some psi_k < 0."""
    fast, _ = _run(SCEN / "obstacle_high_speed_headon.toml", "run.duration=50", "run.eval_window=[25.0,50.0]")
    slow, _ = _run(
        SCEN / "obstacle_high_speed_headon.toml",
        "run.duration=50",
        "run.eval_window=[25.0,50.0]",
        "controller.ecbf_poles_uav_obstacle=[0.5,0.5,0.5,0.5]",
        "controller.ecbf_poles_ugv_obstacle=[0.3,0.3]",
    )
    assert fast["ecbf_rows_entering_range"] == slow["ecbf_rows_entering_range"] > 0
    assert fast["ecbf_rows_entering_with_negative_psi"] == 0
    assert slow["ecbf_rows_entering_with_negative_psi"] > 0


@pytest.mark.slow
def test_a_turn_that_leaves_psi_negative_gets_a_faster_pole_with_ecbf_repole() -> None:
    """The zig-zag of examples/unseen turns at uav2 0.26 m outside its distance at 2.65 m/s (infeasible
    within the tilt limit, docs/safety_campaign.md): with the configured poles the row's psi_k are
    negative and the QP asks for almost nothing (about 1.9 m inside); re-poled it brakes hard (-0.36 m).
    The row-level formula is tested in test_barriers.py; this checks that the key reaches the rows."""
    zigzag = ROOT / "examples" / "unseen" / "mixed6_orbiting_and_zigzag.toml"
    window = ("run.duration=20", "run.eval_window=[5.0,20.0]")
    off, _ = _run(zigzag, *window)
    on, _ = _run(zigzag, *window, "controller.ecbf_repole=obstacles")
    assert off["ecbf_rows_repoled"] == 0 < on["ecbf_rows_repoled"]
    assert off["worst_obstacle_margin"] < -1.5
    assert on["worst_obstacle_margin"] > off["worst_obstacle_margin"] + 1.0


@pytest.mark.slow
def test_head_on_handling_acts_only_in_the_head_on() -> None:
    """The target shift is for a line-of-sight deadlock: idle all along the cut-in and the crossing, where
    no obstacle comes against an agent's motion, and at work in the exact head-on."""
    for name in ("medium_speed_cutin", "low_speed_crossing"):
        _, tr = _run(SCEN / f"obstacle_{name}.toml")
        assert np.abs(tr["head_on_offset"]).max() == 0.0, name
    _, tr = _run(SCEN / "obstacle_high_speed_headon.toml")
    assert np.abs(tr["head_on_offset"]).max() > 1.0


@pytest.mark.slow
def test_threat_window_remedy_keeps_the_estimates() -> None:
    """The printed threat windows (bump (6), all along mu) bias every estimate when they open together in
    the crossing; the zero-mean, spread windows do not (observer RMSE over 25-100 s)."""
    remedy, _ = _run(SCEN / "obstacle_low_speed_crossing.toml")
    printed, tr = _run(
        SCEN / "obstacle_low_speed_crossing.toml",
        "privacy.threat_shape=bump",
        "privacy.threat_directions=aligned",
    )
    assert tr["threat_open"].any()  # the windows did open
    assert printed["observer_rmse"] > 3 * remedy["observer_rmse"]


@pytest.mark.parametrize("failure", ["raises", "nan"])
def test_a_design_without_finite_solution_is_refused_naming_its_keys(
    monkeypatch: pytest.MonkeyPatch, failure: str
) -> None:
    """scipy's Riccati solver raising (formation.omega = 1e9 did) or returning NaN gives a DesignError that
    names the agents and the keys the design came from, not a traceback or a NaN QP later."""
    import scipy.linalg

    from hmas_mj.errors import DesignError

    def broken(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
        if failure == "raises":
            raise ValueError("Reordering of (A, B) failed")
        return np.full_like(Q, np.nan)

    monkeypatch.setattr(scipy.linalg, "solve_continuous_are", broken)
    why = "Reordering of \\(A, B\\) failed" if failure == "raises" else "P, K not finite"
    match = rf"no finite solution for uav1, uav3, uav5: {why}; it is built from .*formation\.omega = 0\.07"
    with pytest.raises(DesignError, match=match):
        Simulation(load_scenario(SCEN / "paper_formation.toml"))


def test_compiled_checks_and_platform_rows_equal_their_numpy_formulas() -> None:
    """qp_kernels' fast-path test, platform rows and anti-windup freeze against the numpy formulas of their
    docstrings, bit for bit, on random rows (some agents feasible, some not; some rows idle, some live)."""
    from hmas_mj.control.qp_kernels import platform_rows, reference_feasible, windup_freeze

    rng = np.random.default_rng(5)
    n, m = 40, 90
    u_max = rng.uniform(0.5, 2.0, n)
    u = rng.normal(scale=0.8, size=(n, 2))
    clf_a, clf_b = rng.normal(size=(n, 2)), rng.normal(scale=2.0, size=n)
    agent = np.sort(rng.integers(0, n, m))
    a, b = rng.normal(size=(m, 2)), rng.normal(scale=3.0, size=m) + 1.0
    tilt_a, tilt_b = rng.normal(size=(n, 6, 2)) * (rng.random((n, 6, 1)) < 0.7), rng.uniform(0.5, 5.0, (n, 6))
    dot = lambda x, y: x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1]  # noqa: E731
    want = np.all(np.abs(u) <= u_max[:, None], axis=1)
    want &= dot(clf_a, u) - clf_b <= -1e-9 * np.sqrt(dot(clf_a, clf_a) + 1.0)
    want[agent[b - dot(a, u[agent]) < 1e-9 * np.sqrt(dot(a, a))]] = False
    want &= np.all(
        tilt_b - np.einsum("nrk,nk->nr", tilt_a, u) >= 1e-9 * np.linalg.norm(tilt_a, axis=2), axis=1
    )
    got = reference_feasible(u, u_max, clf_a, clf_b, agent, a, b, tilt_a, tilt_b)
    assert np.array_equal(got, want) and 0 < want.sum() < n

    is_uav, is_diff = rng.random(n) < 0.5, np.zeros(n, bool)
    is_diff[~is_uav] = rng.random((~is_uav).sum()) < 0.6
    F = rng.uniform(20.0, 50.0, (n, 2))
    tilt_A = np.zeros((n, 6, 2))
    for axis in range(2):
        tilt_A[:, 2 * axis, axis], tilt_A[:, 2 * axis + 1, axis] = F[:, axis], -F[:, axis]
    reach = np.abs(tilt_A).sum(axis=2) * u_max[:, None]
    th, q = rng.normal(scale=0.3, size=(n, 2)), rng.normal(scale=2.0, size=(n, 2))
    wa, wb = rng.normal(size=(n, 6, 2)), rng.normal(scale=2.0, size=(n, 6)) + 1.0
    ag, bg, th_max = 12.0, 4.0, 0.6
    rhs = np.ones((n, 6))
    rhs[:, 0:4:2] = ag * (th_max - th) - bg * q
    rhs[:, 1:4:2] = ag * (th_max + th) + bg * q
    live = np.zeros((n, 6), bool)
    live[:, :4] |= is_uav[:, None]
    A = np.where(is_diff[:, None, None], wa, tilt_A)
    reach = np.where(is_diff[:, None], np.abs(wa).sum(axis=2) * u_max[:, None], reach)
    rhs = np.where(is_diff[:, None], wb, rhs)
    live |= is_diff[:, None]
    idle = (reach <= rhs) | ~live
    A_got, b_got = platform_rows(tilt_A, np.abs(tilt_A).sum(axis=2) * u_max[:, None], is_uav, (True, ag, bg, th_max),
                                 th, q, is_diff, wa, wb, u_max)  # fmt: skip
    assert np.array_equal(A_got, np.where(idle[:, :, None], 0.0, A)) and np.array_equal(
        b_got, np.where(idle, 1.0, rhs)
    )
    assert 0 < idle.sum() < idle.size

    active = rng.integers(0, 2, n) * (rng.random(n) < 0.3)
    u_edge = np.where(rng.random((n, 2)) < 0.2, u_max[:, None], u)
    at_bound = np.any(np.abs(u_edge) >= u_max[:, None] * (1 - 1e-6), axis=1)
    at_bound |= np.any(np.abs(th) >= 0.95 * th_max, axis=1) & is_uav
    got = windup_freeze(u_edge, u_max, active, th, is_uav, th_max, True)
    assert np.array_equal(got, (active > 0) | at_bound) and 0 < got.sum() < n


def test_compiled_clf_bounds_and_error_clamp_equal_their_numpy_formulas() -> None:
    """qp_kernels.clf_bounds is -chi^T M chi + cvec.w (+ 2 chi^T P Pi eps) as numpy's einsum sums it, and
    clamp_errors scales the position error to the clamp, bit for bit."""
    from hmas_mj.control.qp_kernels import clamp_errors, clf_bounds

    rng = np.random.default_rng(6)
    chi = rng.normal(size=(9, 13)) * 10 ** rng.uniform(-3, 3, (9, 13))
    M, PPi, eps = rng.normal(size=(13, 13)), rng.normal(size=(13, 6)), rng.normal(size=(9, 6))
    cvec, w = rng.normal(size=(9, 2)), rng.normal(size=(9, 2))
    want = -np.einsum("ij,jk,ik->i", chi, M, chi) + np.einsum("ij,ij->i", cvec, w)
    assert np.array_equal(clf_bounds(chi, M, cvec, w, PPi, eps[:0], False), want)
    want_eps = want + 2 * np.einsum("ij,jk,ik->i", chi, PPi, eps)
    assert np.array_equal(clf_bounds(chi, M, cvec, w, PPi, eps, True), want_eps)
    err = rng.normal(scale=3.0, size=(9, 4))
    norm = np.sqrt(err[:, 0] ** 2 + err[:, 1] ** 2)
    over = norm > 2.5
    want_err = err.copy()
    want_err[over, 0:2] *= (2.5 / norm[over])[:, None]
    assert (
        np.array_equal(clamp_errors(err, 2.5), over) and np.array_equal(err, want_err) and 0 < over.sum() < 9
    )


def test_compiled_tracker_equals_its_numpy_products() -> None:
    """tracker_kernels: chi~, e^, U zeta^, u_nom, the CLF rows and the internal models' step are numpy's
    products bit for bit (numpy's @ here: OpenBLAS's gemm, one fused multiply-add chain per entry) for groups
    of 2 to 128 agents, with target offsets, the error clamp and frozen rows."""
    from hmas_mj.control.qp_kernels import clf_bounds
    from hmas_mj.control.tracker_kernels import advance_group, clf_rows_group, regulate_group

    rng = np.random.default_rng(11)
    clamped_some = False
    for nx, n in [(8, 2), (8, 3), (4, 3), (4, 7), (8, 128)]:
        nz, nc, big = 4, nx + 4, n + 3
        idx = np.sort(rng.choice(big, n, replace=False))
        Pi, C, Cz, U, K = (rng.normal(size=s) for s in [(nc, 6), (2, nx), (2, 6), (2, 6), (2, nc)])
        PB, M, PPi = rng.normal(size=(nc, 2)), rng.normal(size=(nc, nc)), rng.normal(size=(nc, 6))
        Ad, Bd = rng.normal(size=(nz, nz)), rng.normal(size=(nz, 2))
        x, z = rng.normal(scale=2.0, size=(n, nx)), rng.normal(size=(n, nz))
        zeta, off = rng.normal(scale=3.0, size=(big, 6)), rng.normal(size=(big, 2))
        eps = rng.normal(size=(n, 6))
        # numpy, as NominalTracker._regulate_numpy and qp_controller.clf_rows write it
        zh = zeta[idx]
        chi = np.hstack([x - zh @ Pi[:nx].T, z - zh @ Pi[nx:].T])
        e = x @ C.T - zh @ Cz.T
        chi[:, 0:2] -= off[idx]
        e = e - off[idx]
        norm = np.sqrt(chi[:, 0] ** 2 + chi[:, 1] ** 2)
        clamp = float(np.median(norm))
        over = norm > clamp
        chi[over, 0:2] *= (clamp / norm[over])[:, None]
        u_ff = zh @ U.T
        u_want = chi @ K.T + u_ff
        cvec = 2 * chi @ PB
        keep = (rng.random(n) < 0.3) | over
        z_want = z @ Ad.T + e @ Bd.T
        z_want[keep] = z[keep]
        # compiled
        chi_c, e_c, uff_c = np.zeros((n, nc)), np.zeros((n, 2)), np.zeros((n, 2))
        u, clamped = np.zeros((big, 2)), np.zeros(big, bool)
        regulate_group(idx, x, zeta, z, (Pi, C, Cz, U, K), off, clamp, chi_c, e_c, uff_c, u, clamped)
        assert np.array_equal(chi_c, chi) and np.array_equal(e_c, e) and np.array_equal(uff_c, u_ff)
        assert np.array_equal(u[idx], u_want) and np.array_equal(np.nonzero(clamped)[0], idx[over])
        clamped_some |= 0 < over.sum() < n
        for cancel in (False, True):
            clf_a, clf_b = np.zeros((big, 2)), np.zeros(big)
            clf_rows_group(idx, chi_c, PB, M, PPi, uff_c, eps if cancel else eps[:0], cancel, clf_a, clf_b)
            b_want = clf_bounds(chi, M, cvec, u_ff, PPi, eps if cancel else eps[:0], cancel)
            assert np.array_equal(clf_a[idx], cvec) and np.array_equal(clf_b[idx], b_want)
        advance_group(z, e_c, Ad, Bd, keep)
        assert np.array_equal(z, z_want)
    assert clamped_some


def test_the_one_call_tracker_steps_are_the_calls_one_by_one() -> None:
    """NominalTracker.regulate_with_clf (tracker_kernels.regulate_team, one call for every group) gives
    u_nom, the CLF rows, chi~, e^, U zeta^ and the clamped agents of regulate followed by clf_rows, bit for
    bit, for the paper team's two groups with random states, offsets, corrections and the error clamp; and
    advance_frozen (tracker_kernels.freeze_and_advance) the internal models of windup_freeze and advance."""
    from hmas_mj.control.qp_controller import clf_rows
    from hmas_mj.control.qp_kernels import windup_freeze
    from hmas_mj.control.tracker import NominalTracker

    sc = load_scenario(SCEN / "paper_formation.toml", ["controller.error_clamp=1.5"])
    sim = Simulation(sc)
    one, two = (NominalTracker(sc, list(sim.plant.platforms)) for _ in range(2))
    assert one._team is not None and len(one.laws) == 2
    rng = np.random.default_rng(3)
    n, clamped, frozen = len(sc.agents), 0, 0
    for trial in range(40):
        states = [rng.normal(scale=2.0, size=(len(law.idx), law.design.n_x)) for law in one.laws]
        zeta, off, eps = rng.normal(scale=3.0, size=(n, 6)), rng.normal(size=(n, 2)), rng.normal(size=(n, 6))
        offset, cancel = (off if trial % 2 else None), (eps if trial % 3 else None)
        for a, b in zip(one.laws, two.laws, strict=True):  # the same internal-model states
            a.z[:] = b.z[:] = rng.normal(size=a.z.shape)
        u, clf_a, clf_b = one.regulate_with_clf(states, zeta, offset, cancel)
        u2, chis = two.regulate(states, zeta, offset)
        clf_a2, clf_b2 = clf_rows(two, chis, cancel)
        for x, y in ((u, u2), (clf_a, clf_a2), (clf_b, clf_b2), (one.clamped, two.clamped)):
            assert np.array_equal(x, y), trial
        for a, b in zip(one.laws, two.laws, strict=True):
            assert np.array_equal(a.chi, b.chi) and np.array_equal(a.e_hat, b.e_hat)
            assert np.array_equal(a.u_ff, b.u_ff)
        clamped += int(0 < one.clamped.sum() < n)
        # then the anti-windup step: advance_frozen against windup_freeze and advance
        u_max, is_uav = rng.uniform(0.5, 2.0, n), np.arange(n) % 2 == 0
        u_in = rng.uniform(-1.0, 1.0, (n, 2)) * u_max[:, None] * np.where(rng.random((n, 1)) < 0.3, 1.0, 0.5)
        active, theta = rng.integers(0, 2, n) * (rng.random(n) < 0.3), rng.uniform(-0.3, 0.3, (n, 2))
        over = rng.random(n) < 0.2 if trial % 2 else None
        tilt = (0.25, bool(trial % 4 < 2))
        assert one.advance_frozen(u_in, u_max, active, theta, is_uav, tilt, over)
        freeze = windup_freeze(u_in, u_max, active, theta, is_uav, *tilt)
        frozen += int(0 < freeze.sum() < n)
        two.advance(freeze if over is None else freeze | over)
        for a, b in zip(one.laws, two.laws, strict=True):
            assert np.array_equal(a.z, b.z), trial
    assert clamped and frozen  # the clamp and the freeze acted on some agents and not others


@pytest.mark.slow
def test_threat_trigger_on_obstacle_rows_ignores_the_neighbours() -> None:
    """``privacy.threat_rows = "obstacles"``: with h0 raised to 40 m^2 the paper team's pair rows (h about
    32 m^2 in formation) open threat windows under "all"; on obstacle rows alone none opens in a scene
    without obstacles, so the ipp estimates equal the periodic scheme's bit for bit. In the crossing the
    obstacle still opens them."""
    base = ["run.duration=12", "run.eval_window=[0.0, 12.0]", "privacy.threat_threshold=40"]
    _, every = _run(SCEN / "paper_formation.toml", *base, "privacy.threat_rows=all")
    assert every["threat_open"].any()
    _, obstacles = _run(SCEN / "paper_formation.toml", *base, "privacy.threat_rows=obstacles")
    _, periodic = _run(SCEN / "paper_formation.toml", *base, "privacy.scheme=periodic")
    assert not obstacles["threat_open"].any()
    assert np.array_equal(obstacles["estimates"], periodic["estimates"])
    assert not np.array_equal(every["estimates"], periodic["estimates"])
    crossing = ["run.duration=41", "run.eval_window=[0.0, 41.0]", "privacy.threat_rows=obstacles"]
    _, tr = _run(SCEN / "obstacle_low_speed_crossing.toml", *crossing)
    assert tr["threat_open"].any()


def test_the_compiled_head_on_step_is_the_numpy_step_bit_for_bit() -> None:
    """:func:`hmas_mj.control.head_on.head_on_step` against :meth:`HeadOnOffset.update_numpy` over random
    encounters: head-on and standing obstacles, exact alignments (the miss below 1e-3 m), crossings that
    are no threat, the target's cap and the filter settling back to exactly zero."""
    import copy
    from types import SimpleNamespace

    from hmas_mj.control.head_on import HeadOnOffset

    sc = load_scenario(SCEN / "obstacle_high_speed_headon.toml")
    rng = np.random.default_rng(11)
    n, k = 12, 5
    Do = rng.uniform(1.0, 3.0, (n, k))
    Do[rng.random((n, k)) < 0.3] = np.inf  # pairs on different layers
    compiled = HeadOnOffset(sc, SimpleNamespace(n_agents=n, obstacle_safe_distances=Do))
    numpy_form = copy.deepcopy(compiled)
    seen = {"threat": 0, "settled": 0, "capped": 0}
    for step in range(3300):  # (the filter, 1 rad/s, takes some 25 s to settle under 1e-9)
        ob = np.zeros((k, 5, 2))
        refs = rng.uniform(-8.0, 8.0, (n, 2))
        ref_v = rng.normal(scale=1.5, size=(n, 2))
        ob[:, 0] = rng.uniform(-8.0, 8.0, (k, 2))
        ob[:, 1] = rng.normal(scale=2.0, size=(k, 2))
        if step % 4 == 1:  # head-on: the obstacle against the agent's motion, exactly on its line
            i = rng.integers(n, size=k)
            ob[:, 0] = refs[i] + 3.0 * ref_v[i]
            ob[:, 1] = -ref_v[i] * rng.uniform(0.5, 2.0, (k, 1))
        if step % 4 == 2:  # standing still in the path, a little off the line
            i = rng.integers(n, size=k)
            ob[:, 0] = refs[i] + 2.0 * ref_v[i] + rng.normal(scale=0.3, size=(k, 2))
            ob[:, 1] = 0.0
        if step >= 300:  # nothing near: the offsets decay and settle to exactly zero
            ob[:, 0] = 1e4
        s = SimpleNamespace(obstacles=ob)
        compiled.update(s, refs, ref_v)
        numpy_form.update_numpy(s, refs, ref_v)
        assert np.array_equal(compiled.offset, numpy_form.offset), step
        assert np.array_equal(compiled.offset_rate, numpy_form.offset_rate), step
        assert compiled.quiet == numpy_form.quiet, step
        seen["threat"] += np.count_nonzero(compiled._target)
        seen["capped"] += np.count_nonzero(
            np.isclose(np.linalg.norm(compiled._target, axis=1), sc.controller.head_on_max)
        )
        seen["settled"] += compiled.quiet
    assert seen["threat"] > 50 and seen["capped"] > 5 and seen["settled"] > 10, seen
