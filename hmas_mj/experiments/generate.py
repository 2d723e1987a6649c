"""Large heterogeneous teams for scaling benchmarks: ``hmas-mj generate --uavs N --ugvs M --out FILE``.

:func:`generate` returns the raw data of a scenario file (the TOML structure of
docs/scenario_reference.md) for ``uavs`` UAVs and ``ugvs`` UGVs; :func:`write_scenario` writes it, checked by
:func:`hmas_mj.load_scenario`, atomically. ``scenarios/swarm_{16,64,256}.toml`` are made this way
(their first line gives the command) and a test regenerates them, so they cannot drift from this module.

Design (lengths [m], times [s], rates [rad/s]; s is the spacing, default :data:`SPACING` = 5 m):

* **Layered rings.** Each layer (the UAVs at ``formation.uav_altitude``, the UGVs on the ground) has its
  own concentric rings, of radii s, 2 s, 3 s, ... about the leader (per-agent ``formation_radius``). Ring
  k (radius r = (k + 1) s) holds at most floor(pi / asin(s / 2r)) agents (6, 12, 18, 25, 31, 37, 43, ...),
  so that neighbours on it, evenly spaced in phase, are a chord 2 r sin(pi / n) >= s apart; rings are s
  apart radially, so any two agents of a layer are at least s apart in the formation, which is rigid
  (one formation omega for all) and keeps that spacing at all times. A layer uses the fewest rings that
  hold it and shares its agents among them in proportion to their capacities (largest remainder), so the
  density is even and the outer ring is not a sparse remainder. Slot 0 of every ring has phase 0. With
  equal counts both layers have the same rings: each UAV flies above a UGV, like the paper's pairs.
* **Why s = 5 m.** The pair barriers use D = ``controller.safe_distance_agents`` = 2 m (the bodies'
  extents add up to 1.25 m at most); the paper's ipp threat trigger opens a window when an agent's
  smallest barrier value h = d^2 - D^2 falls below h0 = 15 m^2, i.e. when a neighbour is within
  sqrt(h0 + D^2) = 4.36 m. At 5 m, h = 21 m^2: in steady state no pair barrier binds, and with
  ``--set privacy.scheme=ipp`` neighbours alone open no threat window. A spacing must exceed D
  (:class:`ScenarioError` otherwise).
* **Motion.** The leader's circle grows with the team: b = max(10, R) for the outer ring radius R (the
  paper's 10 m for small teams), so the team travels about its own size rather than spinning in place.
  One omega for the leader and the formation, as in the paper, w = min(0.07, :data:`MAX_SPEED` / (b + R)):
  the fastest reference (outer ring, |leader velocity| + |ring velocity| <= w (b + R)) moves at most
  1.5 m/s, and its acceleration w^2 (b + R) is at most 0.11 m/s^2, far under what a UGV can deliver
  (about 2.7 m/s^2). swarm_16: R = 10, b = 10, w = 0.07 (the paper's); swarm_64: R = 15, b = 15,
  w = 0.05; swarm_256: R = 30, b = 30, w = 0.025. b + (the UGVs' R) must stay 5 m inside the arena's floor,
  which UGVs must not leave (80 m half-width: at most 172 agents a layer, on 7 rings, at 5 m spacing).
* **Initial positions**: the t = 0 reference plus a seeded offset of length in [0.5, 1] * 0.1 (s - D)
  (0.15-0.3 m by default) in a random direction, so agents start near, not at, their references and at
  least 0.8 s + 0.2 D >= D apart (4.4 m by default: h > h0, no threat window at the start either).
* **Graph** (Assumption 3, O(N) edges, about 3 per agent): the leader sends to slot 0 of each layer's
  inner ring, and to the opposite slot too where the ring has at least 4 agents; neighbours on a ring
  exchange messages both ways (a bidirectional cycle); every agent of ring k >= 1 receives from the agent
  of ring k - 1 nearest in phase. Slot 0 of the two inner rings link both ways, which connects the
  layers. Every agent is then reachable from the leader (inner ring, round it, then outward), and the
  followers' subgraph is connected.
* **Obstacles**: by default max(1, (N + M) // 32), radius 1 m, on straight lines ("line" motion) at a
  seeded speed in [0.8, 1.5] m/s (the paper's range). Obstacle k crosses the team at t_k = duration
  (0.3 + 0.5 (k + 1/2) / K), passing within R / 2 of the leader (the formation's centre) then, on a
  heading spread around the circle (2 pi k / K plus seeded jitter, redrawn until the start is clear).
  Layers cycle "both", "ground", "air" (only layers that have agents). Each starts at least
  :data:`OBSTACLE_START_GAP` beyond the team at t = 0 (its distance from the leader exceeds R + its
  radius + ``obstacle_margin`` + :data:`EXTENT_BOUND` + that gap; a run too short for that raises), and
  moves at least 0.8 m/s relative to the team when it crosses, so it passes through rather than drifting
  along. In a big team it is still inside the outer ring for a good part of the run (swarm_256 is 60 m
  across): that is the point of the benchmark, which exercises the obstacle rows.
* **Defaults**: the paper's controller settings with ``sensing_radius`` = 2 s (10 m: each agent sees its
  ring neighbours and the next rings, about a dozen rows, not the whole team, so ``max_barrier_rows`` is
  16 instead of the default 32, which keeps each QP small; a larger radius made the
  obstacle encounters of swarm_64 worse, not better), the distributed observer, and privacy scheme
  "periodic": the paper's periodic masks (6) without the threat trigger. Measured on swarm_16 (100 s):
  with "ipp" (even with ``threat_directions = "spread"``) the obstacle crossing opens threat windows in
  many agents at once, their undecodable masks bias the observer, the formation error reaches 11 m and
  ugv1/ugv5 come within 1.45 m of each other (165 unsafe steps); with "periodic" the crossing is clean
  (no unsafe step), as with "none". "periodic" keeps the cyber layer's masking and decoding in the loop,
  which a benchmark should pay for. ``privacy.scales`` is left unset: the channel then uses distinct
  scales in [0.8, 1.2] for any team size. No Rerun recording, figures or video (benchmarks), 100 s.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import shlex
import sys
import textwrap
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hmas_mj.analysis.rundir import atomic_path
from hmas_mj.config.scenario import LEADER
from hmas_mj.errors import HmasError, ScenarioError
from hmas_mj.experiments.scenario_toml import to_toml
from hmas_mj.loading import load_scenario

SPACING = 5.0  # [m] default spacing between neighbours in a layer's formation
SAFE_DISTANCE = 2.0  # [m] controller.safe_distance_agents written to the file (the schema's default)
OBSTACLE_MARGIN = 2.5  # [m] controller.obstacle_margin (the paper scenario's)
OBSTACLE_RADIUS = 1.0  # [m] (the paper's obstacle scenarios)
OBSTACLE_SPEEDS = (0.8, 1.5)  # [m/s] range of obstacle speeds (the paper's Table III)
OBSTACLE_START_GAP = 5.0  # [m] clear space between an obstacle's start and the team's area
EXTENT_BOUND = 1.0  # [m] bound on an agent body's extent (models: UAV 0.36, UGV 0.62)
LEADER_RADIUS = 10.0  # [m] the paper's leader circle, the smallest used
OMEGA = 0.07  # [rad/s] the paper's leader and formation rate, the largest used
MAX_SPEED = 1.5  # [m/s] bound on the fastest reference speed w (b + R)
OFFSET_FRACTION = 0.1  # largest initial offset from the reference, as a fraction of (spacing - D)
FLOOR_CLEARANCE = 5.0  # [m] the team's swept area stays this far inside the floor's edge
_START_TRIES = 200  # headings drawn per obstacle before giving up


@dataclass(frozen=True)
class Slot:
    """One place in a layer's formation: ring index, ring radius [m], phase [rad], index on the ring."""

    ring: int
    radius: float
    phase: float
    index: int


