"""Where the video's camera looks: the team framed at one zoom for the whole run (``overview``,
``top_down``), or one agent followed (``follow``); and where a point lands in a MuJoCo camera's frame (the
framing test's oracle is MuJoCo's own camera frame and frustum)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

FOLLOW_DISTANCE = 18.0  # [m] the follow camera's distance from its agent


# The overview looks along the arena's named overview camera: azimuth and elevation [deg] of its axis.
OVERVIEW_AZIMUTH, OVERVIEW_ELEVATION = 53.13, -38.5
FRAME_MARGIN = 0.1  # fraction of the half-frame kept clear around the team on every side


@dataclass(frozen=True)
class Framing:
    """A free camera and where it looks at every recorded step: ``lookat`` (T, 3) [m]; ``fovy`` the vertical
    field of view to render it with [deg], or the frame's height [m] for the orthographic top-down view
    (MuJoCo reads ``vis.global.fovy`` so for an orthographic free camera). Plain numbers, so a worker
    process can take it."""

    azimuth: float
    elevation: float
    distance: float
    orthographic: bool
    lookat: np.ndarray
    fovy: float

    def camera(self, k: int = 0) -> mujoco.MjvCamera:
        """The MuJoCo camera looking where it does at step ``k``."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.azimuth, cam.elevation, cam.distance = self.azimuth, self.elevation, self.distance
        cam.orthographic = int(self.orthographic)
        cam.lookat[:] = self.lookat[k]
        return cam


def frame_team(
    camera: str, positions: np.ndarray, size: tuple[int, int], fovy: float, dt: float,
    margin: float = FRAME_MARGIN, smooth: float = 2.0,
) -> Framing:  # fmt: skip
    """A camera that keeps every agent of ``positions`` (T, N, 3) [m] in frame at every step, with
    ``margin`` of the half-frame to spare, following the team's centre (its bounding box, averaged over
    ``smooth`` seconds so the view glides) at one zoom for the whole run.

    ``overview``: perspective along the arena's overview axis, at the distance where a sphere of the
    largest distance r of any agent from the centre fits the narrower half-angle shrunk by the margin
    (every point within r seen from d >= r / sin(a) lies in the cone of half-angle a). ``top_down``:
    orthographic, straight down, the frame as high as the largest spread about the centre needs.
    """
    pos = np.asarray(positions, float)
    finite = np.isfinite(pos).all(axis=2)
    lo = np.where(finite[..., None], pos, np.inf).min(axis=1)
    hi = np.where(finite[..., None], pos, -np.inf).max(axis=1)
    box = 0.5 * (lo + hi)  # (T, 3) the step's bounding-box centre
    k = max(1, int(round(smooth / dt)))
    padded = np.concatenate([np.repeat(box[:1], k, axis=0), box, np.repeat(box[-1:], k, axis=0)])
    kernel = np.ones(2 * k + 1) / (2 * k + 1)
    centre = np.stack([np.convolve(padded[:, j], kernel, mode="valid") for j in range(3)], axis=1)
    rel = np.where(finite[..., None], pos - centre[:, None, :], 0.0)
    width, height = size
    if camera == "top_down":  # x to the right, y up the frame, above the highest agent
        half_y, half_x = float(np.abs(rel[..., 1]).max()), float(np.abs(rel[..., 0]).max())
        span = max(2 * half_y, 2 * half_x * height / width, 1.0)
        above = float(2 * np.abs(rel[..., 2]).max()) + 10.0
        return Framing(90.0, -90.0, above, True, centre, span / (1.0 - margin))
    half_v = np.radians(fovy) / 2
    half = min(half_v, np.arctan(width / height * np.tan(half_v)))
    r = max(float(np.linalg.norm(rel, axis=2).max()), 1.0)
    distance = r / np.sin(np.arctan((1.0 - margin) * np.tan(half)))
    return Framing(OVERVIEW_AZIMUTH, OVERVIEW_ELEVATION, float(distance), False, centre, fovy)


def project(
    model: mujoco.MjModel, data: mujoco.MjData, cam: mujoco.MjvCamera, points: np.ndarray, aspect: float
) -> np.ndarray:
    """(M, 2) where ``points`` (M, 3) [m] land in the frame of ``cam``, from MuJoCo's own camera frame and
    frustum (``mjv_updateScene``): -1..1 from left to right and bottom to top; outside that, off frame."""
    scn = mujoco.MjvScene(model, 10)
    mujoco.mjv_updateScene(
        model, data, mujoco.MjvOption(), mujoco.MjvPerturb(), cam, mujoco.mjtCatBit.mjCAT_STATIC, scn
    )
    g = scn.camera[0]
    fwd, up = np.asarray(g.forward), np.asarray(g.up)
    right = np.cross(fwd, up)
    rel = np.asarray(points, float) - np.asarray(g.pos)
    x, y, z = rel @ right, rel @ up, rel @ fwd
    if g.orthographic:
        return np.stack([x / (g.frustum_top * aspect), y / g.frustum_top], axis=1)
    scale = g.frustum_near / g.frustum_top
    return np.stack([x / z * scale / aspect, y / z * scale], axis=1)


def team_camera(
    model: mujoco.MjModel, camera: str, arrays: dict[str, np.ndarray], size: tuple[int, int], follow: int
) -> Framing:
    """The camera to render with: the team framed (overview, top-down), or one agent followed."""
    fovy = float(model.vis.global_.fovy)
    if camera in ("overview", "top_down"):
        return frame_team(camera, arrays["positions"], size, fovy, float(arrays["control_dt"]))
    target = np.asarray(arrays["positions"][:, follow], float)
    return Framing(-60.0, -30.0, FOLLOW_DISTANCE, False, target, fovy)
