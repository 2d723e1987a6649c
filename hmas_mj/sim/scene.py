"""Scene composition: scenario + ``models/`` -> compiled MuJoCo model and name -> index maps.

Each agent's MJCF file is attached to the arena under its own name prefix (``uav1/pitch``) with
:mod:`dm_control.mjcf`. Obstacles are mocap bodies made here (MuJoCo requires mocap bodies to be children
of the world body, which an attachment frame is not). Nothing in this module runs the simulation.
"""

from __future__ import annotations

import copy
import functools
import gc
import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from hmas_mj.config.files import MODELS_DIR
from hmas_mj.config.scenario import AgentConfig, PlantConfig, Scenario
from hmas_mj.errors import ModelError, ScenarioError
from hmas_mj.sim.obstacles import obstacle_derivatives
from hmas_mj.sim.shapes import agent_geoms

# Rendering colours of obstacles per layer (RGBA).
_LAYER_RGBA = {
    "air": (0.2, 0.5, 0.95, 0.55),
    "ground": (0.95, 0.55, 0.1, 0.6),
    "both": (0.9, 0.15, 0.15, 0.5),
}
# The rigid UAV's rotor actuators (models/uav_rigid.xml).
RIGID_ROTORS = ("rotor_fl", "rotor_rr", "rotor_fr", "rotor_rl")
# Height [m] of ground obstacles' cylinders; air obstacles are discs of this thickness at the UAV altitude.
_OBSTACLE_HEIGHT = 1.0


def model_file(agent: AgentConfig, plant: PlantConfig | None = None) -> Path:
    """The MJCF file for an agent's kind and drive (and, for a UAV, the plant level ``plant.uav``)."""
    if agent.kind == "uav":
        rigid = plant is not None and plant.uav == "rigid"
        return MODELS_DIR / ("uav_rigid.xml" if rigid else "uav.xml")
    return MODELS_DIR / f"ugv_{agent.drive}.xml"


