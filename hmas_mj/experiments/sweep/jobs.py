"""Executors: one run per job in a worker (the ``local`` pool of :mod:`hmas_mj.workers`, or Ray
tasks), the runs' time limits, and what a worker hands back."""

from __future__ import annotations

import signal
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from hmas_mj.config.scenario import Scenario
from hmas_mj.experiments.sweep.errors import RAY_MISSING, SweepError
from hmas_mj.workers import cores

_DIED = (
    "worker process died (killed, out of memory or crashed) before returning this run; "
    "rerun the same command to redo it"
)


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole process group; only the parent handles it (and stops the workers).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_job(scenario: Scenario, trajectory: bool = False, time_limit: float | None = None) -> dict[str, Any]:
    """Simulate one run and return its files as bytes (the function every executor's worker runs).

    ``time_limit`` [s] stops the simulation where it is once that much wall-clock time has passed (status
    ``"timeout"``; the files say ``"stopped_by": "timeout"``).

    The files are the ones ``hmas-mj run`` writes (:func:`hmas_mj.outputs.write_outputs` into a temporary
    folder, ``video.mp4`` included when the scenario's ``output.video`` is on; no ``figures/``), so a
    sweep's run folder is a normal run folder; the parent writes them, which also works where the worker
    does not share the parent's disk (a Ray cluster).

    Returns:
        ``status`` ("ok", "failed", "timeout" or "interrupted"), ``error`` and ``traceback`` (``None``
        when ok),
        ``files`` ({file name: bytes}; empty when the run raised before it had metrics) and
        ``wall_time`` [s].
    """
    import tempfile

    from hmas_mj.analysis.metrics import compute_metrics
    from hmas_mj.outputs import write_outputs
    from hmas_mj.sim.runner import Simulation

    start = time.perf_counter()
    try:
        result = Simulation(scenario).run(time_limit=time_limit)
        metrics = compute_metrics(result)
        with tempfile.TemporaryDirectory(prefix="hmas-sweep-") as tmp:
            # a sweep keeps no figures (one folder each per run would be thousands); a video when asked
            paths = write_outputs(Path(tmp), result, metrics, trajectory=trajectory, figures=False)
            files = {p.name: p.read_bytes() for p in paths.values()}
    except Exception as e:  # noqa: BLE001 - any failure of one run is recorded; the others go on
        return {
            "status": "failed",
            "error": f"{type(e).__name__}: {e}",
            "traceback": traceback.format_exc(),
            "files": {},
            "wall_time": time.perf_counter() - start,
        }
    if result.interrupted:
        status = "interrupted"
    elif result.completed:
        status = "ok"
    else:
        status = "timeout" if result.extra.get("stopped_by") == "timeout" else "failed"
    return {
        "status": status,
        "error": None if status == "ok" else (result.error or "run did not complete"),
        "traceback": None,
        "files": files,
        "wall_time": time.perf_counter() - start,
    }


def _failure(error: str) -> dict[str, Any]:
    return {"status": "failed", "error": error, "traceback": None, "files": {}, "wall_time": None}


Handle = Callable[[int, dict[str, Any]], None]


Job = tuple[Scenario, bool, float | None]  # (scenario, keep the trajectory, soft time limit [s])


def default_timeout(scenario: Scenario) -> float:
    """A sweep run's default time limit [s]: 60 s + 2 ms per agent and control step.

    About ten times what a run takes on one core of a laptop (the paper's 100 s scenario: 180 s for
    ~15 s; ``swarm_256``: 5180 s for ~720 s), so only a run that hangs or crawls reaches it.
    """
    return 60.0 + 2e-3 * scenario.run.n_steps * len(scenario.agents)


def hard_limit(soft: float | None) -> float | None:
    """When the parent kills a worker that has not answered [s]: the soft limit, then time to write
    the run's files (which the soft limit does not cover)."""
    return None if soft is None else soft + 60.0 + 0.25 * soft




def execute(
    jobs: Sequence[Job], executor: str, workers: int | None, address: str | None, handle: Handle,
    ray_init: Mapping[str, Any] | None = None,
) -> bool:  # fmt: skip
    """Run the jobs on the chosen executor (``local`` or ``ray``), each answer to ``handle(k, payload)``
    as it arrives; True if interrupted. Sweeps and the falsifier both go through here."""
    if not jobs:
        return False
    if executor == "ray":
        return _run_ray(jobs, workers, address, handle, ray_init)
    return _run_local(jobs, min(workers or cores(), len(jobs)), handle)


def _run_local(jobs: Sequence[Job], workers: int, handle: Handle) -> bool:
    if workers == 1:  # in-process: no worker start-up; the soft time limit only
        try:
            for k, job in enumerate(jobs):
                payload = run_job(*job)
                if payload["status"] == "interrupted":
                    return True
                handle(k, payload)
        except KeyboardInterrupt:
            return True
        return False
    from hmas_mj.workers import Outcome, WorkerPool

    def take(k: int, outcome: Outcome) -> None:
        if outcome.kind == "answer":
            handle(k, outcome.value)
        elif outcome.kind == "timeout":
            handle(k, {**_failure(outcome.error or "timeout"), "status": "timeout"})
        elif outcome.kind == "died":
            handle(k, _failure(_DIED))
        else:
            handle(k, _failure(outcome.error or "the worker raised"))

    pool = WorkerPool(run_job, workers, limit=lambda k: hard_limit(jobs[k][2]))
    return pool.run(jobs, take)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise SweepError(RAY_MISSING) from None
    return ray


def _run_ray(
    jobs: Sequence[Job],
    workers: int | None,
    address: str | None,
    handle: Handle,
    init: Mapping[str, Any] | None,
) -> bool:
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, **dict(init or {}))
    task = ray.remote(num_cpus=1)(run_job)
    pending: dict[Any, int] = {}
    queue: Iterator[tuple[int, Job]] = iter(enumerate(jobs))
    limit = workers or len(jobs)  # at most this many in flight; Ray schedules them on its CPUs

    def fill() -> None:
        while len(pending) < limit:
            nxt = next(queue, None)
            if nxt is None:
                return
            pending[task.remote(*nxt[1])] = nxt[0]

    try:
        fill()
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(ref)
            try:
                payload = ray.get(ref)
            except Exception as e:  # noqa: BLE001 - a worker or node that died (after Ray's retries)
                payload = _failure(f"{type(e).__name__}: {e}".splitlines()[0])
            handle(k, payload)
            fill()
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        return True
    finally:
        if started:
            ray.shutdown()
    return False
