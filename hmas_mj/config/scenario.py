"""Scenario files: TOML -> validated, frozen configuration.

A scenario file is read with :mod:`tomllib`, optionally patched by ``--set dotted.key=value`` overrides,
checked key by key against the schema below and turned into frozen dataclasses. Every problem is reported
as a :class:`ScenarioError` naming the file, the key path and what is allowed, before anything runs.

Units are SI throughout: lengths [m], times [s], angles [rad], rates [rad/s].
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from hmas_mj.control.dynamics import reference_track
from hmas_mj.errors import ScenarioError

AGENT_KINDS = ("uav", "ugv")
UGV_DRIVES = ("diff", "holonomic")
OBSTACLE_LAYERS = ("air", "ground", "both")
MOTION_KINDS = ("static", "line", "waypoints", "circle", "encounter")
ENCOUNTER_MASKS = ("open", "closed", "any")
CONTROLLER_KINDS = ("qp", "nominal")
OBJECTIVES = ("paper", "filter")
# (w1, w2) that controller.weights = "auto" picks per objective. The paper's w2 = 1e3 is for its own
# objective, where the CLF slack is the only push toward the formation; under "filter" the tracker's
# input carries that push, and w2 = 1e3 makes the QP chatter while a barrier blocks the CLF (see
# docs/physical_layer.md, "Chatter while a barrier blocks the CLF").
AUTO_WEIGHTS = {"paper": (1.0, 1000.0), "filter": (1.0, 10.0)}
PRIVACY_SCHEMES = ("none", "ipp", "periodic", "vanishing", "permanent", "noise", "modal", "dp")
# hmas_mj.cyber.eavesdroppers (and hmas_mj.cyber.inversion)
ATTACKERS = ("naive", "gap", "model_fit", "shape_fit", "colluding", "inversion")
CAMERAS = ("overview", "top_down", "follow")
VIDEO_QUALITIES = ("draft", "standard", "paper")  # output.quality (hmas_mj.viz.video.QUALITIES)
OBSERVER_KINDS = ("distributed", "true_leader")
UAV_PLANTS = ("planar", "rigid")  # plant.uav (docs/plants.md)
LEADER = "leader"
COMMS_AUTH = ("none", "aes_gcm")
ATTACK_KINDS = ("inject", "replay", "jam")

# Relative tolerance for "control_dt is a whole multiple of physics_dt".
_DT_RTOL = 1e-9


# --------------------------------------------------------------------------------------------------
# Frozen configuration objects.


@dataclass(frozen=True)
class RunConfig:
    """Timing and bookkeeping. ``eval_window`` is the [t0, t1] [s] interval the metrics average over."""

    name: str
    duration: float
    physics_dt: float
    control_dt: float
    seed: int
    eval_window: tuple[float, float]

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_dt / self.physics_dt)

    @property
    def n_steps(self) -> int:
        """Control steps in the run."""
        return round(self.duration / self.control_dt)


@dataclass(frozen=True)
class LeaderConfig:
    """Virtual leader on a circle: x = b sin(w t), y = b cos(w t); state (x, y, x', y')."""

    radius: float
    omega: float
    initial_state: tuple[float, float, float, float]


@dataclass(frozen=True)
class FormationConfig:
    """Time-varying formation f_i = b^f (sin(w^f t + phase_i), cos(w^f t + phase_i)) [m]."""

    radius: float
    omega: float
    uav_altitude: float


@dataclass(frozen=True)
class AgentConfig:
    """One follower. ``input_limit`` bounds |u|_inf (UAV: normalised torque; UGV: point acceleration)."""

    name: str
    kind: str
    phase: float
    initial_position: tuple[float, float]
    input_limit: float
    drive: str | None
    initial_heading: float | None
    formation_radius: float | None = None  # [m] this agent's ring (None: formation.radius)
    # Physical parameters of this vehicle, written into its MJCF when the scene is composed (None: the model
    # file's; docs/plants.md, "Heterogeneous teams").
    mass: float | None = None  # [kg] total
    inertia: tuple[float, float, float] | None = None  # [kg m^2] UAV body about x, y, z
    arm_length: float | None = None  # [m] UAV: centre to rotor (scales the rotor layout and k_m L)
    rotor_limit: float | None = None  # [N] UAV: each rotor's largest thrust
    wheel_radius: float | None = None  # [m] diff-drive UGV
    track: float | None = None  # [m] diff-drive UGV: wheel separation
    wheel_torque_limit: float | None = None  # [N m] diff-drive UGV: each wheel motor's limit


@dataclass(frozen=True)
class GraphConfig:
    """Directed communication edges (sender, receiver); the leader is ``"leader"``."""

    edges: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class MotionConfig:
    """Scripted obstacle motion; which fields are used depends on ``kind`` (see README)."""

    kind: str
    position: tuple[float, float] | None = None
    start: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None
    points: tuple[tuple[float, float], ...] | None = None
    speed: float | None = None
    loop: bool = False
    center: tuple[float, float] | None = None
    radius: float | None = None
    omega: float | None = None
    phase: float = 0.0
    # encounter: a straight line set by its closest approach to an agent's reference (start and velocity
    # above are then computed from these; see README, "Obstacles")
    target: str | None = None
    angle: float | None = None  # [deg] heading relative to the target's reference velocity; 180 = head-on
    miss: float | None = None  # [m] signed miss distance, positive on the left of the relative velocity
    time: float | None = None  # [s] time of closest approach


@dataclass(frozen=True)
class ObstacleConfig:
    """A moving obstacle of radius [m] in a layer ("air", "ground" or "both")."""

    name: str
    layer: str
    radius: float
    motion: MotionConfig
    start_inside: bool = False  # allowed to start inside an agent's required distance (fallback studies)


@dataclass(frozen=True)
class ControllerConfig:
    """Controller settings (README, "Scenario format", says what each key does).

    ``kind = "qp"`` is the CLF-ECBF QP controller (44); ``kind = "nominal"`` the output-regulation tracker
    alone (no QP, no barriers: the "unfiltered" baseline). ``safe_distance_agents`` is the centre-to-centre
    distance D_ij [m] required between same-layer agents (raised to the sum of the two bodies' extents
    where that is larger); ``obstacle_margin`` is the clearance [m] required between an agent's body and
    an obstacle's surface. ECBF poles are the positive p_k of real Hurwitz poles -p_k.
    """

    kind: str
    lqr_state_weight: float
    lqr_input_weight: float
    objective: str
    weights: tuple[float, float]  # (w1, w2); "auto" in the file resolves to AUTO_WEIGHTS[objective]
    clf_rate: float | str
    clf_observer_term: str  # "iss": the observer's correction is a disturbance the CLF row tolerates; "cancel"
    ecbf_poles_uav: tuple[float, float, float, float]
    ecbf_poles_ugv: tuple[float, float]
    ecbf_poles_uav_obstacle: tuple[float, float, float, float]
    ecbf_poles_ugv_obstacle: tuple[float, float]
    safe_distance_agents: float
    obstacle_margin: float
    sensing_radius: float
    barrier_buffer: float  # [m] added to every safe distance inside the barrier rows (not in the metrics)
    ugv_barrier: str  # "braking": braking-distance rows from the limits; "squared": |dp|^2 - D^2; "cone"
    braking_gain: float  # [1/s] gamma of the braking-distance barrier's row h_b' >= -gamma h_b
    cone_horizon: float  # [s] T of the collision-cone barrier's (|dp|^2 - D^2) / T term (0: none)
    ecbf_repole: str  # "off" | "obstacles": UAV obstacle rows with psi_k < 0 get a faster pole that step
    uav_pair_share: str  # "limits" (u_max ratio) | "headroom" (acceleration left before the tilt box)
    braking_share: float  # the share of each agent's limit the braking-distance barrier counts on
    barrier_limits: str  # "platform": barriers assume what the platform applies; "scenario": input_limit
    give_way_distance: float  # [m] an agent this close to an obstacle's safe distance hands its pair shares on
    ecbf_poles_from_psi: bool  # UAV rows: per-row poles from the psi condition at entry (errata 17)
    wheel_torque_rows: bool  # diff-drive UGVs: the QP keeps the wheel torques within their limits (4 rows)
    yaw_rate_max: float  # [rad/s] diff-drive UGVs: the QP keeps |yaw rate| under this (0: no limit)
    yaw_rate_reverse_speed: float  # [m/s] reversing: yaw limit yaw_rate_max / (1 + |v| / this); 0: off
    max_barrier_rows: int  # barrier rows an agent's QP holds; beyond, the largest h are left out
    anti_windup: bool
    error_clamp: float  # [m] the position error the tracker's feedback sees is clamped to this (0: off)
    tilt_limit: bool
    tilt_max: float
    tilt_gains: tuple[float, float]
    fallback: bool
    fallback_pair_share: float  # a pair row's share of the fallback's slack (obstacle, platform rows: 1)
    head_on: bool
    head_on_margin: float
    head_on_rate: float
    head_on_max: float
    head_on_horizon: float
    head_on_angle: float  # [deg] act only on obstacles within this of head-on (or nearly still in the path)
    qp_tolerance: float
    qp_fast_path: bool
    qp_active_sets: int  # active sets of up to this many rows solved exactly before ProxSuite (0: none)
    # [s] UAV rows: time constant of the unmodelled-acceleration filter; "auto": 0.1, or 0.05 where the
    # scenario declares gusts (hmas_mj.control.barrier_assembly.disturbance_settings)
    disturbance_observer: float | str = "auto"
    disturbance_rate: bool | str = "auto"  # UAV rows: the estimate's rate enters their jerk ("auto": with gusts)
    input_rate_weight: float = 0.0  # rho of rho |u - u_prev|^2 in the QP's objective (0: none; see qp.py)
    backup_gate: str = "always"  # diff UGVs ("reversing", "off"): QP input only while a backup stays clear
    backup_horizon: float = 4.0  # [s] how far ahead the backups are simulated
    backup_step: float = 0.05  # [s] their integration step
    backup_margin: float = 0.05  # [m] clearance beyond the required distance a backup must keep
    backup_speed: float = 1.5  # [m/s] the speed a backup drives off at
    backup_dash_speed: float = 0.0  # [m/s] > 0: the headings again at this speed where none at backup_speed is clear
    backup_headings: int = 12  # the drive-off headings, evenly spaced
    backup_pairs: str = "never"  # "infeasible": neighbours decide the gate too where the QP was softened


@dataclass(frozen=True)
class ObserverConfig:
    """Leader observer: ``distributed`` is (10) over the comms channel; ``true_leader`` hands every agent
    the exact leader state (no communication). Initial estimates: the leader's state plus Gaussian errors
    of ``initial_error_std`` [m, m/s] (position, velocity parts), from the run's seeded generator."""

    kind: str
    gain: float
    initial_error_std: tuple[float, float]


