"""Linear models, reference systems, internal model and the output-regulation design.

Equation numbers refer to the paper (``shared/paper``), read with the corrections of ``errata.md``:

* leader (52): A^eta = [[0, 1], [-w^2, 0]] (x) I_2, C^eta = [I_2 0]  (errata 1);
* formation (53): A^f = [[0, w^f], [-w^f, 0]], C^f = I_2  (errata 2-3);
* UAV (22): x = (p, v, theta, q) in R^8, UGV (30): x = (p, v) in R^4;
* internal model (14): the p-copy of the minimal polynomial of A^zeta = blkdiag(A^eta, A^f) (errata 8);
* regulator (19)-(21): Pi^x A^zeta = A Pi^x + B U, C Pi^x = C^zeta, Pi^z = 0  (errata 9);
* K, P from the LQR Riccati equation of the augmented pair (A^chi, B^chi)  (errata 10).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg


@dataclass(frozen=True)
class LinearModel:
    """x' = A x + B u, y = C x."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray


def uav_model(g: float, F: np.ndarray) -> LinearModel:
    """Model (22): p' = v, v' = G theta, theta' = q, q' = F u, with G = diag(g, -g).

    Args:
        g: gravitational acceleration [m/s^2] (positive).
        F: (2,) diagonal of the torque input map [rad/s^2 per unit input].
    """
    Z, I = np.zeros((2, 2)), np.eye(2)
    G = np.diag([g, -g])
    A = np.block([[Z, I, Z, Z], [Z, Z, G, Z], [Z, Z, Z, I], [Z, Z, Z, Z]])
    B = np.vstack([Z, Z, Z, np.diag(F)])
    C = np.hstack([I, Z, Z, Z])
    return LinearModel(A, B, C)


def ugv_model() -> LinearModel:
    """Model (30): the double integrator p'' = u of the output point."""
    Z, I = np.zeros((2, 2)), np.eye(2)
    return LinearModel(np.block([[Z, I], [Z, Z]]), np.vstack([Z, I]), np.hstack([I, Z]))


def leader_matrices(omega: float) -> tuple[np.ndarray, np.ndarray]:
    """A^eta (4x4), C^eta (2x4) of (52) for the state (x, y, x', y') (errata 1: -w^2, not -w)."""
    A = np.kron(np.array([[0.0, 1.0], [-(omega**2), 0.0]]), np.eye(2))
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    return A, C


def formation_matrices(omega: float) -> tuple[np.ndarray, np.ndarray]:
    """A^f, C^f of (53): f = b^f (sin(w t + phase), cos(w t + phase))."""
    return np.array([[0.0, omega], [-omega, 0.0]]), np.eye(2)


def formation_initial_state(radius: float, phase: float) -> np.ndarray:
    """f_i(0) = b^f (sin phase, cos phase) [m]."""
    return radius * np.array([np.sin(phase), np.cos(phase)])


def reference_matrices(leader_omega: float, formation_omega: float) -> tuple[np.ndarray, np.ndarray]:
    """A^zeta = blkdiag(A^eta, A^f) and C^zeta = [C^eta, C^f] of (11)-(12)."""
    Ae, Ce = leader_matrices(leader_omega)
    Af, Cf = formation_matrices(formation_omega)
    return scipy.linalg.block_diag(Ae, Af), np.hstack([Ce, Cf])


def transition(A: np.ndarray, dt: float) -> np.ndarray:
    """exp(A dt): the exact one-step map of x' = A x."""
    return scipy.linalg.expm(A * dt)


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Ad, Bd) of x' = A x + B u over dt [s]."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def minimal_polynomial(A: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """Monic minimal polynomial of A, coefficients highest power first (like :func:`numpy.poly`).

    For each distinct eigenvalue lambda the exponent is the smallest k at which the rank of
    (A - lambda I)^k stops falling (the size of its largest Jordan block).
    """
    n = A.shape[0]
    eig = np.linalg.eigvals(A)
    distinct: list[complex] = []
    for lam in eig:
        if all(abs(lam - d) > 1e-6 * max(1.0, abs(d)) for d in distinct):
            distinct.append(complex(lam))
    roots: list[complex] = []
    for lam in distinct:
        N = A - lam * np.eye(n)
        power = np.eye(n, dtype=complex)
        rank_prev = n
        k = 0
        while True:
            power = power @ N
            rank = np.linalg.matrix_rank(power, tol=tol * max(1.0, np.linalg.norm(power)))
            if rank == rank_prev:
                break
            rank_prev, k = rank, k + 1
        roots += [lam] * k
    coeffs = np.poly(np.array(roots))
    return np.real_if_close(coeffs, tol=1e6).real


def internal_model(A_zeta: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    """The p-copy internal model (Phi_1, Phi_2) of A^zeta from its minimal polynomial (errata 8).

    With s^q + a_{q-1} s^{q-1} + ... + a_0 the companion block is [[0, I], [-a_0 ... -a_{q-1}]] and the
    input column is e_q; Phi_1 = I_p (x) companion, Phi_2 = I_p (x) e_q.
    """
    coeffs = minimal_polynomial(A_zeta)  # [1, a_{q-1}, ..., a_0]
    q = len(coeffs) - 1
    comp = np.zeros((q, q))
    comp[:-1, 1:] = np.eye(q - 1)
    comp[-1, :] = -coeffs[:0:-1]
    e = np.zeros((q, 1))
    e[-1, 0] = 1.0
    return np.kron(np.eye(p), comp), np.kron(np.eye(p), e)


def solve_regulator(
    model: LinearModel, A_zeta: np.ndarray, C_zeta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Solve Pi A^zeta = A Pi + B U, C Pi = C^zeta for (Pi^x, U) (errata 9), by vectorisation."""
    A, B, C = model.A, model.B, model.C
    n, m = B.shape
    p = C.shape[0]
    nz = A_zeta.shape[0]
    In, Iz = np.eye(n), np.eye(nz)
    top = np.hstack([np.kron(A_zeta.T, In) - np.kron(Iz, A), -np.kron(Iz, B)])
    bottom = np.hstack([np.kron(Iz, C), np.zeros((p * nz, m * nz))])
    lhs = np.vstack([top, bottom])
    rhs = np.concatenate([np.zeros(n * nz), C_zeta.reshape(-1, order="F")])
    sol, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    Pi = sol[: n * nz].reshape((n, nz), order="F")
    U = sol[n * nz :].reshape((m, nz), order="F")
    return Pi, U


