"""Search-based falsification: ``hmas-mj falsify FILE --out DIR``.

A safety verdict counts only if it survives a search for its counterexample (in the line of S-TaLiRo,
Breach and VerifAI, which search a system's inputs for the run that breaks a temporal-logic property).
Here the property is "no agent comes inside its required distance", its robustness the run's worst
safety margin measured from MuJoCo positions (``worst_safety_margin`` [m]: negative is a collision), and
the inputs are one obstacle's encounter with the team:

    target       the agent whose reference the obstacle's line is aimed at (any agent of its layer)
    speed        [m/s], angle [deg] to the target reference's velocity, miss [m] beside it, time [s] of
                 the closest approach (the ``encounter`` motion of the scenario format)
    turn_before  [s] how long before the closest approach the obstacle turns onto that line, from a
    turn_angle   [deg] heading that far off it (0: a straight line all along)
    seed         the run's seed: sensing noise, packet loss, wind, initial estimates (drawn by the search)

CMA-ES (the ``cma`` package) minimises the margin over these, scaled to [0, 1], restricted to the
feasibility envelope's "inside" (:mod:`hmas_mj.sim.envelope`): a candidate outside (or unknown) is not run
and scores ``OUTSIDE_PENALTY`` plus how far outside it is, which steers the search back in. The budget
counts MuJoCo runs only. Each run ends ``tail`` seconds after the closest approach (nothing later decides
the margin). The obstacle searched is the scenario's ``--obstacle`` (default its first), or, when the
scenario has none (the paper team), a new one of ``--radius`` in ``--layer``; other obstacles stay.

Runs go through the sweeps' executors (the local worker pool, or Ray). The folder is resumable: the search
state (the CMA-ES object, numpy's random state and the generation being evaluated) is saved before and
after each generation, each finished run is kept, and rerunning the same command (a larger ``--budget``
goes on) skips what is done. Layout of ``DIR``::

    falsify.json        what was asked (scenario and its SHA-256, overrides, bounds, seed)
    state.pkl           the search state
    evaluations.jsonl   one line per candidate: parameters, envelope verdict, margin, run folder
    runs/e0000/         config.toml and metrics.json of each run
    evaluations.csv     the same as a table
    progress.csv        run count, each run's margin and the best so far
    progress.md         the best-so-far margin over the runs, and the worst case
    progress.png        the same as a figure
    worst.toml          the worst case found, as a scenario file that reruns alone
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import math
import pickle
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hmas_mj.config.scenario import Scenario
from hmas_mj.errors import HmasError, ScenarioError, stop_status
from hmas_mj.loading import load_scenario, parse_scenario

#: the searched parameters and their default bounds (time: set from the run's duration when not given)
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "speed": (0.5, 5.0),
    "angle": (0.0, 360.0),
    "miss": (-2.0, 2.0),
    "time": (30.0, 60.0),
    "turn_before": (0.5, 10.0),
    "turn_angle": (-90.0, 90.0),
}
PARAMS = ("target", *DEFAULT_BOUNDS, "seed")
SEED_RANGE = 2**31 - 1
#: [m] what a candidate outside the envelope scores, plus 1 - its smallest escape margin (below 1 there)
OUTSIDE_PENALTY = 10.0
#: candidates (runs or not) per MuJoCo run of the budget before the search gives up finding inside ones
MAX_CANDIDATES_PER_RUN = 50


class FalsifyError(HmasError, ValueError):
    """The falsifier is asked for wrongly (bounds, folder, obstacle, target)."""


@dataclass(frozen=True)
class Request:
    """What one falsification asks for (``falsify.json``)."""

    scenario: str
    sha256: str
    overrides: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    seed: int
    popsize: int
    obstacle: str | None
    layer: str
    radius: float
    target: str | None
    tail: float

    def key(self) -> dict[str, Any]:
        """What must match for a folder to be resumed (the budget may grow)."""
        d = dict(self.__dict__)
        d["bounds"] = {k: list(v) for k, v in self.bounds.items()}
        d["overrides"] = list(self.overrides)
        return d


def parse_bounds(specs: Sequence[str], duration: float) -> dict[str, tuple[float, float]]:
    """``NAME=LO,HI`` specs over :data:`DEFAULT_BOUNDS` (time defaults to [30 s, duration - 10 s])."""
    bounds = dict(DEFAULT_BOUNDS)
    bounds["time"] = (min(30.0, 0.5 * duration), max(min(60.0, duration - 10.0), min(30.0, 0.5 * duration)))
    for spec in specs:
        name, _, rest = spec.partition("=")
        if name not in DEFAULT_BOUNDS:
            known = ", ".join(DEFAULT_BOUNDS)
            raise FalsifyError(f"--bound {spec!r}: unknown parameter {name!r}; one of {known}")
        try:
            lo, hi = (float(v) for v in rest.split(","))
        except ValueError:
            raise FalsifyError(f"--bound {spec!r}: expected NAME=LO,HI with two numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise FalsifyError(f"--bound {spec!r}: need finite LO <= HI")
        bounds[name] = (lo, hi)
    if bounds["speed"][0] <= 0:
        raise FalsifyError("--bound speed: the speed must stay positive")
    if bounds["turn_before"][0] < 0:
        raise FalsifyError("--bound turn_before: a turn comes before the closest approach (>= 0 s)")
    if not (0.0 < bounds["time"][0] and bounds["time"][1] < duration):
        raise FalsifyError(f"--bound time: the closest approach must fall inside the run (0, {duration:g}) s")
    return bounds


def _eligible(scenario: Scenario, layer: str) -> list[str]:
    return [a.name for a in scenario.agents if layer == "both" or (layer == "air") == (a.kind == "uav")]


def candidate(base: Scenario, req: Request, x: np.ndarray) -> tuple[Scenario, dict[str, Any]]:
    """The scenario of one point x in [0, 1]^d (``PARAMS`` order) and its parameters in their units."""
    names = _eligible(base, req.layer)
    if req.target is not None:
        target = req.target
    else:
        target = names[min(int(x[0] * len(names)), len(names) - 1)]
    params: dict[str, Any] = {"target": target}
    for k, name in enumerate(DEFAULT_BOUNDS, start=1):
        lo, hi = req.bounds[name]
        params[name] = float(lo + (hi - lo) * float(np.clip(x[k], 0.0, 1.0)))
    params["seed"] = int(np.clip(x[-1], 0.0, 1.0) * (SEED_RANGE - 1))
    raw = base.to_dict()
    run = raw["run"]
    duration = min(base.run.duration, float(math.ceil(params["time"] + req.tail)))  # (whole seconds: steps)
    t0 = base.run.eval_window[0]
    run.update(seed=params["seed"], duration=duration, eval_window=[t0 if t0 < duration else 0.0, duration])
    raw["output"] = {**raw.get("output", {}), "rrd": False, "figures": False, "video": False}
    obstacles = raw.setdefault("obstacles", [])
    index = next((k for k, o in enumerate(obstacles) if o["name"] == req.obstacle), None)
    if index is None:
        obstacles.append({"name": req.obstacle or "falsifier", "layer": req.layer, "radius": req.radius})
        index = len(obstacles) - 1
    o = obstacles[index]
    o["motion"] = {"kind": "encounter", "target": target, "speed": params["speed"], "angle": params["angle"],
                   "miss": params["miss"], "time": params["time"]}  # fmt: skip
    line = parse_scenario(raw, source=req.scenario).obstacles[index].motion
    start, v = np.array(line.start), np.array(line.velocity)
    t_turn = params["time"] - params["turn_before"]
    turn_at = start + v * max(t_turn, 0.0)
    c, s = math.cos(math.radians(params["turn_angle"])), math.sin(math.radians(params["turn_angle"]))
    before = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])  # the heading before the turn
    first = turn_at - before * max(t_turn, 0.0)
    end = start + v * (base.run.duration + 10.0)
    o["motion"] = {"kind": "waypoints", "points": [first.tolist(), turn_at.tolist(), end.tolist()],
                   "speed": float(np.hypot(*v))}  # fmt: skip
    return parse_scenario(raw, source=req.scenario), params


def envelope_of(sc: Scenario) -> Any:
    """The feasibility envelope of a candidate (no physics)."""
    from hmas_mj.sim.envelope import assess
    from hmas_mj.sim.platforms import make_groups
    from hmas_mj.sim.scene import build_scene

    scene = build_scene(sc)
    return assess(sc, scene, make_groups(scene.model, sc.agents, sc.plant))


def _outside_score(env: Any) -> float:
    worst = min((t.escape_margin for t in env.threats if not t.inside), default=0.0)
    return OUTSIDE_PENALTY + 1.0 - min(max(worst, 0.0), 1.0)


class _Folder:
    """The falsification folder: request, search state, evaluations, runs, reports."""

    def __init__(self, out: Path, req: Request):
        self.out = out
        self.req = req
        self.state = out / "state.pkl"
        self.log = out / "evaluations.jsonl"
        spec = out / "falsify.json"
        if spec.exists():
            try:
                was = json.loads(spec.read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise FalsifyError(f"{spec}: unreadable ({e}); use a new --out folder") from None
            if was != req.key():
                diff = sorted(k for k in req.key() if was.get(k) != req.key()[k])
                raise FalsifyError(f"{out} holds another falsification (it differs in {', '.join(diff)}); "
                                   "use a new --out folder or the same arguments to resume")  # fmt: skip
        elif out.exists() and any(out.iterdir()):
            raise FalsifyError(f"{out} exists and is not a falsification folder; use a new --out folder")
        out.mkdir(parents=True, exist_ok=True)
        _write(spec, json.dumps(req.key(), indent=1) + "\n")

    def evaluations(self) -> list[dict[str, Any]]:
        if not self.log.exists():
            return []
        rows = []
        for line in self.log.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut by a kill: its candidate is evaluated again
                break
        return rows

    def append(self, row: dict[str, Any]) -> None:
        with self.log.open("a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")

    def save(self, state: dict[str, Any]) -> None:
        _write_bytes(self.state, pickle.dumps(state))

    def load(self) -> dict[str, Any] | None:
        if not self.state.exists():
            return None
        return pickle.loads(self.state.read_bytes())  # noqa: S301 - our own file


def _write(path: Path, text: str) -> None:
    _write_bytes(path, text.encode())


def _write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


@dataclass
class FalsifyResult:
    """What a falsification found: every evaluation, the worst inside the envelope, and whether it stopped
    early (interrupted, or no inside candidate found)."""

    evaluations: list[dict[str, Any]]
    worst: dict[str, Any] | None
    runs: int
    interrupted: bool
    note: str | None = None


def falsify(
    scenario: Path, out: Path, budget: int, overrides: Sequence[str] = (), bounds: Sequence[str] = (),
    seed: int = 0, popsize: int = 8, workers: int | None = None, executor: str = "local",
    address: str | None = None, obstacle: str | None = None, layer: str = "both", radius: float = 1.0,
    target: str | None = None, tail: float = 10.0, log: Any = None,
) -> FalsifyResult:  # fmt: skip
    """Search ``scenario`` (with ``overrides``) for its worst safety margin inside the envelope, with a
    budget of ``budget`` MuJoCo runs (module docstring); writes and resumes ``out``."""
    if budget < 1:
        raise FalsifyError(f"--budget {budget}: at least one run")
    base, req = _request(scenario, overrides, bounds, seed, popsize, obstacle, layer, radius, target, tail)
    search = _Search(base, req, _Folder(out, req), log or (lambda msg: None))
    result = search.run(budget, lambda jobs, take: _execute(jobs, executor, workers, address, take))
    write_reports(out, base, req, result)
    return result


def _execute(jobs: list, executor: str, workers: int | None, address: str | None, take: Any) -> bool:
    from hmas_mj.experiments.sweep.jobs import execute

    return execute(jobs, executor, workers, address, take)


def _request(
    scenario: Path, overrides: Sequence[str], bounds: Sequence[str], seed: int, popsize: int,
    obstacle: str | None, layer: str, radius: float, target: str | None, tail: float,
) -> tuple[Scenario, Request]:  # fmt: skip
    """The base scenario and the checked request (nothing written yet)."""
    if popsize < 2:
        raise FalsifyError(f"--popsize {popsize}: CMA-ES needs at least 2 candidates a generation")
    if layer not in ("air", "ground", "both"):
        raise FalsifyError(f"--layer {layer!r}: one of air, ground, both")
    if not (radius > 0 and tail > 0):
        raise FalsifyError("--radius and --tail must be positive")
    base = load_scenario(scenario, overrides)
    if obstacle is not None:
        found = [o for o in base.obstacles if o.name == obstacle]
        if not found:
            names = ", ".join(o.name for o in base.obstacles) or "none"
            raise FalsifyError(f"--obstacle {obstacle!r}: not in {scenario} (its obstacles: {names})")
        layer, radius = found[0].layer, found[0].radius
    elif base.obstacles:
        obstacle, layer, radius = base.obstacles[0].name, base.obstacles[0].layer, base.obstacles[0].radius
    if target is not None and target not in _eligible(base, layer):
        raise FalsifyError(f"--target {target!r}: not an agent of the layer {layer!r} "
                           f"({', '.join(_eligible(base, layer))})")  # fmt: skip
    req = Request(str(scenario), hashlib.sha256(Path(scenario).read_bytes()).hexdigest(), tuple(overrides),
                  parse_bounds(bounds, base.run.duration), seed, popsize, obstacle, layer, radius, target,
                  tail)  # fmt: skip
    return base, req


class _Search:
    """CMA-ES generations over the folder's evaluations: ask (or take the pending generation back), screen
    each candidate against the envelope, run the inside ones, tell, save."""

    def __init__(self, base: Scenario, req: Request, folder: _Folder, say: Any):
        self.base, self.req, self.folder, self.say = base, req, folder, say
        self.done = {row["evaluation"]: row for row in folder.evaluations()}
        self.state = folder.load()
        if self.state is None:
            # (cma draws from numpy's global generator: its state is kept with the search's, so that a
            # resumed search asks for the candidates an uninterrupted one would)
            es = self._strategy(np.full(len(PARAMS), 0.5), 0)
            self.state = {"es": es, "generation": 0, "pending": None, "numpy": np.random.get_state(),  # noqa: NPY002
                          "next": 0}  # fmt: skip
        else:
            np.random.set_state(self.state["numpy"])  # noqa: NPY002

    def _strategy(self, x0: np.ndarray, restarts: int) -> Any:
        import cma

        opts = {"bounds": [0.0, 1.0], "popsize": self.req.popsize, "seed": self.req.seed + 1 + restarts,
                "verbose": -9}  # fmt: skip
        return cma.CMAEvolutionStrategy(x0, 0.3, opts)

    def runs(self) -> int:
        return sum(1 for r in self.done.values() if r["ran"])

    def run(self, budget: int, execute: Any) -> FalsifyResult:
        state, interrupted, note = self.state, False, None
        while self.runs() < budget:
            if state["pending"] is None:
                state["pending"] = [np.asarray(x, float) for x in state["es"].ask()]
                state["numpy"] = np.random.get_state()  # noqa: NPY002
                self.folder.save(state)
            X, first = state["pending"], state["next"]
            scores, jobs, where = self._screen(X, first, budget)
            if not jobs and first + len(X) > MAX_CANDIDATES_PER_RUN * max(self.runs(), budget):
                note = f"{first + len(X)} candidates for {self.runs()} runs: no more inside the envelope"
                break

            def take(j: int, payload: dict[str, Any], where: list = where, scores: list = scores) -> None:
                k, row = where[j]
                scores[k] = self._ran(row, payload)

            interrupted = execute(jobs, take)
            if interrupted or any(v is None for v in scores):
                break  # (budget reached mid-generation, or stopped: the generation resumes from here)
            self._tell(X, scores, first)
        rows = [self.done[k] for k in sorted(self.done)]
        return FalsifyResult(rows, _worst(rows), self.runs(), interrupted, note)

    def _screen(self, X: list[np.ndarray], first: int, budget: int) -> tuple[list, list, list]:
        """Each candidate's score where known (evaluated before, invalid, outside), and the jobs of the
        inside ones the budget leaves room for, with where their answers go."""
        from hmas_mj.experiments.sweep.jobs import default_timeout

        scores: list[float | None] = [None] * len(X)
        jobs, where = [], []
        for k, x in enumerate(X):
            index = first + k
            if index in self.done:
                scores[k] = self.done[index]["score"]
                continue
            row = {"evaluation": index, "generation": self.state["generation"], "x": x.tolist(), "ran": False,
                   "params": None}  # fmt: skip
            try:  # (an obstacle moving with the target's reference; one the scene refuses, inside a barrier)
                sc, row["params"] = candidate(self.base, self.req, x)
                env = envelope_of(sc)
            except ScenarioError as e:
                scores[k] = self._keep(row, verdict="invalid", reason=str(e), score=OUTSIDE_PENALTY + 1.0)
                continue
            row["verdict"] = env.verdict
            if env.verdict != "inside":
                scores[k] = self._keep(row, reason=(env.reasons or env.unknown)[0], score=_outside_score(env))
            elif self.runs() + len(jobs) < budget:
                jobs.append((sc, False, default_timeout(sc)))
                where.append((k, row))
        return scores, jobs, where

    def _keep(self, row: dict[str, Any], **update: Any) -> float:
        row.update(update)
        self.folder.append(row)
        self.done[row["evaluation"]] = row
        return row["score"]

    def _ran(self, row: dict[str, Any], payload: dict[str, Any]) -> float:
        """Keep a run's files and its evaluation; its score is its worst safety margin."""
        files = payload.get("files") or {}
        metrics = json.loads(files["metrics.json"]) if "metrics.json" in files else {}
        name = f"e{row['evaluation']:04d}"
        run_dir = self.folder.out / "runs" / name
        run_dir.mkdir(parents=True, exist_ok=True)
        for fname in ("config.toml", "metrics.json"):
            if fname in files:
                _write_bytes(run_dir / fname, files[fname])
        margin = metrics.get("worst_safety_margin")
        return self._keep(row, ran=True, run=f"runs/{name}", status=payload["status"],
                          error=payload.get("error"), margin=margin,
                          unsafe_steps=metrics.get("safety_violations"),
                          run_verdict=(metrics.get("envelope") or {}).get("verdict"),
                          score=OUTSIDE_PENALTY if margin is None else float(margin))  # fmt: skip

    def _tell(self, X: list[np.ndarray], scores: list, first: int) -> None:
        state = self.state
        es = state["es"]
        es.tell(X, [float(v) for v in scores])
        if es.stop():  # converged (or flat, all outside): restart from a fresh random point
            restarts = state.get("restarts", 0) + 1
            x0 = np.random.uniform(0.0, 1.0, len(PARAMS))  # noqa: NPY002
            state.update(es=self._strategy(x0, restarts), restarts=restarts)
        state.update(pending=None, next=first + len(X), generation=state["generation"] + 1,
                     numpy=np.random.get_state())  # noqa: NPY002  # fmt: skip
        self.folder.save(state)
        best = _worst(list(self.done.values()))
        self.say(f"generation {state['generation']}: {self.runs()} runs, worst margin "
                 + ("none yet" if best is None else f"{best['margin']:+.3f} m ({best['run']})"))  # fmt: skip


