"""A run-loop hook that logs a signal the outputs do not have: each step's smallest UGV-UGV separation.

    python examples/log_separation.py          # from the repository root; prints the closest approach

``Simulation.add_hook(name, fn)`` calls ``fn(sim, snap)`` before or after a phase of every step
(``Simulation.HOOKS`` lists the names); ``snap`` holds what the phases so far have computed.
"""

from __future__ import annotations

import numpy as np

import hmas_mj


class SeparationLog:
    """Collects the smallest distance [m] between two UGV output points, once per control step."""

    def __init__(self, sim: hmas_mj.Simulation) -> None:
        self.ugv = [i for i, a in enumerate(sim.scenario.agents) if a.kind == "ugv"]
        self.t: list[float] = []
        self.d: list[float] = []
        sim.add_hook("after_read_state", self)

    def __call__(self, sim: hmas_mj.Simulation, snap: hmas_mj.StepSnapshot) -> None:
        p = snap.positions[self.ugv, :2]
        gaps = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(self.ugv), 1)]
        self.t.append(snap.t)
        self.d.append(float(gaps.min()))


if __name__ == "__main__":
    sim = hmas_mj.Simulation(hmas_mj.load_scenario("scenarios/paper_formation.toml", ["run.duration=20"]))
    log = SeparationLog(sim)
    sim.run()
    k = int(np.argmin(log.d))
    print(f"closest UGV pair: {log.d[k]:.3f} m at t = {log.t[k]:.2f} s ({len(log.d)} steps logged)")
