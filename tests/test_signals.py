"""SIGTERM exits 143 from every command, whatever runs when it comes (issue 38, CLI defect 8): a sweep's
pool, a run's video. Ctrl-C's 130 is tested beside each command (test_runner, test_sweep)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import PAPER, child_env, default_sigint, kill_group, wait_for_http

ENV = child_env()


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hmas_mj.cli.main", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=ENV, cwd=cwd, preexec_fn=default_sigint)  # fmt: skip


def _wait_for_line(proc: subprocess.Popen, text: bytes, limit: float = 240.0) -> bytes:
    """Read stderr until a line holding ``text`` (what came so far is returned)."""
    seen = b""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
        seen += line
        if text in line:
            return seen
    proc.kill()
    pytest.fail(f"no {text!r} on stderr within {limit} s: {seen.decode()[-2000:]}")


@pytest.mark.slow
def test_sigterm_during_a_sweep_exits_143_and_keeps_its_finished_runs(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    proc = _start(["sweep", str(PAPER), "--seeds", "6", "--workers", "1", "--out", str(out),
                   "--set", "run.duration=20", "--set", "run.eval_window=[0.0,20.0]"], tmp_path)  # fmt: skip
    _wait_for_line(proc, b"[1/6]")  # one run finished
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err.decode()
    assert b"interrupted" in err and b"Traceback" not in err
    assert (out / "runs" / "p000_s00" / "metrics.json").is_file()


@pytest.mark.slow
def test_sigterm_during_a_runs_video_exits_143_and_keeps_the_runs_files(tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = ["run", str(PAPER), "--out", str(out), "--video", "--set", "run.duration=4",
            "--set", "run.eval_window=[0.0,4.0]", "--set", "output.figures=false"]  # fmt: skip
    proc = _start(argv, tmp_path)
    _wait_for_line(proc, b"rendering video.mp4")
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err.decode()
    assert b"Traceback" not in err
    assert (out / "metrics.json").is_file() and not (out / "video.mp4").exists()


@pytest.mark.parametrize("exc, code", [("Terminated", 143), ("KeyboardInterrupt", 130)])
def test_a_stop_before_the_first_step_writes_no_run_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], exc: str, code: int
) -> None:
    """SIGTERM (or Ctrl-C) before one step is done leaves nothing on disk, so the same command can be run
    again (a 0-step folder used to refuse the rerun as "incomplete, 0 steps"; defect 9)."""
    from hmas_mj import errors
    from hmas_mj.cli.main import main
    from hmas_mj.sim.runner import Simulation

    def stop(self: Simulation) -> None:
        if exc == "Terminated":
            errors.Terminated.seen = True  # as the SIGTERM handler does
        raise getattr(errors, exc, KeyboardInterrupt)()

    out = tmp_path / "run"
    argv = ["run", str(PAPER), "--out", str(out), "--quiet", "--set", "run.duration=0.2",
            "--set", "run.eval_window=[0.0,0.2]", "--set", "output.figures=false"]  # fmt: skip
    monkeypatch.setattr(errors.Terminated, "seen", False)  # (undone below: other tests see no SIGTERM)
    monkeypatch.setattr(Simulation, "step", stop)
    assert main(argv) == code
    assert "nothing written" in capsys.readouterr().err and not out.exists()
    monkeypatch.undo()
    assert main(argv) == 0 and (out / "metrics.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_view_web_stopped_by_a_signal_to_its_pid_stops_the_viewer_too(
    tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    """``hmas-mj view --web`` stopped by a signal to its own PID (not its group, as a terminal would)
    stops Rerun's server with it: the web port is free again and a second viewer can take it (defect 3)."""
    from hmas_mj.cli.main import free_port

    run = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "hmas_mj.cli.main", "run", str(PAPER), "--out", str(run), "--quiet",
                    "--set", "run.duration=1", "--set", "run.eval_window=[0.0,1.0]", "--set",
                    "output.figures=false"], env=ENV, check=True, cwd=tmp_path)  # fmt: skip
    port = free_port(0)
    log = open(tmp_path / "view.log", "w+")
    proc = subprocess.Popen([sys.executable, "-m", "hmas_mj.cli.main", "view", str(run), "--web", "--port",
                             str(port)], env=ENV, cwd=tmp_path, stderr=log, start_new_session=True,
                            preexec_fn=default_sigint)  # fmt: skip
    try:
        assert wait_for_http(port, proc) == 200, "no web viewer"
        proc.send_signal(sig)  # the PID only
        assert proc.wait(timeout=60) == code
        deadline = time.monotonic() + 15
        while free_port(port) != port and time.monotonic() < deadline:
            time.sleep(0.5)
        assert free_port(port) == port, "the viewer outlived hmas-mj view"
    finally:
        log.close()
        kill_group(proc.pid)


