"""The output-regulation core every controller shares: per platform group, the regulator design
(:func:`hmas_mj.control.dynamics.design_regulator`), the internal models and the nominal input.

With zeta^ = (eta^_i, f_i), chi = (x_i, z_i):

    e^_i = C x_i - C^zeta zeta^_i                                (15)
    u_i  = K (chi_i - Pi zeta^_i) + U zeta^_i, clipped to |u|_inf <= u_max
    z_i' = Phi_1 z_i + Phi_2 e^_i                                 (14), discretised exactly (ZOH)
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.dynamics import RegulatorDesign, design_regulator, reference_matrices, zoh
from hmas_mj.control.platform import PlatformSpec
from hmas_mj.control.qp_kernels import clamp_errors
from hmas_mj.control.tracker_kernels import advance_group, freeze_and_advance, regulate_group, regulate_team
from hmas_mj.errors import DesignError

_NO_EPS = np.zeros((0, 6))  # (no corrections: the CLF rows leave eps out)
_NOBODY = np.zeros(0, dtype=bool)  # (no agent overridden)


def clf_rate_bound(d: RegulatorDesign) -> float:
    """lambda_min(Q + K^T R K) / lambda_max(P): the largest beta the LQR input meets without slack."""
    return float(np.linalg.eigvalsh(d.Q + d.K.T @ d.R @ d.K).min() / np.linalg.eigvalsh(d.P).max())


def _design_message(scenario: Scenario, group: PlatformSpec, why: str) -> str:
    """Which keys the failed regulator/LQR design of a platform group was built from, with their values."""
    c = scenario.controller
    keys = {
        "leader.omega": scenario.leader.omega,
        "formation.omega": scenario.formation.omega,
        "controller.lqr_state_weight": c.lqr_state_weight,
        "controller.lqr_input_weight": c.lqr_input_weight,
        "controller.clf_rate": c.clf_rate,
    }
    names = ", ".join(scenario.agents[i].name for i in group.indices)
    inputs = ", ".join(f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v:g}" for k, v in keys.items())
    return (
        f"{scenario.source}: the output-regulation design (regulator equations, LQR) has no finite solution "
        f"for {names}: {why}; it is built from {inputs}"
    )


def _finite(scenario: Scenario, group: PlatformSpec, **parts: np.ndarray | float) -> None:
    bad = [name for name, v in parts.items() if not np.all(np.isfinite(v))]
    if bad:
        raise DesignError(_design_message(scenario, group, f"{', '.join(bad)} not finite"))


@dataclass
class _GroupLaw:
    design: RegulatorDesign
    Ad: np.ndarray  # internal-model transition over one control step
    Bd: np.ndarray
    z: np.ndarray  # (n, n_z) internal-model states
    M_clf: np.ndarray  # P A + A^T P + beta P
    PB: np.ndarray  # P B_chi
    PPi: np.ndarray  # P Pi
    idx: np.ndarray  # (n,) the group's agents in scenario order
    mats: tuple[np.ndarray, ...]  # (Pi, C, C_zeta, U, K) for the compiled step
    chi: np.ndarray  # (n, n_chi) this step's chi~ (the compiled step's buffer)
    e_hat: np.ndarray  # (n, 2) this step's e^
    u_ff: np.ndarray  # (n, 2) this step's U zeta^
    compiled: bool  # two agents or more: the tracker_kernels loops (one agent: numpy, as they sum alike)


class NominalTracker:
    """The output-regulation core for every agent group of a scene.

    :meth:`regulate` computes chi~ and u_nom for the step; :meth:`advance` then moves the internal models
    one control step (optionally frozen per agent: the anti-windup of errata 13).
    """

    def __init__(self, scenario: Scenario, groups: list[PlatformSpec]):
        A_zeta, C_zeta = reference_matrices(scenario.leader.omega, scenario.formation.omega)
        c = scenario.controller
        self.groups = groups
        self.laws: list[_GroupLaw] = []
        self.clf_rates: list[float] = []
        for g in groups:
            try:  # scipy's Sylvester and Riccati solvers raise ValueError or LinAlgError, or give NaN
                d = design_regulator(g.model, A_zeta, C_zeta, c.lqr_state_weight, c.lqr_input_weight)
                _finite(scenario, g, P=d.P, K=d.K, Pi=d.Pi, U=d.U)
                Ad, Bd = zoh(d.Phi1, d.Phi2, scenario.run.control_dt)
                beta = clf_rate_bound(d) * 0.9 if c.clf_rate == "auto" else c.clf_rate
                M = d.P @ d.A_chi + d.A_chi.T @ d.P + beta * d.P
                _finite(scenario, g, internal_model=Ad, clf_rate=beta, M=M)
            except (ValueError, np.linalg.LinAlgError) as e:
                raise DesignError(_design_message(scenario, g, str(e).rstrip("."))) from None
            self.clf_rates.append(beta)
            n, mats = len(g), (d.Pi, d.model.C, d.C_zeta, d.U, d.K)
            mats = tuple(np.ascontiguousarray(a, dtype=float) for a in mats)
            Ad, Bd = np.ascontiguousarray(Ad), np.ascontiguousarray(Bd)
            idx = np.asarray(g.indices, np.int64)
            self.laws.append(_GroupLaw(
                d, Ad, Bd, np.zeros((n, d.n_z)), M, d.P @ d.B_chi, d.P @ d.Pi, idx, mats,
                np.zeros((n, d.n_x + d.n_z)), np.zeros((n, 2)), np.zeros((n, 2)), n > 1,
            ))  # fmt: skip
        self._no_offset = np.zeros((0, 2))
        self.error_clamp = c.error_clamp  # [m]; 0: off
        self.clamped = np.zeros(len(scenario.agents), dtype=bool)  # agents whose error was clamped this step
        # every group's law as regulate_team takes them, where each is compiled and they have one type
        team = tuple((law.idx, law.z, law.mats, law.chi, law.e_hat, law.u_ff, law.PB, law.M_clf, law.PPi)
                     for law in self.laws)  # fmt: skip
        steps = tuple((law.idx, law.z, law.e_hat, law.Ad, law.Bd) for law in self.laws)  # (advance_frozen)
        one_type = len({numba.typeof(t) for t in team}) == 1 and len({numba.typeof(t) for t in steps}) == 1
        self._team = team if team and one_type and all(law.compiled for law in self.laws) else None
        self._steps = steps

    def regulate(
        self, states: list[np.ndarray], zeta_hat: np.ndarray, offset: np.ndarray | None = None
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """u_nom (N, 2) and, per group, chi~ (n, n_chi) for this step (the tracker's buffers: valid until
        the next call).

        Args:
            states: per group, the (n, state_dim) linear states.
            zeta_hat: (N, 6) estimated reference states (eta^_i, f_i) in scenario order.
            offset: optional (N, 2) shift [m] of each agent's target position (head-on handling).
        """
        u = np.zeros((zeta_hat.shape[0], 2))
        self.clamped[:] = False
        off = self._no_offset if offset is None else offset
        for law, x in zip(self.laws, states, strict=True):
            if law.compiled:
                regulate_group(
                    law.idx, x, zeta_hat, law.z, law.mats, off, self.error_clamp, law.chi, law.e_hat,
                    law.u_ff, u, self.clamped,
                )  # fmt: skip
            else:
                self._regulate_numpy(law, x, zeta_hat, offset, u)
        return u, [law.chi for law in self.laws]

    def regulate_with_clf(
        self,
        states: list[np.ndarray],
        zeta_hat: np.ndarray,
        offset: np.ndarray | None,
        eps: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`regulate`, then :func:`hmas_mj.control.qp_controller.clf_rows` of its chi~ (``eps``: the
        corrections the rows cancel, None: left out), in one compiled call
        (:func:`hmas_mj.control.tracker_kernels.regulate_team`, the same functions in the same order):
        u_nom (N, 2), the CLF rows' c (N, 2) and right-hand sides (N,); None where a group's law is not
        compiled or a group's states are not one C-ordered block (the caller then makes the two calls)."""
        states_t = tuple(states)
        if self._team is None or not all(x.flags.c_contiguous and x.dtype == np.float64 for x in states_t):
            return None
        n = zeta_hat.shape[0]
        u, clf_a, clf_b = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n)
        cancel = eps is not None
        regulate_team(
            states_t, self._team, zeta_hat, self._no_offset if offset is None else offset, self.error_clamp,
            eps if cancel else _NO_EPS, cancel, u, self.clamped, clf_a, clf_b,
        )  # fmt: skip
        return u, clf_a, clf_b

    def _regulate_numpy(
        self, law: _GroupLaw, x: np.ndarray, zeta_hat: np.ndarray, offset: np.ndarray | None, u: np.ndarray
    ) -> None:
        """:meth:`regulate` for one group as numpy products (the formula :func:`regulate_group` follows;
        used for one-agent groups, whose vector-matrix products OpenBLAS sums differently)."""
        d, idx = law.design, law.idx
        zh = zeta_hat[idx]
        nx = d.n_x
        chi_tilde = np.hstack([x - zh @ d.Pi[:nx].T, law.z - zh @ d.Pi[nx:].T])
        e_hat = x @ d.model.C.T - zh @ d.C_zeta.T
        if offset is not None:
            chi_tilde[:, 0:2] -= offset[idx]
            e_hat = e_hat - offset[idx]
        if self.error_clamp > 0:
            # Clamp the position error the feedback sees: a saturated chain of four integrators (the
            # UAV under its tilt limit) cannot be stabilised globally by linear feedback, and after a
            # large displacement (an obstacle pushing an agent metres off) the LQR gain drove it into
            # a growing tilt-limit cycle. With the clamp a far agent approaches at a bounded speed.
            over = clamp_errors(chi_tilde, self.error_clamp)
            if np.count_nonzero(over):
                self.clamped[idx[over]] = True
        law.u_ff[:] = zh @ d.U.T
        u[idx] = chi_tilde @ d.K.T + law.u_ff
        law.chi[:] = chi_tilde
        law.e_hat[:] = e_hat

    def advance_frozen(
        self, u: np.ndarray, u_max: np.ndarray, active_rows: np.ndarray, theta: np.ndarray,
        is_uav: np.ndarray, tilt: tuple[float, bool], overridden: np.ndarray | None,
    ) -> bool:  # fmt: skip
        """:meth:`advance` with the anti-windup freeze of :func:`hmas_mj.control.qp_kernels.windup_freeze`
        (or'ed with ``overridden``), in one compiled call (:func:`hmas_mj.control.tracker_kernels.
        freeze_and_advance`); False, nothing done, where :meth:`regulate_with_clf` does not apply."""
        if self._team is None:
            return False
        over = _NOBODY if overridden is None else overridden
        freeze_and_advance(u, u_max, active_rows, theta, is_uav, tilt, over, self.clamped, self._steps)
        return True

    def advance(self, freeze: np.ndarray | None = None) -> None:
        """Move every internal model one step with this step's e^; agents with freeze[i] keep z, and so do
        agents whose error was clamped this step (a large transient is not a steady error to integrate)."""
        hold = self.clamped if freeze is None else self.clamped | freeze
        for law in self.laws:
            keep = hold[law.idx]
            if law.compiled:
                advance_group(law.z, law.e_hat, law.Ad, law.Bd, keep)
            else:
                z_new = law.z @ law.Ad.T + law.e_hat @ law.Bd.T
                z_new[keep] = law.z[keep]
                law.z[:] = z_new
