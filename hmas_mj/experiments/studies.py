"""Studies over many runs: the paper's Tables I and II, and the comparison of the privacy schemes.

Each point is a normal run of a scenario file with ``--set`` overrides (nothing written to disk), run in
a process pool over the machine's cores; the results are returned in the order asked, so a study is
deterministic whatever the number of workers. ``hmas-mj study NAME`` prints the table as Markdown.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

PAPER_TABLES = json.loads((Path(__file__).resolve().parent / "paper_tables.json").read_text())

# Table II's loss levels (leader -> follower, follower -> follower).
LOSS_LEVELS = {
    name: tuple(v["loss"]) for name, v in PAPER_TABLES["table_II_packet_loss"].items() if name != "note"
}
SCHEMES = ("none", "ipp", "periodic", "vanishing", "permanent", "noise")


def run_point(job: tuple[str, tuple[str, ...]]) -> dict[str, Any]:
    """Run one scenario with overrides and return its metrics (the function a worker runs)."""
    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.config.scenario import load_scenario
    from hmas_mj.sim.runner import Simulation

    path, overrides = job
    result = Simulation(load_scenario(path, list(overrides))).run()
    if not result.completed:
        raise RuntimeError(f"{path} {' '.join(overrides)}: run did not complete: {result.error}")
    return compute_metrics(result)


def run_many(
    jobs: Sequence[tuple[str, tuple[str, ...]]],
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Metrics of every job, in order; ``workers`` processes (default: the core count)."""
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        out = []
        for k, job in enumerate(jobs):
            out.append(run_point(job))
            if progress:
                progress(k + 1, len(jobs))
        return out
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_point, job): k for k, job in enumerate(jobs)}
        done = 0
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            done += 1
            if progress:
                progress(done, len(jobs))
    return results  # type: ignore[return-value]


