"""What a sweep refuses (:class:`SweepError`) and the choices it checks against."""

from __future__ import annotations

from hmas_mj.errors import HmasError

KEEP_CHOICES = ("rrd", "trajectory", "video")


EXECUTORS = ("local", "ray")


RAY_MISSING = "--executor ray needs the ray extra: pip install 'hmas-mj[ray]'"


class SweepError(HmasError, ValueError):
    """A sweep is asked for wrongly (bad grid, seeds or folder) or cannot use the executor asked for."""
