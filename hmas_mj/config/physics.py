"""How much of the real world a run models: the UAV plant (``[plant]``), wind and floor friction
(``[disturbances]``), how the agents sense obstacles and each other (``[sensing]``), and what a run writes
(``[output]``). Each key is declared once with its check, default and doc."""

from __future__ import annotations

from dataclasses import dataclass

from hmas_mj.config.checks import (
    boolean,
    identifier,
    nonneg,
    one_of,
    positive,
    positive_int,
    vector,
)
from hmas_mj.config.fields import key

UAV_PLANTS = ("planar", "rigid")  # plant.uav (docs/plants.md)
CAMERAS = ("overview", "top_down", "follow", "side_by_side")
FLOORS = ("auto", "checker", "plain")  # output.floor
VIDEO_QUALITIES = ("draft", "standard", "paper")  # output.quality (hmas_mj.viz.video.QUALITIES)


@dataclass(frozen=True, kw_only=True)
class PlantConfig:
    """How much of a real vehicle the physics models (``[plant]``; docs/plants.md).

    ``uav = "planar"``: slides and tilt hinges at a fixed altitude (``models/uav.xml``); ``"rigid"``: a free
    rigid body lifted by four rotor actuators (``models/uav_rigid.xml``) that holds its own altitude and
    yaw. The rigid plant's physical numbers (rotor lag, drag) are the model file's unless set here.
    """

    uav: str = key(
        one_of(UAV_PLANTS),
        "planar",
        '"planar": slides and tilt hinges at a fixed altitude (models/uav.xml) | "rigid": a free '
        "body on four rotors with altitude and yaw holds of its own (models/uav_rigid.xml)",
    )
    motor_lag: float | None = key(
        nonneg,
        None,
        "[s] rigid only: the rotors' first-order lag (unset: the model file's 0.02; 0: none)",
    )
    drag: float | None = key(
        nonneg,
        None,
        "[N s/m] rigid only: linear drag on the body's velocity (unset: the model file's)",
    )
    altitude_hold: bool = key(
        boolean,
        True,
        "rigid only; false: the collective thrust stays m g, so a tilted vehicle sinks",
    )
    altitude_gains: tuple[float, float] = key(
        vector(2, nonneg),
        (16.0, 8.0),
        "[1/s^2, 1/s] rigid only: the altitude hold's PD on z - formation.uav_altitude",
    )
    yaw_gains: tuple[float, float] = key(
        vector(2, nonneg),
        (9.0, 6.0),
        "[1/s^2, 1/s] rigid only: the yaw hold's PD about the initial heading 0",
    )


# Keys of [plant] that act on the rigid UAV only: setting one with plant.uav = "planar" is refused.
RIGID_ONLY = ("motor_lag", "drag", "altitude_hold", "altitude_gains", "yaw_gains")


@dataclass(frozen=True, kw_only=True)
class DisturbanceConfig:
    """Wind on the UAVs and the floor's friction (``[disturbances]``, off by default;
    hmas_mj.sim.disturbances)."""

    wind_force: tuple[float, float] = key(
        vector(2),
        (0.0, 0.0),
        "[N] steady wind force on every UAV (world x, y)",
    )
    gust_force: float = key(
        nonneg,
        0.0,
        "[N] RMS per axis of a seeded gust field: gust_modes plane waves in space and time",
    )
    gust_length: float = key(
        positive,
        20.0,
        "[m] typical gust wavelength (UAVs closer than this feel correlated gusts)",
    )
    gust_period: float = key(positive, 5.0, "[s] typical gust period")
    gust_modes: int = key(positive_int, 8, "plane waves in the gust field")
    floor_friction: float | None = key(
        positive,
        None,
        "tyre-floor sliding friction (unset: the model files' 1.0); lower: the UGVs slip",
    )


