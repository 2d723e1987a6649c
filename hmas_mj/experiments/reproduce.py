"""``hmas-mj reproduce``: the paper's Tables I-III measured here, beside the paper's values.

Each table is a sweep (:mod:`hmas_mj.experiments.sweep`) of the shipped scenario files, run in parallel over the
machine's cores into ``DIR/runs/TABLE/`` (so an interrupted ``reproduce`` resumes where it stopped, and
every run's ``metrics.json`` is kept); every figure is one :class:`Row` (table, item, metric, measured,
spread over seeds, paper value), written to ``DIR/tables.csv`` and as Markdown to ``DIR/tables.md``. The
README's tables are the same Markdown, pasted between ``<!-- reproduce:tableN:begin/end -->`` markers
by ``--readme README.md``.

Scenarios (``scenarios/``):
    Table I    privacy_agent4.toml (ipp masks, eavesdropper on ugv4, window 25-75 s), the eavesdropper family
               on the same run, and keyed ipp / modal masks over ``KEYED_KEYS`` keys
    Table II   privacy_agent4.toml at the paper's four loss levels, ``seeds`` seeds each, masked and with
               the masks off
    Table III  obstacle_{low_speed_crossing, medium_speed_cutin, high_speed_headon}.toml, with the
               CLF-ECBF QP and, for contrast, with the barriers off (``controller.kind = "nominal"``)
"""

from __future__ import annotations

import csv
import io
import json
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hmas_mj.workers import WorkerPool

PAPER_TABLES = json.loads((Path(__file__).resolve().parent / "paper_tables.json").read_text())
# Table II's loss levels (leader -> follower, follower -> follower).
LOSS_LEVELS = {
    name: tuple(v["loss"]) for name, v in PAPER_TABLES["table_II_packet_loss"].items() if name != "note"
}

TABLES = ("1", "2", "3")
TITLES = {
    "1": "Table I: privacy of the tapped agent (ugv4), errors against the private value it sent",
    "2": "Table II: observation and formation RMSE under packet loss",
    "3": "Table III: dynamic obstacles, the full design (distributed observer, ipp masks, threat trigger)",
}
NOTES = {
    "1": "The paper-preset rows are a calibration: the scales of errata 20 were chosen to give the paper's "
    "numbers, and the gain is their ratio c_4 / |c_4 - c_3| for any controller or plant (the closed-form row). "
    "The eavesdropper rows are measurements against attackers that use the public schedule and mask family, "
    "and (inversion) the links into ugv4 and the public observer (docs/privacy.md); the keyed rows draw the "
    "constants from a key instead.",
    "2": "The masked observation RMSE does not move with loss: it is the residual (c_j - c_i) mu b of the "
    "masks, which a held message (evolving with the leader model) carries as well as a fresh one; the "
    "masks-off rows show what loss alone does to the observer.",
}
OBSTACLE_CASES = ("low_speed_crossing", "medium_speed_cutin", "high_speed_headon")

# (scenario path, points, seeds, label) -> metrics of every (point, seed), point by point, seeds in order.
# A point is {dotted key: value text}; the CLI's runner is a resumable sweep (hmas_mj.experiments.sweep).
Runner = Callable[[Path, list[dict[str, str]], list[int], str], list[dict[str, Any]]]


@dataclass(frozen=True)
class Row:
    """One measured figure beside the paper's (``paper`` is None where the paper gives none)."""

    table: str
    item: str
    metric: str
    unit: str
    measured: float | None
    std: float | None  # over seeds (None for a single run)
    runs: int
    paper: float | None


