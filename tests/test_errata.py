"""Every "errata N" the code, the tests and the docs cite resolves to an entry of docs/errata.md."""

from __future__ import annotations

import re

from conftest import ROOT

CITE = re.compile(r"errata (\d+)", re.IGNORECASE)
ENTRY = re.compile(r"^### (\d+)\. ", re.MULTILINE)


def _cited() -> dict[int, list[str]]:
    files = [*ROOT.glob("hmas_mj/**/*.py"), *ROOT.glob("tests/*.py"), *ROOT.glob("docs/*.md"),
             *ROOT.glob("scenarios/*.toml"), ROOT / "README.md"]  # fmt: skip
    cited: dict[int, list[str]] = {}
    for f in files:
        if f.name == "errata.md":
            continue
        for n in CITE.findall(f.read_text(encoding="utf-8")):
            cited.setdefault(int(n), []).append(str(f.relative_to(ROOT)))
    return cited


def test_every_cited_erratum_has_an_entry() -> None:
    entries = [int(n) for n in ENTRY.findall((ROOT / "docs" / "errata.md").read_text(encoding="utf-8"))]
    assert entries == list(range(1, len(entries) + 1)), "entries numbered 1, 2, ... once each"
    cited = _cited()
    assert len(cited) > 10  # the code does cite them (the pattern still matches what it writes)
    missing = {n: where[:3] for n, where in cited.items() if n not in entries}
    assert not missing, f"cited but not in docs/errata.md: {missing}"