def _stats(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(values, float)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def table_i(
    path: str, workers: int | None = None, progress: Callable | None = None, base: tuple[str, ...] = ()
) -> str:
    """Table I: the privacy figures of the tapped agent, beside the paper's, and the ``none`` scheme's.

    ``base`` overrides apply to every run (e.g. a shorter duration).
    """
    rows = run_many([(path, base), (path, (*base, "privacy.scheme=none"))], workers, progress)
    paper = PAPER_TABLES["table_I_privacy_agent4"]
    ipp, none = rows[0], rows[1]
    p = ipp["privacy"]["against_private"]
    lines = [
        f"Table I: eavesdropper on {ipp['privacy']['tapped_agent']}, window {ipp['eval_window']} s "
        f"(steps {ipp['privacy']['window_steps'][0]}-{ipp['privacy']['window_steps'][1]}); "
        f"errors against the private value the agent sent",
        "",
        "| metric | measured (ipp) | paper |",
        "| --- | --- | --- |",
        f"| attacker RMSE [m] | {p['attacker_rmse']:.4f} | {paper['attacker_rmse_m']} |",
        f"| legitimate neighbour RMSE [m] | {p['neighbour_rmse']:.4f} "
        f"| {paper['legitimate_neighbour_rmse_m']} |",
        f"| maximum attacker error [m] | {p['attacker_max']:.4f} | {paper['max_attacker_error_m']} |",
        f"| privacy gain | {p['privacy_gain']:.2f}x | {paper['privacy_gain']}x |",
        "",
        "| accuracy | ipp | none (no masks) |",
        "| --- | --- | --- |",
        f"| observation RMSE [m] | {ipp['observer_rmse']:.4f} | {none['observer_rmse']:.4g} |",
        f"| formation RMSE [m] | {ipp['formation_rmse']:.4f} | {none['formation_rmse']:.4g} |",
    ]
    return "\n".join(lines)


def table_ii(
    path: str, seeds: int = 10, workers: int | None = None, progress: Callable | None = None,
    base: tuple[str, ...] = (),
) -> str:  # fmt: skip
    """Table II: observation and formation RMSE per loss level, mean and std over ``seeds`` seeds."""
    jobs = [
        (path, (*base, f"comms.loss_leader={ll}", f"comms.loss_follower={lf}", f"run.seed={s}"))
        for ll, lf in LOSS_LEVELS.values()
        for s in range(seeds)
    ]
    rows = run_many(jobs, workers, progress)
    paper = PAPER_TABLES["table_II_packet_loss"]
    lines = [
        f"Table II: {seeds} seeds per level (mean +- std); loss rates (leader->follower, follower->follower)",
        "",
        "| level | loss | observation RMSE [m] | paper | formation RMSE [m] | paper | measured loss |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    ideal: tuple[float, float] | None = None
    for i, (name, (ll, lf)) in enumerate(LOSS_LEVELS.items()):
        block = rows[i * seeds : (i + 1) * seeds]
        o = _stats([m["observer_rmse"] for m in block])
        f = _stats([m["formation_rmse"] for m in block])
        ml = _stats([m["comms"]["measured_loss_leader"] for m in block])[0]
        mf = _stats([m["comms"]["measured_loss_follower"] for m in block])[0]
        if ideal is None:
            ideal = (o[0], f[0])
        rel = f" ({100 * (o[0] / ideal[0] - 1):+.1f}%, {100 * (f[0] / ideal[1] - 1):+.1f}%)" if i else ""
        lines.append(
            f"| {name}{rel} | {ll:.0%} / {lf:.0%} | {o[0]:.4f} +- {o[1]:.4f} "
            f"| {paper[name]['observation_rmse_m']} | {f[0]:.4f} +- {f[1]:.4f} "
            f"| {paper[name]['formation_rmse_m']} | {ml:.2%} / {mf:.2%} |"
        )
    return "\n".join(lines)


def schemes(
    path: str, workers: int | None = None, progress: Callable | None = None, base: tuple[str, ...] = ()
) -> str:
    """The six privacy schemes on one scenario: attacker and neighbour errors, gain, accuracy."""
    rows = run_many([(path, (*base, f"privacy.scheme={s}")) for s in SCHEMES], workers, progress)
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


# The scheme x eavesdropper comparison: (label, overrides, keyed). Keyed rows run once per key.
PRIVACY_ROWS = (
    ("none", ("privacy.scheme=none",), False),
    ("ipp, paper preset (calibrated)", ("privacy.scheme=ipp", "privacy.preset=paper"), False),
    ("ipp, keyed", ("privacy.scheme=ipp", "privacy.preset=keyed"), True),
    ("periodic, keyed", ("privacy.scheme=periodic", "privacy.preset=keyed"), True),
    ("vanishing, keyed", ("privacy.scheme=vanishing", "privacy.preset=keyed"), True),
    ("permanent, keyed", ("privacy.scheme=permanent", "privacy.preset=keyed"), True),
    ("noise, keyed", ("privacy.scheme=noise", "privacy.preset=keyed"), True),
    ("modal, keyed (ours)", ("privacy.scheme=modal", "privacy.preset=keyed"), True),
)


def _fmt(values: Sequence[float | None], digits: int = 2) -> str:
    """mean +- std over keys ('inf' where a receiver decodes exactly, 'n/a' where nothing is measured)."""
    vals = [v for v in values if v is not None and np.isfinite(v)]
    if not vals:
        return "n/a"
    mean, std = _stats(vals)
    return f"{mean:.{digits}f} +- {std:.{digits}f}" if len(vals) > 1 else f"{mean:.{digits}f}"


def privacy(
    path: str, keys: int = 20, workers: int | None = None, progress: Callable | None = None,
    base: tuple[str, ...] = (),
) -> str:  # fmt: skip
    """Every mask scheme against every eavesdropper, every agent tapped in turn (docs/privacy.md).

    Each keyed row runs ``keys`` keys (``privacy.key`` = ``run.seed`` = 0..keys-1); a cell is the mean +- std
    over keys of the smallest privacy gain over the tapped agents and their receivers. Returns Markdown.
    """
    from hmas_mj.config.scenario import ATTACKERS

    tap = ('privacy.tapped=["all"]',)
    jobs, where = [], []
    for label, over, keyed in PRIVACY_ROWS:
        for k in range(keys if keyed else 1):
            jobs.append((path, (*base, *tap, *over, f"privacy.key={k}", f"run.seed={k}")))
            where.append(label)
    rows = run_many(jobs, workers, progress)
    head = rows[0]
    lines = [
        f"Privacy gain (smallest over every tapped agent and its receivers; mean +- std over {keys} keys for "
        f"keyed rows) on {Path(path).name}, window {head['eval_window']} s",
        "",
        "| scheme | runs | " + " | ".join(ATTACKERS) + " | worst key, any attacker | attacker RMSE, best "
        "attacker [m] | observation RMSE [m] | formation RMSE [m] | threat windows [steps] |",
        "| --- | ---: | " + " | ".join("---:" for _ in ATTACKERS) + " | ---: | ---: | ---: | ---: | ---: |",
    ]
    for label, _, _ in PRIVACY_ROWS:
        block = [m for m, w in zip(rows, where, strict=True) if w == label]
        att = [m["privacy"]["eavesdroppers"]["attackers"] for m in block]
        cells = [_fmt([a[name]["min_privacy_gain"] for a in att]) for name in ATTACKERS]
        # the weakest key against its strongest attacker
        key_mins = [min(g) for a in att if (g := [a[n]["min_privacy_gain"] for n in ATTACKERS
                                                  if a[n]["min_privacy_gain"] is not None])]  # fmt: skip
        worst = _fmt([min(key_mins)]) if key_mins else "n/a"
        best = _fmt([min(a[n]["min_attacker_rmse"] for n in ATTACKERS) for a in att], 3)
        obs = _fmt([m["observer_rmse"] for m in block], 3)
        form = _fmt([m["formation_rmse"] for m in block], 3)
        threat = _fmt([m["comms"].get("threat_window_steps", 0) for m in block], 0)
        lines.append(
            f"| {label} | {len(block)} | "
            + " | ".join(cells)
            + f" | {worst} | {best} | {obs} | {form} | {threat} |"
        )
    return "\n".join(lines)


STUDIES = {"table1": table_i, "table2": table_ii, "schemes": schemes, "privacy": privacy}


def progress_printer(label: str) -> Callable[[int, int], None]:
    def show(done: int, total: int) -> None:
        print(f"{label}: {done}/{total} runs", file=sys.stderr, flush=True)

    return show
