"""The package's layers, checked on its source: which module may import what (issue 14).

Every import statement counts, also the ones inside functions (a lazy import is still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "hmas_mj"
PHYSICS = ("mujoco", "dm_control")
# Layers that must not reach up: the control math and the cyber layer run without a simulator.
FORBIDDEN = {
    "control": ("hmas_mj.sim", "hmas_mj.viz", "hmas_mj.cli", "hmas_mj.experiments", "hmas_mj.analysis"),
    "cyber": ("hmas_mj.sim", "hmas_mj.viz", "hmas_mj.cli", "hmas_mj.experiments", "hmas_mj.analysis"),
    "analysis": ("hmas_mj.viz", "hmas_mj.cli", "hmas_mj.experiments"),
    "sim": ("hmas_mj.viz", "hmas_mj.cli", "hmas_mj.experiments", "hmas_mj.analysis"),
    "viz": ("hmas_mj.cli", "hmas_mj.experiments"),
    "experiments": ("hmas_mj.cli",),
}
# config/ is a leaf: it imports nothing of the package but itself and errors (issue 37).
CONFIG_MAY_IMPORT = ("hmas_mj.config", "hmas_mj.errors")
# Top-level modules (the public API, hmas_mj.env, hmas_mj.outputs) compose the layers: no rule; but the
# shared leaves every layer may use import nothing of the package beyond errors.
LEAVES = {"errors.py": (), "workers.py": ("hmas_mj.errors",)}
# Besides sim/, only the offscreen video renderer (video.py, and camera.py, its cameras) touches MuJoCo.
PHYSICS_ALLOWED = ("sim", "viz/video.py", "viz/camera.py", "viz/decorations.py")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module an import statement in ``path`` names (relative imports resolved)."""
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)  # `from pkg import module`
    return found


MODULES = sorted(PACKAGE.rglob("*.py"))


def _layer(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else ""


def _names(found: set[str], prefixes: tuple[str, ...]) -> list[str]:
    return sorted(m for m in found if any(m == p or m.startswith(p + ".") for p in prefixes))


def test_the_walk_sees_imports():
    # The oracle for the walker itself: modules we know import MuJoCo, lazily or not, are found to.
    assert len(MODULES) > 30
    assert "mujoco" in imports_of(PACKAGE / "sim" / "runner.py")
    assert "hmas_mj.viz.recording" in imports_of(PACKAGE / "outputs.py")  # a lazy import


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_layer_rules(path: Path):
    rel = path.relative_to(PACKAGE).as_posix()
    found = imports_of(path)
    if not any(rel == a or rel.startswith(a + "/") for a in PHYSICS_ALLOWED):
        physics = _names(found, PHYSICS)
        assert not physics, f"{rel} imports {physics}: only sim/ and the video renderer may"
    bad = _names(found, FORBIDDEN.get(_layer(path), ()))
    assert not bad, f"{rel} ({_layer(path)}/) imports {bad}"
    if _layer(path) == "config":
        own = [m for m in _names(found, ("hmas_mj",)) if not _names({m}, CONFIG_MAY_IMPORT)]
        assert not own, f"{rel}: config/ is a leaf but imports {own}"
    if rel in LEAVES:
        own = [m for m in _names(found, ("hmas_mj",)) if not _names({m}, LEAVES[rel])]
        assert not own, f"{rel} is a shared leaf but imports {own}"


def span(node: ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) -> int:
    """A definition's lines, decorators and docstring included."""
    return node.end_lineno - min([node.lineno, *(d.lineno for d in node.decorator_list)]) + 1


def test_span_counts_what_it_says():
    src = '@staticmethod\ndef f():\n    """One\n    two."""\n    x = 1\n\n    return x\n'
    assert span(ast.parse(src).body[0]) == 7


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_long_functions_or_classes(path: Path):
    """No function over 80 lines, no class over 200, docstrings included (issue 14)."""
    long = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            limit = 200 if isinstance(node, ast.ClassDef) else 80
            if span(node) > limit:
                long.append(f"{node.name} (line {node.lineno}): {span(node)} > {limit}")
    assert not long, f"{path.relative_to(PACKAGE)}: {'; '.join(long)}"


def _unit(module: str) -> str | None:
    """The layer (subpackage) or top-level module an import names: hmas_mj.sim.runner -> "sim"."""
    parts = module.split(".")
    if parts[0] != "hmas_mj":
        return None
    return parts[1] if len(parts) > 1 else "__init__"


def layer_graph() -> dict[str, set[str]]:
    """Which layer or top-level module imports which (the package's __init__ left out: it is the API)."""
    graph: dict[str, set[str]] = {}
    for path in MODULES:
        here = _layer(path) or path.stem
        if here == "__init__":
            continue
        deps = {_unit(m) for m in imports_of(path)} - {None, here, "__init__", "__version__"}
        graph.setdefault(here, set()).update(d for d in deps if d is not None)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of the graph as a path (first node repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle_between_layers():
    """No layer (or top-level module) imports one that imports it back, directly or through others
    (config -> control -> config was such a cycle)."""
    graph = layer_graph()
    assert "config" in graph and graph["config"] <= {"errors"}, graph.get("config")
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph))}"


def test_no_module_over_600_lines_and_no_config_module_over_400():
    """Issue 37: a module a reader can hold in mind (config/'s, the schema, shorter still)."""
    long = []
    for path in MODULES:
        lines = path.read_text().count("\n")
        limit = 400 if _layer(path) == "config" else 600
        if lines > limit:
            long.append(f"{path.relative_to(PACKAGE)}: {lines} > {limit}")
    assert not long, "; ".join(long)
