"""The run folder on disk: the one atomic writer (:func:`atomic_path`), the staged folder that replaces a
run in one step (:class:`StagedRun`), and the one loader of a finished run (:func:`load_run`). What goes
into the folder is :func:`hmas_mj.outputs.stage_outputs`'s business.

A run's files (and its figures and video) are written into a staging folder and replace what the output
folder held in one atomic exchange where the system has one (Linux, macOS; see :class:`StagedRun`), so a
reader, or a crash at any moment, sees the previous run or the new one, never a mix. Every file inside the
stage is itself written to a temporary name and renamed. See docs/outputs.md for every
field and unit.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hmas_mj.analysis.metrics import scene_limits
from hmas_mj.errors import OutputError
from hmas_mj.sim.trajectory import RunResult

if TYPE_CHECKING:
    from hmas_mj.config.scenario import Scenario


@contextlib.contextmanager
def atomic_path(path: Path, keep_suffix: bool = False, unique: bool = False) -> Iterator[Path]:
    """A temporary name beside ``path`` to write to: renamed onto ``path`` when the block ends, removed if
    it raises, so a reader sees the old file or the whole new one, never half of one.

    Args:
        keep_suffix: the temporary name ends in ``path``'s suffix (``.x.tmp.mp4``: ffmpeg and others pick
            the format from it); otherwise ``.NAME.tmp``.
        unique: put the process id in the name, for files several processes may write at once.
    """
    tag = f".{os.getpid()}.tmp" if unique else ".tmp"
    tmp = path.with_name(f".{path.stem}{tag}{path.suffix}" if keep_suffix else f".{path.name}{tag}")
    try:
        yield tmp
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _atomic(path: Path, write: Any) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


def write_text(path: Path, text: str) -> None:
    _atomic(path, lambda f: f.write(text.encode("utf-8")))


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary name in the same folder, then a rename)."""
    _atomic(path, lambda f: f.write(data))


def write_json(path: Path, value: Any) -> None:
    """Write ``value`` as indented JSON, atomically; NaN and infinities become ``null`` (strict JSON)."""
    write_text(path, json.dumps(_finite(value), indent=2, allow_nan=False) + "\n")