@dataclass(frozen=True)
class CommsConfig:
    """Channel: Bernoulli loss rates per link and control step, receiver clock offset [s], and the
    messages' authentication (``"aes_gcm"``: sealed with a group key; hmas_mj.cyber.link_security)."""

    loss_leader: float
    loss_follower: float
    clock_offset: float
    hold: str
    auth: str = "none"


@dataclass(frozen=True)
class AttackConfig:
    """An active attack on one graph edge ``link`` = (sender, receiver) over [start, stop) [s]
    (hmas_mj.cyber.link_security): ``inject`` adds ``offset`` [m] to the message's position, ``replay``
    re-sends the edge's packet of ``delay`` [s] earlier, ``jam`` loses the genuine one with probability
    ``loss``."""

    kind: str
    link: tuple[str, str]
    start: float
    stop: float
    offset: tuple[float, float] = (0.0, 0.0)
    delay: float = 10.0
    loss: float = 1.0


@dataclass(frozen=True)
class PrivacyConfig:
    """Message masking (used by the privacy layer); see README for each key."""

    scheme: str
    amplitude: tuple[float, float]
    sharpness: float
    period: float
    window: float
    threat_threshold: float
    threat_window: float
    eavesdrop: str | None
    scales: tuple[float, ...] | None
    decay: float
    noise_std: tuple[float, float]
    threat_directions: str
    threat_shape: str  # "zero_mean": bump (6) times (1 - c x^2), no integral or first moment; "bump": (6)
    tapped: tuple[str, ...] = ()  # agents whose outgoing links the eavesdroppers tap, each in turn
    attackers: tuple[str, ...] = ()  # the eavesdroppers run on each tapped agent (hmas_mj.cyber.eavesdroppers)
    colluding_links: int = 3  # links the colluding eavesdropper taps
    preset: str = "paper"  # "paper": the calibrated constants of errata 20 | "keyed": drawn from `key`
    key: int = 0  # seed of the keyed mask parameters and of the modal scheme's pads
    scale_spread: float = 0.2  # keyed scales c_j ~ U[1 - spread, 1 + spread]
    segment: float = 10.0  # [s] the modal scheme's pad length
    blend: float = 2.0  # [s] the modal scheme's smooth change from one pad to the next
    dp_epsilon: float = 1.0  # the dp scheme's privacy budget over the run
    dp_delta: float = 1e-5
    dp_sensitivity: float = 0.5  # [m] how far two adjacent initial estimates may differ (docs/privacy.md)
    dp_decay: float = 1.0  # [1/s] the dp noise's decay rate
    threat_rows: str = "obstacles"  # the rows whose h opens a threat window | "all": pairs too (as printed)


@dataclass(frozen=True)
class OutputConfig:
    """What a run writes beside metrics.json and trajectory.npz."""

    rrd: bool
    video: bool
    video_size: tuple[int, int]
    fps: int
    camera: str
    follow: str | None  # the agent the "follow" camera tracks (None: the first agent)
    trail: float  # [s] of past path drawn behind each agent in videos
    figures: bool  # DIR/figures/*.png and .pdf after `hmas-mj run`
    quality: str = "standard"  # video and stills: "draft", "standard" or "paper" (viz/video.py QUALITIES)


@dataclass(frozen=True)
class PlantConfig:
    """How much of a real vehicle the physics models (``[plant]``; docs/plants.md).

    ``uav = "planar"``: slides and tilt hinges at a fixed altitude (``models/uav.xml``); ``"rigid"``: a free
    rigid body lifted by four rotor actuators (``models/uav_rigid.xml``) that holds its own altitude and
    yaw. The rigid plant's physical numbers (rotor lag, drag) are the model file's unless set here.
    """

    uav: str = "planar"
    motor_lag: float | None = None  # [s] rotors' first-order time constant (0: none; None: the model's)
    drag: float | None = None  # [N s/m] linear drag on the rigid body's velocity (None: the model's)
    altitude_hold: bool = True  # False: the collective thrust stays m g (no feedback, no tilt compensation)
    altitude_gains: tuple[float, float] = (16.0, 8.0)  # [1/s^2, 1/s] of the altitude hold
    yaw_gains: tuple[float, float] = (9.0, 6.0)  # [1/s^2, 1/s] of the yaw hold (about the initial yaw 0)


@dataclass(frozen=True)
class DisturbanceConfig:
    """Wind on the UAVs and the floor's friction (``[disturbances]``, off by default; hmas_mj.sim.disturbances)."""

    wind_force: tuple[float, float] = (0.0, 0.0)  # [N] steady wind force on every UAV
    gust_force: float = 0.0  # [N] RMS per axis of the gusts (0: none)
    gust_length: float = 20.0  # [m] typical gust wavelength
    gust_period: float = 5.0  # [s] typical gust period
    gust_modes: int = 8  # plane waves in the gust field
    floor_friction: float | None = None  # tyre-floor sliding friction (None: the model files' 1.0)


@dataclass(frozen=True)
class SensingConfig:
    """How the agents perceive the obstacles and, with ``neighbours = "measured"``, each other
    (``[sensing]``; hmas_mj.sim.obstacle_sensing, docs/sensing.md).

    With ``noise_std = 0`` and ``latency = 0`` (the default) the controllers get each obstacle's scripted
    motion exactly, as the paper assumes; otherwise noisy, delayed positions, within ``range`` of some
    agent, estimated by a Kalman filter whose estimate feeds the barrier rows.
    """

    noise_std: float = 0.0  # [m] position measurement noise per axis
    latency: float = 0.0  # [s] age of a measurement when it reaches the controllers (whole control steps)
    range: float | None = None  # [m] an obstacle is measured only within this of some agent (None: always)
    filter: str = "cv"  # "cv": constant velocity; "ca": constant acceleration
    process_noise: float = 1.0  # [m/s^2 (cv) or m/s^3 (ca)] spectral density of the white acceleration/jerk
    margin_sigmas: float = 2.0  # the barrier distance grows by this many sigma of the position estimate
    # the rows and the backup gate assume the worst body velocity within margin_sigmas sigma of the estimate
    # (closing along the line of sight), not only the worst position (docs/sensing.md, "Robust margins")
    robust: bool = True
    # [m/s^2] what the tracked bodies may accelerate beyond the filter's model: over the latency they may
    # move 0.5 a L^2 and speed up a L more than predicted (both added to the margins)
    accel_bound: float = 0.0
    # [m] a track no agent measures any more is dropped once its position sigma passes this (no row for it
    # until it is measured again), instead of coasting with a growing inflation
    coast_sigma_max: float = 1.0
    # "broadcast": neighbouring agents send their own state over the local link (exact); "measured":
    # they are sensed like the obstacles (same noise, latency, range and filter)
    neighbours: str = "broadcast"

    @property
    def exact(self) -> bool:
        """No noise, no latency, no range: the controllers get the scripted motion and states exactly."""
        return self.noise_std == 0 and self.latency == 0 and self.range is None


