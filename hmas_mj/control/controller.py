"""Controllers: turn each agent's state and leader estimate into its input u_i.

Two built-in controllers share one regulation core (:class:`hmas_mj.control.tracker.NominalTracker`):

* ``nominal``: the output-regulation tracker, state feedback plus feedforward with an internal model, no
  QP and no barriers (:class:`NominalController`).
* ``qp``: the CLF-ECBF quadratic program (44) per agent, solved with ProxSuite
  (:class:`hmas_mj.control.qp_controller.QpController`), with the three additions of errata 13
  (anti-windup, tilt limit, softened-barrier fallback) and the head-on handling of errata 18
  (:mod:`hmas_mj.control.head_on`), each a scenario setting (``[controller]``), on by default.

Under the platforms' real limits (issue 11, docs/physical_layer.md): UGV rows are braking-distance
barriers from a quarter of the limits (``ugv_barrier``, ``braking_share``;
:func:`hmas_mj.control.barriers.braking_rows`); a diff-drive UGV's QP also holds its four wheel-torque
rows and two yaw-rate rows (``wheel_torque_rows``, ``yaw_rate_max``), in the slots a UAV uses for its tilt
rows; an agent within ``give_way_distance`` of an obstacle's safe distance leaves its pair rows to free
neighbours, which take the whole condition; and ``barrier_limits = "scenario"`` is the weakened ablation
that plans with ``input_limit`` instead.

Any other ``controller.kind`` is a plug-in's import path, ``"package.module:Name"``, built as
``Name(scenario, plant)`` (the :class:`hmas_mj.control.interface.Controller` protocol), with
``params=`` its ``[controller.params]`` where it declares a ``Params`` dataclass
(:func:`hmas_mj.config.plugins.plugin_params`).
"""

from __future__ import annotations

import numpy as np

from hmas_mj.config.plugins import build_plugin, load_plugin
from hmas_mj.config.scenario import Scenario
from hmas_mj.control.interface import Controller, ControlRecord, Sensing
from hmas_mj.control.platform import Plant
from hmas_mj.control.qp import QP_FAILED, QP_FALLBACK, QP_SOLVED
from hmas_mj.control.qp_controller import QpController
from hmas_mj.control.tracker import NominalTracker, clf_rate_bound
from hmas_mj.errors import ScenarioError


class NominalController:
    """The ``nominal`` controller: the tracker alone (the "unfiltered" baseline)."""

    def __init__(self, scenario: Scenario, plant: Plant):
        self.tracker = NominalTracker(scenario, list(plant.platforms))
        self.n = len(scenario.agents)

    def compute(
        self, sense: Sensing, zeta_hat: np.ndarray, eps: np.ndarray
    ) -> tuple[np.ndarray, ControlRecord]:
        u, _ = self.tracker.regulate(sense.states, zeta_hat)
        self.tracker.advance()
        return u, ControlRecord.start(u, status=-1, offset=np.zeros((self.n, 2)))


def make_controller(scenario: Scenario, plant: Plant) -> Controller:
    """The controller named by ``controller.kind``: ``qp``, ``nominal`` or a plug-in's import path."""
    kind = scenario.controller.kind
    if kind == "nominal":
        return NominalController(scenario, plant)
    if kind == "qp":
        return QpController(scenario, plant)
    cls = load_plugin(kind, "controller.kind", scenario.source)
    params = scenario.controller.params
    ctrl = build_plugin(cls, (scenario, plant), params, "controller.params", scenario.source)
    if not callable(getattr(ctrl, "compute", None)):
        raise ScenarioError(
            f"{scenario.source}: controller.kind: {kind} has no compute(sense, zeta_hat, eps)"
        )
    return ctrl


__all__ = [
    "QP_FAILED",
    "QP_FALLBACK",
    "QP_SOLVED",
    "ControlRecord",
    "Controller",
    "NominalController",
    "NominalTracker",
    "QpController",
    "Sensing",
    "clf_rate_bound",
    "make_controller",
]
