"""How far the linear UAV model (22) is from each plant: open-loop error over a tilt manoeuvre.

One UAV, at rest and level, gets the same input sequence on the MuJoCo plant and in (22) (zero-order hold at
the control step): a bang-bang torque pulse that tilts it to ``tilt`` about one axis in ``ramp`` seconds,
``hold`` seconds at that tilt, the mirrored pulse back to level, and ``coast`` seconds level. The table
gives, per plant and axis, the displacement (22) predicts and the plant's distance from it at the end.
What the numbers mean: on the planar plant the gap is (22)'s g theta against the true g tan(theta) (and the
hinges' coupling); on the rigid plant add the rotors' lag, drag, the altitude hold's transients and the
attitude kinematics. (The paper's controller closes the loop around this gap; the table is open loop.)

    python -m hmas_mj.experiments.fidelity            # the Markdown table of docs/plants.md
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from hmas_mj.control.dynamics import zoh
from hmas_mj.loading import parse_scenario
from hmas_mj.sim.runner import Simulation

# (label, [plant] table) of the plants the table compares
PLANTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("planar", {"uav": "planar"}),
    ("rigid, no lag, no drag", {"uav": "rigid", "motor_lag": 0.0, "drag": 0.0}),
    ("rigid, lag only", {"uav": "rigid", "drag": 0.0}),
    ("rigid, drag only", {"uav": "rigid", "motor_lag": 0.0}),
    ("rigid (defaults)", {"uav": "rigid"}),
)
TILTS = (0.05, 0.1, 0.2, 0.35)  # [rad]; 0.35 is controller.tilt_max


def _one_uav(plant: dict[str, Any]) -> Simulation:
    raw = {
        "run": {"name": "fidelity", "duration": 10.0, "eval_window": [0.0, 10.0]},
        "agents": [{"name": "uav", "kind": "uav", "initial_position": [0.0, 0.0]}],
        "graph": {"edges": [["leader", "uav"]]},
        "plant": plant,
    }
    return Simulation(parse_scenario(raw, source="fidelity"))


def manoeuvre(
    F: float, tilt: float, dt: float, ramp: float = 0.3, hold: float = 1.0, coast: float = 0.5
) -> np.ndarray:
    """(steps,) input on one axis: theta'' = F u reaches ``tilt`` [rad] at rest after ``ramp`` [s]."""
    half = round(ramp / (2 * dt))
    level = tilt / (F * (half * dt) ** 2)  # theta gains F U (ramp / 2)^2 over one up-down pulse
    pulse = np.concatenate([np.full(half, level), np.full(half, -level)])
    return np.concatenate([pulse, np.zeros(round(hold / dt)), -pulse, np.zeros(round(coast / dt))])


def open_loop_error(plant: dict[str, Any], tilt: float, axis: int) -> tuple[float, float]:
    """(displacement (22) predicts, |plant - (22)|) [m] at the end of the manoeuvre on ``axis``
    (0: theta^x, the x axis; 1: theta^y, the y axis)."""
    sim = _one_uav(plant)
    g = sim.groups[0]
    u_axis = manoeuvre(float(g.F[0, axis]), tilt, sim.dt)
    u = np.zeros((u_axis.size, 2))
    u[:, axis] = u_axis
    x0 = g.read(sim.data)[0]
    for k, uk in enumerate(u):
        g.command(sim.data, uk[None, :])
        sim._physics(type("Snap", (), {"k": k, "t": k * sim.dt})())
    x_plant = g.read(sim.data)[0]
    lin = g.linear_model()
    Ad, Bd = zoh(lin.A, lin.B, sim.dt)
    x = x0.copy()
    for uk in u:
        x = Ad @ x + Bd @ uk
    return float(np.linalg.norm(x[:2] - x0[:2])), float(np.linalg.norm(x_plant[:2] - x[:2]))


def table() -> str:
    """The Markdown table of docs/plants.md."""
    lines = [
        "| plant | axis | " + " | ".join(f"tilt {t:g} rad" for t in TILTS) + " |",
        "| --- | --- | " + " | ".join("---" for _ in TILTS) + " |",
    ]
    for label, plant in PLANTS:
        for axis, name in ((0, "x (theta^x)"), (1, "y (theta^y)")):
            cells = []
            for t in TILTS:
                moved, err = open_loop_error(plant, t, axis)
                cells.append(f"{err:.3f} m of {moved:.2f} m ({100 * err / moved:.1f}%)")
            lines.append(f"| {label} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.stdout.write(table() + "\n")
