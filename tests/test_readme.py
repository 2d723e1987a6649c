"""The README's commands run as printed, and those of the pages it sends a new user to first
(:data:`PAGES`): every ```bash block, line by line, from the repository's layout, the pages in order.

Every ```python block runs too, in the same folder after the commands. A few commands are not run here,
each for a stated reason: ``pip install`` (the CI installs the project exactly so
before this suite runs), ``pytest`` (this suite), and the subcommands in :data:`PARSE_ONLY`, which take
3-15 minutes each; those are parsed by the real command-line parser and the scenario files they name are
validated. ``hmas-mj view --web`` is started, answered over HTTP, then stopped with Ctrl-C.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, child_env, default_sigint, kill_group, wait_for_http
from hmas_mj.cli.main import free_port

README = ROOT / "README.md"
# the README, then the pages whose commands continue its session (a page's commands may use its outputs)
PAGES = (README, *(ROOT / "docs" / p for p in ("getting_started.md", "python_api.md", "howto/dm_env.md")))
PARSE_ONLY = {
    "reproduce": "reruns Tables I-III (about 10 minutes on 2 cores) and rewrites README.md",
    "study": "each study takes 3-15 minutes on 2 cores",
    "falsify": "a 300-run search takes about 25 minutes on 2 cores",
}
NOT_HERE = {"pip": "the CI installs the project this way before the suite", "pytest": "this suite"}
ENV = child_env(MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))


def readme_commands(text: str) -> list[list[str]]:
    """Every command of every ```bash block: comments dropped, continuations joined, `&&` chains split."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            while words:
                cut = words.index("&&") if "&&" in words else len(words)
                out.append(words[:cut])
                words = words[cut + 1 :]
    return out


def pages_text() -> str:
    """The README and the pages of :data:`PAGES`, in order, as one text."""
    return "\n".join(p.read_text() for p in PAGES)


def _hmas(argv: list[str]) -> list[str]:
    return [sys.executable, "-m", "hmas_mj.cli", *argv]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder laid out like the repository root for the commands' relative paths (outputs go here)."""
    d = tmp_path_factory.mktemp("readme")
    (d / "scenarios").symlink_to(ROOT / "scenarios")
    (d / "README.md").write_text(README.read_text())
    return d


def test_the_readme_has_the_commands_this_test_expects() -> None:
    cmds = readme_commands(pages_text())
    subcommands = {c[1] for c in cmds if c[0] == "hmas-mj"}
    # every subcommand appears in a runnable block, so none is left untried
    assert {"run", "validate", "render", "figures", "view", "sweep", "bench", "generate"} <= subcommands
    # the two commands of the brief: install and run; install and test, both tiers, as .ci/run does
    assert ["pip", "install", "."] in cmds and ["pip", "install", ".[test]"] in cmds
    tiers = [c for c in cmds if c[0] == "pytest"]
    assert tiers and "-m" not in tiers[0] and ["-m", "slow"] == tiers[1][1:3], tiers
    ci = (ROOT / ".ci" / "run").read_text()
    assert " && ".join(shlex.join(c) for c in tiers) in ci, "the README's test command is .ci/run's"
    assert all(c[0] in ("hmas-mj", *NOT_HERE) for c in cmds), [c for c in cmds if c[0] != "hmas-mj"]


@pytest.mark.slow
def test_every_readme_command_runs_as_printed(workdir: Path) -> None:
    failures = []
    for cmd in readme_commands(pages_text()):
        if cmd[0] != "hmas-mj" or cmd[1] in PARSE_ONLY or cmd[1] == "view":
            continue
        t0 = time.monotonic()
        proc = subprocess.run(_hmas(cmd[1:]), cwd=workdir, env=ENV, capture_output=True, text=True)
        took = time.monotonic() - t0
        if proc.returncode != 0 or "Traceback" in proc.stderr:
            what = f"{shlex.join(cmd)}: exit {proc.returncode} after {took:.0f} s"
            failures.append(f"{what}\n{proc.stderr[-2000:]}")
    assert not failures, "\n\n".join(failures)
    assert (workdir / "runs" / "paper" / "metrics.json").is_file()  # the brief's main job, as printed


@pytest.mark.slow
def test_every_readme_python_block_runs(workdir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """After the commands (the last block reads the main job's runs/paper), in the same folder."""
    blocks = re.findall(r"```python\n(.*?)```", pages_text(), re.S)
    assert blocks, "the README has no Python example"
    if not (workdir / "examples").exists():
        (workdir / "examples").symlink_to(ROOT / "examples")
    monkeypatch.chdir(workdir)
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {"__name__": "readme"})  # noqa: S102 - our own README
    assert (workdir / "runs" / "api" / "metrics.json").is_file()


@pytest.mark.slow
def test_readme_view_web_serves_and_stops_on_ctrl_c(workdir: Path) -> None:
    views = [c for c in readme_commands(pages_text()) if c[:2] == ["hmas-mj", "view"]]
    assert views
    for cmd in views:
        run_dir = workdir / cmd[2]
        if not (run_dir / "run.rrd").is_file():  # made by the command block before it
            subprocess.run(
                _hmas(["run", "scenarios/paper_formation.toml", "--out", cmd[2], "--set", "run.duration=2",
                       "--quiet"]),
                cwd=workdir, env=ENV, check=True,
            )  # fmt: skip
        port = int(cmd[cmd.index("--port") + 1]) if "--port" in cmd else 9090
        if free_port(port) != port:  # another viewer serves there: the same command on another port
            port = free_port(0)
            cmd = [*cmd, "--port", str(port)]
        log = open(workdir / "view.log", "w+")  # a file, not a pipe: the viewer's log never blocks it
        proc = subprocess.Popen(  # SIGINT as in a terminal, even where the suite started with it ignored
            _hmas(cmd[1:]), cwd=workdir, env=ENV, stderr=log, start_new_session=True,
            preexec_fn=default_sigint,
        )  # fmt: skip
        try:
            assert wait_for_http(port, proc) == 200, f"{shlex.join(cmd)}: no web viewer on port {port}"
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                log.seek(0)
                tail = log.read()[-3000:]
                pytest.fail(f"{shlex.join(cmd)} still running 60 s after Ctrl-C; its log:\n{tail}")
            log.seek(0)
            err = log.read()
            assert f"http://127.0.0.1:{port}" in err and "Traceback" not in err
        finally:
            log.close()
            kill_group(proc.pid)


def test_long_readme_commands_parse_and_name_valid_scenarios(workdir: Path) -> None:
    from hmas_mj.cli.main import _parser
    from hmas_mj.loading import load_scenario

    long = [c for c in readme_commands(pages_text()) if c[0] == "hmas-mj" and c[1] in PARSE_ONLY]
    assert long
    for cmd in long:
        args = _parser().parse_args(cmd[1:])  # argparse exits (SystemExit) on a bad command line
        scenario = getattr(args, "scenario", None)
        if scenario is not None:
            load_scenario(workdir / scenario, getattr(args, "overrides", []))
