"""Parameter sweeps: a grid of ``--set`` overrides times seeds, each point a normal run, one tidy table.

``hmas-mj sweep FILE --grid KEY=V1,V2 [--grid ...] --seeds N --out DIR`` runs the cross product of the
grid values and the seeds. Every (point, seed) is a normal run of the scenario with overrides

    base (--set) + the point's KEY=VALUE pairs + run.seed=S, output.rrd=false, output.video=false,
    output.figures=false

(recording and video stay on only with ``--keep rrd`` / ``--keep video``; ``--keep trajectory`` keeps
``trajectory.npz``). Layout of ``DIR``::

    sweep.json                what was asked (scenario and its SHA-256, points, seeds, base overrides)
    runs/p000_s00/            one normal run folder per (point, seed): point.json, config.toml,
                              metrics.json (written last), failed.json when the run failed
    results.csv               one row per run: swept keys, seed, run, status, error, every scalar metric
    summary.csv               one row per grid point: n_runs, n_ok, n_failed, and per numeric metric
                              METRIC.mean, .std (sample, ddof = 1), .min, .max over the point's ok runs
    summary.png               each chosen metric against the first swept key: mean +- std, min-max band

Nothing is lost: a run is done when its ``metrics.json`` says ``"completed": true`` (and its ``config.toml``
is the one this sweep resolves); rerunning the same command skips done runs and redoes failed and
missing ones. Workers only simulate and hand back the run's files as bytes; the parent process writes
every file, each atomically (temporary name, then rename), so a killed sweep or worker never leaves half
a file, and a worker orphaned by a killed sweep cannot write into a folder a rerun is using.

Executors: ``local`` is a process pool (``spawn`` start method, so it is safe whatever threads the parent
runs); ``ray`` sends the same worker function to Ray tasks (the optional extra ``hmas-mj[ray]``). Both
give the same table, since a run depends only on its resolved scenario. See ``docs/sweeps.md``.

Modules: ``grid`` (the --grid specs), ``run`` (:func:`run_sweep`), ``jobs`` (the executors and time
limits), ``store`` (the folder on disk), ``tables`` (results.csv, summary.csv, the campaign report),
``plot`` (summary.png), ``cli`` (the command).
"""

from __future__ import annotations

from hmas_mj.experiments.sweep.cli import add_parser, command
from hmas_mj.experiments.sweep.errors import EXECUTORS, KEEP_CHOICES, RAY_MISSING, SweepError
from hmas_mj.experiments.sweep.grid import grid_points, parse_grid
from hmas_mj.experiments.sweep.jobs import default_timeout, hard_limit, run_job
from hmas_mj.experiments.sweep.plot import DEFAULT_PLOT_METRICS
from hmas_mj.experiments.sweep.run import SweepResult, run_sweep
from hmas_mj.experiments.sweep.store import RunRecord, run_name
from hmas_mj.experiments.sweep.tables import FIXED_COLUMNS, flatten

__all__ = [
    "DEFAULT_PLOT_METRICS",
    "EXECUTORS",
    "FIXED_COLUMNS",
    "KEEP_CHOICES",
    "RAY_MISSING",
    "RunRecord",
    "SweepError",
    "SweepResult",
    "add_parser",
    "command",
    "default_timeout",
    "flatten",
    "grid_points",
    "hard_limit",
    "parse_grid",
    "run_job",
    "run_name",
    "run_sweep",
]
