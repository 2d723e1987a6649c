"""Worker processes for sweeps: one job at a time per process, a time limit per job, and no orphans.

:class:`WorkerPool` runs picklable jobs in ``spawn``-started processes and hands each answer to a callback
as it arrives. It differs from :class:`concurrent.futures.ProcessPoolExecutor` in the three ways a long
sweep needs:

- **a hard time limit per job**: the parent knows when each job started (a worker takes one job at a
  time), and kills a worker that has not answered by its job's deadline, records the job as timed out
  and starts a fresh worker for the rest;
- **workers die with their parent**, however it dies (``kill -9`` included): each worker watches its
  parent process from a thread and exits within half a second of losing it (on Linux the kernel is asked
  to send ``SIGKILL`` at once as well);
- **Ctrl-C in the parent** stops every worker at once (they ignore ``SIGINT`` themselves, so the parent
  alone decides what is kept).
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

# How often a worker checks that its parent is alive [s].
_WATCH_PERIOD = 0.5
_PR_SET_PDEATHSIG = 1  # prctl option (linux/prctl.h)


def cores() -> int:
    """The cores this process may use (containers and ``taskset`` can allow fewer than the machine has)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def _die_with_parent(parent: int) -> None:
    """Exit this process when the process ``parent`` is gone (it is then re-parented)."""
    try:  # Linux: SIGKILL from the kernel the moment the parent exits
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # died before the request took effect
        os._exit(1)

    def watch() -> None:  # every POSIX system: the parent pid changes when the parent dies
        while True:
            time.sleep(_WATCH_PERIOD)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="hmas-mj-parent-watch", daemon=True).start()


def one_thread() -> None:
    """Give numba's parallel loops one thread in this process (a pool runs as many workers as cores:
    threads of their own would only compete for them)."""
    if "numba" in sys.modules:
        import numba

        numba.set_num_threads(1)
    else:
        os.environ["NUMBA_NUM_THREADS"] = "1"


def _serve(conn: Connection, parent: int, fn: Callable[..., Any]) -> None:
    """A worker's life: take (index, args), answer (index, fn(*args)), until told to stop or orphaned."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    one_thread()
    _die_with_parent(parent)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        k, args = msg
        try:
            answer = fn(*args)
        except BaseException as e:  # noqa: BLE001 - reported to the parent, which records it
            answer = _Raised(f"{type(e).__name__}: {e}")
        try:
            conn.send((k, answer))
        except (BrokenPipeError, OSError):
            return


@dataclass
class _Raised:
    """A job's function raised in the worker (the message)."""

    error: str


@dataclass
class Outcome:
    """How a job ended, for :class:`WorkerPool`'s callback.

    ``kind`` is ``"answer"`` (``value`` is what the function returned), ``"raised"``, ``"timeout"`` (no
    answer by the deadline: the worker was killed) or ``"died"`` (the worker exited without answering);
    ``error`` says what happened for the last three.
    """

    kind: str
    value: Any = None
    error: str | None = None


@dataclass
class _Slot:
    proc: Any
    conn: Connection
    job: int | None = None
    deadline: float = float("inf")