def write_study(out: Path, name: str, table: str, data: Any, figure: Any = None) -> None:
    """A study's results into ``out`` (created): ``name.md`` (the table), ``name.json`` (``data``) and,
    where ``figure`` is given, ``name.png`` drawn by ``figure(path)``; the table is printed too."""
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / f"{name}.md", table)
    write_json(out / f"{name}.json", data)
    if figure is not None:
        figure(out / f"{name}.png")
    print(table)


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` as an uncompressed ``.npz`` archive, atomically."""
    _atomic(path, lambda f: np.savez(f, **arrays))


def trajectory_arrays(result: RunResult) -> dict[str, np.ndarray]:
    """Everything ``trajectory.npz`` holds: per-step arrays plus the static facts needed to read them."""
    sc = result.scene.scenario
    scene = result.scene
    out = dict(result.trajectory.arrays())
    out.update(
        agent_names=np.array(sc.agent_names),
        agent_kinds=np.array([a.kind for a in sc.agents]),
        agent_extents=scene.agent_extents,
        input_limits=np.array([a.input_limit for a in sc.agents]),
        effective_input_limits=scene_limits(result),
        obstacle_names=np.array([o.name for o in sc.obstacles], dtype=str),
        obstacle_radii=np.array([o.radius for o in sc.obstacles], dtype=float),
        obstacle_half_heights=scene.obstacle_half_heights,
        **scene.agent_geoms(),
        obstacle_layers=np.array([o.layer for o in sc.obstacles], dtype=str),
        safe_distances=scene.safe_distances,
        obstacle_safe_distances=scene.obstacle_safe_distances,
        graph_edges=np.array(sc.graph.edges, dtype=str).reshape(-1, 2),
        control_dt=np.array(sc.run.control_dt),
        completed=np.array(result.completed),
    )
    return out


def _finite(value: Any) -> Any:
    """JSON has no NaN or infinity: a non-finite figure (a diverged run) is written as null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


# What a run folder holds (besides what the user put there): the files a new run replaces or removes.
RUN_FILES = ("config.toml", "trajectory.npz", "run.rrd", "metrics.json", "video.mp4")
RUN_DIRS = ("figures",)
PARTIAL = ".partial"


def describe_run(out_dir: Path) -> str | None:
    """A line saying which run ``out_dir`` holds, or None when it holds none."""
    if not any((out_dir / f).exists() for f in RUN_FILES):
        return None
    try:
        m = json.loads((out_dir / "metrics.json").read_text())
        done = "completed" if m.get("completed") else "incomplete"
        return f"the run '{m.get('scenario', '?')}' ({done}, {m.get('steps', '?')} steps)"
    except (OSError, ValueError):
        return "the files of an unfinished run (no readable metrics.json)"


_LOCKS: dict[Path, int] = {}  # resolved out folder -> the open lock file this process holds


def lock_out_dir(out_dir: Path) -> None:
    """Hold an exclusive lock on ``out_dir`` for the rest of the process (or :func:`unlock_out_dir`): a
    second hmas-mj writing the same folder at once is refused, naming the holder, instead of two runs
    racing to replace it. The lock is an ``flock`` on a file of the system's temporary folder named after
    the folder's resolved path (a lock inside the folder would be swapped away with it), released by the
    system when the process ends, however it ends. Raises :class:`~hmas_mj.errors.OutputError`."""
    import fcntl
    import hashlib
    import tempfile

    target = out_dir.resolve()
    if target in _LOCKS:
        return
    folder = Path(tempfile.gettempdir()) / "hmas-mj-locks"
    with contextlib.suppress(OSError):
        folder.mkdir(exist_ok=True)
    name = hashlib.sha256(str(target).encode()).hexdigest()[:32]
    try:
        fd = os.open(folder / f"{name}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:  # another user's lock file, a read-only temporary folder: run unlocked, as before
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise OutputError(
            f"--out {out_dir}: another hmas-mj (pid {holder}) is writing there; wait for it to finish, or "
            "choose another folder"
        ) from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _LOCKS[target] = fd


def unlock_out_dir(out_dir: Path) -> None:
    """Release :func:`lock_out_dir`'s lock (a no-op where this process holds none)."""
    fd = _LOCKS.pop(out_dir.resolve(), None)
    if fd is not None:
        os.close(fd)


def refuse_foreign_folder(out_dir: Path, own: tuple[str, ...], what: str = "a run") -> None:
    """``--out`` must name a new folder, an empty one, or one that holds ``what`` already (one of the
    ``own`` entries exists there): never the current folder or one above it (``--out ''`` and ``--out .``
    name it), the filesystem's root, the home folder, a file, or a folder holding other things, whose
    content a run replaces. Hidden entries (a ``.partial`` stage, ``.DS_Store``) do not count.
    Raises :class:`~hmas_mj.errors.OutputError` saying why."""
    shown = str(out_dir) if str(out_dir) not in ("", ".") else f"'{out_dir}' (the current folder)"
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"--out {shown}: exists and is not a folder")
    target, here = out_dir.resolve(), Path.cwd().resolve()
    if target == here or target in here.parents:
        raise OutputError(
            f"--out {shown}: is the current folder or one above it; name a new folder for {what}"
        )
    if target == Path(target.anchor) or target == Path.home().resolve():
        raise OutputError(f"--out {shown}: is the filesystem's root or the home folder; name a new folder")
    if target.is_dir() and not any((target / f).exists() for f in own):
        other = sorted(e.name for e in target.iterdir() if not e.name.startswith("."))
        if other:
            listed = ", ".join(other[:3]) + (", ..." if len(other) > 3 else "")
            raise OutputError(
                f"--out {shown}: holds other files ({listed}), not {what}; name a new or empty folder"
            )


def check_out_dir(out_dir: Path, overwrite: bool = False) -> None:
    """Make sure ``out_dir`` can take a run's files, before any simulation: not holding another run
    (unless ``overwrite``), created (with its parents), and writable (a probe folder ``DIR/.partial/``
    made and removed, so that not even a kill here leaves a stray file outside it).
    Raises :class:`~hmas_mj.errors.OutputError` saying why not (:func:`refuse_foreign_folder` first)."""
    refuse_foreign_folder(out_dir, (*RUN_FILES, "figures"), "a run")
    held = describe_run(out_dir) if out_dir.is_dir() else None
    if held and not overwrite:
        raise OutputError(
            f"--out {out_dir}: holds {held}; pass --overwrite to replace it, or choose another folder"
        )
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / PARTIAL
        if probe.exists():
            shutil.rmtree(probe)
        probe.mkdir()
        (probe / "probe").write_bytes(b"")
        shutil.rmtree(probe)
    except OSError as e:
        raise OutputError(f"--out {out_dir}: cannot write there ({e.strerror or e})") from None


# --------------------------------------------------------------------------------------------------
# Replacing a run folder: one atomic exchange of two folders where the system has it.

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2  # linux/fs.h: renameat2 flag
_RENAME_SWAP = 2  # macOS stdio.h: renamex_np flag


def _exchange_call() -> Any:
    """A function ``(a, b) -> None`` swapping two paths atomically, or None where libc has none."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None

    def check(rc: int, a: Path, b: Path) -> None:
        if rc != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err), str(a), None, str(b))

    if hasattr(libc, "renameat2"):  # Linux, glibc >= 2.28
        f = libc.renameat2
        f.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
        return lambda a, b: check(
            f(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE), a, b
        )
    if hasattr(libc, "renamex_np"):  # macOS >= 10.12
        g = libc.renamex_np
        g.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
        return lambda a, b: check(g(os.fsencode(a), os.fsencode(b), _RENAME_SWAP), a, b)
    return None


_EXCHANGE = _exchange_call()


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _stage_for(out_dir: Path) -> tuple[Path, bool]:
    """Where a run for ``out_dir`` is staged, and whether it can replace the folder in one exchange.

    Atomic: ``.NAME.partial/`` beside the folder, when the system swaps two paths atomically, the folder is
    no mount point, the parent is writable on the same file system, and this process does not work inside
    the folder (its working directory would be swapped away). Otherwise ``DIR/.partial/``, moved in file by
    file (metrics.json last).
    """
    real = out_dir.resolve()
    inside = real / PARTIAL
    try:
        cwd = Path.cwd().resolve()
    except OSError:  # the working directory was deleted
        cwd = Path("/nonexistent")
    if _EXCHANGE is None or os.path.ismount(real) or _inside(cwd, real):
        return inside, False
    beside = real.parent / f".{real.name}{PARTIAL}"
    try:
        if beside.exists():  # what a killed run left: a half-written run, or the run it replaced
            shutil.rmtree(beside)
        beside.mkdir()
        if beside.stat().st_dev != real.stat().st_dev:
            shutil.rmtree(beside)
            return inside, False
    except OSError:
        return inside, False
    shutil.rmtree(beside)
    return beside, True


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM until the block is done, then deliver them (main thread only: elsewhere
    Python runs no handlers, so there is nothing to hold)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda n, _frame: got.append(n)) for s in held}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if got:
            signal.raise_signal(got[0])


def _link_tree(src: Path, dst: Path) -> None:
    """Hard-link (files) or re-create (folders, symlinks) ``src`` at ``dst``: the user's own files in a run
    folder come along with the exchange while the originals stay untouched until it has happened."""
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        shutil.copytree(src, dst, symlinks=True, copy_function=os.link)
    else:
        os.link(src, dst)


@dataclass
class StagedRun:
    """A run's files written into a staging folder, not yet visible in ``out_dir`` (see :meth:`commit`).

    More files may be added to ``folder`` before the commit (figures, the video): they arrive with the rest.
    """

    out_dir: Path
    folder: Path
    atomic: bool
    paths: dict[str, Path] = field(default_factory=dict)  # name -> final path in out_dir

    def commit(self) -> dict[str, Path]:
        """Replace what ``out_dir`` holds with the staged run; returns the final paths.

        Atomic case: the user's own files (anything but the run files, ``figures/`` and ``.partial/``) are
        hard-linked into the stage, then one exchange swaps the two folders, so a reader, or a kill at any
        moment, sees the previous run or the new one. Otherwise (or if the exchange is refused) the files
        move in one by one after the old run's metrics.json and files are gone, metrics.json last: a kill
        then can leave no metrics.json, never one beside another run's files. Ctrl-C and SIGTERM wait
        until the commit is done.
        """
        with _signals_deferred():
            if not (self.atomic and self._exchange()):
                self._move_in()
        return dict(self.paths)

    def _exchange(self) -> bool:
        real = self.out_dir.resolve()
        try:
            for entry in real.iterdir():
                if entry.name in (*RUN_FILES, *RUN_DIRS, PARTIAL) or (self.folder / entry.name).exists():
                    continue
                _link_tree(entry, self.folder / entry.name)
            _EXCHANGE(self.folder, real)
        except OSError:
            return False  # e.g. a file system without the exchange, or links: move in file by file
        shutil.rmtree(self.folder, ignore_errors=True)  # now the previous run
        return True

    def _move_in(self) -> None:
        out_dir, stage = self.out_dir, self.folder
        names = [p.name for p in stage.iterdir() if p.name in (*RUN_FILES, *RUN_DIRS)]
        (out_dir / "metrics.json").unlink(missing_ok=True)
        for f in RUN_FILES:
            if f not in names:
                (out_dir / f).unlink(missing_ok=True)
        for d in RUN_DIRS:
            if (out_dir / d).is_dir():
                shutil.rmtree(out_dir / d)
        for f in names:
            if f != "metrics.json":
                os.replace(stage / f, out_dir / f)
        if "metrics.json" in names:
            os.replace(stage / "metrics.json", out_dir / "metrics.json")
        shutil.rmtree(stage, ignore_errors=True)


@dataclass
class LoadedRun:
    """A finished run folder as read back: its trajectory arrays, its metrics and its resolved scenario.

    Attributes:
        path: the run folder.
        arrays: every array of ``trajectory.npz`` (see docs/outputs.md).
        metrics: ``metrics.json`` as a dictionary, or ``None`` if absent or unreadable.
    """

    path: Path
    arrays: dict[str, np.ndarray]
    metrics: dict[str, Any] | None

    def scenario(self) -> Scenario:
        """The run's resolved scenario (``config.toml``).

        Raises:
            FileNotFoundError: the folder has no ``config.toml``.
        """
        from hmas_mj.loading import load_scenario

        path = self.path / "config.toml"
        if not path.is_file():
            raise FileNotFoundError(
                f"{self.path}: no config.toml; is this a run folder written by `hmas-mj run`?"
            )
        return load_scenario(path)


def load_run(run_dir: Path, require: tuple[str, ...] = ("time",)) -> LoadedRun:
    """Read ``run_dir``'s ``trajectory.npz`` (and ``metrics.json`` where present).

    Args:
        require: arrays the caller needs; a folder whose trajectory lacks one is refused, naming it.

    Raises:
        FileNotFoundError: ``run_dir/trajectory.npz`` does not exist (the message names the path).
        ValueError: the file is not a readable ``.npz`` archive, or lacks a required array.
    """
    run_dir = Path(run_dir)
    path = run_dir / "trajectory.npz"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} does not exist; is {run_dir} a run folder written by `hmas-mj run FILE --out DIR`?"
        )
    try:
        with np.load(path) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError) as exc:  # a truncated or foreign file
        raise ValueError(f"{path} is not a readable trajectory archive: {exc}") from exc
    missing = [k for k in require if k not in arrays]
    if missing:
        raise ValueError(f"{path} has no {', '.join(map(repr, missing))} array; it holds {sorted(arrays)}")
    metrics = None
    mpath = run_dir / "metrics.json"
    if mpath.is_file():
        try:
            metrics = json.loads(mpath.read_text())
        except (OSError, ValueError):
            metrics = None  # readers that need it say so; a broken file only loses what it adds
    return LoadedRun(run_dir, arrays, metrics)


def open_stage(out_dir: Path) -> StagedRun:
    """An empty staging folder for a run into ``out_dir`` (created if needed; a stale stage is removed)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stage, atomic = _stage_for(out_dir)
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir()
    return StagedRun(out_dir, stage, atomic)
