"""A control loop made of named phases, with hooks around each phase and optional per-phase timing.

Like dm_control's ``composer`` hooks: a subclass names its phases in ``PHASES`` and implements each as
``_<name>(snap)``; users attach ``fn(loop, snap)`` before or after any phase by name, and an unknown name is
refused rather than silently never called.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np


def hook_names(phases: tuple[str, ...]) -> tuple[str, ...]:
    """``before_<phase>`` and ``after_<phase>`` for every phase, in phase order."""
    return tuple(f"{when}_{name}" for name in phases for when in ("before", "after"))


class PhasedLoop:
    """Runs ``PHASES`` in order on one step's snapshot (:meth:`_run_phases`)."""

    PHASES: tuple[str, ...] = ()
    HOOKS: tuple[str, ...] = ()

    def _init_phases(self) -> None:
        self._phases = tuple(getattr(self, f"_{name}") for name in self.PHASES)
        self._hooks: dict[str, list[Callable[[Any, Any], None]]] = {}
        self.phase_times: np.ndarray | None = None

    def add_hook(self, name: str, fn: Callable[[Any, Any], None]) -> None:
        """Call ``fn(sim, snap)`` before or after a phase of every step (``"after_control"``, ...).

        ``snap`` is the step's :class:`hmas_mj.sim.trajectory.StepSnapshot` (time ``t`` [s], step ``k``,
        and what the phases so far have put on it: ``positions``, ``estimates``, ``u``, ``u_qp``,
        ``control``, ...); a hook may read anything and log it, and whatever it changes on ``snap`` or
        ``sim`` the next phases see. Hooks of one name run in the order they were added.

        Raises:
            ValueError: ``name`` is not one of :attr:`HOOKS`.
        """
        if name not in self.HOOKS:
            raise ValueError(f"unknown hook '{name}'; hooks are {', '.join(self.HOOKS)}")
        self._hooks.setdefault(name, []).append(fn)

    def enable_phase_timing(self) -> np.ndarray:
        """Accumulate wall time [s] per phase (in ``PHASES`` order) into the returned array, from now on."""
        self.phase_times = np.zeros(len(self.PHASES))
        return self.phase_times

    def _run_phases(self, snap: Any) -> None:
        if self._hooks:
            hooks = self._hooks
            for name, phase in zip(self.PHASES, self._phases, strict=True):
                for fn in hooks.get(f"before_{name}", ()):
                    fn(self, snap)
                phase(snap)
                for fn in hooks.get(f"after_{name}", ()):
                    fn(self, snap)
        elif self.phase_times is None:
            for phase in self._phases:
                phase(snap)
        else:
            clock, acc = time.perf_counter, self.phase_times
            for j, phase in enumerate(self._phases):
                t0 = clock()
                phase(snap)
                acc[j] += clock() - t0