def ring_capacity(ring: int, spacing: float) -> int:
    """Most agents ring ``ring`` (radius (ring + 1) spacing) holds with chords >= spacing."""
    radius = (ring + 1) * spacing
    return int(math.floor(math.pi / math.asin(spacing / (2 * radius)) + 1e-9))


def ring_counts(n: int, spacing: float) -> list[int]:
    """Agents per ring for a layer of n: the fewest rings that hold n, shared by capacity.

    Shares are n c_k / C (c_k the capacities, C their sum), rounded down, the rest given one each to the
    rings with the largest remainders (inner first on ties); no ring exceeds its capacity.
    """
    if n <= 0:
        return []
    caps: list[int] = []
    while sum(caps) < n:
        caps.append(ring_capacity(len(caps), spacing))
    total = sum(caps)
    shares = [divmod(n * c, total) for c in caps]
    counts = [q for q, _ in shares]
    order = sorted(range(len(caps)), key=lambda k: (-shares[k][1], k))
    for k in order[: n - sum(counts)]:
        counts[k] += 1
    return counts


def layer_slots(n: int, spacing: float) -> list[Slot]:
    """The formation places of a layer of n agents, ring by ring from the inside."""
    out: list[Slot] = []
    for k, count in enumerate(ring_counts(n, spacing)):
        radius = (k + 1) * spacing
        out += [Slot(k, radius, 2 * math.pi * j / count, j) for j in range(count)]
    return out


