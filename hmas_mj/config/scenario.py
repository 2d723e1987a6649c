"""Scenario files: TOML -> validated, frozen configuration.

A scenario is checked key by key against the schema (each section's dataclass, whose fields carry their
check, default and doc: :mod:`hmas_mj.config.fields`), then across keys (:mod:`hmas_mj.config.rules`),
and turned into frozen dataclasses. Every problem is reported as a :class:`ScenarioError` naming the file,
the key path and what is allowed, before anything runs. Reading files, ``base`` and ``--set`` are
:mod:`hmas_mj.config.loading`'s; drawing the random encounters is the scene's
(:mod:`hmas_mj.sim.encounters`), as it needs the reference trajectory.

Units are SI throughout: lengths [m], times [s], angles [rad], rates [rad/s].
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import tomli_w

from hmas_mj.config import rules
from hmas_mj.config.controller import (
    AUTO_WEIGHTS,
    CONTROLLER_KINDS,
    OBJECTIVES,
    OBSERVER_KINDS,
    ControllerConfig,
    ObserverConfig,
)
from hmas_mj.config.cyber import (
    ATTACK_KINDS,
    ATTACKERS,
    COMMS_AUTH,
    PRIVACY_SCHEMES,
    AttackConfig,
    CommsConfig,
    PrivacyConfig,
)
from hmas_mj.config.fields import Field, section, table
from hmas_mj.config.physics import (
    CAMERAS,
    RIGID_ONLY,
    UAV_PLANTS,
    VIDEO_QUALITIES,
    DisturbanceConfig,
    OutputConfig,
    PlantConfig,
    SensingConfig,
)
from hmas_mj.config.world import (
    AGENT_KINDS,
    ENCOUNTER_MASKS,
    LEADER,
    MOTION_KINDS,
    OBSTACLE_LAYERS,
    UGV_DRIVES,
    AgentConfig,
    EncounterConfig,
    FormationConfig,
    GraphConfig,
    LeaderConfig,
    MotionConfig,
    ObstacleConfig,
    RunConfig,
)
from hmas_mj.errors import ScenarioError

__all__ = [  # the schema's names, importable from here as before the split
    "AGENT_KINDS", "ATTACKERS", "ATTACK_KINDS", "AUTO_WEIGHTS", "CAMERAS", "COMMS_AUTH", "CONTROLLER_KINDS",
    "ENCOUNTER_MASKS", "LEADER", "MOTION_KINDS", "OBJECTIVES", "OBSERVER_KINDS", "OBSTACLE_LAYERS",
    "PRIVACY_SCHEMES", "RIGID_ONLY", "UAV_PLANTS", "UGV_DRIVES", "VIDEO_QUALITIES", "AgentConfig",
    "AttackConfig", "CommsConfig", "ControllerConfig", "DisturbanceConfig", "EncounterConfig",
    "FormationConfig", "GraphConfig", "LeaderConfig", "MotionConfig", "ObserverConfig", "ObstacleConfig",
    "OutputConfig", "PlantConfig", "PrivacyConfig", "RunConfig", "Scenario", "SensingConfig", "SECTIONS",
    "default_value", "validate",
]  # fmt: skip

#: every table of a scenario file and the dataclass that declares its keys, in the file's order
#: (``agents``, ``obstacles`` and ``attacks`` are arrays of tables; ``obstacles.motion`` a table per kind)
SECTIONS: dict[str, type] = {
    "run": RunConfig,
    "leader": LeaderConfig,
    "formation": FormationConfig,
    "agents": AgentConfig,
    "graph": GraphConfig,
    "obstacles": ObstacleConfig,
    "obstacles.motion": MotionConfig,
    "encounters": EncounterConfig,
    "controller": ControllerConfig,
    "observer": ObserverConfig,
    "comms": CommsConfig,
    "attacks": AttackConfig,
    "privacy": PrivacyConfig,
    "plant": PlantConfig,
    "disturbances": DisturbanceConfig,
    "sensing": SensingConfig,
    "output": OutputConfig,
}
_TOP_LEVEL = tuple(dict.fromkeys(s.split(".")[0] for s in SECTIONS))


def fields_of(path: str, kind: str | None = None) -> dict[str, Field]:
    """The keys of a section (``"controller"``, ``"obstacles.motion"`` with its ``kind``, ...)."""
    return table(SECTIONS[path], kind)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A whole validated scenario. ``source`` is the file it came from (for messages only).

    ``encounters`` holds the ``[encounters]`` ranges until the draw turns them into obstacles (then None),
    and an obstacle with an ``encounter`` motion has no line yet until then
    (:func:`hmas_mj.sim.encounters.resolve_encounters`; :func:`hmas_mj.load_scenario` returns it drawn).
    """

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
    encounters: EncounterConfig | None = None
    source: str = field(default="<memory>", compare=False)
    # What loading decided on the user's behalf (e.g. an eval_window following a shortened run), to tell.
    notes: tuple[str, ...] = field(default=(), compare=False)
    # The --set overrides it was loaded with (for the recording's name; config.toml holds their result).
    overrides: tuple[str, ...] = field(default=(), compare=False)

    @property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    @property
    def resolved(self) -> bool:
        """Whether every obstacle has its motion: no encounter left to draw or to lay out."""
        return self.encounters is None and all(
            o.motion.kind != "encounter" or o.motion.start is not None for o in self.obstacles
        )

    def formation_radius(self, agent: AgentConfig) -> float:
        """[m] the radius of the agent's ring: its own ``formation_radius``, else ``formation.radius``."""
        return self.formation.radius if agent.formation_radius is None else agent.formation_radius

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain TOML-ready data (``None`` entries left out); validating it gives it back."""
        data = dataclasses.asdict(self)
        for name in ("source", "notes", "overrides"):
            data.pop(name)
        for obs in data[
            "obstacles"
        ]:  # only the keys of the motion's kind (others' defaults are unknown keys)
            kind = obs["motion"]["kind"]
            obs["motion"] = {
                k: v for k, v in obs["motion"].items() if k in fields_of("obstacles.motion", kind)
            }
        return _drop_none(data)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_drop_none(v) for v in value]
    return value


def default_value(path: str, name: str) -> Any:
    """The default of ``[path] name`` as the schema gives it (:data:`REQUIRED` if it has none)."""
    return fields_of(path)[name].default


def validate(raw: Mapping[str, Any], source: str = "<memory>") -> Scenario:
    """Validate raw scenario data (as read from TOML, ``base`` merged) into a :class:`Scenario` as
    written (encounters not drawn: :func:`hmas_mj.parse_scenario` draws them)."""
    try:
        return _validate(raw, source)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e.args[0]}") from None


def _validate(raw: Mapping[str, Any], source: str) -> Scenario:
    unknown = sorted(set(raw) - set(_TOP_LEVEL))
    if unknown:
        if unknown[0] == "base":
            raise ScenarioError(
                "base: a file's base is read by load_scenario; pass parse_scenario the merged data"
            )
        raise ScenarioError(
            f'{unknown[0]}: unknown section; allowed are {", ".join(_TOP_LEVEL)} (and base = "file.toml")'
        )
    get = {name: section(raw.get(name), name, fields_of(name)) for name in _PLAIN}
    run, leader, controller = get["run"], get["leader"], get["controller"]
    rules.check_timing(run)
    rules.check_leader(leader)
    if controller["weights"] == "auto":
        controller["weights"] = AUTO_WEIGHTS[controller["objective"]]
    rules.check_rates(run, leader, get["formation"], controller)
    agents = rules.parse_agents(raw.get("agents"), controller["safe_distance_agents"])
    names = [a.name for a in agents]
    graph = rules.parse_graph(raw.get("graph"), names)
    obstacles = rules.parse_obstacles(raw.get("obstacles"), names)
    encounters = None
    if "encounters" in raw:
        enc = section(raw["encounters"], "encounters", fields_of("encounters"))
        rules.check_encounters(enc, run)
        encounters = EncounterConfig(**enc)
    rules.check_privacy(get["privacy"], names)
    rules.check_plugin_tables(controller, get["privacy"])
    rules.check_output(get["output"], names)
    plant = rules.parse_plant(raw.get("plant"))
    attacks = rules.parse_attacks(raw.get("attacks"), graph, run, get["observer"])
    return Scenario(
        run=RunConfig(**run),
        leader=LeaderConfig(**leader),
        formation=FormationConfig(**get["formation"]),
        agents=tuple(agents),
        graph=graph,
        obstacles=tuple(obstacles),
        controller=ControllerConfig(**controller),
        observer=ObserverConfig(**get["observer"]),
        comms=CommsConfig(**get["comms"]),
        privacy=PrivacyConfig(**get["privacy"]),
        output=OutputConfig(**get["output"]),
        plant=PlantConfig(**plant),
        disturbances=DisturbanceConfig(**get["disturbances"]),
        sensing=SensingConfig(**get["sensing"]),
        attacks=tuple(attacks),
        encounters=encounters,
        source=source,
    )


# the sections read as one plain table each (the others have rules of their own in :mod:`rules`)
_PLAIN = (
    "run", "leader", "formation", "controller", "observer", "comms", "privacy", "output", "disturbances", "sensing",
)  # fmt: skip
