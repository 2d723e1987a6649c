"""The scenario's rules across keys and tables: timing, the leader's circle, the rates a control step can
represent, the agents, the graph (Assumption 3), the obstacles, the attacks, the privacy and output keys.
Each raises a :class:`ScenarioError` naming the key and what is allowed."""

from __future__ import annotations

import math
from typing import Any

from hmas_mj.config.checks import MAX_STEPS, show
from hmas_mj.config.cyber import AttackConfig
from hmas_mj.config.fields import section, table
from hmas_mj.config.physics import RIGID_ONLY, PlantConfig
from hmas_mj.config.plugins import is_import_path
from hmas_mj.config.world import (
    LEADER,
    MOTION_KINDS,
    VEHICLE_KEYS,
    AgentConfig,
    GraphConfig,
    MotionConfig,
    ObstacleConfig,
)
from hmas_mj.errors import ScenarioError

# Relative tolerance for "control_dt is a whole multiple of physics_dt".
_DT_RTOL = 1e-9
ATTACK = table(AttackConfig)
PLANT = table(PlantConfig)
AGENT = table(AgentConfig)
GRAPH = table(GraphConfig)
OBSTACLE = table(ObstacleConfig)


def parse_attacks(raw: Any, graph: GraphConfig, run: dict[str, Any],
                   observer: dict[str, Any]) -> list[AttackConfig]:  # fmt: skip
    """The ``[[attacks]]`` tables: each on an edge of the graph, within the run, on a channel that exists."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ScenarioError("attacks: expected [[attacks]] tables")
    if raw and observer["kind"] != "distributed":
        raise ScenarioError(
            f"attacks: the observer kind '{observer['kind']}' sends no messages; attacks need "
            'observer.kind = "distributed"'
        )
    edges = {tuple(e) for e in graph.edges}
    out = []
    for i, entry in enumerate(raw):
        where = f"attacks[{i}]"
        a = section(entry, where, ATTACK)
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


def check_plugin_tables(controller: dict[str, Any], privacy: dict[str, Any]) -> None:
    """Parameter tables are for plug-ins: a built-in controller or scheme takes none, and each
    ``privacy.attacker_params`` entry names a plug-in attacker of ``privacy.attackers`` by its class."""
    for where, kind, params in (("controller", controller["kind"], controller["params"]),
                                ("privacy", privacy["scheme"], privacy["scheme_params"])):  # fmt: skip
        if params and not is_import_path(kind):
            key = "params" if where == "controller" else "scheme_params"
            raise ScenarioError(
                f"{where}.{key}: the built-in '{kind}' takes no parameters (they are for a plug-in named "
                f"by its import path); got {', '.join(params)}"
            )
    plugins = {a.rpartition(":")[2] for a in privacy["attackers"] if is_import_path(a)}
    for name in privacy["attacker_params"]:
        if name not in plugins:
            raise ScenarioError(
                f"privacy.attacker_params.{name}: no plug-in attacker '{name}' in privacy.attackers "
                f"(plug-ins listed: {', '.join(sorted(plugins)) or 'none'}); built-in attackers take none"
            )


def check_privacy(privacy: dict[str, Any], names: list[str]) -> dict[str, Any]:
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
            f'agents are {", ".join(names)} (or ["all"])'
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


def parse_plant(raw: Any) -> dict[str, Any]:
    plant = section(raw, "plant", PLANT)
    # (a resolved config.toml lists every key at its default: only a value that would change something counts)
    given = [k for k in RIGID_ONLY if plant[k] != PLANT[k].default]
    if given and plant["uav"] != "rigid":
        raise ScenarioError(
            f"plant.{given[0]}: acts on the rigid UAV only; set plant.uav = \"rigid\" (now '{plant['uav']}')"
        )
    return plant


def check_output(output: dict[str, Any], names: list[str]) -> None:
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


def check_timing(run: dict[str, Any]) -> None:
    ratio = run["control_dt"] / run["physics_dt"]
    if ratio < 1 - _DT_RTOL or abs(ratio - round(ratio)) > _DT_RTOL * ratio:
        raise ScenarioError(
            f"run.control_dt: {run['control_dt']} s is not a whole multiple of "
            f"run.physics_dt = {run['physics_dt']} s (ratio {ratio:.6g})"
        )
    steps = run["duration"] / run["control_dt"]
    if steps > MAX_STEPS:
        raise ScenarioError(
            f"run.duration: {run['duration']} s is {steps:.3g} control steps of {run['control_dt']} s; "
            f"at most {MAX_STEPS} are allowed (the trajectory is kept in memory)"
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


def check_rates(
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
            f"controller.backup_dash_speed: {dash:g} m/s (default 4) is not above backup_speed = "
            f"{slow:g} m/s: the dashes are the headings again at a higher speed; raise it, or 0 to switch "
            "them off"
        )
    beta = controller["clf_rate"]
    if beta != "auto" and beta * dt > 1.0:
        raise ScenarioError(
            f"controller.clf_rate: {beta:g} 1/s decays faster than one control step can act "
            f'(at most 1 / run.control_dt = {1 / dt:g} 1/s), or use "auto"'
        )


def check_leader(leader: dict[str, Any]) -> None:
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


def parse_agents(raw: Any, safe_distance: float) -> list[AgentConfig]:
    if not isinstance(raw, list) or not raw:
        raise ScenarioError("agents: expected at least one [[agents]] table")
    agents: list[AgentConfig] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(raw):
        where = f"agents[{i}]"
        a = section(entry, where, AGENT)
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
        for key, allowed in VEHICLE_KEYS.items():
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


def parse_graph(raw: Any, names: list[str]) -> GraphConfig:
    g = section(raw, "graph", GRAPH)
    edges_raw = g["edges"]
    if not isinstance(edges_raw, list) or not edges_raw:
        raise ScenarioError("graph.edges: expected a list of [sender, receiver] pairs")
    known = [LEADER, *names]
    edges: list[tuple[str, str]] = []
    for k, e in enumerate(edges_raw):
        where = f"graph.edges[{k}]"
        if not (isinstance(e, list) and len(e) == 2 and all(isinstance(s, str) for s in e)):
            raise ScenarioError(f"{where}: expected [sender, receiver] names, got {show(e)}")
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


def parse_obstacles(raw: Any, agent_names: list[str]) -> list[ObstacleConfig]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ScenarioError("obstacles: expected [[obstacles]] tables")
    out: list[ObstacleConfig] = []
    seen = set(agent_names) | {LEADER}
    for i, entry in enumerate(raw):
        where = f"obstacles[{i}]"
        o = section(entry, where, OBSTACLE)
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
        if kind not in MOTION_KINDS:
            raise ScenarioError(
                f"{mwhere}.kind: expected one of {', '.join(repr(k) for k in MOTION_KINDS)}, got {show(kind)}"
            )
        o["motion"] = MotionConfig(**section(m, mwhere, table(MotionConfig, kind)))
        target = o["motion"].target
        if kind == "encounter" and target not in agent_names:
            raise ScenarioError(
                f"{mwhere}.target: unknown agent '{target}'; agents are {', '.join(agent_names)}"
            )
        out.append(ObstacleConfig(**o))
    return out


def check_encounters(enc: dict[str, Any], run: dict[str, Any]) -> None:
    """The ``[encounters]`` ranges: each [low, high], the closest approaches within the run."""
    for key in ("count", "speed", "angle", "miss", "time"):
        lo, hi = enc[key]
        if lo > hi:
            raise ScenarioError(f"encounters.{key}: [{lo}, {hi}] must be [low, high] with low <= high")
    if enc["time"][1] > run["duration"]:
        raise ScenarioError(
            f"encounters.time: {enc['time'][1]} s is after the end of the run "
            f"(run.duration = {run['duration']} s)"
        )