# Keys of [plant] that act on the rigid UAV only: setting one with plant.uav = "planar" is refused.
RIGID_ONLY = ("motor_lag", "drag", "altitude_hold", "altitude_gains", "yaw_gains")


@dataclass(frozen=True)
class Scenario:
    """A whole validated scenario. ``source`` is the file it came from (for messages only)."""

    run: RunConfig
    leader: LeaderConfig
    formation: FormationConfig
    agents: tuple[AgentConfig, ...]
    graph: GraphConfig
    obstacles: tuple[ObstacleConfig, ...]
    controller: ControllerConfig
    observer: ObserverConfig
    comms: CommsConfig
    privacy: PrivacyConfig
    output: OutputConfig
    plant: PlantConfig = field(default_factory=PlantConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    attacks: tuple[AttackConfig, ...] = ()
    source: str = field(default="<memory>", compare=False)
    # What loading decided on the user's behalf (e.g. an eval_window following a shortened run), to tell.
    notes: tuple[str, ...] = field(default=(), compare=False)
    # The --set overrides it was loaded with (for the recording's name; config.toml holds their result).
    overrides: tuple[str, ...] = field(default=(), compare=False)

    @property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    def formation_radius(self, agent: AgentConfig) -> float:
        """[m] the radius of the agent's ring: its own ``formation_radius``, else ``formation.radius``."""
        return self.formation.radius if agent.formation_radius is None else agent.formation_radius

    def to_dict(self) -> dict[str, Any]:
        """The fully resolved scenario as plain TOML-ready data (``None`` entries left out)."""
        data = dataclasses.asdict(self)
        data.pop("source")
        data.pop("notes")
        data.pop("overrides")
        for obs in data[
            "obstacles"
        ]:  # only the keys of the motion's kind (defaults of others would be unknown)
            obs["motion"] = {k: v for k, v in obs["motion"].items() if k in _MOTION[obs["motion"]["kind"]]}
        return _drop_none(data)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_drop_none(v) for v in value]
    return value


# --------------------------------------------------------------------------------------------------
# Field checkers. Each takes (value, key path) and returns the converted value or raises _CheckError.


class _CheckError(Exception):
    """A value failed its check; ``args[0]`` says what is allowed."""


Check = Callable[[Any], Any]


# Every number of a scenario is a physical quantity, a gain or a tolerance of this testbed: none needs a
# magnitude beyond 1e9 or a positive value under 1e-9, and such values (1e300, 1e-300) overflow the design
# or the solver instead of meaning anything.
_MAX_MAGNITUDE = 1e9
_MIN_POSITIVE = 1e-9
_MAX_STEPS = 2_000_000  # control steps per run (5.6 h at 100 Hz): the trajectory is kept in memory


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _CheckError(f"expected a number, got {_show(v)}")
    if not math.isfinite(v):
        raise _CheckError(f"expected a finite number, got {v}")
    if abs(v) > _MAX_MAGNITUDE:
        raise _CheckError(f"expected a number of magnitude at most {_MAX_MAGNITUDE:g}, got {_show(v)}")
    return float(v)


def _positive(v: Any) -> float:
    x = _number(v)
    if x <= 0:
        raise _CheckError(f"expected a positive number, got {_show(v)}")
    if x < _MIN_POSITIVE:
        raise _CheckError(f"expected a positive number of at least {_MIN_POSITIVE:g}, got {_show(v)}")
    return x


def _integer(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _CheckError(f"expected an integer, got {_show(v)}")
    return v


def _within(convert: Callable[[Any], Any], ok: Callable[[Any], bool], expected: str) -> Callable[[Any], Any]:
    """A checker: ``convert`` the value, then refuse it unless ``ok``, saying what was ``expected``."""

    def check(v: Any) -> Any:
        x = convert(v)
        if not ok(x):
            raise _CheckError(f"expected {expected}, got {_show(v)}")
        return x

    return check


_nonneg = _within(_number, lambda x: x >= 0, "a number >= 0")
_probability = _within(_number, lambda x: 0.0 <= x < 1.0, "a probability in [0, 1)")
def _link(v: Any) -> tuple[str, str]:
    if not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, str) for x in v):
        raise _CheckError(f'expected [sender, receiver], two names as in ["leader", "uav1"], got {_show(v)}')
    return (v[0], v[1])


_positive_probability = _within(_number, lambda x: 0.0 < x <= 1.0, "a probability in (0, 1]")
_angle_deg = _within(_number, lambda x: 0.0 <= x <= 180.0, "an angle in [0, 180] degrees")
_nonneg_int = _within(_integer, lambda x: x >= 0, "an integer >= 0")
_positive_int = _within(_integer, lambda x: x > 0, "a positive integer")


def _auto_or(check: Check, what: str) -> Check:
    """``check``, or the string "auto" (resolved later by whoever reads the key)."""

    def wrapped(v: Any) -> Any:
        if v == "auto":
            return v
        try:
            return check(v)
        except _CheckError:
            raise _CheckError(f'expected "auto" or {what}, got {_show(v)}') from None

    return wrapped


def _scale_list(v: Any) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise _CheckError(
            f"expected a list of positive numbers (leader first, then each agent), got {_show(v)}"
        )
    return tuple(_positive(x) for x in v)


def _boolean(v: Any) -> bool:
    if not isinstance(v, bool):
        raise _CheckError(f"expected true or false, got {_show(v)}")
    return v


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise _CheckError(f"expected a string, got {_show(v)}")
    return v


def _name(v: Any) -> str:
    s = _string(v)
    if not s or not all(c.isalnum() or c in "_-" for c in s):
        raise _CheckError(f"expected a name of letters, digits, '_' or '-', got {_show(v)}")
    return s


def _fraction_below_one(v: Any) -> float:
    x = _nonneg(v)
    if x >= 1.0:
        raise _CheckError(f"expected a number in [0, 1), got {_show(v)}")
    return x


def _name_list(v: Any) -> tuple[str, ...]:
    if not isinstance(v, list):
        raise _CheckError(f"expected a list of names, got {_show(v)}")
    out = tuple(_name(x) for x in v)
    if len(set(out)) < len(out):
        raise _CheckError(f"expected distinct names, got {_show(v)}")
    return out


_IMPORT_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*$")


def _builtin_or_import(options: Sequence[str]) -> Check:
    """A built-in name, or a plug-in's import path ``package.module:Name`` (imported when the run is
    built)."""

    def check(v: Any) -> str:
        if v in options or (isinstance(v, str) and _IMPORT_PATH.match(v)):
            return v
        raise _CheckError(
            f"expected one of {', '.join(repr(o) for o in options)} or an import path "
            f"'package.module:Name', got {_show(v)}"
        )

    return check


def _one_of(options: Sequence[str]) -> Check:
    def check(v: Any) -> str:
        if v not in options:
            raise _CheckError(f"expected one of {', '.join(repr(o) for o in options)}, got {_show(v)}")
        return v

    return check


def _vector(n: int, item: Check = _number) -> Check:
    def check(v: Any) -> tuple:
        if not isinstance(v, list) or len(v) != n:
            raise _CheckError(f"expected a list of {n} numbers, got {_show(v)}")
        try:
            return tuple(item(x) for x in v)
        except _CheckError as e:
            raise _CheckError(f"in {_show(v)}: {e.args[0]}") from None

    return check


def _options_list(options: Sequence[str], plugins: bool = False) -> Check:
    """A non-empty list of distinct values from ``options`` (or, with ``plugins``, import paths)."""

    def allowed(x: Any) -> bool:
        return x in options or (plugins and isinstance(x, str) and bool(_IMPORT_PATH.match(x)))

    def check(v: Any) -> tuple[str, ...]:
        if not isinstance(v, list) or not v or not all(allowed(x) for x in v) or len(set(v)) < len(v):
            extra = " or import paths 'package.module:Name'" if plugins else ""
            raise _CheckError(
                f"expected a non-empty list of distinct values from {', '.join(repr(o) for o in options)}"
                f"{extra}, got {_show(v)}"
            )
        return tuple(v)

    return check