def _stats(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    a = np.array([np.nan if v is None else v for v in values], float)
    if not np.isfinite(a).all():
        return None, None
    return float(a.mean()), (float(a.std(ddof=1)) if a.size > 1 else None)


KEYED_KEYS = 5  # keys per keyed scheme in Table I (the full comparison: ``hmas-mj study privacy``)
KEYED_SPREAD = "0.1"  # keyed scales c_j ~ U[0.9, 1.1]: the naive gain is then at least 0.9 / 0.2 = 4.5


def _attacker_rows(block: Sequence[dict[str, Any]], item: str, agent: str) -> list[Row]:
    """Per eavesdropper, the privacy gain on ``agent`` against its weakest receiver, mean over the runs."""
    rows = []
    from hmas_mj.config.scenario import ATTACKERS

    for att in ATTACKERS:
        gains = [m["privacy"].get("eavesdroppers", {}).get("attackers", {}).get(att, {}).get("privacy_gain", {})
                 .get(agent) for m in block]  # fmt: skip
        mean, std = _stats(gains)
        rows.append(Row("1", item, f"privacy gain, {att} eavesdropper", "x", mean, std, len(block), None))
    return rows


def table_i(path: Path, run: Runner) -> list[Row]:
    """Table I's rows from the privacy scenario ``path`` (the shipped privacy_agent4.toml)."""
    from hmas_mj.cyber.comms import PAPER_SCALES

    (m,) = run(path, [{}], [0], "table1")
    p = m["privacy"]["against_private"]
    paper = PAPER_TABLES["table_I_privacy_agent4"]
    item = f"ipp, paper preset (calibrated), {m['eval_window'][0]:g}-{m['eval_window'][1]:g} s"
    c4, c3 = PAPER_SCALES[4], PAPER_SCALES[3]
    rows = [
        Row("1", item, "attacker RMSE", "m", p["attacker_rmse"], None, 1, paper["attacker_rmse_m"]),
        Row("1", item, "legitimate neighbour RMSE", "m", p["neighbour_rmse"], None, 1,
            paper["legitimate_neighbour_rmse_m"]),
        Row("1", item, "maximum attacker error", "m", p["attacker_max"], None, 1,
            paper["max_attacker_error_m"]),
        Row("1", item, "privacy gain", "x", p["privacy_gain"], None, 1, paper["privacy_gain"]),
        Row("1", item, "privacy gain, closed form c_4 / abs(c_4 - c_3) of the scales", "x", c4 / abs(c4 - c3), None,
            1, paper["privacy_gain"]),
    ]  # fmt: skip
    rows += _attacker_rows([m], "ipp, paper preset: ugv4 against its weakest receiver", "ugv4")
    # Keyed masks: the scales, phase, sharpness and direction drawn from privacy.key.
    for scheme in ("ipp", "modal"):
        points = [
            {"privacy.scheme": scheme, "privacy.preset": "keyed", "privacy.key": str(k),
             "privacy.scale_spread": KEYED_SPREAD}
            for k in range(KEYED_KEYS)
        ]  # fmt: skip
        block = run(path, points, [0], f"table1_{scheme}_keyed")
        label = (
            f"{scheme}, keyed (spread {KEYED_SPREAD}, {KEYED_KEYS} keys): ugv4 against its weakest receiver"
        )
        rows += _attacker_rows(block, label, "ugv4")
        mean, std = _stats([b["observer_rmse"] for b in block])
        rows.append(Row("1", label, "observation RMSE", "m", mean, std, len(block), None))
    return rows


def table_ii(path: Path, run: Runner, seeds: int = 10) -> list[Row]:
    """Table II's rows: the privacy scenario ``path`` at the paper's loss levels, ``seeds`` seeds each."""
    points = [
        {"comms.loss_leader": f"{ll}", "comms.loss_follower": f"{lf}"} for ll, lf in LOSS_LEVELS.values()
    ]
    metrics = run(path, points, list(range(seeds)), "table2")
    # The same levels with the masks off: what packet loss does by itself.
    bare = run(path, [{**pt, "privacy.scheme": "none"} for pt in points], list(range(seeds)), "table2_none")
    paper = PAPER_TABLES["table_II_packet_loss"]
    rows = []
    for i, (name, (ll, lf)) in enumerate(LOSS_LEVELS.items()):
        block = metrics[i * seeds : (i + 1) * seeds]
        item = f"{name} ({ll:.0%} / {lf:.0%})"
        for metric, key, ref in (
            ("observation RMSE", "observer_rmse", "observation_rmse_m"),
            ("formation RMSE", "formation_rmse", "formation_rmse_m"),
        ):
            mean, std = _stats([m[key] for m in block])
            rows.append(Row("2", item, metric, "m", mean, std, len(block), paper[name][ref]))
        for metric, key in (
            ("masks off: observation RMSE", "observer_rmse"),
            ("masks off: formation RMSE", "formation_rmse"),
        ):
            mean, std = _stats([m[key] for m in bare[i * seeds : (i + 1) * seeds]])
            rows.append(Row("2", item, metric, "m", mean, std, seeds, None))
        mean, _ = _stats([m["comms"]["measured_loss_follower"] for m in block])
        rows.append(Row("2", item, "measured follower loss", "-", mean, None, len(block), lf))
    return rows


def table_iii(scenarios: Path, run: Runner) -> list[Row]:
    paper = PAPER_TABLES["table_III_dynamic_obstacles"]
    rows = []
    for c in OBSTACLE_CASES:  # each file with the CLF-ECBF QP and with the barriers off
        points = [{}, {"controller.kind": "nominal"}]
        m, off = run(scenarios / f"obstacle_{c}.toml", points, [0], f"table3_{c}")
        ref = paper[c]
        label = c.replace("_", " ").replace("cutin", "cut-in").replace("headon", "head-on")
        item = f"{label} ({ref['speed_mps']:g} m/s)"
        rows += [
            Row("3", item, "min distance to the obstacle", "m", m["min_distance_obstacle"], None, 1,
                ref["min_distance_m"]),
            Row("3", item, "min distance minus the required one", "m", m.get("worst_obstacle_margin"), None, 1,
                None),
            Row("3", item, "mean formation error", "m", m["formation_error_mean"], None, 1,
                ref["avg_formation_error_m"]),
            Row("3", item, "formation RMSE", "m", m["formation_rmse"], None, 1, None),
            Row("3", item, "peak formation error", "m", m.get("formation_error_max"), None, 1, None),
            Row("3", item, "observation RMSE", "m", m["observer_rmse"], None, 1, None),
            Row("3", item, "infeasible steps", "-", float(m["qp"]["infeasible_steps"]), None, 1, None),
            Row("3", item, "unsafe steps", "-", float(m["safety_violations"]), None, 1, 0.0),
            Row("3", item, "barriers off: min distance", "m", off["min_distance_obstacle"], None, 1, None),
            Row("3", item, "barriers off: unsafe steps", "-", float(off["safety_violations"]), None, 1, None),
        ]  # fmt: skip
    return rows


def reproduce(tables: Sequence[str], run: Runner, scenarios: Path, seeds: int = 10) -> list[Row]:
    """Rows of the chosen tables (``"1"``, ``"2"``, ``"3"``), in table order."""
    unknown = sorted(set(tables) - set(TABLES))
    if unknown:
        raise ValueError(f"--table: unknown {', '.join(unknown)}; choose from {', '.join(TABLES)}")
    rows: list[Row] = []
    for t in TABLES:
        if t in tables:
            if t == "1":
                rows += table_i(scenarios / "privacy_agent4.toml", run)
            elif t == "2":
                rows += table_ii(scenarios / "privacy_agent4.toml", run, seeds)
            else:
                rows += table_iii(scenarios, run)
    return rows


def _fmt(x: float | None, unit: str) -> str:
    if x is None:
        return "-"
    if unit == "-" and float(x).is_integer():
        return f"{int(x)}"
    return f"{x:#.4g}".rstrip(".") if abs(x) < 1e4 else f"{x:.3e}"  # 4 digits, trailing zeros kept


def markdown(rows: Sequence[Row], table: str) -> str:
    """One table's Markdown: measured (+- std over seeds) beside the paper's value."""
    sel = [r for r in rows if r.table == table]
    if not sel:
        return ""
    runs = {r.runs for r in sel}
    lines = [
        f"**{TITLES[table]}** ({'/'.join(str(n) for n in sorted(runs))} run(s) per item)",
        "",
        "| item | metric | measured | paper |",
        "| --- | --- | --- | --- |",
    ]
    for r in sel:
        unit = "" if r.unit == "-" else f" [{r.unit}]"
        value = _fmt(r.measured, r.unit)
        if r.std is not None:
            value += f" +- {r.std:.2g}"
        paper = "-" if r.paper is None else f"{r.paper:g}"  # as the paper prints it
        lines.append(f"| {r.item} | {r.metric}{unit} | {value} | {paper} |")
    if table in NOTES:
        lines += ["", NOTES[table]]
    return "\n".join(lines)


def tables_csv(rows: Sequence[Row]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(Row.__dataclass_fields__), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in asdict(r).items()})
    return buf.getvalue()


