"""The diff-drive UGVs' backup gate (hmas_mj.control.backup_gate): its simulated backups against a closed
form, and the gatekeeper's promise on a plant integrated apart from the gate's own prediction."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT, make_scenario
from hmas_mj.control.backup_gate import BackupGate
from hmas_mj.control.backup_kernels import FIXED_POLICIES, backup_margins
from hmas_mj.control.dynamics import ugv_model
from hmas_mj.control.interface import Sensing
from hmas_mj.control.platform import Plant, PlatformSpec
from hmas_mj.control.qp import QP_FALLBACK, QP_SOLVED

L = 0.25  # [m] look-ahead distance
U_MAX = 2.7  # [m/s^2] the diff-drive UGV's box bound
D = 2.0  # [m] required distance to the obstacle


def _gate(**controller: object) -> BackupGate:
    sc = make_scenario(controller={"backup_gate": "always", **controller})  # (a key given overrides it)
    spec = PlatformSpec("ugv", "diff", np.array([0]), np.array([U_MAX]), ugv_model(), np.zeros((1, 2)), 9.81,
                        np.array([L]))  # fmt: skip
    plant = Plant((spec,), np.full((1, 1), np.nan), np.array([[D]]))
    return BackupGate(sc, plant)


def _sensing(x: np.ndarray, obstacle: np.ndarray) -> Sensing:
    """One diff UGV at unicycle state x = (a_x, a_y, psi, v, w) and one obstacle (position, velocity)."""
    a, psi, v, w = x[:2], x[2], x[3], x[4]
    e, n = np.array([np.cos(psi), np.sin(psi)]), np.array([-np.sin(psi), np.cos(psi)])
    p = a + L * e
    obs = np.zeros((1, 5, 2))
    obs[0, :2] = obstacle
    z = np.zeros((1, 2))
    return Sensing([], p[None], (v * e + L * w * n)[None], z, z, obs, unicycle=np.array([[psi, v, w]]))


def _plant_step(x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 20) -> np.ndarray:
    """The unicycle under the inner loop's exact map (v' = u.e + l w^2, w' = (u.n - v w) / l), RK4 with
    u held: an integrator independent of the gate's one Euler step."""

    def f(s: np.ndarray) -> np.ndarray:
        c, sn = np.cos(s[2]), np.sin(s[2])
        return np.array([s[3] * c, s[3] * sn, s[4], u[0] * c + u[1] * sn + L * s[4] ** 2,
                         (-u[0] * sn + u[1] * c - s[3] * s[4]) / L])  # fmt: skip

    h = dt / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_stop_backup_of_a_vehicle_at_rest_is_the_closest_approach() -> None:
    """At rest the stop policy stays put, so its clearance is the constant-velocity obstacle's closest
    approach to the point over the horizon, minus the distance (closed form), from t0 on."""
    x0 = np.array([1.0, -2.0, 0.7, 0.0, 0.0])
    p = x0[:2] + L * np.array([np.cos(0.7), np.sin(0.7)])
    op, ov = np.array([[5.0, 1.5]]), np.array([[-1.5, -0.8]])
    steps, dt, t0 = 200, 0.02, 0.3
    out = np.empty((FIXED_POLICIES + 12, 2))
    oa = np.zeros((1, 2))
    backup_margins(
        x0, L, op, ov, oa, np.array([D]), np.zeros(1), 1, t0, 12, 1.5, 1.35, 4.0, 1.35, 2.16, dt, steps, out
    )
    r0, rv = op[0] - p, ov[0]
    t_star = np.clip(-(r0 @ rv) / (rv @ rv), t0, t0 + steps * dt)
    expected = np.linalg.norm(r0 + rv * t_star) - D
    assert t0 < t_star < t0 + steps * dt  # the closest approach falls inside the horizon
    assert out[0, 0] == pytest.approx(expected, abs=2e-3)  # the sampling at dt: |v_rel| dt^2 / 8 and below


def test_backups_see_an_accelerating_obstacle() -> None:
    """An obstacle starting at rest 6 m ahead of a vehicle at rest and accelerating at 1 m/s^2 past it
    0.3 m aside reaches it after 3.5 s: the stop backup's clearance is then 0.3 m - D (its closest approach,
    sampled), where a constant-velocity prediction (the obstacle at rest) would call it 4 m clear."""
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    p = x0[:2] + np.array([L, 0.0])
    op, ov, oa = (p + np.array([6.0, 0.3]))[None], np.zeros((1, 2)), np.array([[-1.0, 0.0]])
    out = np.empty((FIXED_POLICIES + 12, 2))
    backup_margins(
        x0, L, op, ov, oa, np.array([D]), np.zeros(1), 1, 0.0, 12, 1.5, 1.35, 4.0, 1.35, 2.16, 0.02, 200, out
    )
    assert out[0, 0] == pytest.approx(0.3 - D, abs=5e-3)  # (sampling at 0.02 s: under 3e-3 m)