def _worst(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    ran = [r for r in rows if r.get("ran") and r.get("margin") is not None]
    return dict(min(ran, key=lambda r: r["margin"])) if ran else None


def write_reports(out: Path, base: Scenario, req: Request, result: FalsifyResult) -> None:
    """evaluations.csv, progress.csv, progress.md, progress.png and worst.toml from the evaluations."""
    rows = result.evaluations
    cols = ["evaluation", "generation", "verdict", "ran", "status", "margin", "unsafe_steps", *PARAMS,
            "reason", "run"]  # fmt: skip
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for r in rows:
        p = r.get("params") or {}
        w.writerow([r.get(c, p.get(c, "")) if c not in PARAMS else p.get(c, "") for c in cols])
    _write(out / "evaluations.csv", buf.getvalue())
    ran = [r for r in rows if r.get("ran") and r.get("margin") is not None]
    best, progress = math.inf, []
    for n, r in enumerate(ran, start=1):
        best = min(best, r["margin"])
        progress.append((n, r["evaluation"], r["margin"], best))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["run", "evaluation", "margin", "best_so_far"])
    w.writerows(progress)
    _write(out / "progress.csv", buf.getvalue())
    worst = result.worst
    lines = ["# Falsification", "", f"Scenario `{req.scenario}`" + (f" with `{' '.join(req.overrides)}`"
             if req.overrides else "") + f"; {result.runs} MuJoCo runs, "
             f"{sum(1 for r in rows if r.get('verdict') not in ('inside', None))} candidates outside the "
             "envelope (not run). Margin: the run's worst safety margin from MuJoCo positions [m] "
             "(negative: inside a required distance).", ""]  # fmt: skip
    if progress:
        lines += ["| runs | best so far [m] |", "| ---: | ---: |"]
        marks = sorted({max(1, round(len(progress) * f / 10)) for f in range(1, 11)})
        lines += [f"| {n} | {progress[n - 1][3]:+.4f} |" for n in marks]
        lines.append("")
    if worst is not None:
        p = worst["params"]
        lines += [f"Worst case: {worst['run']} (evaluation {worst['evaluation']}), margin "
                  f"{worst['margin']:+.4f} m, {worst['unsafe_steps']} unsafe steps; target {p['target']}, "
                  f"speed {p['speed']:.2f} m/s, angle {p['angle']:.1f} deg, miss {p['miss']:+.2f} m, closest "
                  f"approach at {p['time']:.2f} s, turn {p['turn_angle']:+.1f} deg {p['turn_before']:.2f} s "
                  f"before, seed {p['seed']}. Rerun it alone: `hmas-mj run worst.toml --out DIR`.",
                  ""]  # fmt: skip
        sc, _ = candidate(base, req, np.asarray(worst["x"]))
        raw = sc.to_dict()
        raw["run"]["name"] = f"{base.run.name}_falsified"
        raw["output"] = {**raw["output"], "rrd": True, "figures": True}
        import tomli_w

        header = (
            f"# The worst case `hmas-mj falsify` found for {req.scenario} (evaluation "
            f"{worst['evaluation']}: worst safety margin {worst['margin']:+.4f} m). Reruns alone.\n"
        )
        _write(out / "worst.toml", header + tomli_w.dumps(raw))
    if result.note:
        lines += [result.note, ""]
    _write(out / "progress.md", "\n".join(lines))
    if progress:
        _plot_progress(out / "progress.png", progress)


