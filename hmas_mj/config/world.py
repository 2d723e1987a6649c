"""The scenario's world: timing (``[run]``), the leader and the formation, the agents, the graph, the
obstacles and the random encounters. Each key is declared once here, with its check, default and doc
(:func:`hmas_mj.config.fields.key`)."""

from __future__ import annotations

from dataclasses import dataclass

from hmas_mj.config.checks import (
    boolean,
    identifier,
    nonneg,
    nonneg_int,
    number,
    one_of,
    options_list,
    point_list,
    positive,
    positive_int,
    raw,
    text,
    vector,
)
from hmas_mj.config.fields import key

AGENT_KINDS = ("uav", "ugv")
UGV_DRIVES = ("diff", "holonomic")
OBSTACLE_LAYERS = ("air", "ground", "both")
MOTION_KINDS = ("static", "line", "waypoints", "circle", "encounter")
ENCOUNTER_MASKS = ("open", "closed", "any")
LEADER = "leader"  # the virtual leader's name in [graph]


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Timing and bookkeeping. ``eval_window`` is the [t0, t1] [s] interval the metrics average over."""

    name: str = key(text, "scenario", "label in outputs")
    duration: float = key(positive, 100.0, "[s], a whole number of control steps")
    physics_dt: float = key(positive, 0.002, "[s] MuJoCo timestep")
    control_dt: float = key(positive, 0.01, "[s] controller period, a whole multiple of physics_dt")
    seed: int = key(nonneg_int, 0, "seeds every random generator of the run")
    eval_window: tuple[float, float] = key(
        vector(2, nonneg),
        None,
        "[s] window for the RMS metrics (default [min(25, duration/4), duration])",
    )

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_dt / self.physics_dt)

    @property
    def n_steps(self) -> int:
        """Control steps in the run."""
        return round(self.duration / self.control_dt)


@dataclass(frozen=True, kw_only=True)
class LeaderConfig:
    """Virtual leader on a circle: x = b sin(w t), y = b cos(w t); state (x, y, x', y')."""

    radius: float = key(positive, 10.0, "b [m]")
    omega: float = key(positive, 0.07, "w [rad/s]")
    initial_state: tuple[float, float, float, float] = key(
        vector(4),
        None,
        "(x, y, x', y'); default [0, b, b w, 0]; must lie on the circle",
    )


@dataclass(frozen=True, kw_only=True)
class FormationConfig:
    """Time-varying formation f_i = b^f (sin(w^f t + phase_i), cos(w^f t + phase_i)) [m]."""

    radius: float = key(nonneg, 3.5, "b^f [m]")
    omega: float = key(positive, 0.07, "w^f [rad/s]")
    uav_altitude: float = key(positive, 20.0, "H_c [m], the UAVs' plane")


@dataclass(frozen=True, kw_only=True)
class AgentConfig:
    """One follower (``[[agents]]``, in order). The physical keys (``mass`` on) are this vehicle's own,
    written into its MJCF when the scene is composed (None: the model file's; the controller reads them
    back from the compiled model; docs/plants.md, "Heterogeneous teams")."""

    name: str = key(identifier, doc="letters, digits, '_' or '-'; not \"leader\"")
    kind: str = key(one_of(AGENT_KINDS), doc='"uav" | "ugv"')
    phase: float = key(number, 0.0, "[rad] formation phase")
    initial_position: tuple[float, float] = key(
        vector(2),
        doc="[m] output point (UGV: its look-ahead point), at rest",
    )
    input_limit: float = key(
        positive,
        15.0,
        "|u|_inf bound (UAV: normalised torque, UGV: point acceleration [m/s^2])",
    )
    drive: str | None = key(
        one_of(UGV_DRIVES),
        None,
        'UGV only: "diff" (wheels, default) | "holonomic" (exact double integrator)',
    )
    initial_heading: float | None = key(
        number,
        None,
        "UGV only, [rad]; default: along the reference velocity at t = 0",
    )
    formation_radius: float | None = key(
        nonneg,
        None,
        "[m] this agent's ring (optional; default formation.radius): layered rings",
    )
    mass: float | None = key(
        positive,
        None,
        "[kg] total (any agent); a UAV without `inertia` scales its inertia with it",
    )
    inertia: tuple[float, float, float] | None = key(
        vector(3, positive),
        None,
        "[kg m^2] UAV only: about body x, y, z",
    )
    arm_length: float | None = key(
        positive,
        None,
        "[m] UAV only: centre to rotor; scales the rotor layout, k_m L and (without `inertia`) the "
        "inertia by its square",
    )
    rotor_limit: float | None = key(positive, None, "[N] UAV only: each rotor's largest thrust")
    wheel_radius: float | None = key(
        positive,
        None,
        "[m] diff-drive UGV only (the axle and caster heights follow)",
    )
    track: float | None = key(positive, None, "[m] diff-drive UGV only: wheel separation")
    wheel_torque_limit: float | None = key(
        positive,
        None,
        "[N m] diff-drive UGV only: each wheel motor's limit",
    )


# Which vehicles each physical key of [[agents]] applies to (kind or drive).
VEHICLE_KEYS = {
    "inertia": ("uav",), "arm_length": ("uav",), "rotor_limit": ("uav",),
    "wheel_radius": ("diff",), "track": ("diff",), "wheel_torque_limit": ("diff",),
}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class GraphConfig:
    """Directed communication edges (sender, receiver); the leader is ``"leader"``."""

    edges: tuple[tuple[str, str], ...] = key(
        raw,
        doc="sender -> receiver; a spanning tree from the leader (along the edges' direction) and a "
        "follower subgraph connected when read without direction are required (Assumption 3)",
    )


@dataclass(frozen=True, kw_only=True)
class MotionConfig:
    """Scripted obstacle motion: the keys of its ``kind`` only (each key's doc names its kinds). An
    ``encounter`` is a straight line set by its closest approach to an agent's reference; its ``start``
    and ``velocity`` are computed when the scene is composed (:mod:`hmas_mj.sim.encounters`)."""

    kind: str = key(text, doc='"static" | "line" | "waypoints" | "circle" | "encounter"')
    position: tuple[float, float] | None = key(
        vector(2), None, "[m] static: where it stands", kinds={"static": True}
    )
    start: tuple[float, float] | None = key(
        vector(2), None, "[m] line: position at t = 0", kinds={"line": True}
    )
    velocity: tuple[float, float] | None = key(
        vector(2), None, "[m/s] line: its constant velocity", kinds={"line": True}
    )
    points: tuple[tuple[float, float], ...] | None = key(
        point_list, None, "[m] waypoints: [[x, y], ...], at least two", kinds={"waypoints": True}
    )
    speed: float | None = key(
        positive, None, "[m/s] waypoints: along the path; encounter: the line's speed",
        kinds={"waypoints": True, "encounter": True},
    )  # fmt: skip
    loop: bool = key(boolean, False, "waypoints: from the last point back to the first, and round again",
                     kinds={"waypoints": False})  # fmt: skip
    center: tuple[float, float] | None = key(
        vector(2), None, "[m] circle: its centre", kinds={"circle": True}
    )
    radius: float | None = key(positive, None, "[m] circle: its radius", kinds={"circle": True})
    omega: float | None = key(
        number, None, "[rad/s] circle: p = center + radius (cos(omega t + phase), sin(omega t + phase))",
        kinds={"circle": True},
    )  # fmt: skip
    phase: float = key(number, 0.0, "[rad] circle: the phase at t = 0", kinds={"circle": False})
    target: str | None = key(
        identifier, None, "encounter: the agent whose reference the line passes", kinds={"encounter": True}
    )
    angle: float | None = key(
        number, None,
        "[deg] encounter: heading from the target's reference velocity at `time`, counter-clockwise "
        "(180: head-on; 90: coming from the target's right)",
        kinds={"encounter": True},
    )  # fmt: skip
    miss: float = key(
        number, 0.0, "[m] encounter: passing this far beside the reference at `time`, left of the relative "
        "velocity for > 0", kinds={"encounter": False},
    )  # fmt: skip
    time: float | None = key(
        nonneg, None, "[s] encounter: the time of closest approach", kinds={"encounter": True}
    )


@dataclass(frozen=True, kw_only=True)
class ObstacleConfig:
    """A moving obstacle of radius [m] in a layer ("air", "ground" or "both"); optional, any number."""

    name: str = key(identifier, doc="letters, digits, '_' or '-'; not an agent's name")
    layer: str = key(
        one_of(OBSTACLE_LAYERS),
        doc='which agents must avoid it: "air" (UAVs) | "ground" (UGVs) | "both"',
    )
    radius: float = key(positive, doc="[m], at most the arena's half-size (80 m)")
    motion: MotionConfig = key(
        raw,
        doc='its scripted motion, a table such as `{ kind = "line", start = [x, y], velocity = [vx, vy] }` '
        "(the kinds below)",
    )
    start_inside: bool = key(
        boolean,
        False,
        "true: may start inside an agent's required distance (refused otherwise; the run is then "
        "unsafe from its first step: for studies of the fallback)",
    )


@dataclass(frozen=True, kw_only=True)
class EncounterConfig:
    """Random encounter obstacles drawn from ``run.seed`` (``[encounters]``, optional;
    docs/safety_campaign.md). The drawn obstacles (``encounter1``, ...) join ``[[obstacles]]``; a run's
    config.toml lists them and has no [encounters], so a run folder reruns the same draw."""

    count: tuple[int, int] = key(vector(2, positive_int), (1, 3), "obstacles per run (inclusive range)")
    speed: tuple[float, float] = key(vector(2, positive), (0.5, 5.0), "[m/s]")
    angle: tuple[float, float] = key(
        vector(2), (0.0, 360.0), "[deg] heading relative to the target's reference velocity"
    )
    miss: tuple[float, float] = key(vector(2, nonneg), (0.0, 2.0), "[m] |miss|; the side is drawn too")
    time: tuple[float, float] = key(vector(2, nonneg), (40.0, 70.0), "[s] time of closest approach")
    layers: tuple[str, ...] = key(
        options_list(OBSTACLE_LAYERS),
        OBSTACLE_LAYERS,
        "drawn per obstacle; the target is an agent of that layer",
    )
    masks: tuple[str, ...] = key(
        options_list(ENCOUNTER_MASKS),
        ("open", "closed"),
        'move the closest approach into a periodic mask window or a gap between two ("any": leave it)',
    )
    radius: float = key(positive, 1.0, "[m]")
    min_closing_speed: tuple[float, float] = key(
        positive, 0.3, "[m/s] redraw headings that barely close on the reference"
    )
    start_clearance: float = key(
        nonneg,
        1.0,
        "[m] redraw lines starting within radius + obstacle_margin + barrier_buffer + this of an "
        "agent (covers its extent; the scene refuses a start inside)",
    )