def _phase_gap(a: float, b: float) -> float:
    d = (a - b) % (2 * math.pi)
    return min(d, 2 * math.pi - d)


def layer_edges(names: Sequence[str], slots: Sequence[Slot]) -> list[list[str]]:
    """Directed edges inside one layer: ring cycles both ways, and each outer agent fed from inside."""
    edges: list[list[str]] = []
    rings: dict[int, list[int]] = {}
    for i, s in enumerate(slots):
        rings.setdefault(s.ring, []).append(i)
    for members in rings.values():
        m = len(members)
        if m == 2:
            edges += [[names[members[0]], names[members[1]]], [names[members[1]], names[members[0]]]]
        elif m > 2:
            for j in range(m):
                a, b = members[j], members[(j + 1) % m]
                edges += [[names[a], names[b]], [names[b], names[a]]]
    for k in sorted(rings)[1:]:
        inner = rings[k - 1]
        for i in rings[k]:
            src = min(inner, key=lambda q: (_phase_gap(slots[q].phase, slots[i].phase), q))
            edges.append([names[src], names[i]])
    return edges


def _floor_half_size() -> float:
    """[m] half-width of the arena floor (models/arena.xml), which UGVs must not leave."""
    from hmas_mj.config.files import MODELS_DIR

    root = ET.parse(MODELS_DIR / "arena.xml").getroot()
    floor = root.find(".//geom[@name='floor']")
    if floor is None:
        raise ScenarioError(f"{MODELS_DIR / 'arena.xml'}: no geom named 'floor'")
    sx, sy = (float(v) for v in floor.get("size", "").split()[:2])
    return min(sx, sy)


def _uniform(rng: random.Random, lo: float, hi: float) -> float:
    # Only random() is guaranteed the same sequence across Python versions; build uniforms from it.
    return lo + (hi - lo) * rng.random()


