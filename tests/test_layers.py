"""The package's import graph: no cycle, and no module imports from a layer above its own.

Every import of a ``magchain`` module counts, at the top of a module or deferred inside a
function. Third-party libraries (matplotlib, magpylib, dask, ...) are free to be imported
lazily anywhere; they are not part of this graph.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "magchain"

LAYERS: dict[str, int] = {
    # 0 core: errors, input checks, result records, atomic outputs, executors, caches
    "magchain.errors": 0,
    "magchain.validate": 0,
    "magchain.tables": 0,
    "magchain.results": 0,
    "magchain.outputs": 0,
    "magchain.executor": 0,
    "magchain.cache": 0,
    "magchain.interrupt": 0,
    "magchain.compiling": 0,
    # 1 physics kernels
    "magchain.physics": 1,
    # 2 data: robot designs' and scenes' frozen data, independent references
    "magchain.robots": 2,
    "magchain.scene": 2,
    "magchain.references": 2,
    "magchain.lumen.geometry": 2,
    "magchain.lumen.parse": 2,
    "magchain.lumen.walls": 3,
    "magchain.lumen.contact": 5,
    "magchain.lumen.scene_solve": 7,
    "magchain.fitting.settings": 2,
    "magchain.navigation.settings": 2,
    # 3 symbolic models and the design registry that wraps their builders
    "magchain.models": 3,
    "magchain.designs": 3,
    # 4 scene files
    "magchain.scene_io": 4,
    # 5 forward statics
    "magchain.solve": 5,
    # 6 inverse planning
    "magchain.plan": 6,
    # 7 scene-level solving: cached solvers, model ladder, fidelity, whole scenes
    "magchain.scenes": 7,
    # 8 studies built on whole-scene solves
    "magchain.workspace": 8,
    "magchain.lumen": 8,
    "magchain.navigation": 8,
    "magchain.fitting": 8,
    # 9 outputs of studies: figures, benchmarks
    "magchain.plots": 9,
    "magchain.bench": 9,
    # 10 the public API
    "magchain": 10,
    "magchain.api": 10,
    # 11 the command line
    "magchain.commands": 11,
    "magchain.cli": 11,
}
"""Module (or package) name -> layer; the longest matching prefix decides. A module may import
modules of its own layer or below."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layer_of(module: str) -> int | None:
    """The layer of ``module`` (longest prefix in :data:`LAYERS`), None when it has none."""
    parts = module.split(".")
    for k in range(len(parts), 0, -1):
        name = ".".join(parts[:k])
        if name in LAYERS:
            return LAYERS[name]
    return None


def imports_of(module: str, source: str) -> set[str]:
    """The ``magchain`` modules ``module`` imports anywhere in ``source`` (deferred too)."""
    is_package = MODULES[module].name == "__init__.py"
    package = module.split(".") if is_package else module.split(".")[:-1]
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [f"{target}.{a.name}" for a in node.names]
            found = [n for n in names if n in MODULES]
            out.update(found)
            if len(found) < len(names) and target in MODULES:
                out.add(target)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in MODULES)
    out.discard(module)
    return out


GRAPH = {m: imports_of(m, p.read_text()) for m, p in MODULES.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as a list of modules, None when there is none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return [*path[path.index(n) :], n]
            if n not in state and (found := visit(n)):
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_every_module_has_a_layer():
    assert [m for m in MODULES if layer_of(m) is None] == []


def test_the_import_graph_has_no_cycle():
    assert _cycle(GRAPH) is None


def test_no_module_imports_from_a_layer_above_its_own():
    upward = [
        f"{m} (layer {layer_of(m)}) imports {n} (layer {layer_of(n)})"
        for m, targets in sorted(GRAPH.items())
        for n in sorted(targets)
        if (layer_of(n) or 0) > (layer_of(m) or 0)
    ]
    assert upward == []


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from .forward import ForwardSolver", {"magchain.solve.forward"}),
        ("def f():\n    from ..scenes.solve import solve_scene", {"magchain.scenes.solve"}),
        ("from . import codegen", {"magchain.solve.codegen"}),
        ("import magchain.plots.scene as s", {"magchain.plots.scene"}),
        ("import numpy as np\nimport matplotlib", set()),
    ],
)
def test_imports_are_resolved_relative_and_deferred(source, expected):
    assert imports_of("magchain.solve.methods", source) == expected


def test_the_checks_find_a_cycle_and_an_upward_import():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
    assert layer_of("magchain.solve.forward") < layer_of("magchain.scenes.fidelity")
    assert layer_of("magchain.lumen.geometry") < layer_of("magchain.lumen.walls")
