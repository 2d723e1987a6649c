"""`hmas-mj study`: one of reproduce's tables on one file, run in memory through the sweeps' worker pool."""

from __future__ import annotations

import pytest

from conftest import ROOT
from hmas_mj.cli.main import main
from hmas_mj.experiments import reproduce

SCEN = str(ROOT / "scenarios" / "privacy_agent4.toml")
SHORT = ("run.duration=12", "run.eval_window=[2.0,12.0]")


@pytest.mark.slow
def test_pool_and_serial_runs_agree_in_order() -> None:
    jobs = [(SCEN, (*SHORT, f"run.seed={s}", "comms.loss_follower=0.1")) for s in (3, 1, 2)]
    serial = reproduce.run_many(jobs, workers=1)
    pooled = reproduce.run_many(jobs, workers=2)
    for a, b in zip(serial, pooled, strict=True):
        assert a["observer_rmse"] == b["observer_rmse"] and a["formation_rmse"] == b["formation_rmse"]
    assert len({m["observer_rmse"] for m in serial}) == 3  # the seeds differ


@pytest.mark.slow
def test_the_study_table_is_reproduces_table_with_the_runs_own_numbers() -> None:
    """Oracle: the same run made directly. The study's Table I rows are reproduce.table_i's, and the
    measured cells are that run's metrics (not the paper's printed values)."""
    direct = reproduce.run_point((SCEN, (*SHORT, "run.seed=0")))
    md = reproduce.study("table1", SCEN, base=SHORT, workers=2)
    p = direct["privacy"]["against_private"]
    row = next(line for line in md.splitlines() if "| attacker RMSE [m] |" in line)
    assert row.split("|")[3].strip() == reproduce._fmt(p["attacker_rmse"], "m")
    row = next(line for line in md.splitlines() if "| privacy gain [x] |" in line)
    assert row.split("|")[3].strip() == reproduce._fmt(p["privacy_gain"], "x")


def test_a_plugin_that_cannot_be_imported_is_refused_before_any_worker_starts(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = main(["study", "schemes", SCEN, "--set", "controller.kind=examples.nosuch:Ctrl"])
    assert code == 2 and "controller.kind: cannot import 'examples.nosuch'" in capsys.readouterr().err


def test_a_run_that_fails_in_a_worker_stops_the_study_naming_its_overrides() -> None:
    jobs = [(SCEN, (*SHORT, "run.seed=0")), (SCEN, ("run.duration=-1",))]
    with pytest.raises(reproduce.IncompleteRunsError, match=r"run\.duration=-1"):
        reproduce.run_many(jobs, workers=2)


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

    monkeypatch.setattr(reproduce, "run_many", fake)
    md = reproduce.study("privacy", "scen.toml", keys=3)
    assert len(seen) == 2 + 6 * 3  # none and the paper preset once, six keyed rows three keys each
    assert all('privacy.tapped=["all"]' in o for o in seen)
    keys = [o for o in seen if "privacy.scheme=modal" in o]
    assert [next(x for x in o if x.startswith("privacy.key=")) for o in keys] == [
        f"privacy.key={k}" for k in range(3)
    ]
    seeds = [next(x for x in o if x.startswith("run.seed=")) for o in keys]
    assert seeds == [f"run.seed={k}" for k in range(3)]
    row = next(line for line in md.splitlines() if line.startswith("| modal, keyed"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    # modal is jobs 17-19: naive gains 19, 20, 21 -> mean 20 +- 1; the worst key's smallest gain 19
    worst = 2 + len(ATTACKERS)  # the column after the attackers'
    assert cells[1] == "3" and cells[2] == "20.00 +- 1.00" and cells[worst] == "19.00"
