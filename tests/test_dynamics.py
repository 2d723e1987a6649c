"""Reference systems, internal model and regulator design against closed forms and residuals."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from hmas_mj.control.dynamics import (
    design_regulator,
    formation_initial_state,
    formation_matrices,
    internal_model,
    leader_matrices,
    minimal_polynomial,
    reference_matrices,
    solve_regulator,
    transition,
    uav_model,
    ugv_model,
    zoh,
)

W = 0.07
F = np.array([4.78, 3.31])


def test_leader_traces_the_papers_circle() -> None:
    """Errata 1: with -w^2 the state [0, 10, 0.7, 0] follows x = 10 sin(wt), y = 10 cos(wt)."""
    A, C = leader_matrices(W)
    eta0 = np.array([0.0, 10.0, 0.7, 0.0])
    for t in (0.0, 7.3, 45.0, 100.0):
        y = C @ transition(A, t) @ eta0
        assert y == pytest.approx([10 * np.sin(W * t), 10 * np.cos(W * t)], abs=1e-9)


def test_formation_state_is_the_rotating_offset() -> None:
    A, C = formation_matrices(W)
    for phase in (0.0, 2 * np.pi / 3, 4 * np.pi / 3):
        f0 = formation_initial_state(3.5, phase)
        for t in (0.0, 12.0, 80.0):
            y = C @ transition(A, t) @ f0
            assert y == pytest.approx(
                3.5 * np.array([np.sin(W * t + phase), np.cos(W * t + phase)]), abs=1e-9
            )


def test_minimal_polynomial_from_the_spectrum_and_jordan_structure() -> None:
    A_zeta, _ = reference_matrices(W, W)
    assert minimal_polynomial(A_zeta) == pytest.approx([1.0, 0.0, W**2])  # errata 8: s^2 + w^2
    # Distinct frequencies: the product of both factors.
    A2, _ = reference_matrices(W, 0.2)
    assert minimal_polynomial(A2) == pytest.approx(np.polymul([1, 0, W**2], [1, 0, 0.04]))
    # A Jordan block: the nilpotent double integrator needs s^2, not s.
    assert minimal_polynomial(np.array([[0.0, 1.0], [0.0, 0.0]])) == pytest.approx([1.0, 0.0, 0.0])
    assert minimal_polynomial(np.zeros((3, 3))) == pytest.approx([1.0, 0.0])


def test_internal_model_is_the_p_copy_companion() -> None:
    A_zeta, _ = reference_matrices(W, W)
    Phi1, Phi2 = internal_model(A_zeta, 2)
    comp = np.array([[0.0, 1.0], [-(W**2), 0.0]])
    assert Phi1 == pytest.approx(np.kron(np.eye(2), comp))
    assert Phi2 == pytest.approx(np.kron(np.eye(2), np.array([[0.0], [1.0]])))


@pytest.mark.parametrize("model", [uav_model(9.81, F), ugv_model()], ids=["uav", "ugv"])
def test_regulator_equations_residuals(model) -> None:
    A_zeta, C_zeta = reference_matrices(W, W)
    Pi, U = solve_regulator(model, A_zeta, C_zeta)
    assert np.abs(Pi @ A_zeta - model.A @ Pi - model.B @ U).max() < 1e-12
    assert np.abs(model.C @ Pi - C_zeta).max() < 1e-12


def test_regulator_closed_forms() -> None:
    """Errata 9: UAV Pi^x = col(Cz, Cz Az, G^-1 Cz Az^2, G^-1 Cz Az^3), U = F^-1 G^-1 Cz Az^4;
    UGV U = Cz Az^2."""
    A_zeta, C_zeta = reference_matrices(W, W)
    G_inv = np.linalg.inv(np.diag([9.81, -9.81]))
    Pi, U = solve_regulator(uav_model(9.81, F), A_zeta, C_zeta)
    Az = [np.linalg.matrix_power(A_zeta, k) for k in range(5)]
    expected = np.vstack([C_zeta, C_zeta @ Az[1], G_inv @ C_zeta @ Az[2], G_inv @ C_zeta @ Az[3]])
    assert np.abs(Pi - expected).max() < 1e-12
    assert np.abs(U - np.diag(1 / F) @ G_inv @ C_zeta @ Az[4]).max() < 1e-12
    _, U_ugv = solve_regulator(ugv_model(), A_zeta, C_zeta)
    assert np.abs(U_ugv - C_zeta @ Az[2]).max() < 1e-12


@pytest.mark.parametrize("model", [uav_model(9.81, F), ugv_model()], ids=["uav", "ugv"])
def test_lqr_design_riccati_residual_and_stability(model) -> None:
    A_zeta, C_zeta = reference_matrices(W, W)
    d = design_regulator(model, A_zeta, C_zeta, state_weight=1.0, input_weight=10.0)
    P, A, B = d.P, d.A_chi, d.B_chi
    residual = A.T @ P + P @ A - P @ B @ np.linalg.solve(d.R, B.T @ P) + d.Q
    assert np.abs(residual).max() < 1e-9 * max(1.0, np.abs(P).max())
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0
    assert np.linalg.eigvals(A + B @ d.K).real.max() < 0
    # Lyapunov: the closed loop satisfies (A+BK)^T P + P (A+BK) = -(Q + K^T R K).
    Acl = A + B @ d.K
    lyap = Acl.T @ P + P @ Acl + d.Q + d.K.T @ d.R @ d.K
    assert np.abs(lyap).max() < 1e-9 * max(1.0, np.abs(P).max())
    # The pair (A_chi, B_chi) is controllable (errata 10).
    n = A.shape[0]
    ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    assert np.linalg.matrix_rank(ctrb) == n


def test_zoh_matches_the_matrix_exponential_integral() -> None:
    A_zeta, _ = reference_matrices(W, W)
    Phi1, Phi2 = internal_model(A_zeta, 2)
    Ad, Bd = zoh(Phi1, Phi2, 0.01)
    assert Ad == pytest.approx(scipy.linalg.expm(Phi1 * 0.01))
    # Bd = integral_0^dt expm(Phi1 s) ds Phi2, by the trapezoid rule on a fine grid.
    s = np.linspace(0.0, 0.01, 2001)
    integral = np.trapezoid([scipy.linalg.expm(Phi1 * si) for si in s], s, axis=0) @ Phi2
    assert Bd == pytest.approx(integral, abs=1e-12)
