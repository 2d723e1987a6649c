"""Offscreen video of a run (``DIR/video.mp4``), replayed from the recorded trajectory.

Nothing is simulated again: each frame puts the recorded MuJoCo pose (``trajectory.npz``'s ``qpos`` and
the obstacles' positions) into a fresh ``MjData`` of the same scene, runs the kinematics only, and draws
it with ``mujoco.Renderer`` (EGL offscreen on headless Linux, where the package sets ``MUJOCO_GL=egl``
unless the user chose a backend; with a display, or on macOS, MuJoCo's own default). Frames go to H.264
through mediapy with imageio-ffmpeg's bundled ffmpeg, so no system ffmpeg is needed.

Drawn on top of the bodies:
    trails          each agent's path over the last ``trail`` seconds (a line in the agent's colour)
    safety discs    a translucent disc of radius D/2 about each agent, D its smallest safe distance to a
                    same-layer agent: two discs overlap exactly when that pair is closer than D
    references      a small sphere at each agent's reference position r_i = eta + f_i
    threat range    while an agent's threat window is open (h < h0), a red ring at the distance at which
                    an obstacle raises the threat, sqrt(h0 + D_obs^2) with D_obs its obstacle safe distance
                    (a ring, not a disc: seen from above, the discs of both layers washed the frame pink)
    leader          a white marker at the virtual leader's position, on the floor

and, in 2-D on the finished frame (``output.annotate``, :mod:`hmas_mj.viz.annotate`): the time stamp, each
agent's name, a ring of its colour at least 12 px across around every vehicle, and a legend.

Cameras (:mod:`hmas_mj.viz.camera`): ``overview`` and ``top_down`` frame the whole team, with what is
drawn about each agent (its safety disc, its threat ring while open), zoomed with the team's spread;
``follow`` looks at one agent (``output.follow``, default the first) and at the obstacle nearest it while
one is within 25 m; ``side_by_side`` puts the overview and the top-down view next to each other, each
half the width. ``output.floor = "plain"`` (the default at quality ``paper``) draws the floor light grey
instead of the arena's grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from hmas_mj.analysis.rundir import atomic_path, load_run
from hmas_mj.config.physics import FLOORS
from hmas_mj.config.scenario import CAMERAS, Scenario
from hmas_mj.errors import HmasError
from hmas_mj.sim.scene import Scene, build_scene
from hmas_mj.viz.annotate import Marks, annotate
from hmas_mj.viz.camera import Framing, frame_team, project, team_camera  # noqa: F401 (project: the framing test)
from hmas_mj.viz.decorations import AGENT_RGBA, RING_SEGMENTS, THREAT_RGBA, TRAIL_SAMPLES
from hmas_mj.viz.decorations import Overlay as _Overlay

_PLAIN_FLOOR = np.array([0.9, 0.9, 0.88, 1.0], np.float32)


class RenderError(HmasError):
    """A run folder cannot be rendered (missing or mismatched files)."""


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    frames: int
    fps: int
    size: tuple[int, int]  # (width, height) [px]
    camera: str
    wall_time: float  # [s]


def use_bundled_ffmpeg() -> None:
    """Point mediapy at imageio-ffmpeg's bundled binary (no system ffmpeg needed)."""
    import imageio_ffmpeg
    import mediapy

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


def frame_steps(n_steps: int, control_dt: float, fps: int) -> np.ndarray:
    """The recorded step shown in each frame: frame f shows time f / fps, rounded down to a step.

    A run of ``n_steps`` control steps covers ``n_steps * control_dt`` seconds, so it gives
    ``floor(n_steps * control_dt * fps)`` frames (at least one).
    """
    n_frames = max(1, math.floor(n_steps * control_dt * fps + 1e-9))
    steps = np.floor(np.arange(n_frames) / fps / control_dt + 1e-9).astype(int)
    return np.minimum(steps, n_steps - 1)


#: the largest frame [px] and frame rate [1/s] rendered (the scenario's output keys have the same bounds):
#: 8K UHD, and a rate past which a frame per recorded step is the most there is to show
MAX_SIZE = (7680, 4320)
MAX_FPS = 240


