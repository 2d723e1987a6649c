"""`hmas-mj reproduce`: tables beside the paper's values, as Markdown, CSV and README blocks."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from hmas_mj.cli.main import main
from hmas_mj.experiments import reproduce
from hmas_mj.experiments.reproduce import PAPER_TABLES

QUICK = ["--set", "run.duration=6", "--set", "run.eval_window=[2.0,6.0]"]


def _fake_runner(path: Path, points: list[dict], seeds: list[int], label: str) -> list[dict]:
    """Metrics whose values encode the job, so the rows can be checked against their source."""
    out = []
    jobs = [(p, s) for p in points for s in seeds]
    for k, (point, _seed) in enumerate(jobs):
        nominal = point.get("controller.kind") == "nominal"
        out.append(
            {
                "eval_window": [25.0, 75.0],
                "privacy": {"against_private": {"attacker_rmse": 1.0, "neighbour_rmse": 0.5,
                                                "attacker_max": 2.0, "privacy_gain": 2.0},
                            "eavesdroppers": {"attackers": {"gap": {"privacy_gain": {"ugv4": 0.5 + k}}}}},
                "observer_rmse": 0.1 + k,
                "formation_rmse": 0.2 + k,
                "comms": {"measured_loss_follower": 0.05},
                "min_distance_obstacle": 0.5 if nominal else 4.0,
                "formation_error_mean": 0.3,
                "formation_error_max": 1.5,
                "worst_obstacle_margin": -3.0 if nominal else 0.05,
                "qp": {"infeasible_steps": 0},
                "safety_violations": 100 if nominal else 0,
                "path": path,
            }
        )  # fmt: skip
    return out


def test_rows_put_each_measurement_beside_the_papers_value(tmp_path: Path) -> None:
    rows = reproduce.reproduce(["1", "2", "3"], _fake_runner, Path("scen"), seeds=3)
    t1 = {(r.item.split(":")[0], r.metric): r for r in rows if r.table == "1"}
    paper_gain = PAPER_TABLES["table_I_privacy_agent4"]["privacy_gain"]
    calibrated = "ipp, paper preset (calibrated), 25-75 s"
    assert t1[(calibrated, "privacy gain")].paper == paper_gain
    # the calibration's closed form, from errata 20's scales c_4 = 1.2, c_3 = 0.86
    assert t1[(calibrated, "privacy gain, closed form c_4 / abs(c_4 - c_3) of the scales")].measured == pytest.approx(
        1.2 / 0.34
    )
    # keyed rows: one run per key (jobs 0-4 of each scheme), the gap gain of each is 0.5 + job index
    keyed = t1[("modal, keyed (spread 0.1, 5 keys)", "privacy gain, gap eavesdropper")]
    assert keyed.runs == 5 and keyed.measured == pytest.approx(2.5) and keyed.std is not None
    assert t1[("ipp, paper preset", "privacy gain, gap eavesdropper")].measured == 0.5
    assert t1[("ipp, paper preset", "privacy gain, naive eavesdropper")].measured is None  # not in the fake
    t2 = [r for r in rows if r.table == "2" and r.metric == "observation RMSE"]
    # Seeds 0-2 of the first level are jobs 0-2: mean of 0.1, 1.1, 2.1, sample std 1.
    assert t2[0].measured == pytest.approx(1.1) and t2[0].std == pytest.approx(1.0) and t2[0].runs == 3
    assert [r.paper for r in t2] == [v["observation_rmse_m"] for k, v in
                                     PAPER_TABLES["table_II_packet_loss"].items() if k != "note"]  # fmt: skip
    t3 = [r for r in rows if r.table == "3"]
    assert {r.measured for r in t3 if r.metric == "barriers off: min distance"} == {0.5}
    assert len(t3) == 3 * 10
    assert {r.measured for r in t3 if r.metric == "min distance minus the required one"} == {0.05}
    md = reproduce.tables_markdown(rows)
    assert md.count("| item | metric | measured | paper |") == 3
    assert "are a calibration" in md and "masks-off rows" in md
    assert "| high speed head-on (5 m/s) | min distance to the obstacle [m] | 4.000 | 4.82 |" in md
    parsed = list(csv.DictReader(reproduce.tables_csv(rows).splitlines()))
    assert len(parsed) == len(rows) and parsed[0]["table"] == "1" and parsed[0]["std"] == ""
    with pytest.raises(ValueError, match="--table: unknown 4"):
        reproduce.reproduce(["4"], _fake_runner, Path("scen"))


def test_readme_blocks_are_replaced_and_missing_markers_refused(tmp_path: Path) -> None:
    rows = reproduce.reproduce(["1"], _fake_runner, Path("scen"))
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- reproduce:table1:begin -->\nold\n<!-- reproduce:table1:end -->\nend\n")
    assert reproduce.update_readme(readme, rows) == ["1"]
    text = readme.read_text()
    assert "old" not in text and "| privacy gain [x] | 2.000 | 3.52 |" in text and text.endswith("end\n")
    rows3 = reproduce.reproduce(["3"], _fake_runner, Path("scen"))
    with pytest.raises(ValueError, match="no '<!-- reproduce:table3:begin -->'"):
        reproduce.update_readme(readme, rows3)
    assert readme.read_text() == text  # nothing written


def test_the_repository_readme_has_every_tables_block() -> None:
    text = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    for t in reproduce.TABLES:
        assert f"<!-- reproduce:table{t}:begin -->" in text and f"<!-- reproduce:table{t}:end -->" in text


@pytest.mark.slow
def test_reproduce_command_runs_real_scenarios(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Tables I and III end to end on short runs (Table II is the same machinery with more seeds)."""
    out = tmp_path / "rep"
    assert (
        main(["reproduce", "--table", "1", "--table", "3", "--out", str(out), "--workers", "2", *QUICK]) == 0
    )
    rows = list(csv.DictReader((out / "tables.csv").read_text().splitlines()))
    from hmas_mj.config.scenario import ATTACKERS

    # Table I: 7 rows of the paper preset, a row per attacker for it and for two keyed schemes; III: 30
    assert {r["table"] for r in rows} == {"1", "3"} and len(rows) == 7 + 3 * len(ATTACKERS) + 30
    md = (out / "tables.md").read_text()
    assert "Table I:" in md and "Table III:" in md and "Table II:" not in md
    gain = next(r for r in rows if r["metric"] == "privacy gain")
    (run_metrics,) = (out / "runs" / "table1" / "runs").glob("*/metrics.json")
    measured = json.loads(run_metrics.read_text())["privacy"]["against_private"]["privacy_gain"]
    assert float(gain["measured"]) == pytest.approx(measured, rel=1e-12)  # the table is the run's figure
    err = capsys.readouterr().err
    assert "table3_high_speed_headon: 2 runs (0 already done)" in err
    assert (out / "runs" / "table1" / "results.csv").is_file()
    # Rerun: every run is found done, nothing is simulated again, the same tables come out.
    before = (out / "tables.csv").read_text()
    assert (
        main(["reproduce", "--table", "1", "--table", "3", "--out", str(out), "--workers", "2", *QUICK]) == 0
    )
    assert "table1: 1 runs (1 already done)" in capsys.readouterr().err
    assert (out / "tables.csv").read_text() == before


def test_reproduce_rejects_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--set", "run.bogus=1"]) == 2
    assert "run.bogus: unknown key" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["reproduce", "--table", "2", "--seeds", "1", "--out", str(tmp_path / "y")]) == 2
