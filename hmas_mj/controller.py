"""Controllers: turn each agent's state and leader estimate into its input u_i.

This module holds the nominal output-regulation tracker (state feedback plus feedforward, no QP, no
barriers): per agent, with zeta^ = (eta^_i, f_i) and chi = (x_i, z_i),

    e^_i  = C x_i - C^zeta zeta^_i                       (15)
    u_i   = K (chi_i - Pi zeta^_i) + U zeta^_i,  clipped to |u|_inf <= u_max
    z_i'  = Phi_1 z_i + Phi_2 e^_i                        (14), discretised exactly (zero-order hold)

It stays as the "unfiltered" baseline once the CLF-ECBF QP controller exists.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hmas_mj.agents import PlatformGroup
from hmas_mj.dynamics import RegulatorDesign, design_regulator, reference_matrices, zoh
from hmas_mj.scenario import Scenario


@dataclass
class _GroupLaw:
    design: RegulatorDesign
    Ad: np.ndarray  # internal-model transition over one control step
    Bd: np.ndarray
    z: np.ndarray  # (n, n_z) internal-model states


class NominalTracker:
    """The output-regulation tracker for every agent group of a scene."""

    def __init__(self, scenario: Scenario, groups: list[PlatformGroup]):
        A_zeta, C_zeta = reference_matrices(scenario.leader.omega, scenario.formation.omega)
        c = scenario.controller
        self.laws: list[_GroupLaw] = []
        for g in groups:
            d = design_regulator(g.linear_model(), A_zeta, C_zeta, c.lqr_state_weight, c.lqr_input_weight)
            Ad, Bd = zoh(d.Phi1, d.Phi2, scenario.run.control_dt)
            self.laws.append(_GroupLaw(d, Ad, Bd, np.zeros((len(g), d.n_z))))

    def designs(self) -> list[RegulatorDesign]:
        return [law.design for law in self.laws]

    def compute(
        self, groups: list[PlatformGroup], states: list[np.ndarray], zeta_hat: np.ndarray
    ) -> np.ndarray:
        """Inputs (N, 2) for all agents, before clipping, and advance the internal models one step.

        Args:
            groups: the platform groups (same order as at construction).
            states: per group, the (n, state_dim) linear states.
            zeta_hat: (N, 6) estimated reference states (eta^_i, f_i) in scenario order.
        """
        u = np.zeros((zeta_hat.shape[0], 2))
        for g, law, x in zip(groups, self.laws, states, strict=True):
            d = law.design
            zh = zeta_hat[g.indices]
            nx = d.n_x
            chi_tilde = np.hstack([x - zh @ d.Pi[:nx].T, law.z - zh @ d.Pi[nx:].T])
            u[g.indices] = chi_tilde @ d.K.T + zh @ d.U.T
            e_hat = x @ d.model.C.T - zh @ d.C_zeta.T
            law.z = law.z @ law.Ad.T + e_hat @ law.Bd.T
        return u