def tables_markdown(rows: Sequence[Row]) -> str:
    return "\n\n".join(md for t in TABLES if (md := markdown(rows, t))) + "\n"


def update_readme(readme: Path, rows: Sequence[Row]) -> list[str]:
    """Replace each measured table's block between its markers in ``readme``; returns the tables done.

    Raises ValueError naming the missing marker (nothing is written then).
    """
    text = readme.read_text()
    done = []
    for t in TABLES:
        md = markdown(rows, t)
        if not md:
            continue
        begin, end = f"<!-- reproduce:table{t}:begin -->", f"<!-- reproduce:table{t}:end -->"
        pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
        if not pattern.search(text):
            raise ValueError(f"{readme}: no '{begin}' ... '{end}' block to put table {t} in")
        text = pattern.sub(lambda _m, md=md, b=begin, e=end: f"{b}\n{md}\n{e}", text)
        done.append(t)
    from hmas_mj.analysis.rundir import write_text

    write_text(readme, text)
    return done


# ---- runners -------------------------------------------------------------------------------------------


class IncompleteRunsError(RuntimeError):
    """Some runs of a table did not complete (they are kept; rerunning the command redoes only them)."""


def progress_printer(label: str) -> Callable[[int, int], None]:
    def show(done: int, total: int) -> None:
        print(f"{label}: {done}/{total} runs", file=sys.stderr, flush=True)

    return show


