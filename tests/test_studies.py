"""Studies: many runs in a process pool give the same numbers as one by one, in the order asked."""

from __future__ import annotations

from conftest import ROOT
from hmas_mj import studies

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