def _point_list(v: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list) or len(v) < 2:
        raise _CheckError(f"expected a list of at least two [x, y] points, got {_show(v)}")
    return tuple(_vector(2)(p) for p in v)


def _show(v: Any) -> str:
    text = repr(v) if not isinstance(v, str) else f"'{v}'"
    return text if len(text) < 80 else text[:77] + "..."


_REQUIRED = object()


@dataclass(frozen=True)
class _Field:
    check: Check
    default: Any = _REQUIRED


def _section(raw: Any, path: str, fields: Mapping[str, _Field]) -> dict[str, Any]:
    """Validate one table against its fields: unknown keys, missing keys and bad values raise."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: expected a table, got {_show(raw)}")
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ScenarioError(f"{_join(path, unknown[0])}: unknown key; allowed keys are {', '.join(fields)}")
    out: dict[str, Any] = {}
    for key, spec in fields.items():
        where = _join(path, key)
        if key not in raw:
            if spec.default is _REQUIRED:
                raise ScenarioError(f"{where}: missing required key")
            out[key] = spec.default
            continue
        try:
            out[key] = spec.check(raw[key])
        except _CheckError as e:
            raise ScenarioError(f"{where}: {e.args[0]}") from None
    return out


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


# --------------------------------------------------------------------------------------------------
# The schema. Defaults reproduce the paper's Section V where the paper gives a value.

_TOP_LEVEL = (
    "run",
    "leader",
    "formation",
    "agents",
    "graph",
    "obstacles",
    "controller",
    "observer",
    "comms",
    "privacy",
    "output",
    "plant",
    "disturbances",
    "sensing",
    "encounters",
    "attacks",
)

_RUN = {
    "name": _Field(_string, "scenario"),
    "duration": _Field(_positive, 100.0),
    "physics_dt": _Field(_positive, 0.002),
    "control_dt": _Field(_positive, 0.01),
    "seed": _Field(_nonneg_int, 0),
    "eval_window": _Field(_vector(2, _nonneg), None),
}
_LEADER = {
    "radius": _Field(_positive, 10.0),
    "omega": _Field(_positive, 0.07),
    "initial_state": _Field(_vector(4), None),
}
_FORMATION = {
    "radius": _Field(_nonneg, 3.5),
    "omega": _Field(_positive, 0.07),
    "uav_altitude": _Field(_positive, 20.0),
}
_AGENT = {
    "name": _Field(_name),
    "kind": _Field(_one_of(AGENT_KINDS)),
    "phase": _Field(_number, 0.0),
    "initial_position": _Field(_vector(2)),
    "input_limit": _Field(_positive, 15.0),
    "drive": _Field(_one_of(UGV_DRIVES), None),
    "initial_heading": _Field(_number, None),
    "formation_radius": _Field(_nonneg, None),
    "mass": _Field(_positive, None),
    "inertia": _Field(_vector(3, _positive), None),
    "arm_length": _Field(_positive, None),
    "rotor_limit": _Field(_positive, None),
    "wheel_radius": _Field(_positive, None),
    "track": _Field(_positive, None),
    "wheel_torque_limit": _Field(_positive, None),
}
# Which vehicles each physical key applies to (kind or drive).
_VEHICLE_KEYS = {
    "inertia": ("uav",), "arm_length": ("uav",), "rotor_limit": ("uav",),
    "wheel_radius": ("diff",), "track": ("diff",), "wheel_torque_limit": ("diff",),
}  # fmt: skip
_GRAPH = {"edges": _Field(lambda v: v)}
_OBSTACLE = {
    "name": _Field(_name),
    "layer": _Field(_one_of(OBSTACLE_LAYERS)),
    "radius": _Field(_positive),
    "motion": _Field(lambda v: v),
    "start_inside": _Field(_boolean, False),
}
_MOTION: dict[str, dict[str, _Field]] = {
    "static": {"kind": _Field(_string), "position": _Field(_vector(2))},
    "line": {"kind": _Field(_string), "start": _Field(_vector(2)), "velocity": _Field(_vector(2))},
    "waypoints": {
        "kind": _Field(_string),
        "points": _Field(_point_list),
        "speed": _Field(_positive),
        "loop": _Field(_boolean, False),
    },
    "circle": {
        "kind": _Field(_string),
        "center": _Field(_vector(2)),
        "radius": _Field(_positive),
        "omega": _Field(_number),
        "phase": _Field(_number, 0.0),
    },
    "encounter": {
        "kind": _Field(_string),
        "target": _Field(_name),
        "speed": _Field(_positive),
        "angle": _Field(_number),
        "miss": _Field(_number, 0.0),
        "time": _Field(_nonneg),
    },
}
_CONTROLLER = {
    "kind": _Field(_builtin_or_import(CONTROLLER_KINDS), "qp"),
    "lqr_state_weight": _Field(_positive, 1.0),
    "lqr_input_weight": _Field(_positive, 40.0),
    "objective": _Field(_one_of(OBJECTIVES), "filter"),
    "weights": _Field(_auto_or(_vector(2, _positive), "a list of 2 positive numbers"), "auto"),
    "input_rate_weight": _Field(_nonneg, 0.0),
    "disturbance_observer": _Field(_auto_or(_nonneg, "a number >= 0 [s]"), "auto"),
    "disturbance_rate": _Field(_auto_or(_boolean, "true or false"), "auto"),
    "clf_rate": _Field(_auto_or(_positive, "a positive number"), "auto"),
    "clf_observer_term": _Field(_one_of(("iss", "cancel")), "iss"),
    "ecbf_poles_uav": _Field(_vector(4, _positive), (3.0, 3.0, 3.0, 3.0)),
    "ecbf_poles_ugv": _Field(_vector(2, _positive), (1.5, 1.5)),
    "ecbf_poles_uav_obstacle": _Field(_vector(4, _positive), (2.0, 2.0, 2.0, 2.0)),
    "ecbf_poles_ugv_obstacle": _Field(_vector(2, _positive), (1.5, 1.5)),
    "safe_distance_agents": _Field(_positive, 2.0),
    "obstacle_margin": _Field(_nonneg, 2.5),
    "sensing_radius": _Field(_positive, 25.0),
    "barrier_buffer": _Field(_nonneg, 0.05),
    "ugv_barrier": _Field(_one_of(("squared", "braking_pairs", "braking", "cone")), "braking"),
    "braking_gain": _Field(_positive, 1.5),
    "cone_horizon": _Field(_nonneg, 0.0),
    "braking_share": _Field(_positive, 0.25),
    "ecbf_repole": _Field(_one_of(("off", "obstacles")), "off"),
    "uav_pair_share": _Field(_one_of(("limits", "headroom")), "headroom"),
    "barrier_limits": _Field(_one_of(("platform", "scenario")), "platform"),
    "give_way_distance": _Field(_nonneg, 3.0),
    "ecbf_poles_from_psi": _Field(_boolean, False),
    "wheel_torque_rows": _Field(_boolean, True),
    "yaw_rate_max": _Field(_nonneg, 1.5),
    "yaw_rate_reverse_speed": _Field(_nonneg, 0.0),
    "backup_gate": _Field(_one_of(("off", "reversing", "always")), "always"),
    "backup_horizon": _Field(_positive, 4.0),
    "backup_step": _Field(_positive, 0.05),
    "backup_margin": _Field(_nonneg, 0.05),
    "backup_speed": _Field(_positive, 1.5),
    "backup_dash_speed": _Field(_nonneg, 0.0),
    "backup_headings": _Field(_positive_int, 12),
    "backup_pairs": _Field(_one_of(("never", "infeasible")), "never"),
    "max_barrier_rows": _Field(_positive_int, 32),
    "anti_windup": _Field(_boolean, True),
    "error_clamp": _Field(_nonneg, 2.0),
    "tilt_limit": _Field(_boolean, True),
    "tilt_max": _Field(_positive, 0.35),
    "tilt_gains": _Field(_vector(2, _positive), (25.0, 10.0)),
    "fallback": _Field(_boolean, True),
    "fallback_pair_share": _Field(_positive, 10.0),
    "head_on": _Field(_boolean, True),
    "head_on_margin": _Field(_nonneg, 1.0),
    "head_on_rate": _Field(_positive, 1.0),
    "head_on_max": _Field(_positive, 4.0),
    "head_on_horizon": _Field(_positive, 10.0),
    "head_on_angle": _Field(_angle_deg, 45.0),
    "qp_tolerance": _Field(_positive, 1e-6),
    "qp_fast_path": _Field(_boolean, True),
    "qp_active_sets": _Field(_within(_integer, lambda x: 0 <= x <= 3, "an integer from 0 to 3"), 3),
}
_OBSERVER = {
    "kind": _Field(_one_of(OBSERVER_KINDS), "distributed"),
    "gain": _Field(_positive, 1.5),
    "initial_error_std": _Field(_vector(2, _nonneg), (0.5, 0.05)),
}
_COMMS = {
    "loss_leader": _Field(_probability, 0.0),
    "loss_follower": _Field(_probability, 0.0),
    "clock_offset": _Field(_nonneg, 0.0),
    "hold": _Field(_one_of(("model", "zero_order")), "model"),
    "auth": _Field(_one_of(COMMS_AUTH), "none"),
}
_ATTACK = {
    "kind": _Field(_one_of(ATTACK_KINDS)),
    "link": _Field(_link),
    "start": _Field(_nonneg),
    "stop": _Field(_positive),
    "offset": _Field(_vector(2), (0.0, 0.0)),
    "delay": _Field(_positive, 10.0),
    "loss": _Field(_positive_probability, 1.0),
}
_PRIVACY = {
    "scheme": _Field(_builtin_or_import(PRIVACY_SCHEMES), "none"),
    "amplitude": _Field(_vector(2, _nonneg), (0.87, 0.06)),
    "sharpness": _Field(_positive, 0.02),
    "period": _Field(_positive, 10.0),
    "window": _Field(_positive, 9.0),
    "threat_threshold": _Field(_positive, 15.0),
    "threat_window": _Field(_positive, 4.0),
    "eavesdrop": _Field(_name, None),
    "scales": _Field(_scale_list, None),
    "decay": _Field(_positive, 0.05),
    "noise_std": _Field(_vector(2, _nonneg), (0.5, 0.05)),
    "threat_directions": _Field(_one_of(("aligned", "spread")), "spread"),
    "threat_shape": _Field(_one_of(("zero_mean", "bump")), "zero_mean"),
    "tapped": _Field(_name_list, ()),
    "attackers": _Field(_options_list(ATTACKERS, plugins=True), ATTACKERS),
    "colluding_links": _Field(_positive_int, 3),
    "preset": _Field(_one_of(("paper", "keyed")), "paper"),
    "key": _Field(_nonneg_int, 0),
    "scale_spread": _Field(_fraction_below_one, 0.2),
    "segment": _Field(_positive, 10.0),
    "blend": _Field(_positive, 2.0),
    "dp_epsilon": _Field(_positive, 1.0),
    "dp_delta": _Field(_within(_number, lambda x: 0.0 < x < 1.0, "a probability in (0, 1)"), 1e-5),
    "dp_sensitivity": _Field(_positive, 0.5),
    "dp_decay": _Field(_positive, 1.0),
    "threat_rows": _Field(_one_of(("all", "obstacles")), "obstacles"),
}
_ENCOUNTERS = {
    "count": _Field(_vector(2, _positive_int), (1, 3)),
    "speed": _Field(_vector(2, _positive), (0.5, 5.0)),
    "angle": _Field(_vector(2), (0.0, 360.0)),
    "miss": _Field(_vector(2, _nonneg), (0.0, 2.0)),
    "time": _Field(_vector(2, _nonneg), (40.0, 70.0)),
    "layers": _Field(_options_list(OBSTACLE_LAYERS), OBSTACLE_LAYERS),
    "masks": _Field(_options_list(ENCOUNTER_MASKS), ("open", "closed")),
    "radius": _Field(_positive, 1.0),
    "min_closing_speed": _Field(_positive, 0.3),
    "start_clearance": _Field(_nonneg, 1.0),
}
_OUTPUT = {
    "rrd": _Field(_boolean, True),
    "video": _Field(_boolean, False),
    "video_size": _Field(_vector(2, _positive_int), (1280, 720)),
    "fps": _Field(_positive_int, 30),
    "camera": _Field(_one_of(CAMERAS), "overview"),
    "follow": _Field(_name, None),
    "trail": _Field(_nonneg, 10.0),
    "figures": _Field(_boolean, True),
    "quality": _Field(_one_of(VIDEO_QUALITIES), "standard"),
}

_PLANT = {
    "uav": _Field(_one_of(UAV_PLANTS), "planar"),
    "motor_lag": _Field(_nonneg, None),
    "drag": _Field(_nonneg, None),
    "altitude_hold": _Field(_boolean, True),
    "altitude_gains": _Field(_vector(2, _nonneg), (16.0, 8.0)),
    "yaw_gains": _Field(_vector(2, _nonneg), (9.0, 6.0)),
}

_DISTURBANCES = {
    "wind_force": _Field(_vector(2), (0.0, 0.0)),
    "gust_force": _Field(_nonneg, 0.0),
    "gust_length": _Field(_positive, 20.0),
    "gust_period": _Field(_positive, 5.0),
    "gust_modes": _Field(_positive_int, 8),
    "floor_friction": _Field(_positive, None),
}

_SENSING = {
    "noise_std": _Field(_nonneg, 0.0),
    "latency": _Field(_nonneg, 0.0),
    "range": _Field(_positive, None),
    "filter": _Field(_one_of(("cv", "ca")), "cv"),
    "process_noise": _Field(_positive, 1.0),
    "margin_sigmas": _Field(_nonneg, 2.0),
    "robust": _Field(_boolean, True),
    "accel_bound": _Field(_nonneg, 0.0),
    "coast_sigma_max": _Field(_positive, 1.0),
    "neighbours": _Field(_one_of(("broadcast", "measured")), "broadcast"),
}


def default_value(section: str, key: str) -> Any:
    """The default of ``[section] key`` (``"controller"`` or ``"sensing"``) as the schema gives it."""
    return {"controller": _CONTROLLER, "sensing": _SENSING}[section][key].default


# --------------------------------------------------------------------------------------------------
# Loading.


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read, override and validate a scenario file.

    Args:
        path: the TOML file.
        overrides: ``dotted.key=value`` strings; the value is parsed as a TOML value, and a bare word that
            is not valid TOML is taken as a string. List items are addressed by index (``agents.0.phase``).

    Raises:
        ScenarioError: the file is missing or unreadable, an override is malformed, or any key is bad.
    """
    path = Path(path)
    raw = _read_with_base(path, ())
    for item in overrides:
        apply_override(raw, item, source=str(path))
    notes = _window_follows_duration(raw, overrides)
    sc = parse_scenario(raw, source=str(path))
    notes += _sensing_notes(sc.sensing) + _controller_notes(sc.controller)
    return dataclasses.replace(sc, notes=notes, overrides=tuple(overrides)) if notes or overrides else sc


