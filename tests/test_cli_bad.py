"""A scripted list of bad command lines (issue 38): every one is refused with a message, exit status 1 or
2, no traceback, no hang, and nothing written where it was refused. The list crosses every command with
bad values of its arguments: paths (missing, a file for a folder, unwritable, wrong suffix), sizes, frame
rates, times, ports, grids, keys."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

import pytest

from conftest import PAPER
from hmas_mj.cli.main import main

HANG = 120  # [s] no answer by then is a hang


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 1 s run with its recording, for the commands that read one."""
    d = tmp_path_factory.mktemp("bad") / "run"
    argv = ["run", str(PAPER), "--out", str(d), "--quiet", "--set", "run.duration=1", "--set",
            "run.eval_window=[0.0,1.0]", "--set", "output.figures=false"]  # fmt: skip
    assert main(argv) == 0
    return d


def _bad(run: str, tmp: str) -> list[list[str]]:
    """The invocations; ``run`` is a finished run folder, ``tmp`` a folder for outputs (never written)."""
    p = str(PAPER)
    out = []
    for size in ("0x0", "100000x100000", "7682x720", "1281x720", "-2x4", "axb", "1280", "1280x720x3"):
        out.append(["render", run, "--out", f"{tmp}/v.mp4", "--to", "0.2", "--size", size])
        out.append(["still", run, "--time", "0.5", "--out", f"{tmp}/s.png", "--size", size])
    for fps in ("0", "-1", "241", "1000000000", "abc", "2.5"):
        out.append(["render", run, "--out", f"{tmp}/v.mp4", "--to", "0.2", "--fps", fps])
    for path in ("/proc/x.mp4", "/nonexistent/x.mp4", f"{tmp}/v.avi", f"{tmp}/missing/v.mp4", "/"):
        out.append(["render", run, "--out", path, "--to", "0.2"])
    for path in ("/proc/x.png", "/nonexistent/x.png", f"{tmp}/s.jpg", f"{tmp}/missing/s.png"):
        out.append(["still", run, "--time", "0.5", "--out", path])
    for t in ("-1", "1e9", "nan", "inf", "abc"):
        out.append(["still", run, "--time", t, "--out", f"{tmp}/s.png"])
    for a, b in (("5", "6"), ("0.8", "0.2"), ("abc", "1")):
        out.append(["render", run, "--out", f"{tmp}/v.mp4", "--from", a, "--to", b])
    for cam in ("side", ""):
        out.append(["render", run, "--out", f"{tmp}/v.mp4", "--camera", cam])
    out.append(["render", run, "--out", f"{tmp}/v.mp4", "--follow", "nobody", "--camera", "follow"])
    out.append(["render", run, "--workers", "0"])
    for missing in (f"{tmp}/nope", p):  # no such run folder; a scenario file, not a run folder
        out += [["render", missing, "--out", f"{tmp}/v.mp4"], ["still", missing, "--time", "0"],
                ["figures", missing], ["view", missing, "--web", "--port", "9999"]]  # fmt: skip
    for port in ("0", "99999", "-5", "http"):
        out.append(["view", run, "--web", "--port", port])
    for o in ("", ".", "/", p):
        out.append(["run", p, "--out", o, "--quiet"])
        out.append(["sweep", p, "--out", o, "--seeds", "1"])
    for s in ("run.duration=-1", "run.nosuchkey=1", "output.fps=1000000000", "output.fps=0",
              "output.video_size=[100000,100000]", "output.video_size=[7,7]", "output.camera=\"side\"",
              "output.follow=\"nobody\"", "run", "=1", "agents.0.kind=\"boat\"", "run.control_dt=0"):
        out.append(["run", p, "--out", f"{tmp}/r", "--quiet", "--set", s])
        out.append(["validate", p, "--set", s])
    for g in ("observer.gain", "observer.gain=", "=1,2", "observer.gain=a,b", "nosuch.key=1,2"):
        out.append(["sweep", p, "--out", f"{tmp}/sw", "--grid", g])
    for n in ("0", "-3", "x"):
        out.append(["sweep", p, "--out", f"{tmp}/sw", "--seeds", n])
        out.append(["falsify", p, "--out", f"{tmp}/fa", "--budget", n])
    for f in (f"{tmp}/none.toml", tmp, "/proc/self/mem"):
        out += [["run", f, "--out", f"{tmp}/r"], ["validate", f], ["bench", f]]
    out += [["nosuchcommand"], ["run"], ["render"], ["still", run],
            ["generate", "--uavs", "-1", "--out", f"{tmp}/g.toml"],
            ["generate", "--uavs", "2", "--ugvs", "2", "--out", "/proc/g.toml"]]  # fmt: skip
    return out


class _HangError(Exception):
    pass


@pytest.mark.slow
def test_bad_command_lines_are_refused_cleanly(run_dir: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    tmp = tmp_path / "out"
    tmp.mkdir()
    problems = []
    invocations = _bad(str(run_dir), str(tmp))
    assert len(invocations) >= 100  # the bar for the scripted list

    def hang(*_: object) -> None:
        raise _HangError()

    old = signal.signal(signal.SIGALRM, hang)
    try:
        for argv in invocations:
            signal.alarm(HANG)
            try:
                rc = main(argv)
            except SystemExit as e:  # argparse's refusals
                rc = e.code
            except _HangError:
                rc = "hang"
            finally:
                signal.alarm(0)
            err = capsys.readouterr().err
            left = sorted(p.name for p in tmp.iterdir())
            if rc not in (1, 2) or "Traceback" in err or not err.strip() or left:
                problems.append(f"{argv}: exit {rc}, left {left}: {err.strip()[-300:]}")
            for p in tmp.iterdir():  # (so one failure does not fail the next)
                if p.is_dir():
                    import shutil

                    shutil.rmtree(p)
                else:
                    p.unlink()
    finally:
        signal.signal(signal.SIGALRM, old)
    assert not problems, "\n".join(problems)


def test_every_command_names_its_handler() -> None:
    """main only dispatches: each subcommand's parser (one module each) sets the handler it runs."""
    from hmas_mj.cli.main import _parser

    (sub,) = [a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert set(sub.choices) >= {"run", "validate", "render", "still", "figures", "view", "reproduce", "study",
                                "sweep", "falsify", "bench", "generate"}  # fmt: skip
    assert all(callable(p.get_default("handler")) for p in sub.choices.values())


def test_a_stills_path_error_names_the_png(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Defect 7: the error named x.mp4 for ``still --out /nonexistent/x.png``."""
    assert main(["still", str(run_dir), "--time", "0.5", "--out", "/nonexistent/x.png"]) == 2
    err = capsys.readouterr().err
    assert "/nonexistent/x.png" in err and "x.mp4" not in err, err