def _closed_loop(
    gate: BackupGate | None,
    x: np.ndarray,
    obstacle: np.ndarray,
    seconds: float,
    reverse: bool = False,
    ahead: bool = False,
) -> tuple[float, int]:
    """Drive at the obstacle at the box bound (the worst 'QP'): the point straight at it, or with
    ``reverse`` straight back along the vehicle's axis, with ``ahead`` straight forward, whatever is there;
    through the gate if given. Returns the smallest clearance of the point [m] and the steps overridden."""
    dt = 0.01
    ob = obstacle.copy()
    worst, over = np.inf, 0
    for _ in range(int(round(seconds / dt))):
        s = _sensing(x, ob)
        if reverse or ahead:  # along the axis, the yaw damped (w' = -5 w): no spin-round in reverse
            e, n = np.array([np.cos(x[2]), np.sin(x[2])]), np.array([-np.sin(x[2]), np.cos(x[2])])
            u = (1.0 if ahead else -1.0) * U_MAX * e + (x[3] * x[4] - L * 5.0 * x[4]) * n
            u = (u * min(1.0, U_MAX / np.abs(u).max()))[None]
        else:
            toward = ob[0] - s.p[0]
            u = (U_MAX * toward / np.abs(toward).max())[None]
        if gate is not None:
            over += int(gate.apply(s, u)[0])
        worst = min(worst, float(np.linalg.norm(s.p[0] - ob[0])) - D)
        x = _plant_step(x, u[0], dt)
        ob[0] += ob[1] * dt
    return worst, over


@pytest.mark.parametrize("angle", [0.0, 46.0, 120.0])
def test_gate_keeps_a_vehicle_driven_at_an_obstacle_clear(angle: float) -> None:
    """An input that drives the point at a 1 m/s obstacle coming `angle` off head-on collides; through the
    gate it never comes inside the required distance, the plant integrated apart from the gate's
    prediction."""
    a = np.radians(angle)
    x0 = np.array([0.0, 0.0, 0.0, 0.6, 0.0])  # heading +x at 0.6 m/s
    obstacle = np.array([[12.0, 0.3], -np.array([np.cos(a), np.sin(a)])])
    bare, _ = _closed_loop(None, x0, obstacle, 12.0)
    assert bare < -0.5  # the input does collide without the gate
    worst, over = _closed_loop(_gate(), x0, obstacle, 12.0)
    assert over > 0
    assert worst >= 0.0


@pytest.mark.parametrize(("angle", "lead"), [(0.0, 5.0), (46.0, 3.0), (120.0, 3.0)])
def test_reversing_gate_keeps_a_vehicle_backed_at_an_obstacle_clear(angle: float, lead: float) -> None:
    """``backup_gate = "reversing"``: a vehicle backed straight at the box bound into the path of a 1 m/s
    obstacle (crossing `angle` off head-on a point 4 m behind it, `lead` seconds later) collides; through
    the gate it keeps the margin, stops, and drives off before the obstacle arrives."""
    a = np.radians(angle)
    along = np.array([np.cos(a), np.sin(a)])
    x0 = np.array([0.0, 0.0, 0.0, -0.6, 0.0])  # heading +x, reversing at 0.6 m/s
    obstacle = np.array([np.array([-4.0, 0.3]) - lead * along, along])
    bare, _ = _closed_loop(None, x0, obstacle, 12.0, reverse=True)
    assert bare < -0.5
    gate = _gate(backup_gate="reversing")
    worst, over = _closed_loop(gate, x0, obstacle, 12.0, reverse=True)
    assert over > 0 and gate.no_backup == 0
    assert worst >= 0.0


def test_reversing_gate_leaves_a_vehicle_that_accelerates_forward() -> None:
    """``backup_gate = "reversing"`` leaves a vehicle that drives forward without braking to the QP: one
    accelerated straight ahead into a head-on obstacle is never checked (and collides; "always" checks it)."""
    x0 = np.array([0.0, 0.0, 0.0, 0.6, 0.0])
    obstacle = np.array([[12.0, 0.3], [-1.0, 0.0]])
    gate = _gate(backup_gate="reversing")
    worst, over = _closed_loop(gate, x0, obstacle, 4.0, ahead=True)
    assert gate.checks == 0 and over == 0
    assert worst < -0.5
    worst, over = _closed_loop(_gate(backup_gate="always"), x0, obstacle, 4.0, ahead=True)
    assert over > 0 and worst >= 0.0


