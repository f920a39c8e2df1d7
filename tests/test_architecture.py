"""The layer rule, read from the import graph of the source (not from sys.modules).

Every ``import`` and ``from … import`` statement of every module under
``ccgmpc/`` counts, wherever it sits: at the top, inside a function, or under
``if TYPE_CHECKING:``.  The rule (docs/architecture.md, "The layer rule"):

1. ``ccgmpc.runtime`` reaches, transitively, only ``ccgmpc.sets``,
   ``ccgmpc.data``, itself and third-party numerics; never cvxpy.
2. ``ccgmpc.sets`` and ``ccgmpc.data`` import nothing from the design, build or
   runtime layers.
3. Only ``ccgmpc.build``, ``ccgmpc.cli`` and ``ccgmpc.studies`` import ``ccgmpc.build``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "ccgmpc"
RUNTIME_MAY_REACH = ("ccgmpc.sets", "ccgmpc.data", "ccgmpc.runtime")
BUILD_FREE = ("ccgmpc.runtime", "ccgmpc.flight.vehicle")
"""Modules that run on the vehicle: they may reach only what the runtime may reach."""
THIRD_PARTY_NUMERICS = ("numpy", "scipy", "clarabel", "osqp", "qoco", "h5py")
"""Third-party packages the runtime may import (solvers, arrays, the cache format)."""
FORBIDDEN_FOR_SET_AND_DATA = ("ccgmpc.design", "ccgmpc.build", "ccgmpc.runtime")
BUILD_IMPORTERS = ("ccgmpc.build", "ccgmpc.cli", "ccgmpc.studies")

Graph = Mapping[str, frozenset[str]]


def module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(source: str, module: str, is_package: bool) -> frozenset[str]:
    """Every module named by an import statement anywhere in ``source``.

    ``from a import b`` yields ``a`` and ``a.b`` (b may be a submodule); relative
    imports are resolved against ``module``.
    """
    package = module if is_package else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
    return frozenset(found)


def import_graph(root: Path = ROOT) -> dict[str, frozenset[str]]:
    """Module → the modules it imports, for every ``.py`` file under ``root``."""
    graph = {}
    for path in sorted(root.rglob("*.py")):
        name = module_name(path, root)
        graph[name] = imports_of(path.read_text(), name, path.name == "__init__.py")
    return graph


def _within(name: str, prefixes: Iterable[str]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _resolve(name: str, graph: Graph) -> str | None:
    """The module of ``graph`` that ``name`` refers to (``a.b.C`` → ``a.b``), if any."""
    while name:
        if name in graph:
            return name
        name = name.rpartition(".")[0]
    return None


def _parents(name: str) -> list[str]:
    """Importing ``a.b.c`` runs ``a/__init__`` and ``a/b/__init__`` first."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def reachable(start: str, graph: Graph) -> dict[str, str]:
    """Every name imported, transitively, when ``start`` is imported → the module importing it.

    Importing a module first runs its parent packages' ``__init__``, so those count too.
    """
    seen: dict[str, str] = {}
    stack = [start, *(p for p in _parents(start) if p in graph)]
    visited: set[str] = set()
    while stack:
        module = stack.pop()
        if module in visited:
            continue
        visited.add(module)
        for target in graph.get(module, ()):
            seen.setdefault(target, module)
            local = _resolve(target, graph)
            stack += [m for m in [local, *_parents(target)] if m in graph and m not in visited]
    return seen


def _runtime_may_reach(target: str, graph: Graph) -> bool:
    if target.split(".")[0] != "ccgmpc":
        return _is_stdlib(target) or _within(target, THIRD_PARTY_NUMERICS)
    local = _resolve(target, graph) or target
    return local == "ccgmpc" or _within(local, RUNTIME_MAY_REACH)


def violations(graph: Graph) -> list[str]:
    """Every edge of ``graph`` that breaks the layer rule, one line each."""
    out = []
    for module in sorted(graph):
        if _within(module, BUILD_FREE):
            out += [
                f"{module} reaches {target} (imported by {via})"
                for target, via in reachable(module, graph).items()
                if not _runtime_may_reach(target, graph)
            ]
        for target in graph[module]:
            if _within(module, ("ccgmpc.sets", "ccgmpc.data")) and _within(
                target, FORBIDDEN_FOR_SET_AND_DATA
            ):
                out.append(f"{module} imports {target}")
            if _within(target, ("ccgmpc.build",)) and not _within(module, BUILD_IMPORTERS):
                out.append(f"{module} imports {target}")
    return sorted(set(out))


def _is_stdlib(name: str) -> bool:
    import sys

    return name.split(".")[0] in sys.stdlib_module_names or name == "__future__"


def test_every_module_is_parsed() -> None:
    graph = import_graph()
    assert {"ccgmpc.runtime.controller", "ccgmpc.sets.ccg", "ccgmpc.data.conic"} <= set(graph)
    assert "ccgmpc.sets.ccg" in reachable("ccgmpc.runtime.controller", graph)


def test_the_tree_keeps_the_layer_rule() -> None:
    found = violations(import_graph())
    assert not found, "layer rule broken:\n" + "\n".join(found)


def test_runtime_never_reaches_cvxpy() -> None:
    graph = import_graph()
    for module in (m for m in graph if _within(m, ("ccgmpc.runtime",))):
        assert not any(_within(t, ("cvxpy",)) for t in reachable(module, graph)), module


def _graph_with(**edges: tuple[str, ...]) -> dict[str, frozenset[str]]:
    graph = dict(import_graph())
    for module, targets in edges.items():
        name = module.replace("__", ".")
        graph[name] = graph.get(name, frozenset()) | frozenset(targets)
    return graph


@pytest.mark.parametrize(
    ("edges", "expected"),
    [
        ({"ccgmpc__runtime__checks": ("ccgmpc.design.designer",)}, "ccgmpc.design.designer"),
        ({"ccgmpc__runtime__backends": ("cvxpy",)}, "cvxpy"),
        ({"ccgmpc__sets__ccg": ("ccgmpc.build.compile",)}, "ccgmpc.build.compile"),
        ({"ccgmpc__data__design": ("ccgmpc.runtime.cache",)}, "ccgmpc.runtime.cache"),
        ({"ccgmpc__sim__linear": ("ccgmpc.build.pipeline",)}, "ccgmpc.build.pipeline"),
        ({"ccgmpc__flight__vehicle": ("ccgmpc.design.spec",)}, "ccgmpc.design.spec"),
    ],
)
def test_the_check_catches_a_synthetic_bad_edge(
    edges: dict[str, tuple[str, ...]], expected: str
) -> None:
    found = violations(_graph_with(**edges))
    assert any(expected in line for line in found), found


def test_a_bad_edge_two_steps_away_is_caught() -> None:
    """runtime → sets.ccg → (synthetic) cvxpy: transitive, so the runtime is blamed too."""
    found = violations(_graph_with(ccgmpc__sets__ccg=("cvxpy",)))
    assert any(line.startswith("ccgmpc.runtime") and "cvxpy" in line for line in found), found


def test_imports_inside_functions_and_type_checking_count() -> None:
    source = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from ccgmpc.design.model import Model\n"
        "def f():\n    import cvxpy\n    from . import backends\n"
    )
    found = imports_of(source, "ccgmpc.runtime.checks", is_package=False)
    assert {"ccgmpc.design.model", "cvxpy", "ccgmpc.runtime.backends"} <= found