@dataclass(frozen=True)
class RegulatorDesign:
    """Everything the nominal tracker and the CLF row need for one agent model.

    chi = (x, z); chi' = A_chi chi + B_chi u + B_zeta zeta^ (16); chi~ = chi - Pi zeta^ (18);
    u_nom = K chi~ + U zeta^ with K = -R^-1 B_chi^T P (P: the LQR Riccati solution).
    """

    model: LinearModel
    A_zeta: np.ndarray
    C_zeta: np.ndarray
    Phi1: np.ndarray
    Phi2: np.ndarray
    A_chi: np.ndarray
    B_chi: np.ndarray
    B_zeta: np.ndarray
    C_chi: np.ndarray
    Pi: np.ndarray
    U: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    K: np.ndarray

    @property
    def n_x(self) -> int:
        return self.model.A.shape[0]

    @property
    def n_z(self) -> int:
        return self.Phi1.shape[0]


def design_regulator(
    model: LinearModel,
    A_zeta: np.ndarray,
    C_zeta: np.ndarray,
    state_weight: float = 1.0,
    input_weight: float = 1.0,
) -> RegulatorDesign:
    """Build the augmented system (16)-(17), the regulator solution and the LQR gain.

    Args:
        model: the agent's linear model (22) or (30).
        A_zeta, C_zeta: the reference system (11)-(12).
        state_weight: Q = state_weight * I on chi.
        input_weight: R = input_weight * I on u.
    """
    A, B, C = model.A, model.B, model.C
    n, m = B.shape
    p = C.shape[0]
    Phi1, Phi2 = internal_model(A_zeta, p)
    nz = Phi1.shape[0]
    A_chi = np.block([[A, np.zeros((n, nz))], [Phi2 @ C, Phi1]])
    B_chi = np.vstack([B, np.zeros((nz, m))])
    B_zeta = np.vstack([np.zeros((n, A_zeta.shape[0])), -Phi2 @ C_zeta])
    C_chi = np.hstack([C, np.zeros((p, nz))])
    Pi_x, U = solve_regulator(model, A_zeta, C_zeta)
    Pi = np.vstack([Pi_x, np.zeros((nz, A_zeta.shape[0]))])
    Q = state_weight * np.eye(n + nz)
    R = input_weight * np.eye(m)
    P = scipy.linalg.solve_continuous_are(A_chi, B_chi, Q, R)
    K = -np.linalg.solve(R, B_chi.T @ P)
    return RegulatorDesign(model, A_zeta, C_zeta, Phi1, Phi2, A_chi, B_chi, B_zeta, C_chi, Pi, U, Q, R, P, K)


def reference_track(
    leader_omega: float,
    leader_state: tuple[float, float, float, float] | np.ndarray,
    formation_omega: float,
    formation_radius: float,
    phase: float,
    t: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """An agent's reference eta(t) + f_i(t) in closed form: position [m] and velocity [m/s], shape (..., 2).

    The leader (52) is a harmonic oscillator per axis, x(t) = x0 cos wt + (v0 / w) sin wt; the formation
    offset (53) is f = b^f (sin(w^f t + phase), cos(w^f t + phase)).
    """
    t = np.asarray(t, float)[..., None]
    s0 = np.asarray(leader_state, float)
    w, wf, b = leader_omega, formation_omega, formation_radius
    c, s = np.cos(w * t), np.sin(w * t)
    p = s0[0:2] * c + s0[2:4] / w * s
    v = -s0[0:2] * w * s + s0[2:4] * c
    ang = wf * t + phase
    p = p + b * np.concatenate([np.sin(ang), np.cos(ang)], axis=-1)
    v = v + b * wf * np.concatenate([np.cos(ang), -np.sin(ang)], axis=-1)
    return p, v
