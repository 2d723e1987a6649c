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
import re
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hmas_mj.experiments.studies import LOSS_LEVELS, PAPER_TABLES

TABLES = ("1", "2", "3")
TITLES = {
    "1": "Table I: privacy of the tapped agent (ugv4), errors against the private value it sent",
    "2": "Table II: observation and formation RMSE under packet loss",
    "3": "Table III: dynamic obstacles, the full design (distributed observer, ipp masks, threat trigger)",
}
NOTES = {
    "1": "The paper-preset rows are a calibration: the scales of errata 20 were chosen to give the paper's "
    "numbers, and the gain is their ratio c_4 / |c_4 - c_3| for any controller or plant (the closed-form row). "
    "The eavesdropper rows are measurements against attackers that use the public schedule and mask family "
    "(docs/privacy.md); the keyed rows draw the constants from a key instead.",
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


def table_i(scenarios: Path, run: Runner) -> list[Row]:
    from hmas_mj.cyber.comms import PAPER_SCALES

    (m,) = run(scenarios / "privacy_agent4.toml", [{}], [0], "table1")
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
        block = run(scenarios / "privacy_agent4.toml", points, [0], f"table1_{scheme}_keyed")
        label = f"{scheme}, keyed (spread {KEYED_SPREAD}, {KEYED_KEYS} keys): ugv4 against its weakest receiver"
        rows += _attacker_rows(block, label, "ugv4")
        mean, std = _stats([b["observer_rmse"] for b in block])
        rows.append(Row("1", label, "observation RMSE", "m", mean, std, len(block), None))
    return rows


def table_ii(scenarios: Path, run: Runner, seeds: int = 10) -> list[Row]:
    points = [
        {"comms.loss_leader": f"{ll}", "comms.loss_follower": f"{lf}"} for ll, lf in LOSS_LEVELS.values()
    ]
    metrics = run(scenarios / "privacy_agent4.toml", points, list(range(seeds)), "table2")
    # The same levels with the masks off: what packet loss does by itself.
    bare = run(scenarios / "privacy_agent4.toml", [{**pt, "privacy.scheme": "none"} for pt in points],
               list(range(seeds)), "table2_none")  # fmt: skip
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
        for metric, key in (("masks off: observation RMSE", "observer_rmse"), ("masks off: formation RMSE",
                                                                                  "formation_rmse")):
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
                rows += table_i(scenarios, run)
            elif t == "2":
                rows += table_ii(scenarios, run, seeds)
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