def test_gate_leaves_an_input_with_a_clear_backup() -> None:
    """A vehicle at rest 6 m to the side of a passing obstacle, asked for nothing: never overridden."""
    gate = _gate()
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    obstacle = np.array([[-10.0, 6.3], [1.0, 0.0]])
    for _ in range(2000):
        u = np.zeros((1, 2))
        gate.apply(_sensing(x, obstacle), u)
        assert not u.any()
        obstacle[0] += obstacle[1] * 0.01
    assert gate.checks > 0 and gate.overrides == 0


@pytest.mark.parametrize("push", [0.3, 1.0])
def test_gate_lets_a_vehicle_within_the_margin_drive_away(push: float) -> None:
    """A vehicle at rest 0.01 m outside the distance of a static obstacle behind it (inside the 0.02 m
    margin), asked by its QP to drive off ahead at `push` m/s^2: no backup can be clear by the margin, and
    the stop policy ties with driving off (neither ever comes closer than now); the tie must go the QP's
    way, not to the stop policy (first, and the nearest to a small push), which would hold the vehicle
    there for good."""
    gate = _gate()
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.0])  # at rest, heading +x
    obstacle = np.array([[L - D - 0.01, 0.0], [0.0, 0.0]])  # behind the point, 0.01 m outside D
    dt, gaps = 0.01, []
    for _ in range(300):
        u = np.array([[push, 0.0]])  # drive off ahead
        gate.apply(_sensing(x, obstacle), u)
        x = _plant_step(x, u[0], dt)
        gaps.append(float(np.linalg.norm(_sensing(x, obstacle).p[0] - obstacle[0])) - D)
    assert gate.overrides > 0  # the margin was in force
    assert min(gaps) >= 0.0
    assert gaps[-1] > 1.0  # it got away (the stop policy keeps it at 0.01 m)


def test_a_qp_step_that_gains_on_every_backup_stands_within_the_margin() -> None:
    """A vehicle 0.005 m outside the distance of a static obstacle behind it (inside the 0.02 m margin),
    driving away at 0.5 m/s: no backup is clear by the margin from here or from where the QP leads, but the
    QP's step gains 5 mm on the clearest backup (GAIN_TO_STAND is 1 mm), so it stands and is counted; the
    same input backing the vehicle toward the obstacle loses clearance and is overridden."""
    obstacle = np.array([[L - D - 0.005, 0.0], [0.0, 0.0]])  # behind the point
    gate = _gate()
    u = np.array([[0.3, 0.0]])
    over = gate.apply(_sensing(np.array([0.0, 0.0, 0.0, 0.5, 0.0]), obstacle), u)
    assert not over[0] and u[0, 0] == 0.3 and u[0, 1] == 0.0
    assert gate.qp_stood == 1 and gate.overrides == 0
    over = gate.apply(_sensing(np.array([0.0, 0.0, 0.0, -0.5, 0.0]), obstacle), u)
    assert over[0] and gate.qp_stood == 1 and gate.overrides == 1


def test_under_uncertain_sensing_a_gain_below_the_position_margin_does_not_stand() -> None:
    """The same vehicle and input as above, but the obstacle's track is uncertain (eps_p = 0.1 m added to
    its distance, the obstacle moved out by as much, so the geometry is unchanged): a 5 mm gain is below
    what the next measurement may take back, so the QP's step no longer stands and the vehicle is
    overridden (backup_gate.gain_to_stand)."""
    import dataclasses

    eps = 0.1
    obstacle = np.array([[L - D - eps - 0.005, 0.0], [0.0, 0.0]])
    u = np.array([[0.3, 0.0]])
    s = _sensing(np.array([0.0, 0.0, 0.0, 0.5, 0.0]), obstacle)
    gate = _gate()
    over = gate.apply(dataclasses.replace(s, obstacle_inflation=np.array([eps])), u)
    assert over[0] and gate.qp_stood == 0 and gate.overrides == 1
    # the same state with a margin below the gain: it stands, as with exact sensing
    u = np.array([[0.3, 0.0]])
    obstacle = np.array([[L - D - 0.002 - 0.005, 0.0], [0.0, 0.0]])
    s = _sensing(np.array([0.0, 0.0, 0.0, 0.5, 0.0]), obstacle)
    gate = _gate()
    over = gate.apply(dataclasses.replace(s, obstacle_inflation=np.array([0.002])), u)
    assert not over[0] and gate.qp_stood == 1