# A command whose handler has the signal land inside ``stop_inside()`` (``{body}`` defines it; ``send()``
# raises the signal and lets its handler run there), then waits 20 s unless stopped.
_STOPPED_COMMAND = """
import argparse, ctypes, importlib, os, signal, sys, time
cli = importlib.import_module("hmas_mj.cli.main")  # (the module: the package exports its main())

def send():
    os.kill(os.getpid(), signal.SIG{sig})
    for _ in range(10000):  # the handler runs here
        pass
{body}
def handler(args):
    stop_inside()
    time.sleep(20.0)
    return 0

def parser():
    p = argparse.ArgumentParser()
    p.set_defaults(handler=handler)
    return p

cli._parser = parser
sys.exit(cli.main([]))
"""

_IN_A_FINALIZER = """
class Dying:
    def __del__(self):
        send()  # inside the finalizer

def stop_inside():
    Dying()
"""


def _stopped(body: str, sig: str) -> subprocess.CompletedProcess:
    script = _STOPPED_COMMAND.format(sig=sig, body=body)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, env=ENV, timeout=60,
                          preexec_fn=default_sigint)  # fmt: skip


@pytest.mark.parametrize(("sig", "code", "word"), [("TERM", 143, "terminated"), ("INT", 130, "interrupted")])
def test_a_signal_inside_a_finalizer_still_stops_the_command(sig: str, code: int, word: str) -> None:
    """A signal whose handler runs inside a ``__del__`` (seen in llvmlite's, while numba loaded its cache
    at start-up) is not printed as "Exception ignored" and lost: it is delivered again and stops the
    command as anywhere else, without a traceback."""
    t0 = time.monotonic()
    proc = _stopped(_IN_A_FINALIZER, sig)
    err = proc.stderr.decode()
    assert proc.returncode == code and "Traceback" not in err and "Exception ignored" not in err, err
    assert err.strip().splitlines()[-1] == f"hmas-mj: {word}", err
    assert time.monotonic() - t0 < 15.0  # stopped, not left to finish its 20 s


_IN_A_CONVERSION = """
class Stopping:
    @classmethod
    def from_param(cls, obj):
        send()  # inside ctypes' argument conversion
        return ctypes.c_int(obj)

def stop_inside():
    labs = ctypes.CDLL(None).labs
    labs.argtypes = [Stopping]
    labs(1)  # ctypes turns the handler's exception into ArgumentError("argument 1: Terminated: ")
"""


@pytest.mark.parametrize(("sig", "code", "word"), [("TERM", 143, "terminated"), ("INT", 130, "interrupted")])
def test_a_signal_inside_a_c_calls_argument_conversion_still_stops_the_command(
    sig: str, code: int, word: str
) -> None:
    """A signal whose handler runs while ctypes converts an argument comes out as ctypes' ArgumentError
    (CI: a SIGTERM 2 s into ``hmas-mj run``, inside PyOpenGL's EGL set-up as dm_control was imported): the
    command still stops with its one line and exit status, no traceback."""
    proc = _stopped(_IN_A_CONVERSION, sig)
    err = proc.stderr.decode()
    assert proc.returncode == code and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == f"hmas-mj: {word}", err
