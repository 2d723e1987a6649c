"""``--out`` names a new folder, an empty one, or one of its own kind: never the current folder, one above
it, the root, a file, or a folder holding other things (issue 38, CLI defects 1 and 6)."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import PAPER
from hmas_mj.cli.main import main

SHORT = ["--set", "run.duration=0.1", "--set", "run.eval_window=[0.0,0.1]", "--quiet"]
NO_FIGURES = ["--set", "output.figures=false"]  # (a sweep draws none, and refuses the key)


def _listing(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


@pytest.fixture
def cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working folder holding a user's file, and a folder of other files beside it."""
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "a.csv").write_text("1,2")
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    return tmp_path


@pytest.mark.parametrize("command", ["run", "sweep"])
@pytest.mark.parametrize(
    "out, says",
    [
        ("", "the current folder"),
        (".", "the current folder"),
        ("..", "one above it"),
        ("/", "the current folder or one above it"),
        ("../notes.txt", "exists and is not a folder"),
        ("../data", "holds other files (a.csv)"),
    ],
)
def test_a_bad_out_is_refused_with_exit_2_before_anything_is_written(
    cwd: Path, command: str, out: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _listing(cwd)
    extra = ["--seeds", "1"] if command == "sweep" else NO_FIGURES
    assert main([command, str(PAPER), "--out", out, *SHORT, *extra]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err, err
    assert _listing(cwd) == before


def test_the_home_folder_is_refused(cwd: Path, monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    home = cwd / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    assert main(["run", str(PAPER), "--out", str(home), *SHORT]) == 2
    assert "home folder" in capsys.readouterr().err


def test_an_empty_folder_and_a_new_one_take_a_run(cwd: Path) -> None:
    (cwd / "empty").mkdir()
    for out in (cwd / "empty", cwd / "new" / "run"):
        assert main(["run", str(PAPER), "--out", str(out), *SHORT, *NO_FIGURES]) == 0
        assert (out / "metrics.json").is_file()


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_second_writer_of_one_folder_is_refused_naming_the_first(
    tmp_path: Path, command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """One run (or sweep) per folder at a time (defect 2): while another process holds the folder, a
    second is refused with exit 2 and nothing written; once the first has ended, the folder takes a run."""
    import subprocess
    import sys

    from conftest import child_env

    out = tmp_path / "shared"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pathlib import Path; "
         "from hmas_mj.analysis.rundir import lock_out_dir; lock_out_dir(Path(sys.argv[1])); "
         "print('held', flush=True); time.sleep(60)", str(out)],
        stdout=subprocess.PIPE, text=True, env=child_env(),
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        extra = ["--seeds", "1"] if command == "sweep" else NO_FIGURES
        argv = [command, str(PAPER), "--out", str(out), *SHORT, *extra]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert f"another hmas-mj (pid {holder.pid}) is writing there" in err, err
        assert not out.exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(argv) == 0