def sweep_runner(runs_dir: Path, base: Sequence[str] = (), workers: int | None = None) -> Runner:
    """A :data:`Runner` that runs each block as a resumable sweep into ``runs_dir/LABEL`` (the one pool and
    the one on-disk layout of :mod:`hmas_mj.experiments.sweep`), ``base`` overrides applied to every run.

    Raises (from the runner): KeyboardInterrupt when interrupted, :class:`IncompleteRunsError` when a run
    failed.
    """
    from hmas_mj.experiments import sweep

    def run(path: Path, points: list[dict[str, str]], seeds: list[int], label: str) -> list[dict[str, Any]]:
        t0 = time.perf_counter()
        res = sweep.run_sweep(
            path, points, seeds, runs_dir / label, base=base, workers=workers,
            progress=progress_printer(label),
        )  # fmt: skip
        print(
            f"{label}: {len(res.runs)} runs ({res.n_skipped} already done) "
            f"in {time.perf_counter() - t0:.1f} s",
            file=sys.stderr,
        )
        if res.interrupted:
            raise KeyboardInterrupt
        bad = [r for r in res.runs if r.status != "ok"]
        if bad:
            raise IncompleteRunsError(
                f"{len(bad)} run(s) of {label} did not complete (first: {bad[0].path}: {bad[0].error}); "
                f"rerun the same command to redo only those"
            )
        return [r.metrics for r in res.runs]

    return run


def run_point(job: tuple[str, tuple[str, ...]]) -> dict[str, Any]:
    """Run one scenario with overrides in this process and return its metrics (what a worker runs)."""
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.loading import load_scenario
    from hmas_mj.sim.runner import Simulation

    path, overrides = job
    result = Simulation(load_scenario(path, list(overrides))).run()
    if not result.completed:
        raise IncompleteRunsError(f"{path} {' '.join(overrides)}: run did not complete: {result.error}")
    return compute_metrics(result)


def run_many(
    jobs: Sequence[tuple[str, tuple[str, ...]]],
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    pool: WorkerPool | None = None,
) -> list[dict[str, Any]]:
    """Metrics of every (scenario, overrides) job, in order, nothing written: ``workers`` processes of
    :class:`hmas_mj.workers.WorkerPool` (the sweeps' pool; default the core count), or ``pool``'s (a kept
    pool of :func:`run_point`, whose workers then serve the next call too)."""
    from hmas_mj.workers import Outcome, WorkerPool, cores

    workers = min(workers or cores(), max(1, len(jobs)))
    results: list[Any] = [None] * len(jobs)
    done = 0

    def take(k: int, outcome: Outcome) -> None:
        nonlocal done
        if outcome.kind != "answer":
            raise IncompleteRunsError(f"{jobs[k][0]} {' '.join(jobs[k][1])}: {outcome.error or outcome.kind}")
        results[k] = outcome.value
        done += 1
        if progress:
            progress(done, len(jobs))

    if workers == 1 and pool is None:
        for k, job in enumerate(jobs):
            take(k, Outcome("answer", run_point(job)))
    elif (pool or WorkerPool(run_point, workers, limit=lambda k: None)).run([(j,) for j in jobs], take):
        raise KeyboardInterrupt
    return results


