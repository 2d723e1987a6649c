"""Where the video's camera looks: the team framed, zoomed with its spread (``overview``,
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
    distances: np.ndarray | None = None  # (T,) [m] a distance per step where it changes
    heights: np.ndarray | None = None  # (T,) [m] the orthographic frame's height per step (top-down)

    def fovy_at(self, k: int) -> float:
        """What to render step ``k`` with as ``vis.global.fovy``: the field of view, or the orthographic
        frame's height at that step."""
        return self.fovy if self.heights is None else float(self.heights[k])

    def camera(self, k: int = 0) -> mujoco.MjvCamera:
        """The MuJoCo camera looking where it does at step ``k``."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.azimuth, cam.elevation, cam.distance = self.azimuth, self.elevation, self.distance
        cam.orthographic = int(self.orthographic)
        self.aim(cam, k)
        return cam

    def aim(self, cam: mujoco.MjvCamera, k: int) -> None:
        """Point ``cam`` where this framing looks at step ``k``."""
        cam.lookat[:] = self.lookat[k]
        if self.distances is not None:
            cam.distance = float(self.distances[k])


def _smoothed(x: np.ndarray, k: int) -> np.ndarray:
    """(T, ...) the moving average of ``x`` over 2 k + 1 steps, its ends held."""
    padded = np.concatenate([np.repeat(x[:1], k, axis=0), x, np.repeat(x[-1:], k, axis=0)])
    kernel = np.ones(2 * k + 1) / (2 * k + 1)
    flat = padded.reshape(padded.shape[0], -1)
    out = np.stack([np.convolve(flat[:, j], kernel, mode="valid") for j in range(flat.shape[1])], axis=1)
    return out.reshape(x.shape)


def _zoom(need: np.ndarray, k: int) -> np.ndarray:
    """(T,) what the frame must hold at each step, held: the largest need within k steps either side,
    then averaged over the same window. Each step's average takes only values of windows that contain it,
    so it is at least that step's need, and the zoom glides instead of jumping."""
    from scipy.ndimage import maximum_filter1d

    return _smoothed(maximum_filter1d(need, size=2 * k + 1, mode="nearest"), k)


