"""What the video draws into MuJoCo's scene about each agent, frame by frame (:class:`Overlay`): trails,
safety discs, references, threat rings, altitude cues and the leader (listed in
:mod:`hmas_mj.viz.video`). Geoms added to ``MjvScene`` after ``update_scene``, so they are lit and
sorted with the bodies, and cast no shadow."""

from __future__ import annotations

import mujoco
import numpy as np

from hmas_mj.analysis.metrics import safety_radius
from hmas_mj.sim.scene import Scene

AGENT_RGBA = {"uav": (0.25, 0.55, 0.95, 1.0), "ugv": (0.95, 0.5, 0.15, 1.0)}
TRAIL_SAMPLES = 60  # line segments per trail, whatever its length: bounded drawing cost per frame
RING_SEGMENTS = 32  # line segments per threat ring
THREAT_RGBA = np.array([0.85, 0.1, 0.1, 0.8], np.float32)
_DISC_ALPHA = 0.25
_IDENTITY = np.eye(3).ravel()


class Overlay:
    """Adds the decorations of one frame to the renderer's scene (after ``update_scene``)."""

    def __init__(self, scene: Scene, arrays: dict[str, np.ndarray], trail: float):
        sc = scene.scenario
        self.arrays = arrays
        self.kinds = [str(k) for k in arrays["agent_kinds"]]
        self.rgba = np.array([AGENT_RGBA.get(k, (0.8, 0.8, 0.8, 1.0)) for k in self.kinds], np.float32)
        self.disc_radius = safety_radius(scene.safe_distances, scene.agent_extents)
        h0 = sc.privacy.threat_threshold
        d_obs = scene.obstacle_safe_distances
        if d_obs.size and np.isfinite(d_obs).any():
            reach = np.sqrt(h0 + np.nanmax(np.where(np.isnan(d_obs), -np.inf, d_obs), axis=1) ** 2)
            self.threat_radius = np.where(np.isfinite(reach), reach, 0.0)
        else:
            self.threat_radius = np.zeros(len(self.kinds))
        self.trail_steps = max(0, round(trail / sc.run.control_dt))

    def _geom(self, scn: mujoco.MjvScene) -> mujoco.MjvGeom | None:
        if scn.ngeom >= scn.maxgeom:
            return None  # a full scene drops decorations rather than failing the video
        g = scn.geoms[scn.ngeom]
        scn.ngeom += 1
        return g

    def _disc(self, scn: mujoco.MjvScene, pos: np.ndarray, radius: float, rgba: np.ndarray) -> None:
        g = self._geom(scn)
        if g is not None:
            size = np.array([radius, 0.01, 0.0])  # (radius, half-height) as for a model cylinder
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, size, pos, _IDENTITY, rgba)

    def draw(self, scn: mujoco.MjvScene, k: int) -> None:
        """Add step k's decorations to ``scn``. None casts a shadow: MuJoCo casts one from every geom
        whose ``castshadow`` is set (mjv_initGeom sets it), so the see-through discs and spheres threw
        dark shapes on the floor that looked like objects."""
        first = scn.ngeom
        self._draw(scn, k)
        for j in range(first, scn.ngeom):
            scn.geoms[j].castshadow = 0

    def _draw(self, scn: mujoco.MjvScene, k: int) -> None:
        a = self.arrays
        pos = a["positions"][k]
        for i in range(pos.shape[0]):
            rgba = self.rgba[i]
            base = pos[i].copy()
            base[2] = max(base[2], 0.02)  # UGV discs sit just above the floor
            if self.threat_radius[i] > 0 and a["threat_open"].shape[0] and a["threat_open"][k, i]:
                self._ring(scn, base, self.threat_radius[i], THREAT_RGBA)
            self._disc(scn, base, self.disc_radius[i], np.array([*rgba[:3], _DISC_ALPHA], np.float32))
            g = self._geom(scn)
            if g is not None:
                ref = np.array([*a["references"][k, i], pos[i, 2]])
                mujoco.mjv_initGeom(
                    g, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, 0.18), ref, _IDENTITY,
                    np.array([*rgba[:3], 0.55], np.float32),
                )  # fmt: skip
            self._trail(scn, i, k, rgba)
            if pos[i, 2] > 0.5:  # altitude cue for the UAV layer: a drop line and its foot on the floor
                self._drop_line(scn, pos[i], rgba)
        g = self._geom(scn)
        if g is not None:
            leader = np.array([*a["leader"][k, :2], 0.05])
            mujoco.mjv_initGeom(
                g, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, 0.25), leader, _IDENTITY,
                np.array([1.0, 1.0, 1.0, 0.9], np.float32),
            )  # fmt: skip

    def _ring(self, scn: mujoco.MjvScene, centre: np.ndarray, radius: float, rgba: np.ndarray) -> None:
        """A circle of ``radius`` [m] about ``centre``, level, as ``RING_SEGMENTS`` line segments."""
        theta = np.linspace(0.0, 2 * np.pi, RING_SEGMENTS + 1)
        pts = centre + radius * np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=1)
        self._polyline(scn, pts, rgba, 2.5)

    def _polyline(self, scn: mujoco.MjvScene, pts: np.ndarray, rgba: np.ndarray, width: float) -> None:
        """Line segments through ``pts`` (M, 3) [m], ``width`` px wide (as many as the scene has room for)."""
        for p, q in zip(pts[:-1], pts[1:], strict=True):
            g = self._geom(scn)
            if g is None:
                return
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), _IDENTITY, rgba)
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, p, q)

    def _drop_line(self, scn: mujoco.MjvScene, p: np.ndarray, rgba: np.ndarray) -> None:
        foot = np.array([p[0], p[1], 0.02])
        g = self._geom(scn)
        if g is not None:
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), _IDENTITY,
                                np.array([*rgba[:3], 0.35], np.float32))  # fmt: skip
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, 1.5, p, foot)
        g = self._geom(scn)
        if g is not None:
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([0.25, 0.25, 0.005]), foot,
                                _IDENTITY, np.array([*rgba[:3], 0.5], np.float32))  # fmt: skip

    def _trail(self, scn: mujoco.MjvScene, i: int, k: int, rgba: np.ndarray) -> None:
        first = max(0, k - self.trail_steps)
        if k - first < 1:
            return
        idx = np.unique(np.linspace(first, k, min(TRAIL_SAMPLES + 1, k - first + 1)).round().astype(int))
        pts = self.arrays["positions"][idx, i]
        self._polyline(scn, pts, np.array([*rgba[:3], 0.9], np.float32), 3.0)