class MemoryRunner:
    """A :data:`Runner` that runs every (point, seed) of a block in memory (:func:`run_many`), ``base``
    overrides applied to every run; with more than one worker, every block on one kept pool (a context
    manager: its workers stop on leaving it, or at :meth:`close`)."""

    def __init__(self, base: Sequence[str] = (), workers: int | None = None):
        from hmas_mj.workers import WorkerPool, cores

        self.base, self.workers = tuple(base), workers or cores()
        self.pool = (
            WorkerPool(run_point, self.workers, limit=lambda k: None, keep=True) if self.workers > 1 else None
        )

    def __call__(
        self, path: Path, points: list[dict[str, str]], seeds: list[int], label: str
    ) -> list[dict[str, Any]]:
        jobs = [
            (str(path), (*self.base, *(f"{k}={v}" for k, v in point.items()), f"run.seed={s}"))
            for point in points
            for s in seeds
        ]
        return run_many(jobs, self.workers, progress_printer(label), self.pool)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()

    def __enter__(self) -> MemoryRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- studies beyond the paper's tables (``hmas-mj study schemes | privacy``) -------------------------------

SCHEMES = ("none", "ipp", "periodic", "vanishing", "permanent", "noise")

# The scheme x eavesdropper comparison: (label, overrides, keyed). Keyed rows run once per key.
PRIVACY_ROWS = (
    ("none", {"privacy.scheme": "none"}, False),
    ("ipp, paper preset (calibrated)", {"privacy.scheme": "ipp", "privacy.preset": "paper"}, False),
    ("ipp, keyed", {"privacy.scheme": "ipp", "privacy.preset": "keyed"}, True),
    ("periodic, keyed", {"privacy.scheme": "periodic", "privacy.preset": "keyed"}, True),
    ("vanishing, keyed", {"privacy.scheme": "vanishing", "privacy.preset": "keyed"}, True),
    ("permanent, keyed", {"privacy.scheme": "permanent", "privacy.preset": "keyed"}, True),
    ("noise, keyed", {"privacy.scheme": "noise", "privacy.preset": "keyed"}, True),
    ("modal, keyed (ours)", {"privacy.scheme": "modal", "privacy.preset": "keyed"}, True),
)


