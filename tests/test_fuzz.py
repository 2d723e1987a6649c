"""Fuzz campaign: every numeric scenario key at 0, -1, 1e300, 1e-300, nan and inf, and at the largest
magnitude allowed (1e9), wrong types, and broken files. Each is run as a user would (``hmas-mj run``,
in-process): none may end in a traceback or hang (no answer within :data:`HANG` seconds), and a refused
one (exit 2) leaves nothing on disk. The whole campaign is the slow tier's; the fast tier runs a seeded
sample of :data:`SAMPLE` mutations.

The keys come from the scenario schema itself (``hmas_mj.config.scenario.SECTIONS``), so a key added later
is fuzzed too, and a section added later fails :func:`test_every_schema_section_is_fuzzed` until it is placed.
Runs are 3 s of simulation (as in the issue that found the hangs), without recording or figures: the
failures looked for (overflow into the solver, a design without solution, a crash) show in the first steps.
"""

from __future__ import annotations

import random
import signal
import time
from pathlib import Path

import pytest

from conftest import ROOT
from hmas_mj.cli.main import main
from hmas_mj.config.scenario import SECTIONS, fields_of

SCEN = ROOT / "scenarios"
_ATTACK = 'attacks=[{kind = "jam", link = ["leader", "uav1"], start = 1.0, stop = 2.0}]'
_CIRCLE = "obstacles.0.motion={kind = \"circle\", center = [0.0, 0.0], radius = 30.0, omega = 0.1}"
_ENCOUNTER = 'obstacles.0.motion={kind = "encounter", target = "ugv2", speed = 2.0, angle = 90.0, time = 2.0}'
# Where each section of the schema is fuzzed: (base file, the table's dotted path, the kind of an obstacle
# motion or None, overrides that first put the table there). Every section of the schema must be here
# (test_every_schema_section_is_fuzzed): a section added later is fuzzed or fails that test.
WHERE: dict[str, list[tuple[str, str, str | None, tuple[str, ...]]]] = {
    "run": [("paper_formation.toml", "run", None, ())],
    "leader": [("paper_formation.toml", "leader", None, ())],
    "formation": [("paper_formation.toml", "formation", None, ())],
    "agents": [("paper_formation.toml", "agents.0", None, ()),
               ("paper_formation.toml", "agents.1", None, ())],  # a UGV (initial_heading, drive)
    "graph": [],  # its only key, edges, holds names (the bad edges are mutations of their own below)
    "obstacles": [("obstacle_low_speed_crossing.toml", "obstacles.0", None, ())],
    "obstacles.motion": [("obstacle_low_speed_crossing.toml", "obstacles.0.motion", "line", ()),
                         ("obstacle_low_speed_crossing.toml", "obstacles.0.motion", "circle", (_CIRCLE,)),
                         ("obstacle_low_speed_crossing.toml", "obstacles.0.motion", "encounter", (_ENCOUNTER,))],
    "encounters": [("encounter_campaign.toml", "encounters", None, ())],
    "controller": [("paper_formation.toml", "controller", None, ())],
    "observer": [("paper_formation.toml", "observer", None, ())],
    "comms": [("paper_formation.toml", "comms", None, ())],
    "attacks": [("paper_formation.toml", "attacks.0", None, (_ATTACK,))],
    "privacy": [("paper_formation.toml", "privacy", None, ())],
    "plant": [("paper_formation.toml", "plant", None, ())],
    "disturbances": [("paper_formation.toml", "disturbances", None, ())],
    "sensing": [("paper_formation.toml", "sensing", None, ())],
    "output": [("paper_formation.toml", "output", None, ())],
}  # fmt: skip
VALUES = ("0", "-1", "1e300", "1e-300", "nan", "inf", "1e9")
WRONG_TYPES = ('"text"', "true", "[1, 2, 3]", "{ a = 1 }")
SHORT = ["run.duration=3.0", "run.eval_window=[0.0,3.0]", "output.rrd=false", "output.figures=false"]
HANG = 120  # [s] a run that has not answered by then hangs (a limit on hangs, not a speed test)
SAMPLE = 24  # mutations in the fast tier's sample


def _numeric_fields() -> list[tuple[str, str, int, tuple[str, ...]]]:
    """(base file, dotted key, vector length or 0, overrides before it) for every numeric key."""
    out = []
    for section, places in WHERE.items():
        for base, path, kind, prelude in places:
            for key, f in fields_of(section, kind).items():
                if key in ("kind", "name"):  # strings that pick a table's shape
                    continue
                probe = _example(path, key)
                if probe is None:
                    probe = None if f.required else f.default
                if isinstance(probe, (bool, str)) or probe is None or probe == ():
                    continue
                if isinstance(probe, tuple):
                    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in probe):
                        continue
                    out.append((base, f"{path}.{key}", len(probe), prelude))
                elif isinstance(probe, (int, float)):
                    out.append((base, f"{path}.{key}", 0, prelude))
    return out


def _example(path: str, key: str) -> object:
    """A value of the right shape for keys without a default (required, or None by default)."""
    if path.endswith(".motion"):  # the motion kinds' keys (their defaults are None)
        motion = {"center": (0.0, 0.0), "omega": 0.1, "speed": 2.0, "angle": 90.0, "time": 2.0}
        if key in motion:
            return motion[key]
    vectors = {"initial_position": (0.0, 0.0), "initial_state": (0.0, 10.0, 0.7, 0.0), "start": (0.0, 0.0),
               "velocity": (0.0, 0.0), "eval_window": (0.0, 3.0), "weights": (1.0, 10.0)}  # fmt: skip
    scalars = {"radius": 1.0, "formation_radius": 3.5, "initial_heading": 0.0, "clf_rate": 1.0}
    return vectors.get(key, scalars.get(key))