def _plot_progress(path: Path, progress: Sequence[tuple[int, int, float, float]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [p[0] for p in progress]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    ax.scatter(n, [p[2] for p in progress], s=10, color="tab:blue", alpha=0.6, label="each run")
    ax.step(n, [p[3] for p in progress], where="post", color="tab:red", label="worst so far")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_xlabel("MuJoCo runs")
    ax.set_ylabel("worst safety margin [m]")
    ax.legend(loc="upper right", frameon=False)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_parser(subparsers: Any) -> None:
    """Add the ``falsify`` subcommand (its handler is :func:`command`)."""
    p = subparsers.add_parser(
        "falsify",
        help="search a scenario's obstacle encounters for its worst safety margin inside the envelope",
        description="CMA-ES over one obstacle's encounter (target, speed, angle, miss, time, a turn before "
        "it, the run's seed), restricted to the feasibility envelope's inside, minimising the worst "
        "safety margin measured in MuJoCo. Rerun the same command to resume. See docs/safety_campaign.md.",
    )
    p.add_argument("scenario", type=Path, help="scenario file (TOML)")
    p.add_argument("--out", type=Path, required=True, help="falsification folder (created; reused to resume)")
    p.add_argument("--budget", type=int, default=300, help="MuJoCo runs (default 300)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key in every run (repeatable)")  # fmt: skip
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO,HI",
                   help=f"a parameter's range ({', '.join(DEFAULT_BOUNDS)}; repeatable)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="the search's seed (default 0)")
    p.add_argument("--popsize", type=int, default=8, help="candidates per CMA-ES generation (default 8)")
    p.add_argument(
        "--workers", type=int, default=None, help="processes (default: the core count) or Ray tasks"
    )
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="local process pool or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (with --executor ray)")
    p.add_argument("--obstacle", default=None, help="the obstacle searched (default: the scenario's first)")
    p.add_argument("--layer", default="both", help="a new obstacle's layer when the scenario has none")
    p.add_argument("--radius", type=float, default=1.0, help="a new obstacle's radius [m]")
    p.add_argument("--target", default=None, help="aim every encounter at this agent (default: searched)")
    p.add_argument("--tail", type=float, default=10.0, help="seconds run after the closest approach")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(handler=command)


def command(args: argparse.Namespace) -> int:
    """Run ``hmas-mj falsify``: 0 done (a counterexample or not), 1 a run failed, 2 bad input, 130 stopped
    (Ctrl-C), 143 terminated (SIGTERM)."""
    try:
        result = falsify(
            args.scenario, args.out, args.budget, args.overrides, args.bound, args.seed, args.popsize,
            args.workers, args.executor, args.address, args.obstacle, args.layer, args.radius, args.target,
            args.tail, log=None if args.quiet else (lambda m: print(m, file=sys.stderr)),
        )  # fmt: skip
    except HmasError as e:
        print(f"hmas-mj: error: {e}", file=sys.stderr)
        return 2
    w = result.worst
    print(f"{result.runs} runs; worst safety margin inside the envelope: "
          + ("none run" if w is None else f"{w['margin']:+.4f} m ({w['unsafe_steps']} unsafe steps, "
             f"{args.out / 'worst.toml'})"))  # fmt: skip
    if result.note:
        print(f"hmas-mj: {result.note}", file=sys.stderr)
    if result.interrupted:
        print(f"hmas-mj: interrupted; rerun the same command to resume ({args.out})", file=sys.stderr)
        return stop_status()
    failed = [r for r in result.evaluations if r.get("ran") and r.get("status") != "ok"]
    return 1 if failed else 0