@dataclass
class Scene:
    """A compiled scene and the facts about it the rest of the testbed needs.

    Attributes:
        model: the compiled MuJoCo model.
        scenario: the scenario it was built from.
        agent_extents: (N,) radius [m] of a horizontal disc about each agent's output point that covers
            its body (from the geoms' bounding spheres at the initial pose).
        safe_distances: (N, N) centre-to-centre safe distances [m] between same-layer agents
            (``nan`` for pairs in different layers and on the diagonal).
        obstacle_safe_distances: (N, K) required centre distance [m] from each agent's output point to
            each obstacle's centre (``nan`` where the obstacle's layer does not concern the agent).
        obstacle_mocap: (K,) mocap indices of the obstacles.
    """

    model: mujoco.MjModel
    scenario: Scenario
    agent_extents: np.ndarray
    safe_distances: np.ndarray
    obstacle_safe_distances: np.ndarray
    obstacle_mocap: np.ndarray
    xml: str

    @property
    def obstacle_half_heights(self) -> np.ndarray:
        """(K,) half-height [m] of each obstacle's cylinder, read from the compiled model."""
        m = self.model
        return np.array([m.geom_size[m.geom(f"{o.name}_shape").id, 1] for o in self.scenario.obstacles], float)

    def agent_geoms(self) -> dict[str, np.ndarray]:
        """Every agent's visible geoms in its pose body's frame (:func:`hmas_mj.sim.shapes.agent_geoms`)."""
        return agent_geoms(self.model, self.make_data(), self.scenario.agent_names)

    def make_data(self) -> mujoco.MjData:
        """Fresh MjData at the scenario's initial state, with derived quantities computed."""
        data = mujoco.MjData(self.model)
        set_initial_state(self, data)
        return data

    def integration_state(self, data: mujoco.MjData) -> np.ndarray:
        """MuJoCo's integration state of ``data`` (time, positions, velocities, controls, mocap poses, warm
        start...: ``mjSTATE_INTEGRATION``), as a copy."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, data, state, spec)
        return state

    def set_integration_state(self, data: mujoco.MjData, state: np.ndarray) -> None:
        """Put back a state from :meth:`integration_state`."""
        mujoco.mj_setState(self.model, data, state, mujoco.mjtState.mjSTATE_INTEGRATION)

    def set_solver_options(self, integrator: str | None = None, islands: bool | None = None) -> None:
        """Change MuJoCo's integrator (``"Euler"``, ``"implicitfast"``, ``"implicit"``, ``"RK4"``) or turn
        its constraint islands off, on the compiled model, for studies of the physics options
        (:mod:`hmas_mj.experiments.physics_options`); None leaves an option as it is."""
        if integrator is not None:
            self.model.opt.integrator = int(getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}"))
        if islands is not None:
            bit = int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
            flags = int(self.model.opt.disableflags)
            self.model.opt.disableflags = flags & ~bit if islands else flags | bit

    def step_physics(self, data: mujoco.MjData, n: int) -> None:
        """``n`` bare ``mj_step`` calls: the physics alone, without platforms or control (the bench floor)."""
        for _ in range(n):
            mujoco.mj_step(self.model, data)


@dataclass(frozen=True)
class SceneInputs:
    """All that a scene's MJCF depends on (:func:`compose` is given nothing else): the key under which
    :func:`build_scene` keeps compiled models. The runs of a study or a campaign differ in seeds, losses,
    obstacle paths and gains, not in this, and composing a scene with dm_control costs far more than the
    compile (0.28 s for the paper's six agents, 5.5 s for 256)."""

    name: str  # the model's name (``run.name``)
    physics_dt: float  # [s]
    uav_altitude: float  # [m]
    plant: PlantConfig
    floor_friction: float | None
    agents: tuple[AgentConfig, ...]
    obstacles: tuple[tuple[str, str, float], ...]  # each obstacle's (name, layer, radius [m])
    source: str  # the scenario file, for error messages
    files: tuple[tuple[str, int], ...]  # each model file read and its modification time [ns]

    @classmethod
    def of(cls, scenario: Scenario) -> SceneInputs:
        """The inputs of ``scenario``'s scene (the model files' times read now)."""
        # (the agents' own files, and the planar UAV's, whose mass a holonomic UGV may read)
        files = {MODELS_DIR / "arena.xml", *(model_file(a, scenario.plant) for a in scenario.agents)}
        paths = sorted(str(f) for f in files | {model_file(a) for a in scenario.agents})
        return cls(
            scenario.run.name, scenario.run.physics_dt, scenario.formation.uav_altitude, scenario.plant,
            scenario.disturbances.floor_friction, tuple(scenario.agents),
            tuple((o.name, o.layer, o.radius) for o in scenario.obstacles), str(scenario.source),
            tuple((p, os.stat(p).st_mtime_ns) for p in paths),
        )  # fmt: skip


def compose(scene: SceneInputs) -> mjcf.RootElement:
    """Build the MJCF tree of a scene (not compiled)."""
    arena = mjcf.from_path(str(MODELS_DIR / "arena.xml"))
    arena.model = scene.name.replace(" ", "_") or "scene"
    arena.option.timestep = scene.physics_dt
    alt = scene.uav_altitude
    plant = scene.plant
    friction = scene.floor_friction
    if friction is not None:
        floor = arena.find("geom", "floor")
        floor.friction = [friction, *list(floor.friction)[1:]]
    for i, agent in enumerate(scene.agents):
        robot = mjcf.from_path(str(model_file(agent, plant)))
        robot.model = agent.name
        limit = agent.input_limit
        _set_vehicle(robot, agent, model_file(agent, plant), f"{scene.source}: agents[{i}]", friction)
        if agent.kind == "uav" and plant.uav == "rigid":
            _set_rigid_uav(robot, plant)
            frame = arena.worldbody.attach(robot)
            frame.pos = [0.0, 0.0, alt]
            frame.add("freejoint", name="root")
        elif agent.kind == "uav":
            for act in ("pitch_torque", "roll_torque"):
                robot.find("actuator", act).ctrlrange = [-limit, limit]
            frame = arena.worldbody.attach(robot)
            frame.pos = [0.0, 0.0, alt]
        elif agent.drive == "holonomic":
            mass = agent.mass if agent.mass is not None else _standalone_mass(model_file(agent))
            for act in ("force_x", "force_y"):
                a = robot.find("actuator", act)
                a.gear = [mass]
                a.ctrlrange = [-limit, limit]
            arena.worldbody.attach(robot)
        else:
            frame = arena.worldbody.attach(robot)
            frame.add("freejoint", name="root")
    for name, layer, radius in scene.obstacles:
        body = arena.worldbody.add("body", name=name, mocap=True)
        if layer == "ground":
            size, z = [radius, 0.5 * _OBSTACLE_HEIGHT], 0.5 * _OBSTACLE_HEIGHT
        elif layer == "air":
            size, z = [radius, 0.15], alt
        else:  # a column from the floor through the UAVs' plane
            size, z = [radius, 0.5 * (alt + 2.0)], 0.5 * (alt + 2.0)
        body.pos = [0.0, 0.0, z]
        body.add(
            "geom",
            name=f"{name}_shape",
            type="cylinder",
            size=size,
            rgba=_LAYER_RGBA[layer],
            contype=0,
            conaffinity=0,
            group=2,
            mass=0,
        )
        body.add("site", name=f"{name}_center", size=[0.05], group=5)
    return arena


def _set_rigid_uav(robot: mjcf.RootElement, plant: PlantConfig) -> None:
    """The scenario's rotor lag and drag, where it sets them, written into the rigid UAV's MJCF."""
    if plant.motor_lag is not None:
        for act in robot.find_all("actuator"):
            if plant.motor_lag > 0:
                act.dyntype, act.dynprm = "filterexact", [plant.motor_lag]
            else:
                act.dyntype = "none"
    if plant.drag is not None:
        robot.find("numeric", "drag").data = [plant.drag]


_ROTOR_GEOMS = ("rotor_fl", "rotor_fr", "rotor_rl", "rotor_rr")  # both UAV files' rotor discs


def _set_vehicle(
    robot: mjcf.RootElement, agent: AgentConfig, path: Path, where: str, friction: float | None = None
) -> None:
    """Write an agent's own physical parameters (``mass``, ``inertia``, ``arm_length``, ...) into its MJCF;
    the controller then reads them back from the compiled model like any other."""
    if agent.kind == "uav":
        _set_uav(robot, agent)
    elif agent.drive == "diff":
        _set_diff_ugv(robot, agent, path, where)
        if friction is not None:  # MuJoCo takes the larger of the two geoms' friction: set both
            std = _standalone(path)
            for side in ("left", "right"):
                rest = std.geom_friction[std.geom(f"{side}_tyre").id, 1:]  # torsional, rolling as the file's
                robot.find("geom", f"{side}_tyre").friction = [friction, *rest]
    elif agent.mass is not None:  # holonomic: one inertial carries the whole mass
        inertial = robot.find("body", "chassis").inertial
        inertial.diaginertia = np.asarray(inertial.diaginertia) * (agent.mass / inertial.mass)
        inertial.mass = agent.mass


def _set_uav(robot: mjcf.RootElement, agent: AgentConfig) -> None:
    inertial = robot.find("body", "body").inertial
    arm0 = float(np.hypot(*robot.find("geom", "rotor_fl").pos[:2]))
    scale = 1.0 if agent.arm_length is None else agent.arm_length / arm0
    if agent.arm_length is not None:
        # The rotor layout grows about the centre, and with it k_m L (the same rotors on a longer arm).
        for name in _ROTOR_GEOMS:
            for kind in ("geom", "site"):
                el = robot.find(kind, name)  # the rigid plant's rotor sites share the discs' names
                if el is not None:
                    el.pos = [el.pos[0] * scale, el.pos[1] * scale, el.pos[2]]
        numeric = robot.find("numeric", "torque_per_input")
        if numeric is not None:  # the rigid plant
            numeric.data = [numeric.data[0] * scale]
        else:
            for act in ("pitch_torque", "roll_torque"):
                a = robot.find("actuator", act)
                a.gear = [a.gear[0] * scale]
    if agent.inertia is not None:
        inertial.diaginertia = list(agent.inertia)
    elif agent.mass is not None or agent.arm_length is not None:
        # No inertia given: the rotors dominate it, so it scales with the mass and the arm squared.
        ratio = (agent.mass / inertial.mass if agent.mass is not None else 1.0) * scale**2
        inertial.diaginertia = np.asarray(inertial.diaginertia) * ratio
    if agent.mass is not None:
        inertial.mass = agent.mass
    if agent.rotor_limit is not None:
        if robot.find("numeric", "torque_per_input") is not None:
            for name in RIGID_ROTORS:
                robot.find("actuator", name).ctrlrange = [0.0, agent.rotor_limit]
        else:  # the planar plant's thrust total
            for act in ("thrust_x", "thrust_y"):
                robot.find("actuator", act).ctrlrange = [-4 * agent.rotor_limit, 4 * agent.rotor_limit]


def _set_diff_ugv(robot: mjcf.RootElement, agent: AgentConfig, path: Path, where: str) -> None:
    if agent.mass is not None:
        box = robot.find("geom", "chassis_box")
        rest = _standalone_mass(path) - float(box.mass)  # wheels and caster
        if agent.mass <= rest:
            raise ScenarioError(
                f"{where}.mass: {agent.mass:g} kg is not more than the wheels and caster ({rest:g} kg)"
            )
        box.mass = agent.mass - rest
    if agent.wheel_radius is not None:
        r = agent.wheel_radius
        std = _standalone(path)
        caster = float(std.geom_size[std.geom("caster_ball").id, 0])
        if r <= caster:
            raise ScenarioError(f"{where}.wheel_radius: {r:g} m must exceed the caster's radius {caster:g} m")
        robot.find("body", "chassis").pos = [0.0, 0.0, r]  # axle at wheel-centre height
        robot.find("body", "caster").pos = [robot.find("body", "caster").pos[0], 0.0, caster - r]
        for side in ("left", "right"):
            robot.find("geom", f"{side}_tyre").size = [r]
            vis = robot.find("geom", f"{side}_tyre_visual")
            vis.size = [r, vis.size[1]]
            inertial = robot.find("body", f"{side}_wheel").inertial
            m, w = float(inertial.mass), 2 * float(vis.size[1])
            across = m * (3 * r * r + w * w) / 12  # a solid disc of width w
            inertial.diaginertia = [across, m * r * r / 2, across]
    if agent.track is not None:
        for side, sign in (("left", 1.0), ("right", -1.0)):
            robot.find("body", f"{side}_wheel").pos = [0.0, sign * agent.track / 2, 0.0]
    if agent.wheel_torque_limit is not None:
        lim = agent.wheel_torque_limit
        for side in ("left", "right"):
            robot.find("actuator", f"{side}_wheel_torque").ctrlrange = [-lim, lim]


@functools.lru_cache(maxsize=8)
def _standalone(path: Path) -> mujoco.MjModel:
    """A robot file compiled on its own (read only; compiled once per file, not once per agent)."""
    return mujoco.MjModel.from_xml_path(str(path))


def _standalone_mass(path: Path) -> float:
    """Total mass [kg] of a robot file compiled on its own (its single source of truth)."""
    return float(_standalone(path).body_subtreemass[0])


COLLECT_AGENTS = 32  # scenes of more agents than this free their element tree at once (build_scene)


SCENE_CACHE = 4  # compiled models kept per process (build_scene), the most recently used


@functools.lru_cache(maxsize=SCENE_CACHE)
def _compiled(scene: SceneInputs) -> tuple[mujoco.MjModel, str]:
    """The compiled model of a scene and its MJCF, kept (a failure is not: it raises again next time)."""
    root = compose(scene)
    xml = root.to_xml_string()
    try:
        model = mujoco.MjModel.from_xml_string(xml, root.get_assets())
    except ValueError as e:
        raise ModelError(f"scene for {scene.source} does not compile: {e}") from None
    # The dm_control element tree is all reference cycles (children know their parents): freed only by a
    # full collection, which the run loop may never trigger. 190 MiB for the 256-agent scene, so a big
    # scene collects now; a small one (25 000 objects, a few MiB, for the paper's six agents) leaves it to
    # Python's own collector, as a full collection costs about 80 ms once the package is imported.
    del root
    if len(scene.agents) > COLLECT_AGENTS:
        gc.collect()
    return model, xml


def build_scene(scenario: Scenario) -> Scene:
    """Compose and compile the scene of a scenario, and derive its safety geometry.

    The compiled model of each of the last :data:`SCENE_CACHE` distinct :class:`SceneInputs` is kept in
    the process, and every scene gets its own copy (``mj_copyModel``: a run may change its options): the
    runs of a study compose their scene once. A model file edited on disk is composed again (its
    modification time is part of the key)."""
    master, xml = _compiled(SceneInputs.of(scenario))
    model = copy.copy(master)
    n, k = len(scenario.agents), len(scenario.obstacles)
    mocap = np.array([model.body_mocapid[model.body(o.name).id] for o in scenario.obstacles], dtype=int)
    scene = Scene(model, scenario, np.zeros(n), np.full((n, n), np.nan), np.full((n, k), np.nan), mocap, xml)
    data = scene.make_data()
    scene.agent_extents = _agent_extents(model, data, scenario)
    c = scenario.controller
    for i, a in enumerate(scenario.agents):
        for j, b in enumerate(scenario.agents):
            if i != j and a.kind == b.kind:
                scene.safe_distances[i, j] = max(
                    c.safe_distance_agents, scene.agent_extents[i] + scene.agent_extents[j]
                )
        for kk, o in enumerate(scenario.obstacles):
            if o.layer == "both" or (o.layer == "air") == (a.kind == "uav"):
                scene.obstacle_safe_distances[i, kk] = o.radius + c.obstacle_margin + scene.agent_extents[i]
    _check_geometry(scene)
    return scene


def _check_geometry(scene: Scene) -> None:
    """Refuse what would make every step unsafe, or the numbers meaningless, from the first step.

    - an agent starting, or a formation ring (leader circle + the agent's ring) reaching, outside the
      arena; an initial estimate error larger than the arena;
    - two same-layer agents starting inside their barrier (safe distance + ``barrier_buffer``);
    - obstacles larger than the arena, and obstacles starting inside an agent's barrier, unless the
      obstacle says ``start_inside = true``.
    """
    sc, model = scene.scenario, scene.model
    c = sc.controller
    half = float(model.geom("floor").size[0])  # the arena's half-size [m] (models/arena.xml)
    arena = f"the arena (half-size {half:g} m, models/arena.xml)"
    for i, a in enumerate(sc.agents):
        x, y = a.initial_position
        if max(abs(x), abs(y)) > half:
            raise ScenarioError(f"{sc.source}: agents[{i}].initial_position {[x, y]} is outside {arena}")
        reach = sc.leader.radius + sc.formation_radius(a)
        if reach > half:
            key = "formation.radius" if a.formation_radius is None else f"agents[{i}].formation_radius"
            raise ScenarioError(
                f"{sc.source}: {key} = {sc.formation_radius(a):g} m on leader.radius = {sc.leader.radius:g} m"
                f" puts {a.name}'s reference up to {reach:g} m from the centre, outside {arena}"
            )
    # Estimate errors and masks [m, m/s] beyond the arena (crossing it in a second) hide or test nothing
    # more than ones of its size, and drive the QP to numbers it solves slowly or not at all.
    sizes = {
        "observer.initial_error_std": sc.observer.initial_error_std,
        "privacy.amplitude": sc.privacy.amplitude,
        "privacy.noise_std": sc.privacy.noise_std,
    }
    for key, (pos, vel) in sizes.items():
        if pos > half or vel > half:
            raise ScenarioError(
                f"{sc.source}: {key} = {[pos, vel]} is larger than {arena}: "
                f"at most {half:g} m and {half:g} m/s"
            )
    for i, a in enumerate(sc.agents):
        for j in range(i):
            need = scene.safe_distances[i, j] + c.barrier_buffer
            d = math.dist(a.initial_position, sc.agents[j].initial_position)
            if np.isfinite(need) and d < need:
                raise ScenarioError(
                    f"{sc.source}: agents '{sc.agents[j].name}' and '{a.name}' start {d:.3g} m apart, inside "
                    f"their barrier {need:.3g} m (controller.safe_distance_agents or their extents, "
                    f"+ controller.barrier_buffer = {c.barrier_buffer:g} m)"
                )
    for o in sc.obstacles:
        if o.radius > half:
            raise ScenarioError(
                f"{sc.source}: obstacle '{o.name}': radius {o.radius:g} m is larger than the arena "
                f"(half-size {half:g} m, models/arena.xml)"
            )
    if not sc.obstacles:
        return
    start = obstacle_derivatives(sc.obstacles, 0.0)[:, 0]
    for i, a in enumerate(sc.agents):
        for k, o in enumerate(sc.obstacles):
            need = scene.obstacle_safe_distances[i, k] + c.barrier_buffer
            d = float(np.hypot(*(np.asarray(a.initial_position) - start[k])))
            if np.isfinite(need) and d < need and not o.start_inside:
                raise ScenarioError(
                    f"{sc.source}: obstacle '{o.name}' starts {d:.2f} m from {a.name}, inside their barrier "
                    f"{need:.2f} m (its radius + controller.obstacle_margin + the agent's extent "
                    f"+ controller.barrier_buffer); "
                    f"set start_inside = true on the obstacle to study that on purpose"
                )


def _agent_extents(model: mujoco.MjModel, data: mujoco.MjData, scenario: Scenario) -> np.ndarray:
    """Radius [m] about each agent's output point that covers all its geoms (horizontal plane)."""
    out = np.zeros(len(scenario.agents))
    for i, a in enumerate(scenario.agents):
        point = data.site_xpos[model.site(f"{a.name}/{output_site(a)}").id, :2]
        prefix = f"{a.name}/"
        r = 0.0
        for g in range(model.ngeom):
            body = model.geom_bodyid[g]
            if not model.body(body).name.startswith(prefix):
                continue
            d = np.linalg.norm(data.geom_xpos[g, :2] - point) + model.geom_rbound[g]
            r = max(r, float(d))
        out[i] = r
    return out


def output_site(agent: AgentConfig) -> str:
    """Name (without prefix) of the site whose position is the agent's output p_i."""
    return "center" if agent.kind == "uav" else "lookahead"


def initial_heading(scenario: Scenario, agent: AgentConfig) -> float:
    """A UGV's initial yaw [rad]: the scenario's, else the direction of its reference velocity at t=0."""
    if agent.initial_heading is not None:
        return agent.initial_heading
    _, _, lvx, lvy = scenario.leader.initial_state
    b, w = scenario.formation_radius(agent), scenario.formation.omega
    vx = lvx + b * w * math.cos(agent.phase)
    vy = lvy - b * w * math.sin(agent.phase)
    return math.atan2(vy, vx) if math.hypot(vx, vy) > 1e-9 else 0.0


def set_initial_state(scene: Scene, data: mujoco.MjData) -> None:
    """Put every agent at its initial position (output point), at rest, and obstacles at t = 0."""
    model, sc = scene.model, scene.scenario
    mujoco.mj_resetData(model, data)
    rigid = sc.plant.uav == "rigid"
    for a in sc.agents:
        x0, y0 = a.initial_position
        if a.kind == "uav" and rigid:
            # Level at the formation altitude (the frame's qpos0), rotors at hover thrust if they lag.
            adr = model.jnt_qposadr[model.body(f"{a.name}/").jntadr[0]]
            data.qpos[adr : adr + 2] = [x0, y0]
            rotors = [model.actuator(f"{a.name}/{r}").id for r in RIGID_ROTORS]
            hover = float(model.body_subtreemass[model.body(f"{a.name}/").id] * -model.opt.gravity[2]) / 4
            data.ctrl[rotors] = hover
            act = model.actuator_actadr[rotors]
            data.act[act[act >= 0]] = hover
            continue
        if a.kind == "uav" or a.drive == "holonomic":
            data.qpos[model.joint(f"{a.name}/x").qposadr[0]] = x0
            data.qpos[model.joint(f"{a.name}/y").qposadr[0]] = y0
            continue  # a level UAV's thrust has no horizontal part: its slide forces start at 0
        frame = model.body(f"{a.name}/")
        adr = model.jnt_qposadr[frame.jntadr[0]]
        lookahead = model.site_pos[model.site(f"{a.name}/lookahead").id, 0]
        psi = initial_heading(sc, a)
        data.qpos[adr : adr + 3] = [x0 - lookahead * math.cos(psi), y0 - lookahead * math.sin(psi), 0.0]
        data.qpos[adr + 3 : adr + 7] = [math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)]
    if sc.obstacles:
        data.mocap_pos[scene.obstacle_mocap, :2] = obstacle_derivatives(sc.obstacles, 0.0)[:, 0]
    mujoco.mj_forward(model, data)
