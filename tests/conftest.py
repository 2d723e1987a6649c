"""Shared helpers: headless GL, the paper scenario, and small scenarios built in code."""

from __future__ import annotations

import copy
import os
import site
import tomllib
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hmas_mj  # noqa: E402
from hmas_mj.config.scenario import Scenario  # noqa: E402
from hmas_mj.control.qp import QpBatch, QpLayout  # noqa: E402
from hmas_mj.loading import parse_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_formation.toml"
# The folder that holds the hmas_mj this suite imported: the installed copy under CI (.ci/run installs
# the project, not in editable mode), the checkout in an editable install.
PACKAGE_PARENT = Path(hmas_mj.__file__).resolve().parent.parent


def child_env(*paths: Path, **extra: str) -> dict[str, str]:
    """The environment for a child process of a test: it imports the same hmas_mj as the test (and so
    tests the same code and shares its numba cache; with the checkout on its path, CI's children
    compiled every kernel a second time), with ``paths`` (plug-in folders) on its path and ``extra``."""
    search = [] if str(PACKAGE_PARENT) in site.getsitepackages() else [str(PACKAGE_PARENT)]
    search += [str(p) for p in paths]
    env = {**os.environ, **extra}
    if search:
        env["PYTHONPATH"] = os.pathsep.join(search)
    else:
        env.pop("PYTHONPATH", None)
    return env


def paper_raw() -> dict[str, Any]:
    """The paper scenario as raw TOML data (a fresh copy each call)."""
    return tomllib.loads(PAPER.read_text())


def minimal_raw(agents: list[dict[str, Any]] | None = None, **sections: Any) -> dict[str, Any]:
    """A small valid scenario: by default one UAV and one UGV pinned by the leader."""
    agents = agents or [
        {"name": "uav1", "kind": "uav", "initial_position": [0.0, 13.5]},
        {"name": "ugv1", "kind": "ugv", "initial_position": [0.0, 13.5]},
    ]
    names = [a["name"] for a in agents]
    edges = [["leader", n] for n in names]
    edges += [[a, b] for a in names for b in names if a != b]
    raw: dict[str, Any] = {
        "run": {"name": "test", "duration": 2.0, "eval_window": [0.0, 2.0]},
        "agents": copy.deepcopy(agents),
        "graph": {"edges": edges},
    }
    for key, value in sections.items():
        raw.setdefault(key, {})
        if isinstance(value, dict):
            raw[key].update(value)
        else:
            raw[key] = value
    return raw


def default_sigint() -> None:
    """``preexec_fn`` for a child that must see Ctrl-C: a shell's background job inherits SIGINT ignored,
    and Python then installs no KeyboardInterrupt handler (CI started in the background would fail)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_http(port: int, proc: Any, limit: float = 90.0) -> int | None:
    """The HTTP status 127.0.0.1:port answers with, polled until it answers, ``proc`` (a Popen) ends, or
    ``limit`` [s] passes (None)."""
    import time
    import urllib.request

    deadline = time.monotonic() + limit
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=2) as r:
                return int(r.status)
        except OSError:
            time.sleep(0.5)
    return None


def kill_group(pid: int) -> None:
    """SIGKILL a test's child's process group, if it is still there."""
    import signal

    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def make_scenario(agents: list[dict[str, Any]] | None = None, **sections: Any) -> Scenario:
    return parse_scenario(minimal_raw(agents, **sections), source="test")


@pytest.fixture
def paper_path() -> Path:
    return PAPER


def assemble(
    w1: float, w2: float, u_ref: np.ndarray, clf_a: np.ndarray, clf_b: np.ndarray, row_agent: np.ndarray,
    row_a: np.ndarray, row_b: np.ndarray, tilt_a: np.ndarray, tilt_b: np.ndarray, is_uav: np.ndarray,
    u_max: np.ndarray, row_share: np.ndarray | None = None,
) -> QpBatch:  # fmt: skip
    """One-off :class:`hmas_mj.control.qp.QpLayout` + ``fill``, barrier rows in slot order per agent (the
    controller keeps one layout and persistent slots; the QP tests build one batch at a time)."""
    row_agent = np.asarray(row_agent, dtype=int)
    counts = np.bincount(row_agent, minlength=is_uav.size)
    order = np.argsort(row_agent, kind="stable")
    slot = np.empty(row_agent.size, dtype=int)
    slot[order] = np.arange(row_agent.size) - np.searchsorted(row_agent[order], row_agent[order])
    layout = QpLayout(counts, is_uav)
    return layout.fill(
        w1, w2, u_ref, clf_a, clf_b, row_agent, slot, row_a, row_b, tilt_a, tilt_b, u_max, row_share=row_share
    )