def frame_team(
    camera: str, positions: np.ndarray, size: tuple[int, int], fovy: float, dt: float,
    margin: float = FRAME_MARGIN, smooth: float = 2.0, reach: np.ndarray | None = None,
) -> Framing:  # fmt: skip
    """A camera that keeps every agent of ``positions`` (T, N, 3) [m] in frame at every step, with
    ``margin`` of the half-frame to spare, following the team's centre (its bounding box, averaged over
    ``smooth`` seconds so the view glides) and zoomed to the team's spread at that time (held over
    ``smooth`` seconds either side, :func:`_zoom`): a compact team fills the frame instead of sitting small
    in a zoom chosen for its widest moment. ``reach`` (T, N) [m]: how far about each agent what is drawn
    for it extends (its safety disc, its threat range while open), kept in frame too.

    ``overview``: perspective along the arena's overview axis, at the least distance from which every
    agent (and what is drawn about it) projects inside the frame shrunk by the margin. ``top_down``:
    orthographic, straight down, the frame as high as the spread about the centre needs.
    """
    pos = np.asarray(positions, float)
    finite = np.isfinite(pos).all(axis=2)
    lo = np.where(finite[..., None], pos, np.inf).min(axis=1)
    hi = np.where(finite[..., None], pos, -np.inf).max(axis=1)
    box = 0.5 * (lo + hi)  # (T, 3) the step's bounding-box centre
    k = max(1, int(round(smooth / dt)))
    centre = _smoothed(box, k)
    rel = np.where(finite[..., None], pos - centre[:, None, :], 0.0)
    extra = np.zeros(rel.shape[:2]) if reach is None else np.where(finite, np.nan_to_num(reach), 0.0)
    width, height = size
    if camera == "top_down":  # x to the right, y up the frame, above the highest agent
        half_y = (np.abs(rel[..., 1]) + extra).max(axis=1)
        half_x = (np.abs(rel[..., 0]) + extra).max(axis=1)
        span = _zoom(np.maximum(np.maximum(2 * half_y, 2 * half_x * height / width), 1.0), k) / (1.0 - margin)
        above = float(2 * np.abs(rel[..., 2]).max()) + 10.0
        return Framing(90.0, -90.0, above, True, centre, float(span.max()), heights=span)
    # Each point p (relative to the centre) seen from d along the axis lies at depth d + p.fwd and must
    # keep |x|, |y| within (1 - margin) tan(half-angle) of it; a disc of radius rho about it moves x and y
    # by rho at most. The distance is the largest such d (at least 5 m).
    az, el = np.radians(OVERVIEW_AZIMUTH), np.radians(OVERVIEW_ELEVATION)
    fwd = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    up = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
    right = np.cross(fwd, up)
    tan_y = (1.0 - margin) * np.tan(np.radians(fovy) / 2)
    tan_x = tan_y * width / height
    x, y, ahead = np.abs(rel @ right) + extra, np.abs(rel @ up) + extra, rel @ fwd
    need = (np.maximum(x / tan_x, y / tan_y) - ahead).max(axis=1)
    distance = _zoom(np.maximum(need, 5.0), k)
    return Framing(OVERVIEW_AZIMUTH, OVERVIEW_ELEVATION, float(distance.max()), False, centre, fovy, distance)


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
    model: mujoco.MjModel, camera: str, arrays: dict[str, np.ndarray], size: tuple[int, int], follow: int,
    reach: np.ndarray | None = None,
) -> Framing:  # fmt: skip
    """The camera to render with: the team framed (overview, top-down; ``reach`` as for
    :func:`frame_team`), or one agent followed (:func:`follow_agent`)."""
    fovy = float(model.vis.global_.fovy)
    if camera in ("overview", "top_down"):
        return frame_team(camera, arrays["positions"], size, fovy, float(arrays["control_dt"]), reach=reach)
    return follow_agent(arrays, follow, size, fovy)


FOLLOW_THREAT = 25.0  # [m] an obstacle this close to the followed agent joins it in the frame


def follow_agent(arrays: dict[str, np.ndarray], i: int, size: tuple[int, int], fovy: float,
                 smooth: float = 2.0) -> Framing:  # fmt: skip
    """Agent i followed from ``FOLLOW_DISTANCE``; while an obstacle is within ``FOLLOW_THREAT`` of it the
    camera looks at the midpoint of the two and backs off until both fit (the obstacle's radius and a
    margin kept), both smoothed over ``smooth`` seconds so the view glides."""
    target = np.asarray(arrays["positions"][:, i], float)
    dt = float(arrays["control_dt"])
    lookat, distance = target.copy(), np.full(len(target), FOLLOW_DISTANCE)
    obstacles = np.asarray(arrays.get("obstacle_positions", np.zeros((len(target), 0, 3))), float)
    if obstacles.ndim == 3 and obstacles.shape[1]:
        gap = np.linalg.norm(obstacles - target[:, None, :], axis=2)
        k = np.argmin(gap, axis=1)
        nearest = obstacles[np.arange(len(target)), k]
        near = gap[np.arange(len(target)), k] < FOLLOW_THREAT
        radius = np.asarray(arrays.get("obstacle_radii", np.zeros(obstacles.shape[1])), float)[k]
        mid = np.where(near[:, None], 0.5 * (target + nearest), target)
        half_v = np.radians(fovy) / 2
        half = min(half_v, np.arctan(size[0] / size[1] * np.tan(half_v)))
        need = 0.5 * gap[np.arange(len(target)), k] + radius + 2.0
        fit = need / np.sin(np.arctan((1.0 - FRAME_MARGIN) * np.tan(half)))
        lookat = mid
        distance = np.where(near, np.maximum(FOLLOW_DISTANCE, fit), FOLLOW_DISTANCE)
    n = max(1, int(round(smooth / dt)))
    return Framing(-60.0, -30.0, FOLLOW_DISTANCE, False, _smoothed(lookat, n), fovy, _smoothed(distance, n))
