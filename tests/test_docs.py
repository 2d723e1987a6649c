"""The documentation: the site builds with no warning (mkdocs --strict: every page in the nav, every link
and API reference resolves), and the README stays a front page."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT


def test_the_readme_is_a_front_page() -> None:
    """Under 250 lines (issue 37): what it is, the two commands, a picture, the results, links."""
    lines = (ROOT / "README.md").read_text().count("\n")
    assert lines < 250, f"README.md has {lines} lines"


def test_every_page_is_in_the_site() -> None:
    """A page of docs/ left out of mkdocs.yml's nav would be built but unreachable."""
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md"))
    assert pages and [p for p in pages if f": {p}" not in nav] == []


@pytest.mark.slow
def test_the_site_builds_strictly(tmp_path: Path) -> None:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, env=env, capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-3000:]
    assert (tmp_path / "site" / "scenario_reference" / "index.html").is_file()
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "load_scenario" in api and "Simulation" in api  # the docstrings made it in
