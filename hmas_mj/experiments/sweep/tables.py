"""``results.csv`` and ``summary.csv``: flattened metrics per run and per grid point; the campaign report."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hmas_mj.experiments.sweep.store import RunRecord, _write_bytes

FIXED_COLUMNS = ("seed", "run", "status", "error")


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested metrics as ``{dotted name: scalar}``: dicts by key, lists by index (``eval_window.0``)."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, (list, tuple)):
            out.update(flatten({str(i): v for i, v in enumerate(value)}, f"{name}."))
        else:
            out[name] = value
    return out


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def _rows(runs: Sequence[RunRecord], keys: Sequence[str]) -> tuple[list[dict[str, Any]], list[str]]:
    fixed = [*keys, *FIXED_COLUMNS]
    columns = dict.fromkeys(fixed)
    rows = []
    for r in runs:
        row: dict[str, Any] = {k: r.point.get(k) for k in keys}
        row.update(seed=r.seed, run=r.name, status=r.status, error=r.error)
        for name, value in flatten(r.metrics or {}).items():
            if name not in row:  # "seed", "error" and the comms.loss_* rates are columns already
                row[name] = value
                columns.setdefault(name)
        rows.append(row)
    return [{c: row.get(c) for c in columns} for row in rows], list(columns)


def _csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow(["" if row.get(c) is None else row[c] for c in columns])
    return buf.getvalue()


def _summary(
    runs: Sequence[RunRecord], rows: Sequence[Mapping[str, Any]], columns: Sequence[str], keys: Sequence[str]
) -> tuple[list[dict[str, Any]], list[str]]:
    """One row per grid point (runs are grouped by point, in order): counts and per-metric statistics."""
    metric_cols = [
        c
        for c in columns[len(keys) + len(FIXED_COLUMNS) :]
        if any(row["status"] == "ok" and _number(row.get(c)) is not None for row in rows)
    ]
    groups: dict[int, list[int]] = {}
    for i, r in enumerate(runs):
        groups.setdefault(r.index, []).append(i)
    out = []
    for members in groups.values():
        first = runs[members[0]]
        entry: dict[str, Any] = {k: first.point.get(k) for k in keys}
        ok = [rows[i] for i in members if runs[i].status == "ok"]
        entry.update(
            n_runs=len(members),
            n_ok=len(ok),
            n_failed=sum(runs[i].status == "failed" for i in members),
            n_timeout=sum(runs[i].status == "timeout" for i in members),
        )
        for c in metric_cols:
            vals = [x for x in (_number(row.get(c)) for row in ok) if x is not None]
            n = len(vals)
            mean = sum(vals) / n if n else None
            std = math.sqrt(sum((x - mean) ** 2 for x in vals) / (n - 1)) if n > 1 else None
            entry.update(
                {
                    f"{c}.mean": mean,
                    f"{c}.std": std,
                    f"{c}.min": min(vals) if n else None,
                    f"{c}.max": max(vals) if n else None,
                }
            )
        out.append(entry)
    stats = [f"{c}.{s}" for c in metric_cols for s in ("mean", "std", "min", "max")]
    return out, [*keys, "n_runs", "n_ok", "n_failed", "n_timeout", *stats]


def _write_campaign(
    out_dir: Path, records: list[RunRecord], paths: dict[str, Path], notes: list[str]
) -> None:
    """campaign.csv, campaign.md and campaign.png when the runs have encounters
    (:mod:`hmas_mj.experiments.campaign`)."""
    from hmas_mj.analysis.rundir import write_text
    from hmas_mj.experiments import campaign

    rows = campaign.encounter_rows(records)
    if not rows:
        return
    paths["campaign_table"] = out_dir / "campaign.csv"
    paths["campaign"] = out_dir / "campaign.md"
    write_text(paths["campaign_table"], campaign.csv_text(rows))
    write_text(paths["campaign"], campaign.markdown(records, rows) + "\n")
    try:
        _write_bytes(out_dir / "campaign.png", campaign.plot(rows))
        paths["campaign_plot"] = out_dir / "campaign.png"
    except Exception as e:  # noqa: BLE001 - the tables are written; a plotting problem must not hide them
        notes.append(f"campaign.png not written: {type(e).__name__}: {e}")
