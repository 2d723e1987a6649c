"""Offscreen video: frame count and size, frames that change, `render` replaying trajectory.npz."""

from __future__ import annotations

from pathlib import Path

import mediapy
import numpy as np
import pytest

from conftest import PAPER, ROOT
from hmas_mj.cli.main import main
from hmas_mj.viz.video import RenderError, frame_steps, render_run, use_bundled_ffmpeg

SHORT = ["run.duration=2.0", "run.eval_window=[0.0,2.0]", "output.rrd=false", "output.figures=false"]


@pytest.fixture(scope="module")
def video_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 s run of the head-on obstacle scenario with a small video (10 fps, 160x90)."""
    out = tmp_path_factory.mktemp("video")
    sets = [*SHORT, "output.video_size=[160,90]", "output.fps=10"]
    # No shadows: the replay test below asks for identical frames, and one unexplained mismatch was seen
    # in a full CI run (not reproduced in 30 reruns); the shadow pass is the suspect in software EGL.
    argv = ["run", str(ROOT / "scenarios" / "obstacle_high_speed_headon.toml"), "--out", str(out), "--video"]
    argv.append("--no-shadows")
    assert main([*argv, *(a for s in sets for a in ("--set", s)), "--quiet"]) == 0
    use_bundled_ffmpeg()
    return out


def test_frame_steps_cover_the_run() -> None:
    steps = frame_steps(200, 0.01, 30)  # 2 s of 10 ms steps at 30 fps
    assert len(steps) == 60 and steps[0] == 0 and steps[-1] == 196  # frame 59 shows t = 1.9667 s
    assert np.all(np.diff(steps) > 0)
    assert list(frame_steps(3, 0.01, 30)) == [0]  # a run shorter than a frame still gives one


def test_video_has_the_expected_frames_and_size(video_run: Path) -> None:
    video = mediapy.read_video(video_run / "video.mp4")
    assert video.shape == (20, 90, 160, 3)  # 2 s at 10 fps
    assert video.metadata.fps == pytest.approx(10)
    # The team and the obstacle move: consecutive frames differ, and the last differs from the first.
    diffs = [np.abs(video[i + 1].astype(int) - video[i]).mean() for i in range(len(video) - 1)]
    assert min(diffs) > 0
    assert np.abs(video[-1].astype(int) - video[0]).mean() > 0.2
    assert video.std() > 10  # not a blank frame


def test_render_replays_the_run_from_the_trajectory(video_run: Path, tmp_path: Path) -> None:
    """Same options -> the same frames as the video written during the run (no resimulation)."""
    again = render_run(video_run, tmp_path / "again.mp4", shadows=False)
    assert again.frames == 20
    a, b = mediapy.read_video(video_run / "video.mp4"), mediapy.read_video(tmp_path / "again.mp4")
    assert a.shape == b.shape
    # Usually bit-identical; under heavy load CI has decoded replays off by up to a quarter of one frame's
    # motion (0.17 against 0.68 levels on 2026-12-15, with other EGL renders running beside it; never
    # reproduced alone: the lossy encoder or software EGL). The check that can fail if the replay showed
    # other states: one frame later is a whole frame's motion away, so it must be under half of that.
    replay = np.abs(a.astype(int) - b).mean()
    next_frame = np.abs(a[1:].astype(int) - a[:-1]).mean()
    assert replay <= 0.5 * next_frame, (replay, next_frame)
    other = render_run(video_run, tmp_path / "top.mp4", camera="top_down", size=(128, 72), fps=5)
    top = mediapy.read_video(tmp_path / "top.mp4")
    assert other.frames == 10 and top.shape == (10, 72, 128, 3)
    assert not np.array_equal(top[0], mediapy.resize_video(a[:1], (72, 128))[0])


def test_follow_camera_keeps_its_agent_in_view(video_run: Path, tmp_path: Path) -> None:
    render_run(video_run, tmp_path / "f.mp4", camera="follow", follow="uav1", size=(96, 64), fps=5)
    assert mediapy.read_video(tmp_path / "f.mp4").shape == (10, 64, 96, 3)
    with pytest.raises(RenderError, match="follow: unknown agent 'nobody'"):
        render_run(video_run, tmp_path / "x.mp4", camera="follow", follow="nobody")
    assert not (tmp_path / "x.mp4").exists()
    with pytest.raises(RenderError, match=r"must end in \.mp4"):
        render_run(video_run, tmp_path / "x.avi")
    with pytest.raises(RenderError, match="does not exist"):
        render_run(video_run, tmp_path / "no" / "x.mp4")


def test_render_errors_are_clear(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", str(tmp_path / "missing")]) == 2
    assert "trajectory.npz does not exist; is" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["render", str(tmp_path), "--size", "161x90"])
    assert "must be positive and even" in capsys.readouterr().err


def test_trajectory_without_video_still_renders(tmp_path: Path) -> None:
    """A plain run (video off) keeps what `render` needs: qpos for every step."""
    sets = [*SHORT, "run.duration=0.5", "run.eval_window=[0.0,0.5]"]
    assert (
        main(["run", str(PAPER), "--out", str(tmp_path), "--quiet", *(a for s in sets for a in ("--set", s))])
        == 0
    )
    assert not (tmp_path / "video.mp4").exists()
    with np.load(tmp_path / "trajectory.npz") as f:
        assert f["qpos"].shape[0] == 50
    info = render_run(tmp_path, size=(64, 48), fps=4)
    assert info.path == tmp_path / "video.mp4" and info.frames == 2


def test_view_opens_the_recording_in_the_rerun_viewer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import subprocess
    import sys

    calls = []

    class _Viewer:  # the viewer process, not started
        def __init__(self, argv: list[str], **_: object) -> None:
            calls.append(argv)
            self.pid = -1

        def wait(self, timeout: float | None = None) -> int:
            return 0

        def poll(self) -> int:
            return 0

    monkeypatch.setattr(subprocess, "Popen", _Viewer)
    assert main(["view", str(tmp_path)]) == 2  # no run.rrd there
    assert "no such recording" in capsys.readouterr().err and not calls
    (tmp_path / "run.rrd").write_bytes(b"")
    rrd = str(tmp_path / "run.rrd")
    monkeypatch.setenv("DISPLAY", ":0")
    assert main(["view", str(tmp_path)]) == 0
    assert calls == [[sys.executable, "-m", "rerun", rrd]]
    # No display: the native viewer would fail with a raw windowing error; say to use --web instead.
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["view", str(tmp_path)]) == 2
    assert f"use `hmas-mj view {tmp_path} --web`" in capsys.readouterr().err and len(calls) == 1
    assert main(["view", str(tmp_path), "--web", "--port", "9321"]) == 0
    *cmd, _grpc = calls[-1]  # Rerun's server hosts the viewer's page only: the file comes over HTTP
    assert cmd == [sys.executable, "-m", "rerun", "--serve-web", "--bind", "127.0.0.1",
                   "--web-viewer-port", "9321", "--port"]  # fmt: skip
    from urllib.parse import parse_qs, urlparse

    printed = capsys.readouterr().err.split()
    (page,) = [w for w in printed if w.startswith("http://127.0.0.1:9321/")]
    (file_url,) = parse_qs(urlparse(page).query)["url"]
    assert file_url.startswith("http://127.0.0.1:") and file_url.endswith("/run.rrd")


def _in_frame(scene, arrays: dict, camera: str, size: tuple[int, int], fps: int) -> float:
    """The largest |frame coordinate| (1 = the frame's edge) of any agent over every rendered frame, from
    MuJoCo's own camera frame and frustum (hmas_mj.viz.video.project)."""
    import mujoco

    from hmas_mj.viz.video import frame_team, project

    model = scene.model
    fovy, dt = float(model.vis.global_.fovy), float(arrays["control_dt"])
    framing = frame_team(camera, arrays["positions"], size, fovy, dt)
    before, model.vis.global_.fovy = model.vis.global_.fovy, framing.fovy
    data = mujoco.MjData(model)
    worst = 0.0
    try:
        for k in frame_steps(arrays["positions"].shape[0], float(arrays["control_dt"]), fps):
            model.vis.global_.fovy = framing.fovy_at(k)  # the zoom of that frame
            xy = project(model, data, framing.camera(k), arrays["positions"][k], size[0] / size[1])
            worst = max(worst, float(np.abs(xy).max()))
    finally:
        model.vis.global_.fovy = before
    return worst


@pytest.mark.slow
@pytest.mark.parametrize("camera", ["overview", "top_down"])
def test_the_framed_cameras_keep_every_agent_in_frame_in_every_shipped_scenario(camera: str) -> None:
    """Every agent of both layers stays inside the frame, with a margin, at every frame of each shipped
    scenario's video (short runs; swarm_256 for 0.5 s), projected through MuJoCo's camera."""
    from hmas_mj.analysis.rundir import trajectory_arrays
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        t = 0.5 if path.stem == "swarm_256" else 3.0
        extra = ["encounters.time=[1.0,2.5]"] if path.stem == "encounter_campaign" else []
        over = [f"run.duration={t}", f"run.eval_window=[0.0,{t}]", "output.rrd=false", *extra]
        sc = load_scenario(path, over)
        result = Simulation(sc).run()
        worst = _in_frame(result.scene, trajectory_arrays(result), camera, (1280, 720), 30)
        assert worst <= 0.95, (path.stem, worst)  # the 10 % margin, less the smoothing's slack


def test_the_framing_holds_for_any_team_motion() -> None:
    """The same bound on a team that drifts, spreads and climbs (both layers), checked frame by frame."""
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.scene import build_scene

    scene = build_scene(load_scenario(PAPER, SHORT))
    rng = np.random.default_rng(5)
    T, N = 400, 6
    t = np.arange(T) * 0.01
    drift = np.stack([30 * np.sin(0.5 * t), 20 * np.cos(0.3 * t), np.zeros(T)], axis=1)
    pos = drift[:, None, :] + rng.normal(size=(T, N, 3)) * np.array([8.0, 5.0, 0.1])
    pos[:, :3, 2] += 20.0  # a UAV layer 20 m up
    arrays = {"positions": pos, "control_dt": np.array(0.01)}
    for camera in ("overview", "top_down"):
        for size in ((1280, 720), (720, 1280)):
            assert _in_frame(scene, arrays, camera, size, 25) <= 0.95, (camera, size)


@pytest.mark.slow
def test_frames_rendered_by_two_processes_join_into_the_same_video(video_run: Path, tmp_path: Path) -> None:
    """Two workers each encode a chunk; the join (no re-encoding) has every frame, in order: losslessly
    encoded (crf 0), it decodes to the one-process video exactly. --from/--to keeps that range's frames."""
    opts = {"size": (128, 72), "fps": 30, "shadows": False, "crf": 0}
    one = render_run(video_run, tmp_path / "one.mp4", **opts)
    two = render_run(video_run, tmp_path / "two.mp4", **opts, workers=2)
    a, b = mediapy.read_video(tmp_path / "one.mp4"), mediapy.read_video(tmp_path / "two.mp4")
    assert one.frames == two.frames == a.shape[0] == b.shape[0] >= 60
    # The same pictures in the same order: per frame far less apart than two consecutive frames are (a
    # handful of pixels may differ: Mesa's software rasteriser is not bit-stable across processes).
    apart = np.abs(a.astype(int) - b.astype(int)).mean(axis=(1, 2, 3))
    motion = np.abs(a[1:].astype(int) - a[:-1]).mean(axis=(1, 2, 3)).min()
    assert apart.max() < 0.1 * motion, (apart.max(), motion)
    part = render_run(video_run, tmp_path / "part.mp4", size=(128, 72), fps=30, shadows=False,
                      start=0.5, end=1.5)  # fmt: skip
    assert part.frames == mediapy.read_video(tmp_path / "part.mp4").shape[0] == 31
    with pytest.raises(RenderError, match="no frame between"):
        render_run(video_run, tmp_path / "none.mp4", size=(128, 72), start=50.0)
    assert not list(tmp_path.glob(".*part*")) and not list(tmp_path.glob(".*tmp*"))


def test_a_still_is_the_videos_frame_at_that_time(video_run: Path, tmp_path: Path) -> None:
    """Oracle: the lossless video's frames (same camera, framing and decorations): the still is closest to
    the frame of its own time, within the video's colour conversion."""
    render_run(video_run, tmp_path / "v.mp4", size=(128, 72), fps=10, shadows=False, crf=0)
    video = mediapy.read_video(tmp_path / "v.mp4").astype(int)
    assert main(["still", str(video_run), "--time", "1.2", "--size", "128x72", "--no-shadows",
                 "--out", str(tmp_path / "s.png")]) == 0  # fmt: skip
    still = mediapy.read_image(tmp_path / "s.png").astype(int)
    apart = np.abs(video - still[None]).mean(axis=(1, 2, 3))
    assert still.shape == video.shape[1:] and int(np.argmin(apart)) == 12 and apart[12] < 3.0, apart
    assert main(["still", str(video_run), "--time", "99"]) == 2


def test_decorations_cast_no_shadow(video_run: Path) -> None:
    """MuJoCo casts a shadow from every geom with ``castshadow`` set (mjv_initGeom sets it): the overlay's
    see-through discs, spheres and trails must clear it, or they throw dark shapes on the floor."""
    import mujoco

    from hmas_mj.analysis.rundir import load_run
    from hmas_mj.sim.scene import build_scene
    from hmas_mj.viz.video import _Overlay

    run = load_run(video_run, require=("qpos",))
    scene = build_scene(run.scenario())
    scn = mujoco.MjvScene(scene.model, maxgeom=scene.model.ngeom + 2000)
    scn.ngeom = 3  # three model geoms already in the scene: theirs is MuJoCo's to decide
    for j in range(3):
        scn.geoms[j].castshadow = 1
    _Overlay(scene, run.arrays, trail=1.0).draw(scn, 15)
    assert scn.ngeom > 3 + len(run.arrays["agent_names"])  # discs, references, trails were drawn
    assert [scn.geoms[j].castshadow for j in range(3)] == [1, 1, 1]
    assert not any(scn.geoms[j].castshadow for j in range(3, scn.ngeom))


@pytest.mark.slow
def test_paper_quality_antialiases_the_same_picture(video_run: Path, tmp_path: Path) -> None:
    """``output.quality = "paper"`` (2x2 supersampling over 8x MSAA) is closer to the ideal picture than
    draft (no anti-aliasing) and standard (the model's 4x MSAA). Oracle for the ideal: the same frame
    rendered at 4x the size and averaged down 4x4, the definition of an anti-aliased pixel."""
    from hmas_mj.config.scenario import VIDEO_QUALITIES
    from hmas_mj.viz.video import QUALITIES, render_still

    assert tuple(QUALITIES) == VIDEO_QUALITIES  # the scenario key's options are the renderer's
    w, h = 320, 180
    same = {"shadows": False, "annotate": False, "floor": "checker"}  # one picture: only the sampling differs
    big = render_still(video_run, 1.2, tmp_path / "big.png", size=(4 * w, 4 * h), **same)
    ideal = mediapy.read_image(big).astype(float).reshape(h, 4, w, 4, 3).mean(axis=(1, 3))
    error = {}
    for q in VIDEO_QUALITIES:
        path = render_still(video_run, 1.2, tmp_path / f"{q}.png", size=(w, h), quality=q, **same)
        frame = mediapy.read_image(path).astype(float)
        assert frame.shape == (h, w, 3)
        error[q] = float(np.abs(frame - ideal).mean())
    assert error["paper"] < error["standard"] < error["draft"], error
    # "paper" draws the plain floor unless told otherwise; the others the arena's grid
    shots = {f: mediapy.read_image(render_still(video_run, 1.2, tmp_path / f"{f}.png", size=(w, h),
                                                quality="paper", floor=f, annotate=False))
             for f in ("auto", "plain", "checker")}  # fmt: skip
    assert (shots["auto"] == shots["plain"]).all() and (shots["auto"] != shots["checker"]).any()
    with pytest.raises(RenderError, match="quality: 'best' is not one of draft, standard, paper"):
        render_still(video_run, 1.2, tmp_path / "x.png", size=(w, h), quality="best")


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["obstacle_low_speed_crossing", "obstacle_medium_speed_cutin", "obstacle_high_speed_headon"]
)
def test_frames_at_the_closest_approach_show_every_agent_whole_and_legible(name: str, tmp_path: Path) -> None:
    """Issue 38's framing test, at each obstacle scenario's closest approach (from the run's own
    distances), 1280x720: overview and top-down show every agent ringed at least 12 px wide, its label,
    the time stamp and the legend, all inside the frame, and every safety disc and open threat ring whole
    (their edges projected through the camera MuJoCo rendered with); the follow camera shows its agent
    and the obstacle nearest it. The annotations are drawn: the frame differs from the plain one there."""
    from hmas_mj.viz.annotate import MIN_MARK, project_pixels
    from hmas_mj.viz.figures import distance_margins
    from hmas_mj.viz.video import _Overlay, still_frame

    run = tmp_path / "run"
    path = ROOT / "scenarios" / f"{name}.toml"
    args = ["run", str(path), "--out", str(run), "--quiet", "--set", "run.duration=60", "--set",
            "run.eval_window=[0.0,60.0]", "--set", "output.figures=false",
            "--set", "output.rrd=false"]  # fmt: skip
    assert main(args) == 0
    with np.load(run / "trajectory.npz") as tr:
        arrays = dict(tr)
    _, obstacle = distance_margins(arrays)
    k = int(np.nanargmin(np.nanmin(obstacle, axis=1)))
    at = float(arrays["time"][k])
    names = [str(n) for n in arrays["agent_names"]]
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.scene import build_scene

    scene = build_scene(load_scenario(run / "config.toml"))
    overlay = _Overlay(scene, arrays, 0.0)
    for camera in ("overview", "top_down", "follow"):
        frame, (marks,) = still_frame(run, at, camera=camera, size=(1280, 720), quality="draft")
        plain, none = still_frame(run, at, camera=camera, size=(1280, 720), quality="draft", annotate=False)
        assert none == [] and frame.shape == plain.shape == (720, 1280, 3)
        w, h = marks.size

        def inside(box: tuple[float, float, float, float], w: int = w, h: int = h) -> bool:
            return 0 <= box[0] <= box[2] <= w and 0 <= box[1] <= box[3] <= h

        x0, y0, x1, y1 = (int(v) for v in marks.time_box)
        assert inside(marks.time_box) and (frame[y0:y1, x0:x1] != plain[y0:y1, x0:x1]).any(), camera
        assert marks.legend_box is not None and inside(marks.legend_box)
        shown = np.isfinite(marks.radii)
        who = range(len(names)) if camera != "follow" else [0]  # follow: output.follow, the first agent
        for i in who:
            assert shown[i], (camera, names[i], "off the frame")
            c, r = marks.centres[i], marks.radii[i]
            assert 2 * r >= MIN_MARK and r <= c[0] <= w - r and r <= c[1] <= h - r, (camera, names[i], c, r)
        assert len(marks.labels) == int(shown.sum()) and all(inside(b) for b in marks.labels)
        if camera == "follow":
            o = int(
                np.argmin(np.linalg.norm(arrays["obstacle_positions"][k] - arrays["positions"][k, 0], axis=1))
            )
            (c,), _, ahead = project_pixels(
                marks.camera, arrays["obstacle_positions"][k, o : o + 1], [0.0], (w, h)
            )
            assert ahead and 0 <= c[0] <= w and 0 <= c[1] <= h, (name, "the threat is off the follow frame")
            continue
        theta = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=1)
        for i in range(len(names)):
            radius = overlay.disc_radius[i]
            if arrays["threat_open"][k, i] and overlay.threat_radius[i] > 0:
                radius = max(radius, overlay.threat_radius[i])
            base = arrays["positions"][k, i] * [1, 1, 0] + [0, 0, max(arrays["positions"][k, i, 2], 0.02)]
            edge, _, _ = project_pixels(marks.camera, base + radius * ring, np.zeros(16), (w, h))
            assert (edge >= -1).all() and (edge[:, 0] <= w + 1).all() and (edge[:, 1] <= h + 1).all(), (
                camera, names[i], "a disc or threat ring is cut at the edge")  # fmt: skip