def _pair_gate(**controller: object) -> BackupGate:
    """Two diff-drive UGVs D apart at least, no obstacle."""
    sc = make_scenario(controller={"backup_gate": "always", **controller})
    spec = PlatformSpec("ugv", "diff", np.array([0, 1]), np.full(2, U_MAX), ugv_model(), np.zeros((2, 2)),
                        9.81, np.full(2, L))  # fmt: skip
    plant = Plant((spec,), np.array([[np.nan, D], [D, np.nan]]), np.zeros((2, 0)))
    return BackupGate(sc, plant)


def _pair_loop(gate: BackupGate, softened: bool, seconds: float = 8.0) -> tuple[float, int]:
    """UGV 0 heading +x at 0.6 m/s is driven at the box bound straight at UGV 1, which comes head-on at
    0.9 m/s (pushed, as by an obstacle, and not giving way): the worst a softened QP can answer. Returns the
    smallest clearance of the pair [m] and the steps UGV 0 was overridden."""
    dt = 0.01
    x = np.array([0.0, 0.0, 0.0, 0.6, 0.0])
    mate = np.array([8.0, 0.3])
    v_mate = np.array([-0.9, 0.0])
    worst, over = np.inf, 0
    for _ in range(int(round(seconds / dt))):
        a, psi, v, w = x[:2], x[2], x[3], x[4]
        e, n = np.array([np.cos(psi), np.sin(psi)]), np.array([-np.sin(psi), np.cos(psi)])
        p = np.stack([a + L * e, mate])
        vel = np.stack([v * e + L * w * n, v_mate])
        z = np.zeros((2, 2))
        unicycle = np.array([[psi, v, w], [np.pi, 0.9, 0.0]])
        s = Sensing([], p, vel, z, z, np.zeros((0, 5, 2)), unicycle=unicycle)
        toward = mate - p[0]
        u = np.zeros((2, 2))
        u[0] = U_MAX * toward / np.abs(toward).max()
        status = np.array([QP_FALLBACK if softened else QP_SOLVED, QP_SOLVED])
        over += int(gate.apply(s, u, status)[0])
        worst = min(worst, float(np.linalg.norm(p[0] - mate)) - D)
        x = _plant_step(x, u[0], dt)
        mate = mate + v_mate * dt
    return worst, over


def test_neighbours_decide_the_gate_where_the_qp_was_softened() -> None:
    """``backup_pairs = "infeasible"``: a UGV whose QP was softened (its pair rows given up) and answers at
    the box bound into a neighbour that does not give way collides when only obstacles decide; with the
    neighbours deciding for a softened agent the gate keeps the pair apart. An agent whose QP solved is
    left to its pair rows (never checked without an obstacle)."""
    bare, _ = _pair_loop(_pair_gate(backup_pairs="never"), softened=True)
    assert bare < -0.5
    gate = _pair_gate(backup_pairs="infeasible")
    left, over = _pair_loop(gate, softened=False)
    assert left < -0.5 and over == 0 and gate.checks == 0
    gate = _pair_gate(backup_pairs="infeasible")
    worst, over = _pair_loop(gate, softened=True)
    assert over > 0
    assert worst >= 0.0


def _chased(dash: float, seconds: float = 6.0) -> tuple[float, int]:
    """A vehicle at rest, its QP holding it there, and an obstacle 8 m behind it and 0.5 m to the side
    closing at 5 m/s: the smallest clearance [m] in the closed loop (the gate's overrides on the plant
    integrated apart) and the steps a dash-speed backup drove."""
    gate = _gate(backup_dash_speed=dash)
    dt, x = 0.01, np.zeros(5)
    o, vo = np.array([-8.0, 0.5]), np.array([5.0, 0.0])
    worst, dashed = np.inf, 0
    for _ in range(int(round(seconds / dt))):
        u = np.zeros((1, 2))
        gate.apply(_sensing(x, np.array([o, vo])), u)
        dashed += int(gate._drove_dash[0])
        p = x[:2] + L * np.array([np.cos(x[2]), np.sin(x[2])])
        worst = min(worst, float(np.linalg.norm(p - o)) - D)
        x = _plant_step(x, u[0], dt)
        o = o + vo * dt
    return worst, dashed


def test_dashes_outrun_an_obstacle_the_backups_at_backup_speed_cannot() -> None:
    """``backup_dash_speed`` (off by default): where no backup at ``backup_speed`` (1.5 m/s) is clear, the
    headings again at the dash speed drive where their clearest is clearer. A 5 m/s obstacle from behind:
    the 1.5 m/s backups alone let it come inside the distance; with dashes at 4 m/s the vehicle keeps
    outside it, and a dash drove."""
    slow, dashed = _chased(0.0)
    assert slow < -0.05 and dashed == 0
    fast, dashed = _chased(4.0)
    assert fast >= 0.0 and dashed > 0


