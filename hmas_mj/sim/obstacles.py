"""Scripted obstacle motions: position, velocity and acceleration at time t, from the scenario.

Motions (all planar, [m], [s]):
    static:    p = position.
    line:      p = start + velocity t.
    encounter: a line, its start and velocity computed from a closest approach to an agent's reference
               (:func:`hmas_mj.sim.encounters.encounter_line`).
    waypoints: constant ``speed`` along the polyline ``points``; stops at the last point, or with
               ``loop = true`` goes back to the first and repeats. Acceleration is zero on each segment
               (the corners are instantaneous turns).
    circle:    p = center + radius (cos(omega t + phase), sin(omega t + phase)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hmas_mj.config.scenario import MotionConfig, ObstacleConfig


def motion_state(m: MotionConfig, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position [m], velocity [m/s] and acceleration [m/s^2] of one motion at time t [s]."""
    zero = np.zeros(2)
    if m.kind == "static":
        return np.array(m.position, float), zero, zero
    if m.kind in ("line", "encounter"):
        v = np.array(m.velocity, float)
        return np.array(m.start, float) + v * t, v, zero
    if m.kind == "circle":
        ang = m.omega * t + m.phase
        c, s = math.cos(ang), math.sin(ang)
        r, w = m.radius, m.omega
        return (
            np.array(m.center, float) + r * np.array([c, s]),
            r * w * np.array([-s, c]),
            -r * w * w * np.array([c, s]),
        )
    if m.kind == "waypoints":
        pts = np.array(m.points, float)
        if m.loop:
            pts = np.vstack([pts, pts[:1]])
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        total = float(lengths.sum())
        if total == 0.0:
            return pts[0].copy(), zero, zero
        s_along = m.speed * t
        if m.loop:
            s_along %= total
        elif s_along >= total:
            return pts[-1].copy(), zero, zero
        ends = np.cumsum(lengths)
        k = int(np.searchsorted(ends, s_along, side="right"))
        k = min(k, len(lengths) - 1)
        while lengths[k] == 0.0:  # repeated points: skip zero-length segments
            k += 1
        start = ends[k] - lengths[k]
        direction = seg[k] / lengths[k]
        return pts[k] + direction * (s_along - start), direction * m.speed, zero
    raise ValueError(f"unknown motion kind {m.kind!r}")


def motion_derivatives(m: MotionConfig, t: float, order: int = 4) -> np.ndarray:
    """(order + 1, 2): position [m] and its time derivatives up to ``order`` at time t [s].

    Needed by the UAV's relative-degree-4 barriers, which use the obstacle's acceleration, jerk and snap.
    """
    out = np.zeros((order + 1, 2))
    if m.kind == "circle":
        ang = m.omega * t + m.phase
        out[0] = m.center
        for k in range(order + 1):
            phase = ang + k * math.pi / 2
            out[k] += m.radius * m.omega**k * np.array([math.cos(phase), math.sin(phase)])
        return out
    p, v, a = motion_state(m, t)
    out[0], out[1] = p, v
    if order >= 2:
        out[2] = a
    return out


def obstacle_derivatives(obstacles: Sequence[ObstacleConfig], t: float, order: int = 4) -> np.ndarray:
    """(K, order + 1, 2) positions and derivatives of all obstacles at time t [s]."""
    if not obstacles:
        return np.zeros((0, order + 1, 2))
    return np.stack([motion_derivatives(o.motion, t, order) for o in obstacles])


class ObstacleMotions:
    """:func:`obstacle_derivatives` for one scenario's obstacles with the same arithmetic, element for
    element: the lines (and encounter lines) and static obstacles as one array operation each (start +
    velocity t), the circles' derivatives as arrays too (their coefficients radius omega^k computed once
    as :func:`motion_derivatives` computes them, the cosines and sines with :mod:`math` as there), the
    waypoint paths one by one. About 15 us an obstacle a step less than a call per obstacle."""

    def __init__(self, obstacles: Sequence[ObstacleConfig], order: int = 4):
        self._obstacles, self._order = tuple(obstacles), order
        kinds = [o.motion.kind for o in self._obstacles]
        self._line = np.array([i for i, k in enumerate(kinds) if k in ("line", "encounter")], dtype=np.int64)
        self._static = np.array([i for i, k in enumerate(kinds) if k == "static"], dtype=np.int64)
        self._circle = np.array([i for i, k in enumerate(kinds) if k == "circle"], dtype=np.int64)
        self._other = [i for i, k in enumerate(kinds) if k not in ("line", "encounter", "static", "circle")]
        circles = [self._obstacles[i].motion for i in self._circle]
        self._omega = np.array([m.omega for m in circles], float)
        self._phase = np.array([m.phase for m in circles], float)
        self._center = np.array([m.center for m in circles], float).reshape(-1, 2)
        # (C, order + 1) radius omega^k, and k pi / 2, as Python floats compute them
        self._coef = np.array([[m.radius * m.omega**k for k in range(order + 1)] for m in circles], float)
        self._coef = self._coef.reshape(-1, order + 1)
        self._quarter = np.array([k * math.pi / 2 for k in range(order + 1)])
        lines = [self._obstacles[i].motion for i in self._line]
        self._start = np.array([m.start for m in lines], float).reshape(-1, 2)
        self._velocity = np.array([m.velocity for m in lines], float).reshape(-1, 2)
        self._position = np.array([self._obstacles[i].motion.position for i in self._static], float)
        self._position = self._position.reshape(-1, 2)

    def at(self, t: float) -> np.ndarray:
        """(K, order + 1, 2) positions and derivatives of all obstacles at time t [s]."""
        out = np.zeros((len(self._obstacles), self._order + 1, 2))
        if self._line.size:
            out[self._line, 0] = self._start + self._velocity * t
            out[self._line, 1] = self._velocity
        if self._static.size:
            out[self._static, 0] = self._position
        if self._circle.size:
            ang = self._omega * t + self._phase  # (C,)
            phase = ang[:, None] + self._quarter[None, :]  # (C, order + 1)
            cs = np.array([[math.cos(a), math.sin(a)] for a in phase.ravel()]).reshape(*phase.shape, 2)
            block = np.zeros((self._circle.size, self._order + 1, 2))
            block[:, 0] = self._center
            block += self._coef[:, :, None] * cs
            out[self._circle] = block
        for i in self._other:
            out[i] = motion_derivatives(self._obstacles[i].motion, t, self._order)
        return out