def schemes_table(path: Path, run: Runner) -> str:
    """The six privacy schemes on one scenario: attacker and neighbour errors, gain, accuracy (Markdown)."""
    rows = run(path, [{"privacy.scheme": s} for s in SCHEMES], [0], "schemes")
    lines = [
        f"Privacy schemes on {Path(path).name} (window {rows[0]['eval_window']} s; errors against the "
        f"private value sent, and against the true leader state)",
        "",
        "| scheme | attacker RMSE [m] | neighbour RMSE [m] | gain | attacker RMSE vs leader [m] | "
        "neighbour RMSE vs leader [m] | observation RMSE [m] | formation RMSE [m] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s, m in zip(SCHEMES, rows, strict=True):
        p, q = m["privacy"]["against_private"], m["privacy"]["against_leader"]
        gain = "n/a" if p["privacy_gain"] is None else f"{p['privacy_gain']:.2f}"
        lines.append(
            f"| {s} | {p['attacker_rmse']:.4f} | {p['neighbour_rmse']:.4f} | {gain} "
            f"| {q['attacker_rmse']:.4f} | {q['neighbour_rmse']:.4f} | {m['observer_rmse']:.4f} "
            f"| {m['formation_rmse']:.4f} |"
        )
    return "\n".join(lines)


def _mean_std(values: Sequence[float | None], digits: int = 2) -> str:
    """mean +- std over keys of the finite values ('n/a' where nothing is measured)."""
    vals = [v for v in values if v is not None and np.isfinite(v)]
    if not vals:
        return "n/a"
    mean, std = _stats(vals)
    return f"{mean:.{digits}f} +- {std:.{digits}f}" if std is not None else f"{mean:.{digits}f}"


def privacy_table(path: Path, keys: int = 20, base: Sequence[str] = (), workers: int | None = None) -> str:
    """Every mask scheme against every eavesdropper, every agent tapped in turn (docs/privacy.md).

    Each keyed row runs ``keys`` keys (``privacy.key`` = ``run.seed`` = 0..keys-1); a cell is the mean +- std
    over keys of the smallest privacy gain over the tapped agents and their receivers. Returns Markdown.
    """
    from hmas_mj.config.scenario import ATTACKERS

    # Key k runs with run.seed = k (a sweep crosses points with seeds: these jobs go to the pool as they are)
    jobs, where = [], []
    for label, over, keyed in PRIVACY_ROWS:
        for k in range(keys if keyed else 1):
            point = {"privacy.tapped": '["all"]', **over, "privacy.key": str(k), "run.seed": str(k)}
            jobs.append((str(path), (*base, *(f"{a}={v}" for a, v in point.items()))))
            where.append(label)
    rows = run_many(jobs, workers, progress_printer("privacy"))
    blocks = {lab: [m for m, w in zip(rows, where, strict=True) if w == lab] for lab, _, _ in PRIVACY_ROWS}
    head = rows[0]
    lines = [
        f"Privacy gain (smallest over every tapped agent and its receivers; mean +- std over {keys} keys for "
        f"keyed rows) on {Path(path).name}, window {head['eval_window']} s",
        "",
        "| scheme | runs | " + " | ".join(ATTACKERS) + " | worst key, any attacker | attacker RMSE, best "
        "attacker [m] | prior RMSE, watching the robots [m] | secrecy, best attacker / prior "
        "| observation RMSE [m] | formation RMSE [m] | threat windows [steps] |",
        "| --- | ---: | "
        + " | ".join("---:" for _ in ATTACKERS)
        + " | ---: | ---: | ---: | ---: | ---: | ---: "
        "| ---: |",
    ]
    for label, block in blocks.items():
        att = [m["privacy"]["eavesdroppers"]["attackers"] for m in block]
        cells = [_mean_std([a[name]["min_privacy_gain"] for a in att]) for name in ATTACKERS]
        # the weakest key against its strongest attacker
        key_mins = [min(g) for a in att if (g := [a[n]["min_privacy_gain"] for n in ATTACKERS
                                                  if a[n]["min_privacy_gain"] is not None])]  # fmt: skip
        worst = _mean_std([min(key_mins)]) if key_mins else "n/a"
        best = _mean_std([min(a[n]["min_attacker_rmse"] for n in ATTACKERS) for a in att], 3)
        eav = [m["privacy"]["eavesdroppers"] for m in block]
        prior = _mean_std([e.get("prior", {}).get("min_prior_rmse") for e in eav], 3)
        # per key, the attacker that beats the prior most (the smallest secrecy), then over keys
        secrecy = _mean_std([min((s for n in ATTACKERS if (s := a[n].get("min_secrecy")) is not None),
                                 default=None) for a in att], 3)  # fmt: skip
        obs = _mean_std([m["observer_rmse"] for m in block], 3)
        form = _mean_std([m["formation_rmse"] for m in block], 3)
        threat = _mean_std([m["comms"].get("threat_window_steps", 0) for m in block], 0)
        tail = f" | {worst} | {best} | {prior} | {secrecy} | {obs} | {form} | {threat} |"
        lines.append(f"| {label} | {len(block)} | " + " | ".join(cells) + tail)
    return "\n".join(lines)


def study(
    name: str, path: Path, seeds: int = 10, keys: int = 20, base: Sequence[str] = (),
    workers: int | None = None,
) -> str:  # fmt: skip
    """``hmas-mj study NAME``: one table on one scenario file, run in memory, as Markdown (Tables I and II
    are :func:`table_i` and :func:`table_ii`, the rows ``hmas-mj reproduce`` writes)."""
    if name == "privacy":
        return privacy_table(path, keys, base, workers)
    if name not in ("table1", "table2", "schemes"):
        raise ValueError(f"study: unknown {name!r}; choose from table1, table2, schemes, privacy")
    with MemoryRunner(base, workers) as run:
        if name == "table1":
            return markdown(table_i(path, run), "1")
        if name == "table2":
            return markdown(table_ii(path, run, seeds), "2")
        return schemes_table(path, run)