def test_compiled_quick_check_decides_as_the_search_over_every_disc() -> None:
    """backup_kernels.quick_checks (the gate's usual step, obstacle discs only) passes the same vehicles,
    with the same first clear policy, as backup_margins' early search over the obstacles and the
    neighbours together: only the obstacles' column decides there."""
    from hmas_mj.control.backup_kernels import predict_step, quick_checks

    rng = np.random.default_rng(3)
    m_veh, k_obs, n_head = 40, 3, 12
    agents = np.arange(m_veh)
    unicycle = np.column_stack([rng.uniform(-np.pi, np.pi, m_veh), rng.uniform(-1.5, 1.5, m_veh),
                                rng.uniform(-0.5, 0.5, m_veh)])  # fmt: skip
    p, u = rng.uniform(-8, 8, (m_veh, 2)), rng.normal(scale=2.0, size=(m_veh, 2))
    lookahead = np.full(m_veh, L)
    obstacles = np.zeros((k_obs, 5, 2))
    obstacles[:, :3] = rng.normal(scale=[[4.0], [1.0], [0.2]], size=(k_obs, 3, 2))
    Dm = np.full((m_veh, k_obs), D)
    near = rng.random((m_veh, k_obs)) < 0.6
    accel, u_box = np.full(m_veh, 0.5 * U_MAX), np.full(m_veh, 0.8 * U_MAX)
    dt, step, steps, margin = 0.01, 0.05, 80, 0.1
    grow = np.array([0.0, 0.2, 0.5])  # [m/s] the obstacles' velocity margins (sensing.robust)
    for reversing in (False, True):
        watched, last = rng.random(m_veh) < 0.5, rng.integers(0, FIXED_POLICIES + n_head, m_veh)
        w_ref, last_ref = watched.copy(), last.copy()
        policy = (accel, 4.0, 1.35, u_box, n_head, 1.5, step, steps, margin, reversing)
        out = np.empty((FIXED_POLICIES + n_head, 2))
        cands = np.nonzero(near.any(axis=1))[0]
        checks, failed = quick_checks(cands, agents, p, unicycle, u, lookahead, near, obstacles, Dm, grow, dt,
                                      watched, last, policy, out)  # fmt: skip
        want_checks, want_failed = 0, []
        for m in cands:  # the Python gate's per-vehicle check, with every disc (obstacles, then neighbours)
            psi, v, w = unicycle[m]
            x = np.array([p[m, 0] - L * np.cos(psi), p[m, 1] - L * np.sin(psi), psi, v, w])
            x1 = np.empty(5)
            predict_step(x, L, u[m, 0], u[m, 1], dt, x1)
            forward = v >= 0.0 and x1[3] >= v
            if reversing and forward and not w_ref[m]:
                continue
            want_checks += 1
            mates = np.nonzero(np.arange(m_veh) != m)[0][:8]
            op = np.concatenate([obstacles[near[m], 0], p[mates]])
            ov = np.concatenate([obstacles[near[m], 1], rng.normal(size=(mates.size, 2))])
            oa = np.concatenate([obstacles[near[m], 2], np.zeros((mates.size, 2))])
            dist = np.concatenate([Dm[m, near[m]], np.full(mates.size, 1.0)])
            gr = np.concatenate([grow[near[m]], np.zeros(mates.size)])
            k = backup_margins(x1, L, op, ov, oa, dist, gr, int(near[m].sum()), dt, n_head, 1.5, accel[m], 4.0,
                               1.35, u_box[m], step, steps, out, last_ref[m], margin)  # fmt: skip
            if k >= 0:
                last_ref[m], w_ref[m] = k, not forward
            else:
                want_failed.append(m)
        assert checks == want_checks and np.array_equal(failed, want_failed)
        assert np.array_equal(last, last_ref) and np.array_equal(watched, w_ref)
        assert 0 < len(want_failed) < want_checks  # both outcomes exercised


@pytest.mark.slow
def test_reversing_gate_makes_campaign_seed_180_safe_in_mujoco() -> None:
    """Campaign seed 180 (docs/physical_layer.md, "Oblique slow obstacles"): a diff-drive UGV reversing ahead
    of a 1 m/s obstacle 46 deg off head-on comes 0.27 m inside its distance with the QP alone; with the
    reversing gate it stays outside, measured from MuJoCo's positions, and the metrics count the overrides."""
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    path = ROOT / "tests" / "data" / "campaign_seed180.toml"
    base = ["run.duration=46", "run.eval_window=[25.0, 46.0]"]
    results = {}
    for gate in ("off", "reversing"):
        result = Simulation(load_scenario(path, [*base, f"controller.backup_gate={gate}"])).run()
        assert result.completed
        tr = result.trajectory.arrays()
        gap = np.linalg.norm(
            tr["positions"][:, :, None, :2] - tr["obstacle_positions"][:, None, :, :2], axis=3
        )
        required = result.scene.obstacle_safe_distances  # (N, K), NaN across layers
        results[gate] = (np.nanmin(gap - required[None]), compute_metrics(result))
    assert results["off"][0] < -0.1  # the trap, without the gate
    assert results["reversing"][0] > 0.0
    counts = results["reversing"][1]["qp"]["backup_gate"]
    assert counts["overrides"] > 0 and counts["no_clear_backup"] == 0
    assert "backup_gate" not in results["off"][1]["qp"]


