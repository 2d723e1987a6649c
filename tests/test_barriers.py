"""ECBF rows: gains from poles, and every barrier derivative against finite differences along MuJoCo runs."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_scenario
from hmas_mj.control.barriers import ecbf_gains, psi_functions, uav_rows, ugv_rows
from hmas_mj.sim.runner import Simulation, StepSnapshot


def test_ecbf_gains_from_poles() -> None:
    """K matches H = [h, h', ...]: prod (s + p_k) = s^r + k_{r-1} s^{r-1} + ... + k_0 (errata 17)."""
    assert ecbf_gains([2.0, 5.0]) == pytest.approx([10.0, 7.0])  # [p1 p2, p1 + p2]
    p = 3.0
    assert ecbf_gains([p] * 4) == pytest.approx([p**4, 4 * p**3, 6 * p**2, 4 * p])
    with pytest.raises(ValueError, match="positive"):
        ecbf_gains([1.0, -2.0])


def test_psi_functions_are_the_nested_ecbf_terms() -> None:
    H = np.array([[3.0, -1.0, 0.5, 2.0]])
    p = np.array([1.0, 2.0, 3.0, 4.0])
    psi = psi_functions(H, p)
    # psi_1 = h' + p1 h, psi_2 = h'' + (p1 + p2) h' + p1 p2 h, ...
    assert psi[0, 1] == pytest.approx(-1.0 + 1.0 * 3.0)
    assert psi[0, 2] == pytest.approx(0.5 + 3.0 * -1.0 + 2.0 * 3.0)
    assert psi[0, 3] == pytest.approx(2.0 + 6.0 * 0.5 + 11.0 * -1.0 + 6.0 * 3.0)


def _record(sim: Simulation, inputs, steps: int):
    """Sensing (and applied inputs) before every control step of an open-loop run."""
    out = []
    for k in range(steps):
        snap = StepSnapshot(k=k)
        sim._read_state(snap)
        u = inputs(k * sim.dt)
        for g in sim.groups:
            u[g.indices] = g.command(sim.data, u[g.indices])
        out.append((snap.sensing, u.copy(), sim._obstacles.copy()))
        sim._physics(snap)
    return out


def _fd_check(H: np.ndarray, top: np.ndarray, dt: float, rtol: float, skip: int = 0) -> None:
    """Central differences of each column of H against the next column (and of the last against top)."""
    full = np.hstack([H, top[:, None]])[skip:]
    for j in range(H.shape[1]):
        fd = (full[2:, j] - full[:-2, j]) / (2 * dt)
        exact = full[1:-1, j + 1]
        scale = np.abs(exact).max()
        assert scale > 1e-6, f"derivative {j + 1} does not move: no test"
        err = np.abs(fd - exact).max()
        assert err <= rtol * scale, f"h^({j + 1}): finite-difference error {err:.3g} vs scale {scale:.3g}"


OBSTACLE = [
    {
        "name": "o",
        "layer": "both",
        "radius": 1.0,
        "motion": {"kind": "circle", "center": [3.0, 11.0], "radius": 4.0, "omega": 0.6},
        "start_inside": True,  # the derivatives are checked inside the barrier's range too
    }
]


def test_uav_barrier_derivatives_match_finite_differences() -> None:
    agents = [
        {"name": "a", "kind": "uav", "initial_position": [0.0, 13.5]},
        {"name": "b", "kind": "uav", "initial_position": [4.0, 10.0]},
    ]
    sim = Simulation(make_scenario(agents, obstacles=OBSTACLE, run={"control_dt": 0.002}))
    g = sim.groups[0]
    GF = g.F[0] * np.array([g.g, -g.g])

    def inputs(t: float) -> np.ndarray:  # small torques: tilts stay under 0.1 rad
        return np.array(
            [[0.05 * np.sin(3 * t), -0.04 * np.cos(2 * t)], [-0.03 * np.cos(2.5 * t), 0.05 * np.sin(t)]]
        )

    rec = _record(sim, inputs, 600)
    G = np.array([g.g, -g.g])
    H_pair, top_pair, H_obs, top_obs = [], [], [], []
    for s, u, ob in rec:
        dp, dv = s.p[:1] - s.p[1:], s.v[:1] - s.v[1:]
        da, dj = G * (s.theta[:1] - s.theta[1:]), G * (s.q[:1] - s.q[1:])
        _, drift, H = uav_rows(dp, dv, da, dj, np.zeros((1, 2)), GF, np.array([2.0]), np.zeros(4), np.ones(1))
        H_pair.append(H[0])
        top_pair.append(drift[0] + 2 * dp[0] @ (GF * u[0]) - 2 * dp[0] @ (GF * u[1]))
        o = ob[0]
        dp, dv = s.p[:1] - o[0], s.v[:1] - o[1]
        da, dj = G * s.theta[:1] - o[2], G * s.q[:1] - o[3]
        _, drift, H = uav_rows(dp, dv, da, dj, -o[4][None], GF, np.array([4.0]), np.zeros(4), np.ones(1))
        H_obs.append(H[0])
        top_obs.append(drift[0] + 2 * dp[0] @ (GF * u[0]))
    # The plant is nonlinear (g tan(theta)); at these tilts the linearised derivatives hold to ~1%.
    _fd_check(np.array(H_pair), np.array(top_pair), sim.dt, rtol=0.02)
    _fd_check(np.array(H_obs), np.array(top_obs), sim.dt, rtol=0.02)


@pytest.mark.parametrize("drive", ["holonomic", "diff"])
def test_ugv_barrier_derivatives_match_finite_differences(drive: str) -> None:
    """h' and h'' of the relative-degree-2 rows along MuJoCo runs of both UGV drives.

    h'' is evaluated twice: with the commanded inputs (exact for the holonomic drive up to the Euler
    step), and with the point accelerations MuJoCo actually produced (for the diff drive, whose inner
    loop tracks the command to a few percent: its fidelity is tested in test_physics).
    """
    agents = [
        {"name": "a", "kind": "ugv", "drive": drive, "initial_position": [0.0, 13.5]},
        {"name": "b", "kind": "ugv", "drive": drive, "initial_position": [4.0, 10.0]},
    ]
    sim = Simulation(make_scenario(agents, obstacles=OBSTACLE, run={"control_dt": 0.002}))

    def inputs(t: float) -> np.ndarray:
        return np.array(
            [[0.6 * np.sin(1.3 * t), 0.4 * np.cos(t)], [-0.5 * np.cos(0.9 * t), 0.3 * np.sin(2 * t)]]
        )

    rec = _record(sim, inputs, 1000)
    v = np.array([s.v for s, _, _ in rec])
    measured = np.gradient(v, sim.dt, axis=0)  # point accelerations MuJoCo produced
    for use_measured in (False, True):
        if drive == "diff" and not use_measured:
            continue
        H_pair, top_pair, H_obs, top_obs = [], [], [], []
        for k, (s, u, ob) in enumerate(rec):
            acc = measured[k] if use_measured else u
            dp, dv = s.p[:1] - s.p[1:], s.v[:1] - s.v[1:]
            _, drift, H = ugv_rows(dp, dv, np.zeros((1, 2)), np.array([2.0]), np.zeros(2), np.ones(1))
            H_pair.append(H[0])
            top_pair.append(drift[0] + 2 * dp[0] @ (acc[0] - acc[1]))
            o = ob[0]
            dp, dv = s.p[:1] - o[0], s.v[:1] - o[1]
            _, drift, H = ugv_rows(dp, dv, -o[2][None], np.array([4.0]), np.zeros(2), np.ones(1))
            H_obs.append(H[0])
            top_obs.append(drift[0] + 2 * dp[0] @ acc[0])
        # O(h) of the semi-implicit Euler step; the vehicles settle on their tyres in the first 0.1 s.
        _fd_check(np.array(H_pair), np.array(top_pair), sim.dt, 5e-3, skip=50)
        _fd_check(np.array(H_obs), np.array(top_obs), sim.dt, 5e-3, skip=50)


def test_rows_are_the_decoupled_ecbf_condition() -> None:
    """-a.u_i <= d (drift + K H): with u_i on the row's boundary h^(r) + K H = 0 (the neighbour's share 0)."""
    rng = np.random.default_rng(3)
    dp, dv, da, dj = (rng.normal(size=(5, 2)) for _ in range(4))
    GF = np.array([46.9, -32.4])
    K = ecbf_gains([3.0] * 4)
    a, b, H = uav_rows(dp, dv, da, dj, np.zeros((5, 2)), GF, np.full(5, 2.0), K, np.ones(5))
    # Any u on a . u = b: h'''' + K H = 0 exactly.
    for r in range(5):
        u = a[r] * b[r] / (a[r] @ a[r])
        h4 = 6 * da[r] @ da[r] + 8 * dv[r] @ dj[r] + 2 * dp[r] @ (GF * u)
        assert h4 + K @ H[r] == pytest.approx(0.0, abs=1e-9 * max(1.0, abs(b[r])))


def test_braking_barrier_derivative_matches_finite_differences() -> None:
    """h_b' = (known terms) + n.u_i of the braking-distance row, against a central difference of
    h_b = sqrt(2 a (|dp| - D)) + dp.dv / |dp| along exact double-integrator motion."""
    from hmas_mj.control.barriers import braking_rows

    rng = np.random.default_rng(3)
    D, acc, gamma = np.array([2.0]), np.array([1.7]), 1.3

    def hb(dp: np.ndarray, dv: np.ndarray) -> float:
        d = np.linalg.norm(dp)
        return float(np.sqrt(2 * acc[0] * (d - D[0])) + dp @ dv / d)

    for _ in range(20):
        dp = rng.normal(size=2)
        dp *= rng.uniform(2.5, 8.0) / np.linalg.norm(dp)
        dv, a_o, u = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        a, b, h = braking_rows(dp[None], dv[None], -a_o[None], D, acc, gamma, np.ones(1))
        assert h[0] == pytest.approx(hb(dp, dv), rel=1e-12)
        rel = u - a_o  # relative acceleration
        e = 1e-5
        fwd = hb(dp + dv * e + 0.5 * rel * e * e, dv + rel * e)
        back = hb(dp - dv * e + 0.5 * rel * e * e, dv - rel * e)
        fd = (fwd - back) / (2 * e)
        # the row is -n.u <= known + gamma h_b, so h_b' = (b - gamma h_b) + n.u with n = -a
        assert (b[0] - gamma * h[0]) - a[0] @ u == pytest.approx(fd, rel=1e-6, abs=1e-7)
        # with the share d the right-hand side scales: the pair's condition split between two agents
        _, b_half, _ = braking_rows(dp[None], dv[None], -a_o[None], D, acc, gamma, np.full(1, 0.25))
        assert b_half[0] == pytest.approx(0.25 * b[0])


@pytest.mark.parametrize("horizon", [np.inf, 4.0])
def test_cone_barrier_derivative_matches_finite_differences(horizon: float) -> None:
    """h_c' = (known terms) + c.u_i of the collision-cone row, against a central difference of
    h_c = dp.dv + sqrt(|dv|^2 + f^2) sqrt(|dp|^2 - D^2) + (|dp|^2 - D^2) / T along double-integrator motion."""
    from hmas_mj.control.barriers import cone_rows

    rng = np.random.default_rng(4)
    D, gamma, f = np.array([2.0]), 1.3, 0.1

    def hc(dp: np.ndarray, dv: np.ndarray) -> float:
        q2 = dp @ dp - D[0] ** 2
        return float(dp @ dv + np.sqrt(dv @ dv + f * f) * np.sqrt(q2) + q2 / horizon)

    for _ in range(20):
        dp = rng.normal(size=2)
        dp *= rng.uniform(2.5, 8.0) / np.linalg.norm(dp)
        dv, a_o, u = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        a, b, h = cone_rows(dp[None], dv[None], -a_o[None], D, gamma, np.ones(1), horizon, f)
        assert h[0] == pytest.approx(hc(dp, dv), rel=1e-12)
        rel = u - a_o
        e = 1e-5
        fwd = hc(dp + dv * e + 0.5 * rel * e * e, dv + rel * e)
        back = hc(dp - dv * e + 0.5 * rel * e * e, dv - rel * e)
        assert (b[0] - gamma * h[0]) - a[0] @ u == pytest.approx((fwd - back) / (2 * e), rel=1e-6, abs=1e-7)


def test_cone_barrier_is_the_collision_cone_and_steers_off_the_line_of_sight() -> None:
    """Without the speed floor and the horizon, h_c >= 0 exactly when the relative velocity leaves the
    cone of half-angle asin(D / |dp|) toward the other body; off the exact head-on, the row's gradient in
    u leans sideways (a distance barrier's is the line of sight), and in the exact head-on it does not."""
    from hmas_mj.control.barriers import cone_rows

    dp, D = np.array([[6.0, 0.0]]), np.array([3.0])
    half = np.arcsin(3.0 / 6.0)
    for off in (half - 0.05, half + 0.05):  # angle between dv and -dp
        dv = 2.0 * np.array([[-np.cos(off), np.sin(off)]])
        a, _, h = cone_rows(dp, dv, np.zeros((1, 2)), D, 1.0, np.ones(1), np.inf, 0.0)
        assert (h[0] >= 0) == (off > half)
        assert abs(a[0, 1]) > 0.5 * abs(a[0, 0])  # pushes sideways, not only back along dp
    a, _, _ = cone_rows(dp, np.array([[-2.0, 0.0]]), np.zeros((1, 2)), D, 1.0, np.ones(1), np.inf, 0.0)
    assert a[0, 1] == 0.0 and a[0, 0] < 0


def test_slowest_safe_pole_is_where_psi_turns_nonnegative() -> None:
    """The per-row pole of ``ecbf_poles_from_psi``: psi_k >= 0 (psi_functions) at the returned p, some
    psi_k < 0 just below it; and the repeated-pole gains are ecbf_gains'."""
    from hmas_mj.control.barriers import repeated_pole_gains, slowest_safe_pole

    rng = np.random.default_rng(5)
    H = np.column_stack(
        [rng.uniform(5, 500, 30), -rng.uniform(1, 300, 30), rng.normal(0, 30, 30), rng.normal(0, 30, 30)]
    )
    p = slowest_safe_pole(H)
    assert np.all(p > 0)
    for row, pk in zip(H, p, strict=True):
        assert np.all(psi_functions(row[None], np.full(4, pk * (1 + 1e-7)))[0] >= -1e-6 * abs(row).max())
        assert np.any(psi_functions(row[None], np.full(4, pk * 0.99))[0] < 0)
    np.testing.assert_allclose(repeated_pole_gains(np.array([1.7]), 4)[0], ecbf_gains([1.7] * 4))
    np.testing.assert_allclose(repeated_pole_gains(np.array([0.9]), 2)[0], ecbf_gains([0.9] * 2))
    # already safe for any pole (closing at no speed): zero
    assert slowest_safe_pole(np.array([[10.0, 1.0, 1.0, 1.0]]))[0] == 0.0


@pytest.mark.parametrize("mode", ["squared", "braking_pairs", "braking"])
def test_compiled_rows_equal_the_numpy_formulas(mode: str) -> None:
    """The compiled per-row loop (row_kernel.assemble_rows) gives the rows of barriers.uav_rows,
    ugv_rows and braking_rows bit for bit, UAV rows first, with the give-way rule applied as documented."""
    from hmas_mj.control.barriers import braking_rows
    from hmas_mj.control.row_kernel import UGV_MODES, assemble_rows

    rng = np.random.default_rng(7)
    n, k = 6, 2
    is_uav = np.array([True, False, True, False, False, True])
    agent, other = np.nonzero(rng.random((n, n + k)) < 0.6)
    keep = agent != other
    agent, other = agent[keep], other[keep]
    m = agent.size
    entering = rng.random(m) < 0.3
    p, v, own_acc, own_jerk = (rng.normal(scale=3.0, size=(n, 2)) for _ in range(4))
    P_o, V_o, acc, jerk, snap = (rng.normal(scale=2.0, size=(n + k, 2)) for _ in range(5))
    D_ext = rng.uniform(0.5, 3.0, (n, n + k))
    share_ext = rng.uniform(0.2, 1.0, (n, n + k))
    dist_add, a_ext = rng.uniform(0, 0.2, n + k), rng.uniform(0.5, 3.0, n + k)
    GF = rng.normal(scale=30.0, size=(n, 2))
    K4p, K4o, K2p, K2o = (
        ecbf_gains([2.0] * 4),
        ecbf_gains([3.0] * 4),
        ecbf_gains([1.0, 2.0]),
        ecbf_gains([2.5, 2.5]),
    )
    # give-way levels: 0 free, 1 busy with an obstacle, 2 overridden by the backup gate
    busy, u_prev = np.array([0, 1, 0, 2, 1, 2], dtype=np.int8), rng.normal(size=(n, 2))
    # sensing.robust: some bodies may close in faster than estimated (a zero leaves the velocity as it is)
    speed_add = np.where(rng.random(n + k) < 0.6, rng.uniform(0.0, 0.5, n + k), 0.0)
    buffer, gamma = 0.05, 1.3
    nu, out = assemble_rows(
        (agent, other, entering), n, is_uav, (p, v, P_o, V_o, acc, jerk, snap, own_acc, own_jerk),
        (D_ext, share_ext, dist_add, a_ext, GF, speed_add), (K4p, K4o, K2p, K2o), (UGV_MODES[mode], buffer, gamma, 0.0),
        (busy, True, u_prev),
    )  # fmt: skip
    i, o, ent, a, b, h, H4, H2, yields = out[:9]
    order = np.argsort(~is_uav[agent], kind="stable")
    assert nu == is_uav[agent].sum() and np.array_equal(i, agent[order]) and np.array_equal(o, other[order])
    assert np.array_equal(ent, entering[order])
    # the numpy formulas, row by row, with the give-way rule of BarrierAssembler
    obs = o >= n
    oa = np.minimum(o, n - 1)
    takes, gives = ~obs & (busy[oa] > busy[i]), ~obs & (busy[i] > busy[oa])
    assert (takes & (busy[i] == 1)).any()  # a busy agent takes an overridden neighbour's share
    share = np.where(takes, 1.0, share_ext[i, o])
    acc_o, snap_o = acc[o].copy(), snap[o].copy()
    acc_o[takes & ~is_uav[oa]] += u_prev[o[takes & ~is_uav[oa]]]
    snap_o[takes & is_uav[oa]] = GF[o[takes & is_uav[oa]]] * u_prev[o[takes & is_uav[oa]]]
    dp, dv, D = p[i] - P_o[o], v[i] - V_o[o], D_ext[i, o] + dist_add[o]
    # the worst velocity along the line of sight: V_o + e n, n = dp / |dp|
    e, d_los = speed_add[o], np.sqrt(dp[:, 0] * dp[:, 0] + dp[:, 1] * dp[:, 1])
    assert (e > 0).any() and (e == 0).any()
    for c in range(2):
        dv[:, c] = np.where(e > 0, dv[:, c] - e * dp[:, c] / d_los, dv[:, c])
    U, G = slice(0, nu), slice(nu, m)
    K4 = np.where(obs[U, None], K4o, K4p)
    a4, b4, H4_ref = uav_rows(
        dp[U],
        dv[U],
        own_acc[i[U]] - acc_o[U],
        own_jerk[i[U]] - jerk[o[U]],
        -snap_o[U],
        GF[i[U]],
        D[U],
        K4,
        share[U],
    )
    K2 = np.where(obs[G, None], K2o, K2p)
    a2, b2, H2_ref = ugv_rows(dp[G], dv[G], -acc_o[G], D[G], K2, share[G])
    sel = np.arange(m - nu)
    if mode != "squared":
        if mode == "braking_pairs":
            sel = sel[~obs[G][sel]]
        sel = sel[np.einsum("ij,ij->i", dp[G][sel], dp[G][sel]) > (D[G][sel] - buffer) ** 2]
        a2[sel], b2[sel], _ = braking_rows(
            dp[G][sel], dv[G][sel], -acc_o[G][sel], D[G][sel], a_ext[i[G][sel]] + a_ext[o[G][sel]], gamma,
            share[G][sel],
        )  # fmt: skip
        assert sel.size > 0  # the braking rows were exercised
    a_ref, b_ref = np.concatenate([a4, a2]), np.concatenate([b4, b2])
    a_ref[gives], b_ref[gives] = 0.0, 1.0
    assert gives.any() and takes.any()
    assert np.array_equal(yields, gives)
    assert np.array_equal(H4[:nu], H4_ref) and np.array_equal(H2[: m - nu], H2_ref)
    assert np.array_equal(h, np.concatenate([H4_ref[:, 0], H2_ref[:, 0]]))
    assert np.array_equal(a, a_ref) and np.array_equal(b, b_ref)


def test_uav_pair_shares_follow_the_acceleration_left_before_the_tilt_box() -> None:
    """``controller.uav_pair_share = "headroom"``: agent i's share of a UAV pair's condition is
    h_i / (h_i + h_o), h the acceleration each has left along its way out (i along n = dp / |dp|, o
    along -n) before g tilt_max (|n_x| + |n_y|), floored at 5% of that; the two agents' shares add to
    one; obstacle rows, UGV rows and a busy neighbour's handed-over share keep theirs."""
    from hmas_mj.control.row_kernel import UGV_MODES, assemble_rows

    n, k = 4, 1
    is_uav = np.array([True, True, True, False])
    p = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [9.0, 9.0]])
    v, jerk_own = np.array([[1.0, 0.2], [-0.5, 0.1], [0.0, -0.3], [0.0, 0.0]]), np.zeros((n, 2))
    acc_own = np.array([[3.0, 0.5], [2.0, -0.4], [0.0, 3.3], [0.0, 0.0]])  # G theta, broadcast alike
    P_o = np.vstack([p, [[-4.0, 0.0]]])
    V_o, jerk, snap = np.vstack([v, [[1.0, 0.0]]]), np.zeros((n + k, 2)), np.zeros((n + k, 2))
    acc = np.vstack([acc_own, [[0.0, 0.0]]])
    agent = np.array([0, 0, 0, 1, 2, 3])
    other = np.array([1, 2, 4, 0, 0, 4])
    D_ext, share_ext = np.full((n, n + k), 2.0), np.full((n, n + k), 0.5)
    share_ext[:, n:] = 1.0
    GF = np.full((n, 2), 30.0)
    gains = (ecbf_gains([3.0] * 4), ecbf_gains([2.0] * 4), ecbf_gains([1.5, 1.5]), ecbf_gains([1.5, 1.5]))
    reach = 9.81 * 0.35

    def rows(reach: float, busy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        _, out = assemble_rows(
            (agent, other, np.zeros(agent.size, bool)), n, is_uav,
            (p, v, P_o, V_o, acc, jerk, snap, acc_own, jerk_own),
            (D_ext, share_ext, np.zeros(n + k), np.zeros(n + k), GF, np.zeros(n + k)), gains,
            (UGV_MODES["squared"], 0.05, 1.0, reach), (busy, bool(busy.any()), np.zeros((n, 2))),
        )  # fmt: skip
        return out[0], out[1], out[4]

    def expected(i: int, o: int) -> float:
        d = p[i] - p[o]
        e = d / np.linalg.norm(d)
        top = reach * np.abs(e).sum()
        h_i = max(top - acc_own[i] @ e, 0.05 * top)
        h_o = max(top + acc_own[o] @ e, 0.05 * top)
        return h_i / (h_i + h_o)

    free = np.zeros(n, np.int8)
    i, o, b_fixed = rows(0.0, free)
    i2, o2, b_head = rows(reach, free)
    assert np.array_equal(i, i2) and np.array_equal(o, o2)
    pair = (o < n) & is_uav[i] & is_uav[np.minimum(o, n - 1)]
    assert pair.sum() == 4
    want = np.array([expected(a, c) for a, c in zip(i[pair], o[pair], strict=True)])
    np.testing.assert_allclose(b_head[pair], b_fixed[pair] / 0.5 * want, rtol=1e-12)
    # uav1 accelerates toward uav2 with 6.4 m/s^2 to spare, uav2 away with 1.4: uav1 holds 82%
    np.testing.assert_allclose(want[0], (reach + 3.0) / (2 * reach + 1.0), rtol=1e-12)
    # uav3 already at 3.3 of its 3.43 along its way out (+y): the 5% floor, never a share of zero
    assert 0.0 < expected(2, 0) < 0.05
    shares = dict(zip(zip(i[pair], o[pair], strict=True), want, strict=True))
    assert shares[(0, 1)] + shares[(1, 0)] == pytest.approx(1.0, abs=1e-15)
    assert shares[(0, 2)] + shares[(2, 0)] == pytest.approx(1.0, abs=1e-15)
    assert np.array_equal(b_head[~pair], b_fixed[~pair])  # obstacle and UGV rows keep their shares
    # a busy uav2 hands its share to the free uav1 (share 1 either way), and gives its own row up
    busy = np.array([0, 1, 0, 0], np.int8)
    _, _, b_busy_fixed = rows(0.0, busy)
    _, _, b_busy_head = rows(reach, busy)
    with_busy = (i == 1) | (o == 1)
    assert np.array_equal(b_busy_head[with_busy], b_busy_fixed[with_busy])
    assert b_busy_head[3] == 1.0 and b_busy_fixed[0] != b_fixed[0]


def test_rows_with_negative_psi_take_the_slowest_pole_that_makes_psi_non_negative() -> None:
    """``controller.ecbf_repole``: a row whose psi_k (errata 17) are negative at the configured poles gets
    1.05 times the slowest repeated pole with every psi_k >= 0, its bound moved to that pole's gains (the
    closed form share (K_new - K) H); rows already fine, rows not named, and rows with h <= 0 keep theirs."""
    from hmas_mj.control.barriers import repole_rows, slowest_safe_pole

    poles = np.full(4, 2.0)
    K = ecbf_gains(poles)
    H = np.array(
        [
            [4.0, -20.0, 5.0, 0.0],  # closing fast from close by: psi_1 = h' + 2 h < 0
            [4.0, 1.0, 0.5, 0.1],  # opening: psi >= 0 at any pole
            [-1.0, -5.0, 0.0, 0.0],  # already inside: no pole helps, left alone
            [4.0, -20.0, 5.0, 0.0],  # as row 0, but not named
        ]
    )
    share = np.array([0.7, 1.0, 1.0, 1.0])
    b0 = np.array([1.0, 2.0, 3.0, 4.0])
    assert np.any(psi_functions(H[:1], poles) < 0) and np.all(psi_functions(H[1:2], poles) >= 0)
    b = b0.copy()
    assert repole_rows(H, share, b, np.array([0, 1, 2]), poles, K) == 1
    assert np.array_equal(b[1:], b0[1:])
    p = 1.05 * slowest_safe_pole(H[:1])[0]
    assert p > 2.0 and np.all(psi_functions(H[:1], np.full(4, p)) >= 0)
    assert np.any(psi_functions(H[:1], np.full(4, p / 1.05 * 0.99)) < 0)  # and not much slower would do
    np.testing.assert_allclose(b[0], b0[0] + 0.7 * (ecbf_gains([p] * 4) - K) @ H[0], rtol=1e-12)
    assert repole_rows(H, share, b.copy(), np.array([], int), poles, K) == 0


def test_the_one_call_usual_rows_are_the_calls_one_by_one() -> None:
    """BarrierAssembler's usual step in one compiled call (row_kernel.usual_rows) gives the rows, slots,
    disturbance estimates and range state of the calls one by one, bit for bit, along a cut-in where rows
    come into range and leave (both slot paths) with the disturbance observer and its rate on."""
    from hmas_mj.loading import load_scenario

    sets = ["run.duration=25", "controller.disturbance_rate=true"]
    sims = [Simulation(load_scenario("scenarios/obstacle_medium_speed_cutin.toml", sets)) for _ in range(2)]
    sims[1].controller.barriers.neighbours.untreed = False  # the calls one by one
    assert sims[0].controller.barriers.neighbours.untreed
    got: list[list] = [[], []]
    for sim, rows in zip(sims, got, strict=True):
        b = sim.controller.barriers

        def keep(s, b=b, rows=rows, rows_fn=b.rows):  # noqa: ANN001, ANN202
            r = rows_fn(s)
            state = (b.dob.d_hat, b.dob.dd_hat, b.neighbours._seen, b._cand.entering)
            rows.append(tuple(np.copy(x) for x in (r.agent, r.other, r.a, r.b, r.h, r.slot, *state)))
            return r

        b.rows = keep
        for _ in range(2500):  # (the intruder's rows come into range after 17 s)
            sim.step()
    assert len(got[0]) == len(got[1]) == 2500
    for k, (x, y) in enumerate(zip(*got, strict=True)):
        for u, w in zip(x, y, strict=True):
            assert u.dtype == w.dtype and np.array_equal(u, w), k
    entering = sum(int(r[9].sum()) for r in got[0])
    changes = sum(a[0].size != c[0].size for a, c in zip(got[0], got[0][1:], strict=False))
    assert entering > 0 and changes > 0  # rows came into range, and the slots were assigned again
    assert np.count_nonzero(got[0][-1][7])  # the rate estimate moved


def test_the_compiled_give_way_test_is_the_numpy_norm_test() -> None:
    """row_kernel.near_obstacles_any (which agents are busy with an obstacle, the give-way rule) decides
    as np.any(np.linalg.norm(...) - D < within, axis=1), on random teams whose gaps crowd the threshold,
    with NaN distances (layers an obstacle does not concern)."""
    from hmas_mj.control.row_kernel import near_obstacles_any

    rng = np.random.default_rng(17)
    differs = 0
    for _ in range(200):
        n, k = rng.integers(1, 40), rng.integers(1, 9)
        p, obstacles = rng.normal(scale=5.0, size=(n, 2)), rng.normal(scale=5.0, size=(k, 5, 2))
        dist = np.linalg.norm(p[:, None] - obstacles[None, :, 0], axis=2)
        within = 0.5
        D = dist - within + rng.normal(scale=1e-15, size=(n, k)) * dist  # gaps a few ulps around `within`
        D[rng.random((n, k)) < 0.2] = np.nan
        want = np.any(np.linalg.norm(p[:, None] - obstacles[None, :, 0], axis=2) - D < within, axis=1)
        got = np.empty(n, dtype=bool)
        near_obstacles_any(p, obstacles, D, within, got)
        assert np.array_equal(got, want)
        differs += int(0 < want.sum() < n)
    assert differs > 50  # the threshold split the teams
