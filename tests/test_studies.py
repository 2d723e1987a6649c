"""Studies: many runs in a process pool give the same numbers as one by one, in the order asked."""

from __future__ import annotations

import pytest

from conftest import ROOT
from hmas_mj.experiments import studies

SCEN = str(ROOT / "scenarios" / "privacy_agent4.toml")
SHORT = ("run.duration=12", "run.eval_window=[2.0,12.0]")


def test_pool_and_serial_runs_agree_in_order() -> None:
    jobs = [(SCEN, (*SHORT, f"run.seed={s}", "comms.loss_follower=0.1")) for s in (3, 1, 2)]
    serial = studies.run_many(jobs, workers=1)
    pooled = studies.run_many(jobs, workers=2)
    for a, b in zip(serial, pooled, strict=True):
        assert a["observer_rmse"] == b["observer_rmse"] and a["formation_rmse"] == b["formation_rmse"]
    assert len({m["observer_rmse"] for m in serial}) == 3  # the seeds differ


def test_tables_render_with_the_papers_values() -> None:
    t1 = studies.table_i(SCEN, workers=2, base=SHORT)
    assert "| privacy gain |" in t1 and "3.52x" in t1
    t2 = studies.table_ii(SCEN, seeds=2, workers=2, base=SHORT)
    assert t2.count("\n| ") == 6 and "extreme" in t2 and "0.1882" in t2  # header, rule, 4 levels


def test_privacy_study_reports_mean_spread_and_worst_key(monkeypatch: pytest.MonkeyPatch) -> None:
    from hmas_mj.config.scenario import ATTACKERS

    seen = []

    def fake(jobs, workers=None, progress=None):  # noqa: ANN001, ANN202
        out = []
        for k, (_path, over) in enumerate(jobs):
            seen.append(over)
            gains = {a: 2.0 + k + i for i, a in enumerate(ATTACKERS)}  # naive smallest, by 2 + job index
            out.append({
                "eval_window": [25.0, 75.0], "observer_rmse": 0.1, "formation_rmse": 0.2, "comms": {},
                "privacy": {"eavesdroppers": {"attackers": {
                    a: {"min_privacy_gain": g, "min_attacker_rmse": 1.0} for a, g in gains.items()}}},
            })  # fmt: skip
        return out

    monkeypatch.setattr(studies, "run_many", fake)
    md = studies.privacy("scen.toml", keys=3)
    assert len(seen) == 2 + 6 * 3  # none and the paper preset once, six keyed rows three keys each
    assert all('privacy.tapped=["all"]' in o for o in seen)
    keys = [o for o in seen if "privacy.scheme=modal" in o]
    assert [next(x for x in o if x.startswith("privacy.key=")) for o in keys] == [
        f"privacy.key={k}" for k in range(3)
    ]
    row = next(line for line in md.splitlines() if line.startswith("| modal, keyed"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    # modal is jobs 17-19: naive gains 19, 20, 21 -> mean 20 +- 1; the worst key's smallest gain 19
    assert cells[1] == "3" and cells[2] == "20.00 +- 1.00" and cells[7] == "19.00"