def _biased_loop(x: np.ndarray, obstacle: np.ndarray, bias: np.ndarray, margin: float | None) -> float:
    """The worst 'QP' (the point driven straight at the obstacle at the box bound) through the gate, which
    sees the obstacle's true position but its velocity off by ``bias`` [m/s] (a filter's estimate), with
    the velocity margin ``margin`` [m/s] (sensing.robust; None: none). Returns the smallest clearance [m]
    from the true motion."""
    import dataclasses

    gate, dt = _gate(), 0.01
    ob = obstacle.copy()
    worst = np.inf
    for _ in range(1200):
        s = _sensing(x, np.array([ob[0], ob[1] + bias]))
        if margin is not None:
            s = dataclasses.replace(s, obstacle_speed_margin=np.array([margin]))
        toward = ob[0] - s.p[0]
        u = (U_MAX * toward / np.abs(toward).max())[None]
        gate.apply(s, u)
        worst = min(worst, float(np.linalg.norm(s.p[0] - ob[0])) - D)
        x = _plant_step(x, u[0], dt)
        ob[0] += ob[1] * dt
    return worst


@pytest.mark.slow
@pytest.mark.parametrize("angle", [0.0, 46.0, 120.0])
def test_robust_gate_keeps_clear_whatever_the_velocity_error_within_its_margin(angle: float) -> None:
    """sensing.robust: the backups' discs grow by the velocity margin eps_v t, so a clear backup is clear
    for every obstacle velocity within eps_v of the estimate. Searched over eight directions of a 0.3 m/s
    error (eps_v = 0.35 m/s) against the worst QP: the robust gate never comes inside the distance, where
    the gate that trusts the estimate does for some direction (up to 0.25 m at head-on)."""
    a = np.radians(angle)
    x0 = np.array([0.0, 0.0, 0.0, 0.6, 0.0])
    obstacle = np.array([[12.0, 0.3], -np.array([np.cos(a), np.sin(a)])])
    dirs = [0.3 * np.array([np.cos(b), np.sin(b)]) for b in np.arange(8) * np.pi / 4]
    robust = [_biased_loop(x0, obstacle, e, 0.35) for e in dirs]
    assert min(robust) >= 0.0
    plain = [_biased_loop(x0, obstacle, e, None) for e in dirs]
    assert min(plain) < -0.05


@pytest.mark.slow
def test_noise_with_the_gate_is_safe_in_mujoco_with_the_robust_margins() -> None:
    """The reviewers' case (issue 35): a 2 m/s cut-in sensed with 0.1 m noise. With sensing.robust = false
    (and the dashes off, which also save this case) the gate's rollouts trust the noisy velocity and drive
    ugv6 inside its distance; with the robust margins every agent stays outside, dashes or not, measured
    from MuJoCo's positions."""
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    path = ROOT / "tests" / "data" / "cutin_2ms_noisy.toml"
    worst, margin = {}, {}
    for robust, dash in (("false", 0.0), ("true", 0.0), ("true", 4.0)):
        sc = load_scenario(path, ["run.duration=52", "run.eval_window=[25.0, 52.0]", f"sensing.robust={robust}",
                                  f"controller.backup_dash_speed={dash}"])  # fmt: skip
        result = Simulation(sc).run()
        tr = result.trajectory.arrays()
        gap = np.linalg.norm(
            tr["positions"][:, :, None, :2] - tr["obstacle_positions"][:, None, :, :2], axis=3
        )
        worst[robust, dash] = float(np.nanmin(gap - result.scene.obstacle_safe_distances[None]))
        margin[robust] = compute_metrics(result)["obstacle_sensing"]["speed_margin_max"]
    assert worst["false", 0.0] < -0.05
    assert worst["true", 0.0] >= 0.0 and worst["true", 4.0] >= 0.0
    # the margin was applied: none without robust, at least a settled track's eps_v with it (the filter's own
    # covariance recursion, obstacle_sensing.track_margins)
    from hmas_mj.sim.obstacle_sensing import track_margins

    settled = track_margins(sc.sensing, sc.run.control_dt)[1]
    assert margin["false"] == 0.0 and margin["true"] >= settled > 0.5