@dataclass(frozen=True, kw_only=True)
class SensingConfig:
    """How the agents perceive the obstacles and, with ``neighbours = "measured"``, each other
    (``[sensing]``; hmas_mj.sim.obstacle_sensing, docs/sensing.md).

    With ``noise_std = 0`` and ``latency = 0`` (the default) the controllers get each obstacle's scripted
    motion exactly, as the paper assumes; otherwise noisy, delayed positions, within ``range`` of some
    agent, estimated by a Kalman filter whose estimate feeds the barrier rows.
    """

    noise_std: float = key(
        nonneg,
        0.0,
        "[m] per-axis position noise; with noise_std = latency = 0 and no range (the",
    )
    latency: float = key(
        nonneg,
        0.0,
        "default) the controllers get the scripted motion exactly; [s] whole control steps",
    )
    range: float | None = key(
        positive,
        None,
        "[m] an obstacle is measured only within this of some agent (unset: always)",
    )
    filter: str = key(
        one_of(("cv", "ca")),
        "cv",
        'Kalman filter per obstacle: "cv" constant velocity | "ca" constant acceleration',
    )
    process_noise: float = key(
        positive,
        1.0,
        "[m/s^2 (cv) or m/s^3 (ca)] spectral density of the filter's white acceleration/jerk",
    )
    margin_sigmas: float = key(
        nonneg,
        2.0,
        "each obstacle's barrier distance grows by this many sigma of its estimate (0: off)",
    )
    robust: bool = key(
        boolean,
        True,
        "rows and backup gate also take the worst velocity within margin_sigmas sigma",
    )
    accel_bound: float = key(
        nonneg,
        0.0,
        "[m/s^2] unmodelled body acceleration: adds 0.5 a L^2 [m] and a L [m/s] (L: latency)",
    )
    coast_sigma_max: float = key(
        positive,
        1.0,
        "[m] a track nobody measures is dropped once its sigma passes this (no phantom rows)",
    )
    neighbours: str = key(
        one_of(("broadcast", "measured")),
        "broadcast",
        'other agents: "broadcast" their exact state | "measured" like the obstacles (tracked)',
    )

    @property
    def exact(self) -> bool:
        """No noise, no latency, no range: the controllers get the scripted motion and states exactly."""
        return self.noise_std == 0 and self.latency == 0 and self.range is None


@dataclass(frozen=True, kw_only=True)
class OutputConfig:
    """What a run writes beside metrics.json and trajectory.npz (docs: docs/outputs.md)."""

    rrd: bool = key(boolean, True, "DIR/run.rrd, a Rerun recording (open with `rerun DIR/run.rrd`)")
    video: bool = key(
        boolean,
        False,
        "DIR/video.mp4 (or `hmas-mj run --video`; `hmas-mj render DIR` afterwards)",
    )
    video_size: tuple[int, int] = key(
        vector(2, positive_int),
        (1280, 720),
        "[px] width, height (even, for H.264)",
    )
    fps: int = key(positive_int, 30, "[1/s], 1 to 240")
    camera: str = key(
        one_of(CAMERAS),
        "overview",
        '"overview" | "top_down" | "follow" (one agent and the obstacle nearest it) | "side_by_side" '
        "(overview and top-down, each half the width)",
    )
    follow: str | None = key(
        identifier,
        None,
        'the agent the "follow" camera looks at (default: the first agent)',
    )
    trail: float = key(nonneg, 10.0, "[s] of past path drawn behind each agent in the video")
    figures: bool = key(
        boolean,
        True,
        "DIR/figures/*.png and .pdf after the run (`hmas-mj figures DIR` redraws them)",
    )
    annotate: bool = key(
        boolean,
        True,
        "video and stills: the time stamp, the agents' names, a ring of each agent's colour at least 12 px "
        "across around every vehicle, and a small legend, drawn on each frame (`--no-annotate`)",
    )
    floor: str = key(
        one_of(FLOORS),
        "auto",
        'video and stills: "checker" (the arena\'s grid) | "plain" (light grey, for papers) | "auto" '
        '(plain at quality "paper", the grid otherwise)',
    )
    quality: str = key(
        one_of(VIDEO_QUALITIES),
        "standard",
        'video and stills: "draft" (no shadows, no anti-aliasing, crf 28) | "standard" | "paper" '
        "(2x2 supersampling over 8x MSAA, 8192 px shadow map, crf 16)",
    )
