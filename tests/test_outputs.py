"""A run folder holds one run: killed at any moment while writing, it holds the previous run or the new."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER, child_env
from hmas_mj.analysis import rundir as outputs

SHORT = ["--set", "run.eval_window=[0.5,1.0]", "--quiet"]
RUNS = {  # two runs that differ in every file: name (config, metrics, recording), length (trajectory)
    "runA": ["--set", "run.name='runA'", "--set", "run.duration=1.5", "--set", "run.seed=1"],
    "runB": ["--set", "run.name='runB'", "--set", "run.duration=1.0", "--set", "run.seed=2"],
}
NOTE = "the user's own file\n"
# Figures are byte-identical between two runs of one scenario when matplotlib stamps PDFs with a fixed
# date; metrics.json (wall times), run.rrd and trajectory.npz (zip dates) are identified by content.
ENV = child_env(SOURCE_DATE_EPOCH="0")


def _command(name: str, out: Path) -> list[str]:
    return [sys.executable, "-m", "hmas_mj.cli", "run", str(PAPER), "--out", str(out), *RUNS[name], *SHORT]


def _owner(path: Path, refs: dict[str, Path], rel: Path) -> set[str]:
    """The runs (of refs) whose file rel this file could be."""
    if rel.name == "metrics.json":
        return {json.loads(path.read_text())["scenario"]}
    if rel.name == "config.toml":
        return {n for n in refs if f"name = \"{n}\"" in path.read_text()}
    if rel.name == "run.rrd":
        data = path.read_bytes()
        return {n for n in refs if n.encode() in data}
    if rel.name == "trajectory.npz":
        t = np.load(path)["time"]
        return {n for n, ref in refs.items() if np.array_equal(np.load(ref / rel)["time"], t)}
    data = path.read_bytes()
    return {n for n, ref in refs.items() if (ref / rel).is_file() and (ref / rel).read_bytes() == data}


def _state(out: Path, refs: dict[str, Path]) -> str:
    """Which one run the folder holds, all its files and nothing else of a run; fails on a mix."""
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file() and p.name != "notes.txt")
    assert (out / "notes.txt").read_text() == NOTE, "the user's file was lost"
    owners = {rel: _owner(out / rel, refs, rel) for rel in files}
    common = set(refs)
    for who in owners.values():
        common &= who
    assert len(common) == 1, f"a mix of runs: {owners}"
    (name,) = common
    expected = sorted(p.relative_to(refs[name]) for p in refs[name].rglob("*") if p.is_file())
    assert files == expected, f"{name} incomplete: {files}"
    return name


def _strays(root: Path, run_dir: Path) -> list[Path]:
    """Temporary files anywhere under root but inside a '*.partial' folder (run files are not strays)."""
    out = []
    for p in root.rglob("*"):
        if not p.is_file() or any(part.endswith(outputs.PARTIAL) for part in p.relative_to(root).parts):
            continue
        if p.name.endswith(".tmp") or p.name.startswith(".probe") or not p.is_relative_to(run_dir):
            out.append(p)
    return out


@pytest.mark.slow
@pytest.mark.skipif(outputs._EXCHANGE is None, reason="this system has no atomic exchange of two folders")
def test_sigkill_while_writing_leaves_the_previous_run_or_the_new_one(tmp_path: Path) -> None:
    refs = {}
    for name in RUNS:
        refs[name] = tmp_path / "refs" / name
        subprocess.run(_command(name, refs[name]), env=ENV, check=True)
    work = tmp_path / "work"
    work.mkdir()
    out = work / "run"
    stage = work / f".run{outputs.PARTIAL}"

    def reset() -> None:  # the previous run: runA complete, with a file of the user's
        if out.exists():
            shutil.rmtree(out)
        shutil.copytree(refs["runA"], out)
        (out / "notes.txt").write_text(NOTE)

    # How long runB spends writing: from its staging folder appearing to its exit.
    reset()
    proc = subprocess.Popen([*_command("runB", out), "--overwrite"], env=ENV)
    while not stage.exists() and proc.poll() is None:
        time.sleep(0.002)
    t0 = time.monotonic()
    assert proc.wait(timeout=120) == 0
    writing = time.monotonic() - t0
    assert _state(out, refs) == "runB" and not stage.exists()

    rng = np.random.default_rng(0)
    seen = {"runA": 0, "runB": 0}
    killed_writing = 0
    for _ in range(40):
        reset()
        proc = subprocess.Popen([*_command("runB", out), "--overwrite"], env=ENV)
        while not stage.exists() and proc.poll() is None:
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, writing))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            killed_writing += 1
        proc.wait(timeout=120)
        seen[_state(out, refs)] += 1
        assert not _strays(work, out), _strays(work, out)
        if killed_writing >= 20:
            break
    assert killed_writing >= 20, f"only {killed_writing} kills landed while runB was writing"
    # (nearly every kill lands before the exchange, the last thing a run does: those leave runA)
    # The next run clears what a killed one left beside the folder.
    reset()
    subprocess.run([*_command("runB", out), "--overwrite"], env=ENV, check=True)
    assert _state(out, refs) == "runB" and not stage.exists()


def test_a_working_directory_inside_the_folder_is_not_swapped_away(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    out.mkdir()
    monkeypatch.chdir(out)
    assert outputs._stage_for(out) == (out.resolve() / outputs.PARTIAL, False)
    monkeypatch.chdir(tmp_path)
    if outputs._EXCHANGE is not None:
        assert outputs._stage_for(out) == (tmp_path.resolve() / f".run{outputs.PARTIAL}", True)


@pytest.mark.slow
def test_the_api_and_the_command_line_write_the_same_run_folder(tmp_path: Path) -> None:
    """hmas_mj.write_outputs and ``hmas-mj run`` are one writer: the same files (figures and recording
    included, per the scenario's output keys), the same trajectory bit for bit, the same metrics but for
    wall times and the recording's id."""
    import hmas_mj
    from hmas_mj.cli.main import main

    sets = ["run.duration=2.0", "run.eval_window=[0.0,2.0]", "output.figures=true", "output.rrd=true"]
    cli, api = tmp_path / "cli", tmp_path / "api"
    flags = [x for o in sets for x in ("--set", o)]
    assert main(["run", str(PAPER), "--out", str(cli), "--quiet", *flags]) == 0
    sc = hmas_mj.load_scenario(PAPER, sets)
    result = hmas_mj.Simulation(sc).run()
    hmas_mj.write_outputs(api, result, hmas_mj.compute_metrics(result))

    def files(d: Path) -> set[str]:
        return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()}

    assert files(cli) == files(api)
    assert {"config.toml", "metrics.json", "trajectory.npz", "run.rrd"} <= files(api)
    assert any(f.startswith("figures/") for f in files(api))
    assert (cli / "config.toml").read_text() == (api / "config.toml").read_text()
    with np.load(cli / "trajectory.npz") as a, np.load(api / "trajectory.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            if not k.endswith("time_us"):  # wall-clock timings per step
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)

    def clocked(key: str) -> bool:  # wall-clock figures, which no two runs share
        timed = "wall_time" in key or "time_us" in key or key.startswith("real_time_factor")
        return timed or key == "recording_id"

    def scrub(m: object) -> object:
        return {k: scrub(v) for k, v in m.items() if not clocked(k)} if isinstance(m, dict) else m

    def metrics(d: Path) -> object:
        return scrub(json.loads((d / "metrics.json").read_text()))

    assert metrics(cli) == metrics(api)


def test_write_study_writes_the_table_the_data_and_the_figure(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    """The studies' one writer (channel_attacks, dp_curve, privacy_horizons): name.md, strict name.json
    (NaN as null), name.png from the figure callback, and the table printed."""
    from hmas_mj.analysis.rundir import write_study

    drawn = []
    write_study(tmp_path / "s", "demo", "| a |\n", {"x": [1.0, float("nan")]},
                lambda p: drawn.append(p) or p.write_bytes(b"png"))  # fmt: skip
    assert (tmp_path / "s" / "demo.md").read_text() == "| a |\n"
    assert json.loads((tmp_path / "s" / "demo.json").read_text()) == {"x": [1.0, None]}
    assert drawn == [tmp_path / "s" / "demo.png"] and (tmp_path / "s" / "demo.png").read_bytes() == b"png"
    assert "| a |" in capsys.readouterr().out
    write_study(tmp_path / "t", "plain", "t\n", [1])
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["plain.json", "plain.md"]