def _mutations() -> list[tuple[str, list[str]]]:
    out = []
    for base, key, n, prelude in _numeric_fields():
        for v in VALUES:
            value = f"[{', '.join([v] * n)}]" if n else v
            out.append((base, [*prelude, f"{key}={value}"]))
        if n:  # one bad item among good ones
            out.append((base, [*prelude, f"{key}=[{', '.join(['1.0'] * (n - 1) + ['nan'])}]"]))
    for base, key, _, prelude in _numeric_fields()[::4]:
        for wrong in WRONG_TYPES:
            out.append((base, [*prelude, f"{key}={wrong}"]))
    out += [
        ("paper_formation.toml", ["agents.9.phase=0"]),
        ("paper_formation.toml", ["run.nosuchkey=1"]),
        ("paper_formation.toml", ["privacy.scheme=martian"]),
        ("paper_formation.toml", ["graph.edges=[[\"leader\", \"nobody\"]]"]),
        ("paper_formation.toml", ["=1"]),
        ("paper_formation.toml", ["run"]),
    ]
    return out


MUTATIONS = _mutations()


class _OverranError(Exception):
    pass


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, float]:
    def overran(*_: object) -> None:
        raise _OverranError()

    old = signal.signal(signal.SIGALRM, overran)
    signal.alarm(HANG)  # a hang fails this run instead of the whole suite
    t0 = time.perf_counter()
    try:
        rc = main(argv)
    except _OverranError:
        rc = -1
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    wall = time.perf_counter() - t0
    return rc, capsys.readouterr().err, wall


def test_the_campaign_covers_every_section() -> None:
    """The keys are read from the schema: a refactor that hides a section's fields from it shows here."""
    assert len(MUTATIONS) >= 150, len(MUTATIONS)
    keys = {m[1][-1].partition("=")[0] for m in MUTATIONS}
    for must in ("observer.gain", "controller.clf_rate", "privacy.amplitude", "formation.radius",
                 "obstacles.0.radius", "controller.obstacle_margin", "controller.tilt_gains",
                 "controller.weights", "encounters.speed", "obstacles.0.motion.velocity",
                 "agents.1.initial_heading", "sensing.noise_std", "disturbances.gust_force",
                 "plant.altitude_gains", "attacks.0.start", "obstacles.0.motion.omega",
                 "obstacles.0.motion.miss", "output.fps"):  # fmt: skip
        assert must in keys, must


def test_every_schema_section_is_fuzzed() -> None:
    """The fuzz places cover the schema's sections, and a place's kind picks keys the schema has."""
    assert set(WHERE) == set(SECTIONS), set(SECTIONS) ^ set(WHERE)
    for section, places in WHERE.items():
        for _, _, kind, _ in places:
            assert fields_of(section, kind), (section, kind)


def _campaign(mutations: list[tuple[str, list[str]]], tmp_path: Path,
              capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    problems = []
    codes: dict[int, int] = {}
    slowest = (0.0, "")
    for k, (base, over) in enumerate(mutations):
        out = tmp_path / f"m{k}"
        sets = [x for o in [*SHORT, *over] for x in ("--set", o)]
        argv = ["run", str(SCEN / base), "--out", str(out), "--quiet", *sets]
        rc, err, wall = _run(argv, capsys)
        codes[rc] = codes.get(rc, 0) + 1
        what = f"{base} --set {over[-1]}"
        slowest = max(slowest, (wall, what))
        if rc == -1:
            problems.append(f"{what}: no answer within {HANG} s")
        elif rc not in (0, 1, 2) or "Traceback" in err:
            problems.append(f"{what}: exit {rc}: {err.strip()[-300:]}")
        elif rc == 2 and out.exists():
            problems.append(f"{what}: refused (exit 2) but {out} was created")
        elif rc == 2 and "error: " not in err:
            problems.append(f"{what}: refused without an error message: {err!r}")
    assert not problems, "\n".join(problems)
    with capsys.disabled():  # what the campaign met, for the log (not a check)
        print(f"\nfuzz: {len(mutations)} mutations, exit codes {dict(sorted(codes.items()))}; "
              f"slowest {slowest[0]:.1f} s: {slowest[1]}")  # fmt: skip


def test_a_seeded_sample_of_mutations_ends_in_no_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _campaign(random.Random(0).sample(MUTATIONS, SAMPLE), tmp_path, capsys)


@pytest.mark.slow
def test_no_mutation_ends_in_a_traceback_or_hangs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The even half of the whole campaign; tests/test_fuzz_odd.py runs the odd half, so that the slow
    tier's workers (one file each, --dist loadfile) share its four minutes."""
    _campaign(MUTATIONS[0::2], tmp_path, capsys)


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("binary.toml", bytes(range(256)) * 20),
        ("truncated.toml", (SCEN / "paper_formation.toml").read_bytes()[:1234]),
        ("empty.toml", b""),
        ("latin1.toml", "[run]\nname = \"caf\xe9\"\n".encode("latin-1")),
        ("nul.toml", b"[run]\x00duration = 1\n"),
    ],
)
def test_broken_files_are_refused_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, content: bytes
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    for cmd in (["validate", str(path)], ["run", str(path), "--out", str(tmp_path / "out")]):
        rc, err, _ = _run(cmd, capsys)
        assert rc == 2 and "Traceback" not in err and str(path) in err, err
        assert not (tmp_path / "out").exists()


def test_missing_and_folder_scenarios_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for path in (tmp_path / "none.toml", tmp_path):
        rc, err, _ = _run(["validate", str(path)], capsys)
        assert rc == 2 and "Traceback" not in err and str(path) in err, err