class WorkerPool:
    """``workers`` processes running ``fn(*args)`` for each job; see the module docstring.

    Args:
        fn: a module-level function (it is pickled by name into ``spawn``-started workers).
        workers: processes (at least 1).
        limit: the hard wall-clock limit [s] of job k (``limit(k)``; ``None``: none).
    """

    def __init__(
        self, fn: Callable[..., Any], workers: int, limit: Callable[[int], float | None], keep: bool = False
    ):
        if workers < 1:
            raise ValueError(f"workers: expected at least 1, got {workers}")
        self.fn, self.workers, self.limit = fn, workers, limit
        # ``keep``: the workers stay up between calls of run() that end well, until close() (a study's
        # blocks share them: each start costs a worker its imports and numba's cache loads, seconds)
        self.keep = keep
        self._ctx = multiprocessing.get_context("spawn")
        self._slots: list[_Slot] = []

    def _start(self) -> _Slot:
        parent_end, child_end = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=_serve, args=(child_end, os.getpid(), self.fn), name="hmas-mj-worker", daemon=True
        )
        proc.start()
        child_end.close()
        return _Slot(proc, parent_end)

    def run(self, jobs: Sequence[tuple], handle: Callable[[int, Outcome], None]) -> bool:
        """Run every job (its index k and ``fn(*jobs[k])``), calling ``handle(k, outcome)`` as each ends.

        Returns:
            True if Ctrl-C stopped it (the jobs not yet handled are not run); False when all ended.
        """
        queue = collections.deque(range(len(jobs)))
        ended = False
        try:
            # (a kept pool's workers serve again; one that died while idle is replaced by _give)
            self._slots += [self._start() for _ in range(min(self.workers, len(jobs)) - len(self._slots))]
            while queue or any(s.job is not None for s in self._slots):
                for i in range(len(self._slots)):
                    if self._slots[i].job is None and queue:
                        k = queue.popleft()
                        self._give(i, k, tuple(jobs[k]), handle)
                busy = [s for s in self._slots if s.job is not None]
                now = time.monotonic()
                wake = min(s.deadline for s in busy) - now
                wait([x for s in busy for x in (s.conn, s.proc.sentinel)], timeout=max(0.0, min(wake, 1.0)))
                for i, s in enumerate(self._slots):
                    if s.job is not None:
                        self._check(i, s, handle)
            ended = True
        except KeyboardInterrupt:
            # Keep the answers that had arrived but were not handed over yet.
            for s in self._slots:
                answer = self._answer(s) if s.job is not None else None
                if answer is not None:
                    k, s.job = s.job, None
                    handle(k, answer)
            return True
        finally:
            if not (self.keep and ended):
                self._stop_all()
        return False

    def close(self) -> None:
        """Stop the workers a ``keep`` pool kept (nothing to do otherwise)."""
        self._stop_all()

    def _give(self, i: int, k: int, args: tuple, handle: Callable[[int, Outcome], None]) -> None:
        """Send job k to idle slot i; a worker that died while idle (killed, out of memory) is replaced.

        The job had not started, so it goes to the fresh worker; if that one cannot take it either, the
        job is handed over as ``"died"`` rather than retried for ever.
        """
        for _ in range(2):
            s = self._slots[i]
            lim = self.limit(k)
            s.job, s.deadline = k, time.monotonic() + (lim if lim is not None else float("inf"))
            try:
                s.conn.send((k, args))
                return
            except (BrokenPipeError, ConnectionResetError, EOFError):  # its end of the pipe is closed
                code = s.proc.exitcode
                self._kill(s)
                self._slots[i] = self._start()
        handle(k, Outcome("died", error=f"worker process exited (code {code}) before taking the job"))

    def _check(self, i: int, s: _Slot, handle: Callable[[int, Outcome], None]) -> None:
        """Hand over slot i's answer, or record its death or timeout and give it a fresh worker."""
        k = s.job
        assert k is not None
        answer = self._answer(s)
        if answer is not None:
            s.job, s.deadline = None, float("inf")
            handle(k, answer)
            return
        if not s.proc.is_alive():
            code = s.proc.exitcode
            outcome = Outcome("died", error=f"worker process exited (code {code}) without answering")
        elif time.monotonic() >= s.deadline:
            lim = self.limit(k)
            outcome = Outcome("timeout", error=f"no answer within the time limit of {lim:g} s; worker killed")
        else:
            return
        self._kill(s)
        self._slots[i] = self._start()
        handle(k, outcome)

    @staticmethod
    def _answer(s: _Slot) -> Outcome | None:
        """The answer waiting in slot s's pipe, if there is one."""
        try:
            if not s.conn.poll():
                return None
            got, value = s.conn.recv()
        except (EOFError, OSError):  # the worker died instead of answering
            return None
        assert got == s.job
        if isinstance(value, _Raised):
            return Outcome("raised", error=value.error)
        return Outcome("answer", value)

    @staticmethod
    def _kill(s: _Slot) -> None:
        if s.proc.is_alive():
            s.proc.kill()
        s.proc.join(5.0)
        s.conn.close()

    def _stop_all(self) -> None:
        """Ask idle workers to stop; kill busy ones (Ctrl-C, an error in the parent, or the end)."""
        for s in self._slots:
            try:
                if s.job is None:
                    s.conn.send(None)
                elif s.proc.is_alive():
                    s.proc.kill()
            except (BrokenPipeError, OSError):
                pass
        for s in self._slots:
            s.proc.join(5.0)
            if s.proc.is_alive():
                s.proc.kill()
                s.proc.join(5.0)
            s.conn.close()
        self._slots = []