def _sensing_notes(s: SensingConfig) -> tuple[str, ...]:
    """What exact sensing makes of the filter's keys (nothing to filter), said."""
    if not s.exact:
        return ()
    out = []
    if s.neighbours == "measured":
        out.append(
            'sensing.neighbours = "measured" with exact sensing (noise_std = latency = 0, no range): the '
            "neighbours' states are used as broadcast; set one of them to measure the neighbours"
        )
    default = SensingConfig()
    moot = [k for k in ("filter", "process_noise", "margin_sigmas", "robust", "accel_bound", "coast_sigma_max")
            if getattr(s, k) != getattr(default, k)]  # fmt: skip
    if moot:
        out.append(
            f"sensing.{', sensing.'.join(moot)} set with exact sensing (noise_std = latency = 0, no range): "
            "no filter runs and no margin is added; set one of those to use them"
        )
    return tuple(out)


def _controller_notes(c: ControllerConfig) -> tuple[str, ...]:
    """A reverse yaw-rate limit asked for where no yaw-rate rows exist, said."""
    if c.yaw_rate_reverse_speed > 0 and not (
        c.yaw_rate_max > 0 and c.wheel_torque_rows and c.barrier_limits == "platform"
    ):
        return (
            "controller.yaw_rate_reverse_speed has no effect: it scales the yaw-rate rows, which need "
            'yaw_rate_max > 0, wheel_torque_rows = true and barrier_limits = "platform"',
        )
    return ()


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read scenario file: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"{path}: not a text file in UTF-8 (byte {e.start}: {e.object[e.start:e.start + 1]!r}); "
            f"a scenario is a TOML text file"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None


