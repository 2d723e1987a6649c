"""The sweep's worker pool: a hard time limit per job, answers kept, and no worker outliving its parent."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT
from hmas_mj.workers import Outcome, WorkerPool


def _job(kind: str, value: int) -> int:
    """A job for the pool's workers (module level: spawned workers import it by name)."""
    if kind == "hang":
        time.sleep(3600)  # a run stuck in a solver, as far as the parent can tell
    if kind == "raise":
        raise RuntimeError(f"bad job {value}")
    if kind == "exit":
        os._exit(3)  # the OOM killer, a segfault
    if kind == "pid":
        time.sleep(0.2)  # (long enough that both workers take a job)
        return os.getpid()
    return value * value


def test_a_kept_pool_serves_the_next_call_with_the_same_workers_until_closed() -> None:
    """``keep``: a second run() goes to the processes the first started (a study's blocks share them);
    close() stops them. Without ``keep`` every call starts its own."""
    jobs = [("pid", 0)] * 4
    for keep in (True, False):
        pool = WorkerPool(_job, 2, limit=lambda k: 60.0, keep=keep)
        calls = []
        for _ in range(2):
            got: dict[int, Outcome] = {}
            assert not pool.run(jobs, lambda k, o: got.__setitem__(k, o))
            calls.append({o.value for o in got.values()})
        procs = [s.proc for s in pool._slots]
        pool.close()
        assert len(calls[0]) == 2 and (calls[0] == calls[1]) == keep, calls
        assert all(not p.is_alive() for p in procs) and not pool._slots


@pytest.mark.slow
def test_pool_kills_a_job_past_its_limit_and_answers_the_others() -> None:
    jobs = [("ok", 2), ("hang", 0), ("ok", 3), ("raise", 7), ("exit", 0), ("ok", 4)]
    got: dict[int, Outcome] = {}
    t0 = time.monotonic()
    interrupted = WorkerPool(_job, 2, limit=lambda k: 3.0).run(jobs, lambda k, o: got.__setitem__(k, o))
    wall = time.monotonic() - t0
    assert not interrupted and sorted(got) == list(range(6))
    assert [got[k].value for k in (0, 2, 5)] == [4, 9, 16]  # a fresh worker took the jobs after the kill
    assert got[1].kind == "timeout" and "time limit of 3 s" in got[1].error
    assert got[3].kind == "raised" and got[3].error == "RuntimeError: bad job 7"
    assert got[4].kind == "died" and "code 3" in got[4].error
    assert wall < 30, f"the hanging job held the pool for {wall:.0f} s"


def test_a_worker_killed_while_idle_is_replaced_and_its_next_job_runs() -> None:
    # Job 0 answers at once, job 1 sleeps: when job 0's answer is handed over, its worker is idle and
    # the other is busy. Killing both there (as the OOM killer might) used to raise BrokenPipeError when
    # the pool sent job 2 to the idle, dead worker.
    jobs = [("ok", 2), ("hang", 0), ("ok", 3), ("ok", 4)]
    got: dict[int, Outcome] = {}

    def handle(k: int, o: Outcome) -> None:
        got[k] = o
        if k == 0:
            for child in multiprocessing.active_children():
                os.kill(child.pid, signal.SIGKILL)
                child.join(5.0)  # dead for sure: its end of the pipe is closed before the next send

    interrupted = WorkerPool(_job, 2, limit=lambda k: 60.0).run(jobs, handle)
    assert not interrupted and sorted(got) == [0, 1, 2, 3]
    assert got[1].kind == "died" and "code -9" in got[1].error
    assert [(got[k].kind, got[k].value) for k in (0, 2, 3)] == [("answer", 4), ("answer", 9), ("answer", 16)]


_ORPHANING_PARENT = """
import multiprocessing, sys, threading, time
sys.path[:0] = [{root!r}, {tests!r}]
from hmas_mj.workers import WorkerPool
from test_workers import _job


def report():
    time.sleep(3.0)  # the workers are up and busy
    print(" ".join(str(p.pid) for p in multiprocessing.active_children()), flush=True)


if __name__ == "__main__":
    threading.Thread(target=report, daemon=True).start()
    WorkerPool(_job, 2, limit=lambda k: None).run([("hang", 0), ("hang", 1)], lambda k, o: None)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"  # a zombie is dead (waiting for whoever adopted it to reap it)


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_exit_when_their_parent_dies(tmp_path: Path, sig: signal.Signals) -> None:
    script = tmp_path / "parent.py"
    script.write_text(_ORPHANING_PARENT.format(root=str(ROOT), tests=str(ROOT / "tests")))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        workers = [int(p) for p in line.split()]
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        proc.send_signal(sig)  # the parent dies without a word to its workers
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10.0
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in workers if _alive(p)], "a worker outlived its parent by 10 s"
    finally:
        proc.kill()
        for p in workers if "workers" in locals() else []:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
