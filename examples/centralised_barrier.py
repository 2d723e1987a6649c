"""A plug-in controller: the ground layer's barriers solved jointly, in one centralised QP per step.

The paper's controller solves one QP per agent and splits each pair's barrier condition between the two
(d_ij); a centralised safety filter (as the Robotarium's barrier certificates do for single integrators)
solves for every UGV's input at once, so a pair's condition needs no split:

    min  sum_i |u_i - u_nom,i|^2
    s.t. h'' + k1 h' + k0 h >= 0   for every UGV pair and every UGV-obstacle pair in range,
         |u_i|_inf <= the platform's limit,

with h = |p_i - p_j|^2 - D_ij^2 (the exponential CBF of the paper's (26)-(27), poles from
``controller.ecbf_poles_ugv``) on the UGVs' point accelerations u. The UAVs keep the plain tracker: this
example filters the ground layer only. Use it from a scenario,

    [controller]
    kind = "examples.centralised_barrier:CentralisedBarrier"

run from the repository root (the current directory is searched for plug-ins), or from Python through
``hmas_mj.load_scenario(..., overrides=["controller.kind=examples.centralised_barrier:CentralisedBarrier"])``.
Its barrier pole is a parameter of its own (its ``Params``, checked when the run is built):

    [controller.params]
    pole = 2.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import proxsuite

from hmas_mj.config.checks import positive
from hmas_mj.config.fields import key

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.barriers import ecbf_gains
from hmas_mj.control.controller import QP_FAILED, QP_SOLVED, ControlRecord, NominalTracker, Sensing
from hmas_mj.control.platform import Plant


class CentralisedBarrier:
    """Built once per run as ``CentralisedBarrier(scenario, plant)`` (the plug-in contract): ``plant`` is the
    scene as plain arrays (:class:`hmas_mj.control.platform.Plant`), its platform groups and distances."""

    @dataclass(frozen=True)
    class Params:
        pole: float | None = key(
            positive, None, "[1/s] the barrier's repeated pole p (poles -p); unset: controller.ecbf_poles_ugv"
        )

    def __init__(self, scenario: Scenario, plant: Plant, params: Params = Params()) -> None:  # noqa: B008
        self.tracker = NominalTracker(scenario, list(plant.platforms))
        agents = scenario.agents
        self.n = len(agents)
        self.ugv = np.array([i for i, a in enumerate(agents) if a.kind == "ugv"], dtype=int)
        self.u_max = np.zeros(self.n)
        for g in plant.platforms:
            self.u_max[g.indices] = g.input_limit  # what each platform applies (the scene's, not 15)
        poles = scenario.controller.ecbf_poles_ugv if params.pole is None else (params.pole, params.pole)
        self.k0, self.k1 = ecbf_gains(poles)
        D = plant.safe_distances + scenario.controller.barrier_buffer
        idx = list(enumerate(self.ugv))
        self.pairs = [(a, b, D[i, j]) for a, i in idx for b, j in idx if a < b]
        Do = plant.obstacle_safe_distances + scenario.controller.barrier_buffer
        self.obstacles = [(a, k, Do[i, k]) for a, i in enumerate(self.ugv) for k in range(Do.shape[1])
                          if np.isfinite(Do[i, k])]  # fmt: skip
        self.sensing_radius = scenario.controller.sensing_radius
        m = 2 * self.ugv.size
        self.rows = len(self.pairs) + len(self.obstacles)
        self.qp = proxsuite.proxqp.dense.QP(m, 0, self.rows, True)  # kept between steps
        self.qp.settings.eps_abs = 1e-8
        self.qp.settings.verbose = False
        self.started = False

    def compute(
        self, sense: Sensing, zeta_hat: np.ndarray, eps: np.ndarray
    ) -> tuple[np.ndarray, ControlRecord]:
        u_nom, _ = self.tracker.regulate(sense.states, zeta_hat)
        self.tracker.advance()
        u = u_nom.copy()
        record = ControlRecord.start(u_nom, status=QP_SOLVED, offset=np.zeros((self.n, 2)))
        if self.ugv.size == 0:
            return u, record
        p, v = sense.p[self.ugv], sense.v[self.ugv]
        C = np.zeros((max(self.rows, 1), 2 * self.ugv.size))
        b = np.full(C.shape[0], 1e9)  # rows out of sensing range stay inactive
        h_min = np.full(self.n, np.inf)
        r = 0
        for a, c, D in self.pairs:  # -2 dp.(u_a - u_c) <= 2|dv|^2 + 2 k1 dp.dv + k0 h
            dp, dv = p[a] - p[c], v[a] - v[c]
            h = dp @ dp - D * D
            if np.hypot(*dp) < self.sensing_radius:
                C[r, 2 * a : 2 * a + 2], C[r, 2 * c : 2 * c + 2] = -2 * dp, 2 * dp
                b[r] = 2 * dv @ dv + 2 * self.k1 * dp @ dv + self.k0 * h
                h_min[self.ugv[[a, c]]] = np.minimum(h_min[self.ugv[[a, c]]], h)
            r += 1
        for a, k, D in self.obstacles:  # the obstacle's acceleration is known: its scripted motion
            dp, dv = p[a] - sense.obstacles[k, 0], v[a] - sense.obstacles[k, 1]
            h = dp @ dp - D * D
            if np.hypot(*dp) < self.sensing_radius:
                C[r, 2 * a : 2 * a + 2] = -2 * dp
                b[r] = 2 * dv @ dv + 2 * self.k1 * dp @ dv + self.k0 * h - 2 * dp @ sense.obstacles[k, 2]
                h_min[self.ugv[a]] = min(h_min[self.ugv[a]], h)
            r += 1
        H = 2 * np.eye(C.shape[1])
        g = -2 * u_nom[self.ugv].ravel()
        lim = np.repeat(self.u_max[self.ugv], 2)
        lower = np.full(C.shape[0], -1e20)
        if not self.started:
            self.qp.init(H, g, None, None, C, lower, b, -lim, lim)
            self.started = True
        else:
            self.qp.update(g=g, C=C, u=b, l_box=-lim, u_box=lim)
        self.qp.solve()
        ok = self.qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        x = self.qp.results.x
        if ok and np.all(np.isfinite(x)):
            u[self.ugv] = x.reshape(-1, 2)
        else:  # infeasible: brake as hard as the platform allows, against the velocity
            u[self.ugv] = -np.sign(v) * self.u_max[self.ugv, None]
            record.status[self.ugv] = QP_FAILED
        record.min_h = h_min
        return u, record