def _check_counts(uavs: int, ugvs: int, obstacles: int | None) -> None:
    for key, v in (("uavs", uavs), ("ugvs", ugvs)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ScenarioError(f"{key}: expected a whole number >= 0, got {v!r}")
    if uavs + ugvs == 0:
        raise ScenarioError("uavs, ugvs: a team needs at least one agent (both are 0)")
    if obstacles is not None and (
        isinstance(obstacles, bool) or not isinstance(obstacles, int) or obstacles < 0
    ):
        raise ScenarioError(f"obstacles: expected a whole number >= 0, got {obstacles!r}")


def generate(
    uavs: int,
    ugvs: int,
    *,
    name: str | None = None,
    seed: int = 0,
    duration: float = 100.0,
    obstacles: int | None = None,
    spacing: float | None = None,
    sensing_radius: float | None = None,
) -> dict[str, Any]:
    """Raw scenario data (the TOML structure) for a team of ``uavs`` UAVs and ``ugvs`` UGVs.

    Args:
        uavs, ugvs: agents of each kind (>= 0, together >= 1).
        name: ``run.name`` (default ``swarm_{uavs + ugvs}``).
        seed: seeds the initial offsets and the obstacles, and is the run's ``run.seed``.
        duration: ``run.duration`` [s]; obstacles cross the team at 30-80 % of it.
        obstacles: moving obstacles (default max(1, (uavs + ugvs) // 32)).
        spacing: [m] least distance between neighbours of a layer in the formation (default 5 m, above
            D = 2 m; see the module docstring).
        sensing_radius: ``controller.sensing_radius`` [m] (default 2 spacings).

    Raises:
        ScenarioError: bad counts, a spacing not above the safe distance, a team too large for the
            arena, or a run too short for obstacles to start outside the team and cross it.
    """
    _check_counts(uavs, ugvs, obstacles)
    n = uavs + ugvs
    s, duration, sensing = _check_lengths(spacing, duration, sensing_radius)
    rng = random.Random(seed)
    layers = [("uav", uavs), ("ugv", ugvs)]
    slots = {kind: layer_slots(count, s) for kind, count in layers}
    outer, _, b, w = _circle(slots, ugvs)
    leader0 = (0.0, b)
    names = {kind: [f"{kind}{i + 1}" for i in range(len(slots[kind]))] for kind, _ in layers}
    agents = _agents(layers, slots, names, leader0, s, rng)
    edges = _edges(layers, slots, names, uavs, ugvs)
    n_obs = max(1, n // 32) if obstacles is None else obstacles
    obstacle_list = _obstacles(n_obs, uavs, ugvs, outer, b, w, duration, rng)

    raw: dict[str, Any] = {
        "run": {
            "name": name if name is not None else f"swarm_{n}",
            "duration": duration,
            "physics_dt": 0.002,
            "control_dt": 0.01,
            "seed": seed,
            "eval_window": [min(25.0, 0.25 * duration), duration],
        },
        "leader": {"radius": b, "omega": w, "initial_state": [0.0, b, round(b * w, 9), 0.0]},
        "formation": {"radius": s, "omega": w, "uav_altitude": 20.0},
        "agents": agents,
        "graph": {"edges": edges},
        **({"obstacles": obstacle_list} if obstacle_list else {}),
        "controller": {
            "kind": "qp",
            "lqr_state_weight": 1.0,
            "lqr_input_weight": 40.0,
            "objective": "filter",
            "weights": "auto",
            "safe_distance_agents": SAFE_DISTANCE,
            "obstacle_margin": OBSTACLE_MARGIN,
            "sensing_radius": sensing,
            # About a dozen bodies are in range; 16 slots keep a margin and make each QP 21 rows, not the
            # default 37 (ProxSuite's dense solve costs about in proportion). Beyond 16 the farthest drop.
            "max_barrier_rows": 16,
        },
        "observer": {"kind": "distributed", "gain": 1.5, "initial_error_std": [0.5, 0.05]},
        "comms": {"loss_leader": 0.0, "loss_follower": 0.0},
        "privacy": {
            "scheme": "periodic",
            "amplitude": [0.87, 0.06],
            "sharpness": 0.02,
            "period": 10.0,
            "window": 9.0,
        },
        "output": {"rrd": False, "figures": False, "video": False},
    }
    return raw


def _circle(slots: dict[str, list[Slot]], ugvs: int) -> tuple[dict[str, float], float, float, float]:
    """Each layer's outermost ring radius, the largest R, the leader circle's radius b [m] and the angular
    rate w [rad/s] that keeps the outermost agent under MAX_SPEED; refused if UGVs would leave the floor."""
    outer = {kind: max((sl.radius for sl in ring), default=0.0) for kind, ring in slots.items()}
    R = max(outer.values())
    b = max(LEADER_RADIUS, R)
    w = round(min(OMEGA, MAX_SPEED / (b + R)), 6)
    half = _floor_half_size()
    if ugvs and b + outer["ugv"] > half - FLOOR_CLEARANCE:
        raise ScenarioError(
            f"ugvs: the UGVs' rings reach {outer['ugv']:g} m and the leader circle {b:g} m, so UGVs would "
            f"sweep out to {b + outer['ugv']:g} m, past the arena floor ({half:g} m, less "
            f"{FLOOR_CLEARANCE:g} m); use fewer UGVs or a smaller spacing"
        )
    return outer, R, b, w


def _check_lengths(
    spacing: float | None, duration: float, sensing_radius: float | None
) -> tuple[float, float, float]:
    """The spacing [m], duration [s] and sensing radius [m] to use, or a ScenarioError naming the bad one."""
    s = SPACING if spacing is None else float(spacing)
    if not math.isfinite(s) or s <= SAFE_DISTANCE:
        raise ScenarioError(
            f"spacing: {s} m must exceed controller.safe_distance_agents = {SAFE_DISTANCE} m "
            f"(default {SPACING} m)"
        )
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not duration > 0:
        raise ScenarioError(f"duration: expected a positive number of seconds, got {duration!r}")
    sensing = 2 * s if sensing_radius is None else float(sensing_radius)
    if not math.isfinite(sensing) or sensing <= 0:
        raise ScenarioError(f"sensing_radius: expected a positive number of metres, got {sensing_radius!r}")
    return s, float(duration), sensing


def _agents(
    layers: list[tuple[str, int]], slots: dict[str, list[Slot]], names: dict[str, list[str]],
    leader0: tuple[float, float], s: float, rng: random.Random,
) -> list[dict[str, Any]]:  # fmt: skip
    """UAVs then UGVs, ring by ring; the t = 0 reference is leader + r (sin phase, cos phase), each agent
    offset from it by a seeded draw within OFFSET_FRACTION of the room between neighbours."""
    agents: list[dict[str, Any]] = []
    off_max = OFFSET_FRACTION * (s - SAFE_DISTANCE)
    for kind, _ in layers:
        for nm, sl in zip(names[kind], slots[kind], strict=True):
            rho = _uniform(rng, 0.5, 1.0) * off_max
            ang = _uniform(rng, 0.0, 2 * math.pi)
            x = leader0[0] + sl.radius * math.sin(sl.phase) + rho * math.cos(ang)
            y = leader0[1] + sl.radius * math.cos(sl.phase) + rho * math.sin(ang)
            agent: dict[str, Any] = {
                "name": nm,
                "kind": kind,
                "phase": sl.phase,
                "formation_radius": sl.radius,
                "initial_position": [round(x, 4), round(y, 4)],
                "input_limit": 15.0,
            }
            if kind == "ugv":
                agent["drive"] = "diff"
            agents.append(agent)
    return agents


def _edges(
    layers: list[tuple[str, int]], slots: dict[str, list[Slot]], names: dict[str, list[str]], uavs: int,
    ugvs: int,
) -> list[list[str]]:  # fmt: skip
    """The leader pins each inner ring at slot 0 (and the opposite slot), rings, inward feeds, and one
    two-way link between the layers' slot-0 agents."""
    edges: list[list[str]] = []
    for kind, _ in layers:
        inner = [i for i, sl in enumerate(slots[kind]) if sl.ring == 0]
        if inner:
            edges.append([LEADER, names[kind][inner[0]]])
            if len(inner) >= 4:
                edges.append([LEADER, names[kind][inner[len(inner) // 2]]])
    for kind, _ in layers:
        edges += layer_edges(names[kind], slots[kind])
    if uavs and ugvs:
        edges += [[names["uav"][0], names["ugv"][0]], [names["ugv"][0], names["uav"][0]]]
    return edges


def _obstacles(
    n_obs: int, uavs: int, ugvs: int, outer: dict[str, float], b: float, w: float, duration: float,
    rng: random.Random,
) -> list[dict[str, Any]]:  # fmt: skip
    """Straight-line obstacles crossing the team at 30-80 % of the run, each starting clear of it; their
    layers cycle through those the team has (both, ground, air)."""
    obs_layers = [ly for ly, ok in (("both", uavs and ugvs), ("ground", ugvs), ("air", uavs)) if ok]
    reach = {"both": max(outer.values()), "ground": outer["ugv"], "air": outer["uav"]}
    theta0 = _uniform(rng, 0.0, 2 * math.pi)
    leader0 = (0.0, b)
    obstacle_list: list[dict[str, Any]] = []
    for k in range(n_obs):
        layer = obs_layers[k % len(obs_layers)]
        t_c = duration * (0.3 + 0.5 * (k + 0.5) / n_obs)
        lx, ly = b * math.sin(w * t_c), b * math.cos(w * t_c)  # the formation's centre then
        need = reach[layer] + OBSTACLE_RADIUS + OBSTACLE_MARGIN + EXTENT_BOUND + OBSTACLE_START_GAP
        for attempt in range(_START_TRIES):
            # First the spread heading with jitter; if its start is not clear, any heading.
            if attempt == 0:
                heading = theta0 + 2 * math.pi * k / n_obs + _uniform(rng, -0.3, 0.3)
            else:
                heading = _uniform(rng, 0.0, 2 * math.pi)
            speed = round(_uniform(rng, *OBSTACLE_SPEEDS), 2)
            miss = _uniform(rng, -0.5, 0.5) * reach[layer]
            c, sn = math.cos(heading), math.sin(heading)
            vx, vy = round(speed * c, 4), round(speed * sn, 4)
            # Crossing point beside the centre, across the heading; start = that point - v t_c.
            px, py = lx - miss * sn, ly + miss * c
            sx, sy = round(px - vx * t_c, 3), round(py - vy * t_c, 3)
            # Clear of the team at t = 0, and through it at the paper's speeds relative to the team
            # (not drifting along with it).
            rel = math.hypot(vx - b * w * math.cos(w * t_c), vy + b * w * math.sin(w * t_c))
            if math.dist((sx, sy), leader0) >= need and rel >= OBSTACLE_SPEEDS[0]:
                break
        else:
            raise ScenarioError(
                f"duration: in {duration:g} s an obstacle at <= {OBSTACLE_SPEEDS[1]} m/s cannot start "
                f"{need:.0f} m from the team's centre and cross the team; use a longer duration or "
                f"obstacles = 0"
            )
        obstacle_list.append(
            {
                "name": f"obstacle{k + 1}",
                "layer": layer,
                "radius": OBSTACLE_RADIUS,
                "motion": {"kind": "line", "start": [sx, sy], "velocity": [vx, vy]},
            }
        )
    return obstacle_list


def summary(raw: dict[str, Any]) -> str:
    """One line about a generated scenario: team, rings, graph, obstacles, motion."""
    agents = raw["agents"]
    parts = []
    for kind in ("uav", "ugv"):
        radii = sorted({a["formation_radius"] for a in agents if a["kind"] == kind})
        count = sum(a["kind"] == kind for a in agents)
        if count:
            parts.append(f"{count} {kind.upper()}s on {len(radii)} rings (to {radii[-1]:g} m)")
    e = len(raw["graph"]["edges"])
    k = len(raw.get("obstacles", []))
    ld = raw["leader"]
    return (
        f"{' + '.join(parts)}, {e} edges ({e / len(agents):.2f} per agent), {k} obstacle{'s' * (k != 1)}, "
        f"leader circle {ld['radius']:g} m at {ld['omega']:g} rad/s, {raw['run']['duration']:g} s"
    )


def write_scenario(raw: dict[str, Any], path: Path, *, header: str | None = None) -> Path:
    """Write raw scenario data as TOML, checked by :func:`load_scenario`, atomically.

    The text goes to a temporary file beside ``path``, is loaded and validated from there, and only then
    renamed to ``path``; a scenario that does not validate leaves nothing behind.

    Args:
        raw: scenario data as :func:`generate` returns it (TOML types only).
        path: the file to write (its folder is created if missing).
        header: comment text put first (each line gets a ``# `` prefix).

    Raises:
        ScenarioError: the data does not validate (the message names ``path`` and the bad key).
    """
    path = Path(path)
    text = to_toml(raw)
    if header:
        text = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines()) + "\n" + text
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, unique=True) as tmp:  # validated before it takes the name
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        try:
            load_scenario(tmp)
        except ScenarioError as e:
            reason = str(e).removeprefix(f"{tmp}: ")
            raise ScenarioError(f"{path}: the generated scenario does not validate: {reason}") from None
    return path


def _command_line(args: argparse.Namespace) -> str:
    """The ``hmas-mj generate`` command that reproduces ``args`` (for the file's header)."""
    words = [
        "hmas-mj",
        "generate",
        "--uavs",
        str(args.uavs),
        "--ugvs",
        str(args.ugvs),
        "--out",
        str(args.out),
    ]
    if args.name is not None:
        words += ["--name", args.name]
    if args.seed != 0:
        words += ["--seed", str(args.seed)]
    if args.duration != 100.0:
        words += ["--duration", f"{args.duration:g}"]
    for flag, value in (
        ("--obstacles", args.obstacles),
        ("--spacing", args.spacing),
        ("--sensing-radius", args.sensing_radius),
    ):
        if value is not None:
            words += [flag, f"{value:g}"]
    return shlex.join(words)


def add_parser(subparsers: Any) -> None:
    """Add ``generate`` to the ``hmas-mj`` sub-command parsers (``subparsers.add_parser``)."""
    g = subparsers.add_parser(
        "generate", help="write a large UAV/UGV team scenario (layered rings) for scaling benchmarks"
    )
    g.add_argument("--uavs", type=int, required=True, help="number of UAVs (>= 0)")
    g.add_argument("--ugvs", type=int, required=True, help="number of UGVs (>= 0)")
    g.add_argument("--out", type=Path, required=True, help="scenario file to write (TOML)")
    g.add_argument("--name", default=None, help="run.name (default swarm_N, N the team size)")
    g.add_argument("--seed", type=int, default=0, help="seed of offsets and obstacles, and run.seed")
    g.add_argument("--duration", type=float, default=100.0, help="run.duration [s] (default 100)")
    g.add_argument("--obstacles", type=int, default=None, help="moving obstacles (default max(1, N // 32))")
    g.add_argument("--spacing", type=float, default=None, help=f"[m] neighbour spacing (default {SPACING:g})")
    g.add_argument("--sensing-radius", type=float, default=None, help="[m] (default 2 spacings)")
    g.add_argument("--force", action="store_true", help="overwrite an existing file")
    g.set_defaults(handler=command)


def command(args: argparse.Namespace) -> int:
    """Run ``hmas-mj generate``: 0 when written, 2 for bad input (nothing is written then)."""
    out = Path(args.out)
    try:
        keys = ("name", "seed", "duration", "obstacles", "spacing", "sensing_radius")
        options = {k: getattr(args, k) for k in keys}
        raw = generate(args.uavs, args.ugvs, **options)
        if out.exists() and not args.force:
            raise ScenarioError(f"{out}: file exists; pass --force to overwrite it")
        if out.exists() and not out.is_file():
            raise ScenarioError(f"{out}: not a file")
        header = "\n".join(
            [
                f"Generated with `{_command_line(args)}`",
                "(hmas_mj/experiments/generate.py, whose docstring explains the design). "
                "Do not edit: regenerate.",
                *textwrap.wrap(f"{summary(raw)}.", 106, break_on_hyphens=False),
            ]
        )
        write_scenario(raw, out, header=header)
    except HmasError as e:
        print(f"hmas-mj generate: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"hmas-mj generate: error: {out}: cannot write: {e.strerror}", file=sys.stderr)
        return 2
    print(f"{out}: {summary(raw)}")
    return 0


def read_scenario_data(path: Path) -> dict[str, Any]:
    """The raw data of a scenario file (comments dropped), to compare with :func:`generate`'s."""
    return tomllib.loads(Path(path).read_text(encoding="utf-8"))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hmas_mj.experiments.generate ...``: the same as ``hmas-mj generate ...``."""
    parser = argparse.ArgumentParser(prog="hmas-mj")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["generate", *(sys.argv[1:] if argv is None else argv)])
    return command(args)


if __name__ == "__main__":
    sys.exit(main())