def test_with_no_clear_backup_the_one_with_the_largest_robust_clearance_drives() -> None:
    """The documented rule where no backup is clear (docs/sensing.md): the backup whose clearance,
    guaranteed for every obstacle velocity within eps_v of the estimate, is largest drives, and the
    override is counted as having no clear backup. Checked against every policy simulated apart, from a
    vehicle 0.3 m outside the distance of an obstacle closing at 2 m/s, its QP driving it at the obstacle."""
    import dataclasses

    from hmas_mj.control.backup_kernels import backup_input

    gate = _gate(backup_dash_speed=0.0)  # the rule within one set (the dashes: their own test)
    x = np.array([0.0, 0.0, 0.0, 0.5, 0.0])
    p = x[:2] + np.array([L, 0.0])
    obstacle = np.array([p + np.array([D + 0.3, 0.2]), [-2.0, 0.0]])
    s = dataclasses.replace(_sensing(x, obstacle), obstacle_speed_margin=np.array([0.4]))
    u = np.array([[U_MAX, 0.0]])  # straight at it
    over = gate.apply(s, u)
    assert over[0] and gate.no_backup == 1
    n_pol = FIXED_POLICIES + gate.n_head
    out = np.empty((n_pol, 2))
    limits = (float(gate.accel[0]), 4.0, gate.yaw_rate, float(gate.u_box[0]))
    backup_margins(x, L, obstacle[:1], obstacle[1:], np.zeros((1, 2)), np.array([D]), np.array([0.4]), 1, 0.0,
                   gate.n_head, gate.speed, *limits, gate.step, gate.steps, out)  # fmt: skip
    assert out[:, 0].max() < 0.0  # none clear, as counted
    best = int(np.argmax(out[:, 0]))
    want = backup_input(best, x, L, gate.n_head, gate.speed, *limits)
    np.testing.assert_allclose(u[0], want, atol=1e-12)


def test_with_no_clear_backup_the_driven_one_goes_on_within_the_position_margin() -> None:
    """Under imperfect sensing the backup that drove last step with none clear goes on while its
    guaranteed clearance is within eps_p of the clearest (docs/sensing.md). From a first step with none
    clear, a second estimate moves the obstacle sideways (shifts up to 1 m): where another backup becomes
    the clearest by less than eps_p = 0.1 m the first keeps driving, where by more the new clearest
    drives; both cases occur."""
    import dataclasses

    from hmas_mj.control.backup_kernels import backup_input

    x = np.array([0.0, 0.0, 0.0, 0.5, 0.0])
    p = x[:2] + np.array([L, 0.0])
    eps = 0.1

    def drive(gate: BackupGate, shift: float) -> tuple[np.ndarray, np.ndarray]:
        obstacle = np.array([p + np.array([D + eps + 0.3, 0.2 + shift]), [-2.0, 0.0]])
        s = dataclasses.replace(_sensing(x, obstacle), obstacle_speed_margin=np.array([0.4]),
                                obstacle_inflation=np.array([eps]))  # fmt: skip
        u = np.array([[U_MAX, 0.0]])  # straight at it
        assert gate.apply(s, u)[0]
        return gate._out[:, 0].copy(), u[0]

    kept = switched = 0
    for d in np.linspace(-1.0, 1.0, 81):
        gate = _gate(backup_dash_speed=0.0)
        out0, _ = drive(gate, 0.0)
        assert out0.max() < gate.margin  # none clear
        first = int(np.argmax(out0))
        out, u = drive(gate, d)
        args = (gate.n_head, gate.speed, float(gate.accel[0]), 4.0, gate.yaw_rate, float(gate.u_box[0]))
        clearest = int(np.argmax(out))
        if clearest == first or out.max() >= gate.margin:
            continue
        if out[first] >= out.max() - eps:
            kept += 1
            np.testing.assert_allclose(u, backup_input(first, x, L, *args), atol=1e-12)
        else:
            switched += 1
            np.testing.assert_allclose(u, backup_input(clearest, x, L, *args), atol=1e-12)
    assert kept and switched


@pytest.mark.slow
def test_a_resolved_pair_holds_where_the_neighbours_last_input_did_not() -> None:
    """``controller.backup_resolve``: campaign seed 146 with 4 m/s dashes. ugv2's QP is softened for 1.5 s
    (its half of the pair condition given up) while ugv4 solves with ugv2's share but not its acceleration,
    and the pair comes 1.4 m inside. Solving ugv4 again with ugv2's input of this step known and the whole
    pair condition its own keeps them apart (judged on MuJoCo positions)."""
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    base = ["run.seed=146", "controller.backup_dash_speed=4.0", "output.rrd=false"]
    margins = {}
    for resolve in ("false", "true"):
        over = [*base, f"controller.backup_resolve={resolve}"]
        sc = load_scenario(ROOT / "scenarios" / "encounter_campaign.toml", over)
        margins[resolve] = compute_metrics(Simulation(sc).run())["worst_safety_margin"]
    assert margins["false"] < -1.0
    assert margins["true"] >= -0.01  # the metrics' tolerance