def _check_writable(path: Path) -> None:
    """Refuse an output file whose folder is missing or takes no file (``/proc``, read-only), before any
    frame is rendered: a probe file is made there and removed."""
    import tempfile

    if not path.parent.is_dir():
        raise RenderError(f"{path}: folder {path.parent} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".hmas-probe-"):
            pass
    except OSError as e:
        raise RenderError(f"{path}: cannot write into {path.parent} ({e.strerror or e})") from None


def _check_request(
    scene: Scene, arrays: dict[str, np.ndarray], path: Path, camera: str, size: tuple[int, int],
    follow: str | None, suffix: str = ".mp4", writable: bool = True,
) -> str:  # fmt: skip
    """Refuse what cannot be rendered, before any frame; returns the agent the follow camera looks at.
    ``suffix``: what ``path`` must end in (``.png`` for a still)."""
    if camera not in CAMERAS:
        raise RenderError(f"camera: unknown '{camera}'; choose one of {', '.join(CAMERAS)}")
    width, height = size
    if width % 2 or height % 2 or width <= 0 or height <= 0:
        raise RenderError(f"size: {width}x{height} is not allowed; width and height must be even and > 0")
    if width > MAX_SIZE[0] or height > MAX_SIZE[1]:
        raise RenderError(f"size: {width}x{height} is larger than {MAX_SIZE[0]}x{MAX_SIZE[1]} (8K UHD)")
    qpos, nq = arrays["qpos"], scene.model.nq
    if qpos.ndim != 2 or qpos.shape[1] != nq:
        raise RenderError(
            f"trajectory qpos has shape {qpos.shape}; the scene expects (steps, {nq}) "
            f"(was the trajectory recorded by an older hmas-mj, or from another scenario?)"
        )
    if qpos.shape[0] == 0:
        raise RenderError("trajectory has no recorded steps: nothing to render")
    if suffix == ".mp4" and path.suffix.lower() != ".mp4":
        raise RenderError(f"{path}: the video file must end in .mp4 (H.264 in an MP4 container)")
    if writable:
        _check_writable(path)
    names = [str(n) for n in arrays["agent_names"]]
    target = follow if follow is not None else names[0]
    if target not in names:
        raise RenderError(f"follow: unknown agent '{target}'; agents are {', '.join(names)}")
    return target


@dataclass(frozen=True)
class Quality:
    """How a frame is rendered: MSAA samples of the offscreen buffer (None: the model's, 4 in
    models/arena.xml), supersampling (frames rendered ``supersample`` times larger and averaged down),
    shadows, the shadow map's size [px] (None: the model's) and the H.264 crf."""

    samples: int | None
    supersample: int
    shadows: bool
    shadow_size: int | None
    crf: int


# ``output.quality``: draft for a quick look, standard (the default), paper for the best the offscreen
# renderer gives: 2x2 supersampling over 8x MSAA (edges of thin trails and discs), an 8192 px shadow
# map (no stair-stepped shadow edges), crf 16. Seconds per frame: docs/outputs.md, DIR/video.mp4.
QUALITIES = {
    "draft": Quality(samples=0, supersample=1, shadows=False, shadow_size=None, crf=28),
    "standard": Quality(samples=None, supersample=1, shadows=True, shadow_size=None, crf=23),
    "paper": Quality(samples=8, supersample=2, shadows=True, shadow_size=8192, crf=16),
}


def render_arrays(
    scene: Scene,
    arrays: dict[str, np.ndarray],
    path: Path,
    *,
    camera: str = "overview",
    size: tuple[int, int] = (1280, 720),
    fps: int = 30,
    follow: str | None = None,
    trail: float = 10.0,
    shadows: bool = True,
    progress: Callable[[int, int], None] | None = None,
    start: float | None = None,
    end: float | None = None,
    workers: int = 1,
    crf: int | None = None,
    quality: str = "standard",
    annotate: bool = True,
    floor: str = "auto",
) -> VideoInfo:
    """Render a recorded trajectory of ``scene`` to an H.264 file at ``path`` (written atomically).

    Args:
        scene: the scene the trajectory was recorded in (same model: ``qpos`` must fit it).
        arrays: ``trajectory.npz``'s arrays (``qpos``, ``positions``, ``references``, ``leader``,
            ``obstacle_positions``, ``threat_open`` and the static facts).
        camera: one of ``overview``, ``top_down``, ``follow``.
        size: (width, height) [px], both even.
        fps: frames per second [1/s]; frame f shows the recorded step at time f / fps.
        follow: the agent the ``follow`` camera looks at (default: the first agent).
        trail: [s] of past path drawn behind each agent (0: none).
        shadows: cast shadows (about 1.6x the frame time with Mesa's software EGL; little on a GPU).
        progress: called with (frames done, frames in all).
        start, end: render only the frames of this time range of the run [s] (default: all).
        workers: processes rendering chunks of frames at once (joined without re-encoding); 1 renders in
            this process. Chunks are at least 30 frames.
        crf: H.264 quality, 0 (lossless) to 51; 23 is x264's default, 18 about visually lossless
            (default: the quality's).
        quality: ``draft``, ``standard`` or ``paper`` (:data:`QUALITIES`); ``shadows=False`` turns the
            shadows off at any quality.
        annotate: the time stamp, names, markers and legend on each frame (:mod:`hmas_mj.viz.annotate`).
        floor: ``checker``, ``plain`` or ``auto`` (plain at quality ``paper``).
    """
    import time

    path = Path(path)
    if not (isinstance(fps, int) and 1 <= fps <= MAX_FPS):
        raise RenderError(f"fps: {fps} is not a frame rate from 1 to {MAX_FPS} per second")
    target = _check_request(scene, arrays, path, camera, size, follow)
    t0 = time.perf_counter()
    use_bundled_ffmpeg()
    dt = float(arrays["control_dt"])
    steps = frame_steps(arrays["qpos"].shape[0], dt, fps)
    if start is not None or end is not None:
        t = steps * dt
        steps = steps[(t >= (start or 0.0) - 1e-9) & (t <= (np.inf if end is None else end) + 1e-9)]
        if steps.size == 0:
            raise RenderError(f"--from/--to: no frame between {start} s and {end} s of the run")
    names = [str(n) for n in arrays["agent_names"]]
    framings = _framings(scene, arrays, camera, size, names.index(target))
    q = _quality(quality)
    job = _FrameJob(size, fps, trail, shadows and q.shadows, framings, q.crf if crf is None else crf, quality,
                    annotate, _floor(floor, quality))  # fmt: skip
    chunks = [c for c in np.array_split(steps, max(1, min(workers, steps.size // 30))) if c.size]
    with atomic_path(path, keep_suffix=True) as tmp:  # ffmpeg picks the container from the suffix
        if len(chunks) == 1:
            _render_steps(scene, arrays, job, steps, tmp, progress)
        else:
            _render_parallel(scene, arrays, job, chunks, tmp, progress)
    return VideoInfo(path, int(steps.size), fps, size, camera, time.perf_counter() - t0)


@dataclass(frozen=True)
class _FrameJob:
    """What every frame shares: size [px], fps, trail [s], shadows, the cameras' framings (one per panel,
    side by side), the quality, the annotations and the floor."""

    size: tuple[int, int]
    fps: int
    trail: float
    shadows: bool
    framings: tuple[Framing, ...]
    crf: int = 23
    quality: str = "standard"
    annotate: bool = True
    floor: str = "checker"


def _floor(floor: str, quality: str) -> str:
    if floor not in FLOORS:
        raise RenderError(f"floor: '{floor}' is not one of {', '.join(FLOORS)}")
    return ("plain" if quality == "paper" else "checker") if floor == "auto" else floor


def _reach(scene: Scene, arrays: dict[str, np.ndarray]) -> np.ndarray:
    """(T, N) [m] how far about each agent the frame draws for it: its safety disc, and its threat ring
    while its window is open (the framings keep them whole)."""
    overlay = _Overlay(scene, arrays, 0.0)
    n_steps = arrays["positions"].shape[0]
    reach = np.broadcast_to(overlay.disc_radius, (n_steps, overlay.disc_radius.size)).copy()
    open_ = arrays.get("threat_open")
    if open_ is not None and open_.shape[:2] == reach.shape:
        reach = np.where(open_ & (overlay.threat_radius > 0), np.maximum(reach, overlay.threat_radius), reach)
    return reach


def _framings(
    scene: Scene, arrays: dict[str, np.ndarray], camera: str, size: tuple[int, int], follow: int
) -> tuple[Framing, ...]:
    """The panels' cameras: one, or (``side_by_side``) the overview and the top-down view, each half the
    width."""
    reach = _reach(scene, arrays)
    if camera != "side_by_side":
        return (team_camera(scene.model, camera, arrays, size, follow, reach),)
    if size[0] % 4:
        raise RenderError(
            f"size: {size[0]}x{size[1]} side by side needs a width divisible by 4 (two even halves)"
        )
    half = (size[0] // 2, size[1])
    return tuple(team_camera(scene.model, c, arrays, half, follow, reach) for c in ("overview", "top_down"))


def _legend(arrays: dict[str, np.ndarray], overlay: _Overlay) -> list[tuple[str, tuple]]:
    """The legend's entries for this run: the kinds it has, the disc, the threat ring, obstacles."""
    kinds = set(overlay.kinds)
    out: list[tuple[str, tuple]] = [(k.upper(), AGENT_RGBA[k]) for k in ("uav", "ugv") if k in kinds]
    out.append(("safety disc D/2 (overlap: too close)", (0.62, 0.66, 0.72, 1.0)))
    if (overlay.threat_radius > 0).any():
        out.append(("threat range (window open)", tuple(float(c) for c in THREAT_RGBA)))
    if len(arrays.get("obstacle_names", ())):
        out.append(("obstacle", (0.85, 0.15, 0.15, 1.0)))
    out.append(("reference", (0.55, 0.6, 0.7, 1.0)))
    return out


def _quality(name: str) -> Quality:
    if name not in QUALITIES:
        raise RenderError(f"quality: '{name}' is not one of {', '.join(QUALITIES)}")
    return QUALITIES[name]


def _frames(
    scene: Scene, arrays: dict[str, np.ndarray], job: _FrameJob, steps: np.ndarray,
    marks: list[list[Marks]] | None = None,
) -> Iterator[np.ndarray]:  # fmt: skip
    """The (height, width, 3) RGB frames of the recorded ``steps``, rendered offscreen in this process
    (one panel per framing, side by side); ``marks`` collects each frame's annotations' geometry."""
    model = scene.model
    q = _quality(job.quality)
    panels = job.framings
    panel_w = job.size[0] // len(panels)
    width, height = panel_w * q.supersample, job.size[1] * q.supersample
    # The offscreen buffer must hold the frame; the arena asks for 1920x1080, larger videos widen it.
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    # Read when the renderer's GL context is made, so set before it and restored after (the model is
    # the scene's, shared with whatever renders next).
    before = model.vis.quality.offsamples, model.vis.quality.shadowsize
    if q.samples is not None:
        model.vis.quality.offsamples = q.samples
    if q.shadow_size is not None:
        model.vis.quality.shadowsize = q.shadow_size
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor") if job.floor == "plain" else -1
    floor_before = (int(model.geom_matid[floor]), model.geom_rgba[floor].copy()) if floor >= 0 else None
    if floor >= 0:
        model.geom_matid[floor], model.geom_rgba[floor] = -1, _PLAIN_FLOOR
    data = mujoco.MjData(model)
    overlay = _Overlay(scene, arrays, job.trail)
    legend = _legend(arrays, overlay) if job.annotate else None
    names = [str(n) for n in arrays["agent_names"]]
    extents = np.asarray(scene.agent_extents, float)
    cams = [f.camera() for f in panels]
    qpos, mocap = arrays["qpos"], scene.obstacle_mocap
    dt = float(arrays["control_dt"])
    n_decor = len(names) * (TRAIL_SAMPLES + RING_SEGMENTS + 6) + 16  # discs, rings, trails, cues
    fovy_before = model.vis.global_.fovy
    try:
        with mujoco.Renderer(model, height, width, max_geom=max(10_000, model.ngeom + n_decor)) as r:
            for k in steps:
                data.qpos[:] = qpos[k]
                if mocap.size:
                    data.mocap_pos[mocap] = arrays["obstacle_positions"][k]
                mujoco.mj_kinematics(model, data)
                mujoco.mj_camlight(model, data)
                parts, frame_marks = [], []
                for j, (framing, cam) in enumerate(zip(panels, cams, strict=True)):
                    model.vis.global_.fovy = framing.fovy_at(int(k))  # (free cameras: fov or ortho height)
                    framing.aim(cam, int(k))
                    r.update_scene(data, camera=cam)
                    r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = job.shadows
                    overlay.draw(r.scene, int(k))
                    image = _downsample(r.render(), q.supersample)
                    if job.annotate:
                        key = legend if j == 0 else None
                        image, m = annotate(image, r.scene.camera[0], arrays["positions"][k], extents, names,
                                            overlay.rgba, float(k) * dt, key)  # fmt: skip
                        frame_marks.append(m)
                    parts.append(image)
                if marks is not None:
                    marks.append(frame_marks)
                yield parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
    finally:
        model.vis.global_.fovy = fovy_before
        model.vis.quality.offsamples, model.vis.quality.shadowsize = before
        if floor_before is not None:
            model.geom_matid[floor], model.geom_rgba[floor] = floor_before


def _downsample(frame: np.ndarray, s: int) -> np.ndarray:
    """The mean of each s x s block of pixels, rounded (s = 1: the frame itself)."""
    if s == 1:
        return frame
    h, w = frame.shape[0] // s, frame.shape[1] // s
    blocks = frame.reshape(h, s, w, s, frame.shape[2]).astype(np.uint16).sum(axis=(1, 3))
    return ((blocks + s * s // 2) // (s * s)).astype(np.uint8)


def _render_steps(
    scene: Scene, arrays: dict[str, np.ndarray], job: _FrameJob, steps: np.ndarray, path: Path,
    progress: Callable[[int, int], None] | None = None,
) -> None:  # fmt: skip
    """Render the recorded ``steps`` into one H.264 file at ``path``, in this process."""
    import mediapy

    width, height = job.size
    with mediapy.VideoWriter(path, shape=(height, width), fps=job.fps, codec="h264", crf=job.crf) as out:
        for f, frame in enumerate(_frames(scene, arrays, job, steps)):
            out.add_image(frame)
            if progress is not None:
                progress(f + 1, len(steps))


def render_still(
    run_dir: Path, time: float, out: Path | None = None, *, camera: str | None = None,
    size: tuple[int, int] | None = None, shadows: bool = True, quality: str | None = None,
    annotate: bool | None = None, floor: str | None = None,
) -> Path:  # fmt: skip
    """One frame of a finished run, at ``time`` [s] of the run, as a PNG (for figures); options default
    to the run's ``[output]`` (``quality`` too: ``"paper"`` for a figure), the framing to the whole
    run's (as in its video). Returns the file."""
    import mediapy

    path = Path(out) if out is not None else Path(run_dir) / f"still_{time:g}s.png"
    if path.suffix.lower() != ".png":
        raise RenderError(f"{path}: a still is written as .png")
    frame, _ = still_frame(run_dir, time, camera=camera, size=size, shadows=shadows, quality=quality,
                           annotate=annotate, floor=floor, check=path)  # fmt: skip
    with atomic_path(path, keep_suffix=True) as tmp:
        mediapy.write_image(tmp, frame)
    return path


def still_frame(
    run_dir: Path, time: float, *, camera: str | None = None, size: tuple[int, int] | None = None,
    shadows: bool = True, quality: str | None = None, annotate: bool | None = None, floor: str | None = None,
    check: Path | None = None,
) -> tuple[np.ndarray, list[Marks]]:  # fmt: skip
    """The frame :func:`render_still` writes, (H, W, 3) RGB, and its annotations' geometry per panel
    (empty without annotations). ``check``: the output file to validate first (None: none)."""
    scenario, arrays = _load(run_dir)
    o = scenario.output
    camera, size = camera or o.camera, size or o.video_size
    scene = build_scene(scenario)
    target = _check_request(scene, arrays, check or Path(run_dir) / "x.png", camera, size, o.follow,
                            suffix=".png", writable=check is not None)  # fmt: skip
    dt, n = float(arrays["control_dt"]), arrays["qpos"].shape[0]
    if not 0.0 <= time <= n * dt + 1e-9:
        raise RenderError(f"--time: {time:g} s is outside the run (0 to {n * dt:g} s)")
    k = min(int(np.floor(time / dt + 1e-9)), n - 1)
    names = [str(n) for n in arrays["agent_names"]]
    framings = _framings(scene, arrays, camera, size, names.index(target))
    quality = quality or o.quality
    annotate = o.annotate if annotate is None else annotate
    job = _FrameJob(size, o.fps, o.trail, shadows and _quality(quality).shadows, framings, quality=quality,
                    annotate=annotate, floor=_floor(floor or o.floor, quality))  # fmt: skip
    marks: list[list[Marks]] = []
    (frame,) = list(_frames(scene, arrays, job, np.array([k]), marks))
    return frame, marks[0]


def _render_segment(scenario: Scenario, arrays: dict[str, np.ndarray], job: _FrameJob, steps: np.ndarray,
                    path: str, threads: int) -> int:  # fmt: skip
    """A worker's part: the scene built again from its scenario (the same model), ``steps`` into ``path``.

    Mesa's software rasteriser (llvmpipe) runs as many threads as there are cores in every process;
    ``threads`` shares the cores out among the workers instead (read when this process opens its first
    GL context; a GPU driver ignores it)."""
    import os

    os.environ.setdefault("LP_NUM_THREADS", str(threads))
    use_bundled_ffmpeg()
    _render_steps(build_scene(scenario), arrays, job, steps, Path(path))
    return int(steps.size)


def _render_parallel(
    scene: Scene, arrays: dict[str, np.ndarray], job: _FrameJob, chunks: list[np.ndarray], path: Path,
    progress: Callable[[int, int], None] | None,
) -> None:  # fmt: skip
    """Each chunk of frames rendered by its own process into a segment, the segments joined without
    re-encoding (ffmpeg's concat demuxer: same codec, size and rate, so the join is exact)."""
    import subprocess

    import imageio_ffmpeg

    from hmas_mj.workers import Outcome, WorkerPool, cores

    parts = [path.with_name(f".{path.stem}.part{i}{path.suffix}") for i in range(len(chunks))]
    total, done = sum(c.size for c in chunks), 0
    failed: list[str] = []

    def take(i: int, outcome: Outcome) -> None:
        nonlocal done
        if outcome.kind != "answer":
            failed.append(outcome.error or outcome.kind)
            return
        done += outcome.value
        if progress is not None:
            progress(done, total)

    try:
        threads = max(1, cores() // len(chunks))
        jobs = [(scene.scenario, arrays, job, c, str(p), threads) for c, p in zip(chunks, parts, strict=True)]
        if WorkerPool(_render_segment, len(chunks), limit=lambda i: None).run(jobs, take):
            raise KeyboardInterrupt
        if failed:
            raise RenderError(f"a frame worker failed: {failed[0]}")
        listing = path.with_name(f".{path.stem}.parts.txt")
        listing.write_text("".join(f"file '{p.name}'\n" for p in parts))
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-f", "concat", "-safe", "0",
               "-i", str(listing), "-c", "copy", str(path)]  # fmt: skip
        joined = subprocess.run(cmd, capture_output=True, text=True, check=False)
        listing.unlink()
        if joined.returncode != 0:
            raise RenderError(f"joining the video segments failed: {joined.stderr.strip()}")
    finally:
        for p in parts:
            p.unlink(missing_ok=True)


def _load(run_dir: Path) -> tuple[Scenario, dict[str, np.ndarray]]:
    """A finished run folder's resolved scenario and trajectory arrays, or a RenderError saying why not."""
    try:
        run = load_run(run_dir, require=("time", "qpos"))
        return run.scenario(), run.arrays
    except (FileNotFoundError, ValueError) as e:
        old = "'qpos'" in str(e)
        hint = " (written by an hmas-mj older than 0.1 with video; rerun the scenario)" if old else ""
        raise RenderError(f"{e}{hint}") from None


def render_run(
    run_dir: Path,
    out: Path | None = None,
    *,
    camera: str | None = None,
    size: tuple[int, int] | None = None,
    fps: int | None = None,
    follow: str | None = None,
    trail: float | None = None,
    shadows: bool = True,
    progress: Callable[[int, int], None] | None = None,
    **options: Any,
) -> VideoInfo:
    """Re-render a finished run from ``trajectory.npz``; options default to the run's ``[output]``
    (``options``: :func:`render_arrays`'s ``start``, ``end``, ``workers``, ``quality``, ``crf``,
    ``annotate``, ``floor``)."""
    scenario, arrays = _load(run_dir)
    o = scenario.output
    return render_arrays(
        build_scene(scenario),
        arrays,
        out if out is not None else Path(run_dir) / "video.mp4",
        camera=camera or o.camera,
        size=size or o.video_size,
        fps=fps or o.fps,
        follow=follow if follow is not None else o.follow,
        trail=o.trail if trail is None else trail,
        shadows=shadows,
        progress=progress,
        **{
            "quality": o.quality,
            "annotate": o.annotate,
            "floor": o.floor,
            **{k: v for k, v in options.items() if v is not None},
        },  # fmt: skip
    )