def _read_with_base(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """A scenario file with its ``base`` resolved: the base file (relative to this one's folder, itself
    possibly with a base) and this file's keys on top. Tables merge key by key; any other value, arrays
    of tables ([[agents]], [[obstacles]]) included, replaces the base's whole."""
    raw = _read_toml(path)
    if "base" not in raw:
        return raw
    name = raw.pop("base")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{path}: base: expected the file name of a scenario, got {_show(name)}")
    base = (path.parent / name).resolve()
    if base in chain or base == path.resolve():
        loop = " -> ".join(str(p) for p in (*chain, path.resolve(), base))
        raise ScenarioError(f"{path}: base: '{name}' includes itself ({loop})")
    try:
        under = _read_with_base(base, (*chain, path.resolve()))
    except ScenarioError as e:
        raise ScenarioError(f"{path}: base '{name}': {e}") from None
    return _merge(under, raw)


def _merge(under: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(under)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _window_follows_duration(raw: dict[str, Any], overrides: Sequence[str]) -> tuple[str, ...]:
    """The rule for ``--set run.duration=D`` without ``--set run.eval_window``: a file's eval_window that
    ends after D is dropped, so the default [min(25, D / 4), D] applies (returns the note saying so)."""
    keys = {item.partition("=")[0].strip() for item in overrides}
    run = raw.get("run")
    if "run.duration" not in keys or "run.eval_window" in keys or not isinstance(run, dict):
        return ()
    window, d = run.get("eval_window"), run.get("duration")
    numbers = isinstance(window, list) and len(window) == 2 and all(_is_real(x) for x in (*window, d))
    if not numbers or not 0 < d < window[1] or not math.isfinite(d):
        return ()  # nothing to follow, or left to validation to refuse
    del run["eval_window"]
    return (
        f"run.eval_window {list(window)} of the file ends after run.duration = {d:g} s (--set); the window "
        f"follows the default rule [min(25, duration / 4), duration] = [{min(25.0, 0.25 * d):g}, {d:g}] "
        f"(--set run.eval_window=[T0,T1] to choose another)",
    )


def _is_real(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def apply_override(raw: dict[str, Any], item: str, source: str = "--set") -> None:
    """Apply one ``dotted.key=value`` override to raw scenario data in place."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"{source}: --set '{item}': expected dotted.key=value")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    parts = key.split(".")
    node: Any = raw
    walked = ""
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(
                    f"{source}: --set {key}: '{walked}' has {len(node)} entries; "
                    f"use an index from 0 to {len(node) - 1}"
                )
            idx = int(part)
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise ScenarioError(f"{source}: --set {key}: '{walked}' is a value, not a table")
        walked = _join(walked, part)


def parse_scenario(raw: Mapping[str, Any], source: str = "<memory>") -> Scenario:
    """Validate raw scenario data (as read from TOML) into a :class:`Scenario`."""
    try:
        return _parse(raw, source)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e.args[0]}") from None


def _parse(raw: Mapping[str, Any], source: str) -> Scenario:
    unknown = sorted(set(raw) - set(_TOP_LEVEL))
    if unknown:
        if unknown[0] == "base":
            raise ScenarioError(
                "base: a file's base is read by load_scenario; pass parse_scenario the merged data"
            )
        raise ScenarioError(
            f"{unknown[0]}: unknown section; allowed are {', '.join(_TOP_LEVEL)} (and base = \"file.toml\")"
        )

    run = _section(raw.get("run"), "run", _RUN)
    _check_timing(run)
    leader = _section(raw.get("leader"), "leader", _LEADER)
    _check_leader(leader)
    formation = _section(raw.get("formation"), "formation", _FORMATION)
    controller = _section(raw.get("controller"), "controller", _CONTROLLER)
    if controller["weights"] == "auto":
        controller["weights"] = AUTO_WEIGHTS[controller["objective"]]
    _check_rates(run, leader, formation, controller)
    agents = _parse_agents(raw.get("agents"), controller["safe_distance_agents"])
    names = [a.name for a in agents]
    graph = _parse_graph(raw.get("graph"), names)
    obstacles = _parse_obstacles(raw.get("obstacles"), names)
    if "encounters" in raw:
        enc = _section(raw["encounters"], "encounters", _ENCOUNTERS)
        obstacles += _draw_encounters(
            enc, run, leader, formation, controller, agents, raw.get("privacy"),
            set(names) | {o.name for o in obstacles},
        )  # fmt: skip
    obstacles = [_resolve_encounter(o, i, agents, leader, formation) for i, o in enumerate(obstacles)]
    observer = _section(raw.get("observer"), "observer", _OBSERVER)
    comms = _section(raw.get("comms"), "comms", _COMMS)
    privacy = _check_privacy(_section(raw.get("privacy"), "privacy", _PRIVACY), names)
    output = _section(raw.get("output"), "output", _OUTPUT)
    _check_output(output, names)
    plant = _parse_plant(raw.get("plant"))
    attacks = _parse_attacks(raw.get("attacks"), graph, run, observer)

    return Scenario(
        run=RunConfig(**run),
        leader=LeaderConfig(**leader),
        formation=FormationConfig(**formation),
        agents=tuple(agents),
        graph=graph,
        obstacles=tuple(obstacles),
        controller=ControllerConfig(**controller),
        observer=ObserverConfig(**observer),
        comms=CommsConfig(**comms),
        privacy=PrivacyConfig(**privacy),
        output=OutputConfig(**output),
        plant=PlantConfig(**plant),
        disturbances=DisturbanceConfig(**_section(raw.get("disturbances"), "disturbances", _DISTURBANCES)),
        sensing=SensingConfig(**_section(raw.get("sensing"), "sensing", _SENSING)),
        attacks=tuple(attacks),
        source=source,
    )


def _parse_attacks(raw: Any, graph: GraphConfig, run: dict[str, Any],
                   observer: dict[str, Any]) -> list[AttackConfig]:  # fmt: skip
    """The ``[[attacks]]`` tables: each on an edge of the graph, within the run, on a channel that exists."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ScenarioError("attacks: expected [[attacks]] tables")
    if raw and observer["kind"] != "distributed":
        raise ScenarioError(
            f"attacks: the observer kind '{observer['kind']}' sends no messages; attacks need "
            "observer.kind = \"distributed\""
        )
    edges = {tuple(e) for e in graph.edges}
    out = []
    for i, entry in enumerate(raw):
        where = f"attacks[{i}]"
        a = _section(entry, where, _ATTACK)
        a["link"] = tuple(a["link"])
        if a["link"] not in edges:
            raise ScenarioError(
                f"{where}.link: {list(a['link'])} is not an edge of [graph] (a [sender, receiver] pair "
                "listed in graph.edges)"
            )
        if a["stop"] <= a["start"]:
            raise ScenarioError(f"{where}.stop: {a['stop']} must be after start = {a['start']} [s]")
        if a["start"] >= run["duration"]:
            raise ScenarioError(
                f"{where}.start: {a['start']} is not before run.duration = {run['duration']} [s]"
            )
        if a["kind"] == "replay" and a["delay"] < run["control_dt"]:
            raise ScenarioError(
                f"{where}.delay: {a['delay']} s is under one control step ({run['control_dt']} s)"
            )
        out.append(AttackConfig(**a))
    return out


def _check_privacy(privacy: dict[str, Any], names: list[str]) -> dict[str, Any]:
    if privacy["eavesdrop"] is not None and privacy["eavesdrop"] not in names:
        raise ScenarioError(
            f"privacy.eavesdrop: unknown agent '{privacy['eavesdrop']}'; agents are {', '.join(names)}"
        )
    tapped = privacy["tapped"]
    if tapped == ("all",):
        tapped = tuple(names)
    bad = [t for t in tapped if t not in names]
    if bad:
        raise ScenarioError(
            f"privacy.tapped: unknown agent(s) {', '.join(repr(b) for b in bad)}; "
            f"agents are {', '.join(names)} (or [\"all\"])"
        )
    if not tapped and privacy["eavesdrop"] is not None:
        tapped = (privacy["eavesdrop"],)
    privacy["tapped"] = tapped
    if privacy["blend"] > privacy["segment"]:
        raise ScenarioError(
            f"privacy.blend: {privacy['blend']} s is longer than privacy.segment = {privacy['segment']} s"
        )
    if privacy["scales"] is not None and len(privacy["scales"]) != len(names) + 1:
        raise ScenarioError(
            f"privacy.scales: {len(privacy['scales'])} values given; expected {len(names) + 1} "
            f"(the leader first, then one per agent)"
        )
    if privacy["window"] > privacy["period"]:
        raise ScenarioError(
            f"privacy.window: {privacy['window']} s is longer than privacy.period {privacy['period']} s"
        )
    return privacy


def _parse_plant(raw: Any) -> dict[str, Any]:
    plant = _section(raw, "plant", _PLANT)
    # (a resolved config.toml lists every key at its default: only a value that would change something counts)
    given = [k for k in RIGID_ONLY if plant[k] != _PLANT[k].default]
    if given and plant["uav"] != "rigid":
        raise ScenarioError(
            f"plant.{given[0]}: acts on the rigid UAV only; set plant.uav = \"rigid\" (now '{plant['uav']}')"
        )
    return plant


def _check_output(output: dict[str, Any], names: list[str]) -> None:
    if output["fps"] > 240:  # hmas_mj.viz.video.MAX_FPS (config imports nothing of viz)
        raise ScenarioError(f"output.fps: {output['fps']} is more than 240 frames per second")
    w, h = output["video_size"]
    if w % 2 or h % 2 or w > 7680 or h > 4320:
        raise ScenarioError(
            f"output.video_size: [{w}, {h}] is not allowed; width and height must be even (H.264) "
            f"and at most [7680, 4320]"
        )
    if output["follow"] is not None and output["follow"] not in names:
        raise ScenarioError(
            f"output.follow: unknown agent '{output['follow']}'; agents are {', '.join(names)}"
        )


def _check_timing(run: dict[str, Any]) -> None:
    ratio = run["control_dt"] / run["physics_dt"]
    if ratio < 1 - _DT_RTOL or abs(ratio - round(ratio)) > _DT_RTOL * ratio:
        raise ScenarioError(
            f"run.control_dt: {run['control_dt']} s is not a whole multiple of "
            f"run.physics_dt = {run['physics_dt']} s (ratio {ratio:.6g})"
        )
    steps = run["duration"] / run["control_dt"]
    if steps > _MAX_STEPS:
        raise ScenarioError(
            f"run.duration: {run['duration']} s is {steps:.3g} control steps of {run['control_dt']} s; "
            f"at most {_MAX_STEPS} are allowed (the trajectory is kept in memory)"
        )
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError(
            f"run.duration: {run['duration']} s is not a whole number of "
            f"run.control_dt = {run['control_dt']} s steps"
        )
    if run["eval_window"] is None:
        run["eval_window"] = (min(25.0, 0.25 * run["duration"]), run["duration"])
    t0, t1 = run["eval_window"]
    if not 0 <= t0 < t1 <= run["duration"] + 1e-9:
        d = run["duration"]
        hint = ""
        if 0 <= t0 < t1 and t1 > d:  # a window that fitted the file's duration, not the new one
            hint = (
                f"; for a {d:g} s run set --set run.eval_window=[{min(25.0, 0.25 * d):g},{d:g}] "
                f"(the default rule [min(25, duration / 4), duration]) or remove eval_window from the file"
            )
        raise ScenarioError(
            f"run.eval_window: [{t0}, {t1}] must satisfy 0 <= t0 < t1 <= run.duration = {d} s{hint}"
        )


def _check_rates(
    run: dict[str, Any], leader: dict[str, Any], formation: dict[str, Any], controller: dict[str, Any]
) -> None:
    """Rates the controller, sampled every control_dt, can represent: reference frequencies below the
    Nyquist frequency pi / control_dt, and a CLF decay rate of at most 1 / control_dt."""
    dt = run["control_dt"]
    for key, w in (("leader.omega", leader["omega"]), ("formation.omega", formation["omega"])):
        if w * dt >= math.pi:
            raise ScenarioError(
                f"{key}: {w:g} rad/s is at or above the Nyquist frequency of the control step, "
                f"pi / run.control_dt = {math.pi / dt:.4g} rad/s: the sampled reference would alias"
            )
    dash, slow = controller["backup_dash_speed"], controller["backup_speed"]
    if 0.0 < dash <= slow:
        raise ScenarioError(
            f"controller.backup_dash_speed: {dash:g} m/s is not above backup_speed = {slow:g} m/s: the "
            "dashes are the headings again at a higher speed; raise it, or 0 to switch them off"
        )
    beta = controller["clf_rate"]
    if beta != "auto" and beta * dt > 1.0:
        raise ScenarioError(
            f"controller.clf_rate: {beta:g} 1/s decays faster than one control step can act "
            f"(at most 1 / run.control_dt = {1 / dt:g} 1/s), or use \"auto\""
        )


def _check_leader(leader: dict[str, Any]) -> None:
    b, w = leader["radius"], leader["omega"]
    if leader["initial_state"] is None:
        leader["initial_state"] = (0.0, b, b * w, 0.0)
        return
    x, y, vx, vy = leader["initial_state"]
    tol = 1e-6 * max(1.0, b)
    if abs(math.hypot(x, y) - b) > tol or abs(vx - w * y) > tol * w or abs(vy + w * x) > tol * w:
        raise ScenarioError(
            f"leader.initial_state: {list(leader['initial_state'])} is not on the leader's circle "
            f"(radius {b} m, omega {w} rad/s): need hypot(x, y) = radius, vx = omega*y, vy = -omega*x, "
            f"e.g. [0, {b}, {b * w:g}, 0]"
        )


def _parse_agents(raw: Any, safe_distance: float) -> list[AgentConfig]:
    if not isinstance(raw, list) or not raw:
        raise ScenarioError("agents: expected at least one [[agents]] table")
    agents: list[AgentConfig] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(raw):
        where = f"agents[{i}]"
        a = _section(entry, where, _AGENT)
        if a["name"] == LEADER:
            raise ScenarioError(f"{where}.name: '{LEADER}' is reserved for the virtual leader")
        if a["name"] in seen:
            raise ScenarioError(f"{where}.name: '{a['name']}' is already used by agents[{seen[a['name']]}]")
        seen[a["name"]] = i
        if a["kind"] == "uav":
            if a["drive"] is not None:
                raise ScenarioError(f"{where}.drive: only a UGV has a drive (this agent is a 'uav')")
        elif a["drive"] is None:
            a["drive"] = "diff"
        vehicle = a["kind"] if a["kind"] == "uav" else a["drive"]
        for key, allowed in _VEHICLE_KEYS.items():
            if a[key] is not None and vehicle not in allowed:
                raise ScenarioError(
                    f"{where}.{key}: applies to a {' or '.join(allowed)} agent only (this one is '{vehicle}')"
                )
        agents.append(AgentConfig(**a))
    for i, a in enumerate(agents):
        for j in range(i):
            b = agents[j]
            if a.kind != b.kind:
                continue  # different layers: UAVs fly above the UGVs
            d = math.dist(a.initial_position, b.initial_position)
            if d < safe_distance:
                raise ScenarioError(
                    f"agents[{i}].initial_position: {list(a.initial_position)} is {d:.3g} m from "
                    f"agents[{j}] ('{b.name}'), closer than controller.safe_distance_agents = "
                    f"{safe_distance} m"
                )
    return agents


def _parse_graph(raw: Any, names: list[str]) -> GraphConfig:
    g = _section(raw, "graph", _GRAPH)
    edges_raw = g["edges"]
    if not isinstance(edges_raw, list) or not edges_raw:
        raise ScenarioError("graph.edges: expected a list of [sender, receiver] pairs")
    known = [LEADER, *names]
    edges: list[tuple[str, str]] = []
    for k, e in enumerate(edges_raw):
        where = f"graph.edges[{k}]"
        if not (isinstance(e, list) and len(e) == 2 and all(isinstance(s, str) for s in e)):
            raise ScenarioError(f"{where}: expected [sender, receiver] names, got {_show(e)}")
        for s in e:
            if s not in known:
                raise ScenarioError(f"{where}: unknown agent '{s}'; known are {', '.join(known)}")
        if e[1] == LEADER:
            raise ScenarioError(f"{where}: the leader receives nothing; edges go sender -> receiver")
        if e[0] == e[1]:
            raise ScenarioError(f"{where}: an edge from '{e[0]}' to itself")
        if tuple(e) in edges:
            raise ScenarioError(f"{where}: duplicate edge {e}")
        edges.append((e[0], e[1]))
    # Assumption 3: a spanning tree rooted at the leader, and a connected follower subgraph.
    reached = {LEADER}
    frontier = [LEADER]
    while frontier:
        s = frontier.pop()
        for a, b in edges:
            if a == s and b not in reached:
                reached.add(b)
                frontier.append(b)
    missing = [n for n in names if n not in reached]
    if missing:
        raise ScenarioError(
            f"graph.edges: no spanning tree from the leader: {', '.join(missing)} cannot be reached "
            f"from 'leader' along sender -> receiver edges (Assumption 3)"
        )
    comp = {names[0]}
    frontier = [names[0]]
    while frontier:
        s = frontier.pop()
        for a, b in edges:
            for u, v in ((a, b), (b, a)):
                if u == s and v != LEADER and v not in comp:
                    comp.add(v)
                    frontier.append(v)
    if len(comp) < len(names):
        apart = [n for n in names if n not in comp]
        raise ScenarioError(
            f"graph.edges: the followers' subgraph is not connected ({', '.join(apart)} apart from "
            f"'{names[0]}'), as Assumption 3 requires"
        )
    return GraphConfig(edges=tuple(edges))


def _resolve_encounter(
    o: ObstacleConfig, i: int, agents: list[AgentConfig], leader: dict[str, Any], formation: dict[str, Any]
) -> ObstacleConfig:
    """An ``encounter`` motion's straight line: at ``time`` the obstacle is ``miss`` beside the target's
    reference, across the relative velocity, and moves at ``speed`` at ``angle`` to the reference velocity
    (so ``time`` is exactly the closest approach of the obstacle to that reference, to first order)."""
    m = o.motion
    if m.kind != "encounter":
        return o
    where = f"obstacles[{i}].motion"
    target = next((a for a in agents if a.name == m.target), None)
    if target is None:
        raise ScenarioError(
            f"{where}.target: unknown agent '{m.target}'; agents are {', '.join(a.name for a in agents)}"
        )
    radius = formation["radius"] if target.formation_radius is None else target.formation_radius
    p_ref, v_ref = reference_track(
        leader["omega"], leader["initial_state"], formation["omega"], radius, target.phase, m.time
    )
    sv = np.hypot(*v_ref)
    heading = (v_ref / sv if sv > 1e-9 else np.array([1.0, 0.0])) @ _rotation(math.radians(m.angle)).T
    v_ob = m.speed * heading
    dv = v_ob - v_ref
    closing = float(np.hypot(*dv))
    if closing < 1e-3:
        raise ScenarioError(
            f"{where}: speed {m.speed} m/s at angle {m.angle} deg moves with the target's reference "
            f"(relative speed {closing:.2g} m/s): the obstacle never reaches it; change speed or angle"
        )
    left = np.array([-dv[1], dv[0]]) / closing
    p_ca = p_ref + m.miss * left  # where the obstacle is at its closest approach
    start = p_ca - v_ob * m.time
    motion = dataclasses.replace(
        m, start=(float(start[0]), float(start[1])), velocity=(float(v_ob[0]), float(v_ob[1]))
    )
    return dataclasses.replace(o, motion=motion)


def _rotation(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _encounter_schedule(enc: dict[str, Any], run: dict[str, Any], privacy: Any) -> tuple[float, float]:
    """Check the ``[encounters]`` ranges; the privacy schedule's (period, window) [s] the masks key uses."""
    for key in ("count", "speed", "angle", "miss", "time"):
        lo, hi = enc[key]
        if lo > hi:
            raise ScenarioError(f"encounters.{key}: [{lo}, {hi}] must be [low, high] with low <= high")
    if enc["time"][1] > run["duration"]:
        raise ScenarioError(
            f"encounters.time: {enc['time'][1]} s is after the end of the run "
            f"(run.duration = {run['duration']} s)"
        )
    prv = privacy if isinstance(privacy, dict) else {}
    period = float(prv.get("period", _PRIVACY["period"].default))
    return period, float(prv.get("window", _PRIVACY["window"].default))


def _draw_encounters(
    enc: dict[str, Any],
    run: dict[str, Any],
    leader: dict[str, Any],
    formation: dict[str, Any],
    controller: dict[str, Any],
    agents: list[AgentConfig],
    privacy: Any,
    taken: set[str],
) -> list[ObstacleConfig]:
    """Random encounters from the ``[encounters]`` ranges, seeded by ``run.seed`` (its own stream).

    Each obstacle draws its layer, a target agent in that layer, speed, heading angle, a miss distance of
    random sign and a time of closest approach; ``masks`` then moves that time into a periodic mask window
    ("open") or the gap between two ("closed") of the scenario's privacy schedule (global clock). A draw
    that barely closes on the reference (``min_closing_speed``), or whose line would start within
    radius + obstacle_margin + barrier_buffer + ``start_clearance`` of an agent of its layer (the scene
    refuses obstacles starting inside an agent's barrier; the clearance covers the agent's own extent,
    at most 0.62 m for the shipped models), is drawn again.
    """
    period, window = _encounter_schedule(enc, run, privacy)
    rng = np.random.default_rng(np.random.SeedSequence([run["seed"], 0x0E7C0]))
    margins = controller["obstacle_margin"] + controller["barrier_buffer"]
    clear = enc["radius"] + margins + enc["start_clearance"]  # [m] the least start distance to an agent
    out: list[ObstacleConfig] = []
    n_obs = int(rng.integers(enc["count"][0], enc["count"][1] + 1))
    for k in range(n_obs):
        layer = str(enc["layers"][int(rng.integers(len(enc["layers"])))])
        pool = [a for a in agents if layer == "both" or (layer == "air") == (a.kind == "uav")]
        if not pool:
            raise ScenarioError(f"encounters.layers: no agent is in layer '{layer}'")
        target = pool[int(rng.integers(len(pool)))]
        radius = formation["radius"] if target.formation_radius is None else target.formation_radius
        closing_ok = False
        for _ in range(1000):  # redraw until the obstacle closes on the reference and starts clear
            speed = float(rng.uniform(*enc["speed"]))
            angle = float(rng.uniform(*enc["angle"]))
            miss = float(rng.uniform(*enc["miss"]) * rng.choice([-1.0, 1.0]))
            t = float(rng.uniform(*enc["time"]))
            mask = str(enc["masks"][int(rng.integers(len(enc["masks"])))])
            if mask != "any" and window < period:
                base = math.floor(t / period) * period
                lo, hi = (base + 0.5, base + window - 0.5) if mask == "open" else (base + window, base + period)
                lo, hi = max(lo, enc["time"][0]), min(hi, enc["time"][1])
                if hi <= lo:  # that window or gap lies outside the time range: draw again
                    continue
                t = float(rng.uniform(lo, hi))
            _, v_ref = reference_track(
                leader["omega"], leader["initial_state"], formation["omega"], radius, target.phase, t
            )
            heading = v_ref / max(float(np.hypot(*v_ref)), 1e-9) @ _rotation(math.radians(angle)).T
            if np.hypot(*(speed * heading - v_ref)) < enc["min_closing_speed"]:
                continue
            closing_ok = True
            motion = MotionConfig(
                kind="encounter", target=target.name, speed=round(speed, 4), angle=round(angle, 3),
                miss=round(miss, 4), time=round(t, 4),
            )  # fmt: skip
            candidate = ObstacleConfig(name="", layer=layer, radius=enc["radius"], motion=motion)
            start = np.array(_resolve_encounter(candidate, k, agents, leader, formation).motion.start)
            if min((math.dist(a.initial_position, start) for a in pool), default=math.inf) >= clear:
                break
        else:
            if not closing_ok:
                raise ScenarioError(
                    f"encounters.min_closing_speed: {enc['min_closing_speed']} m/s cannot be reached with "
                    f"speeds {list(enc['speed'])} m/s against the agents' reference speeds"
                )
            raise ScenarioError(
                f"encounters: no draw of obstacle {k + 1} in 1000 starts {clear:g} m or more from every "
                f"'{layer}' agent (encounters.radius + controller.obstacle_margin + barrier_buffer + "
                f"encounters.start_clearance); lower start_clearance or widen encounters.time"
            )
        name = f"encounter{k + 1}"
        while name in taken:
            name += "_"
        taken.add(name)
        out.append(ObstacleConfig(name=name, layer=layer, radius=enc["radius"], motion=motion))
    return out


def _parse_obstacles(raw: Any, agent_names: list[str]) -> list[ObstacleConfig]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ScenarioError("obstacles: expected [[obstacles]] tables")
    out: list[ObstacleConfig] = []
    seen = set(agent_names) | {LEADER}
    for i, entry in enumerate(raw):
        where = f"obstacles[{i}]"
        o = _section(entry, where, _OBSTACLE)
        if o["name"] in seen:
            raise ScenarioError(f"{where}.name: '{o['name']}' is already the name of an agent or obstacle")
        seen.add(o["name"])
        m = o["motion"]
        mwhere = f"{where}.motion"
        if not isinstance(m, dict):
            raise ScenarioError(
                f'{mwhere}: expected a table such as {{ kind = "static", position = [x, y] }}'
            )
        kind = m.get("kind")
        if kind not in _MOTION:
            raise ScenarioError(
                f"{mwhere}.kind: expected one of {', '.join(repr(k) for k in MOTION_KINDS)}, "
                f"got {_show(kind)}"
            )
        o["motion"] = MotionConfig(**_section(m, mwhere, _MOTION[kind]))
        out.append(ObstacleConfig(**o))
    return out