@pytest.mark.slow
@pytest.mark.parametrize(
    ("case", "before"),
    [("paper_noise_worst.toml", -0.54), ("paper_noise_pair_overtake.toml", -0.34)],
)
def test_the_resolve_follows_the_give_way_order(case: str, before: float) -> None:
    """The falsifier's runs 240 and 158 (0.1 m / 50 ms sensing; ugv2 and ugv6 came ``before`` [m] inside
    their pair distance with the re-solve of 2026-12-24). Run 240: softened ugv2 was solved again, yielded
    its pair row to busy ugv6, which had just solved with ugv2's first input, and drove into it; run 158:
    ugv2 held the pair with busy ugv6's last input while ugv6's input jumped. With the inputs that a stage
    takes as known left standing, and the free neighbours of a busy agent solved again with its input of
    this step, both stay apart (judged on MuJoCo positions)."""
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    sc = load_scenario(ROOT / "examples" / "falsify" / case, ["output.rrd=false"])
    metrics = compute_metrics(Simulation(sc).run())
    assert metrics["envelope"]["verdict"] == "inside"
    assert metrics["worst_safety_margin"] >= -0.01 > before  # the metrics' tolerance


def test_the_second_pass_builds_the_rows_of_the_agents_it_solves_again_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``backup_resolve``'s second pass builds only the rows of the agents it solves again: each call in
    the head-on scenario's encounter (41-43 s) against the whole team's rows built at that moment, row by
    row, bit for bit (agent, body, a, b, h and slot)."""
    from hmas_mj.control.barrier_assembly import BarrierAssembler
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    real = BarrierAssembler.rows_again
    compared = []

    def both(self: BarrierAssembler, s: Sensing, agents: np.ndarray | None = None):  # noqa: ANN202
        if agents is None:
            return real(self, s)
        fields = ("agent", "other", "a", "b", "h", "slot")
        rows = real(self, s)
        whole = {f: getattr(rows, f).copy() for f in fields}  # (first: both write the same buffers)
        part = real(self, s, agents)
        mine = agents[whole["agent"]]
        for f in fields:
            got, want = getattr(part, f), whole[f][mine]
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), f
        compared.append(int(agents.sum()))
        return part

    monkeypatch.setattr(BarrierAssembler, "rows_again", both)
    path = ROOT / "scenarios" / "obstacle_high_speed_headon.toml"
    result = Simulation(load_scenario(path, ["run.duration=43", "run.eval_window=[0.0,43.0]"])).run()
    assert result.completed, result.error
    assert len(compared) > 50 and min(compared) >= 1, compared


def test_the_compiled_near_table_is_the_numpy_formula() -> None:
    """backup_kernels.near_table (which obstacles each diff-drive UGV's backups must clear) is
    np.isfinite(D) & (np.hypot(p - o) - D < reach + |v| horizon) element for element, on random scenes
    whose gaps crowd the limit, with NaN and infinite distances."""
    from hmas_mj.control.backup_kernels import near_table

    rng = np.random.default_rng(23)
    split = 0
    for _ in range(200):
        n, k, horizon = rng.integers(2, 30), rng.integers(1, 9), 4.0
        agents = np.sort(rng.choice(n, rng.integers(1, n + 1), replace=False))
        p, obstacles = rng.normal(scale=8.0, size=(n, 2)), rng.normal(scale=8.0, size=(k, 5, 2))
        speed, reach = rng.normal(size=n), rng.uniform(0.0, 5.0, k)
        d = p[agents][:, None, :] - obstacles[None, :, 0]
        lim = reach[None, :] + np.abs(speed[agents])[:, None] * horizon
        D = np.hypot(d[..., 0], d[..., 1]) - lim + rng.normal(scale=1e-15, size=lim.shape) * lim
        D[rng.random(D.shape) < 0.15] = np.nan
        D[rng.random(D.shape) < 0.05] = np.inf
        want = np.isfinite(D) & (np.hypot(d[..., 0], d[..., 1]) - D < lim)
        got = np.empty(D.shape, dtype=bool)
        near_table(p, agents, obstacles, D, reach, speed, horizon, got)
        assert np.array_equal(got, want)
        split += int(0 < want.sum() < want.size)
    assert split > 50
