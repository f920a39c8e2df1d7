"""The layer rules, read from the import graph of the source (not from sys.modules).

Every ``import`` and ``from … import`` statement of every module under
``ccgmpc/`` counts, wherever it sits: at the top, inside a function, or under
``if TYPE_CHECKING:``.  The rules (docs/architecture.md, "The layer rules"):

1. Every package imports only the ccgmpc packages :data:`ALLOWED` lists for it, so
   the packages form one acyclic order from the set library up to the CLI.
2. Onboard code (:data:`ONBOARD`: the runtime, the plant layer and the parts of
   ``flight`` a vehicle runs) reaches, transitively, only ``ccgmpc.sets``,
   ``ccgmpc.data``, ``ccgmpc.runtime``, ``ccgmpc.plant``, other onboard modules, the
   standard library and third-party numerics; never cvxpy, the design or the offline build.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "ccgmpc"
_LOW = ("ccgmpc.sets", "ccgmpc.data")
ALLOWED: dict[str, tuple[str, ...]] = {
    "ccgmpc.sets": ("ccgmpc.sets",),
    "ccgmpc.data": _LOW,
    "ccgmpc.design": ("ccgmpc.design", *_LOW),
    "ccgmpc.offline": ("ccgmpc.offline", "ccgmpc.design", *_LOW),
    "ccgmpc.runtime": ("ccgmpc.runtime", *_LOW),
    "ccgmpc.plant": ("ccgmpc.plant", "ccgmpc.runtime", *_LOW),
    "ccgmpc.plotting": ("ccgmpc.plotting", "ccgmpc.design", *_LOW),
    "ccgmpc.flight": ("ccgmpc.flight", "ccgmpc.plant", "ccgmpc.runtime", "ccgmpc.plotting", *_LOW),
    "ccgmpc.sim": ("ccgmpc.sim", "ccgmpc.flight", "ccgmpc.plant", "ccgmpc.runtime", *_LOW),
    "ccgmpc.studies": (
        "ccgmpc.studies",
        "ccgmpc.sim",
        "ccgmpc.flight",
        "ccgmpc.plant",
        "ccgmpc.runtime",
        "ccgmpc.offline",
        "ccgmpc.design",
        "ccgmpc.plotting",
        *_LOW,
    ),
    "ccgmpc.export": ("ccgmpc.export", "ccgmpc.runtime", *_LOW),
    "ccgmpc.cli": ("ccgmpc",),
    "ccgmpc": ("ccgmpc.sets",),
}
"""Package → the ccgmpc packages its modules may import (the package itself included)."""
ONBOARD = (
    "ccgmpc.runtime",
    "ccgmpc.plant",
    "ccgmpc.flight.vehicle",
    "ccgmpc.flight.governor",
    "ccgmpc.flight.px4",
    "ccgmpc.flight.estimator",
    "ccgmpc.flight.inner",
    "ccgmpc.flight.reference",
)
"""Modules that run on the vehicle."""
ONBOARD_MAY_REACH = ("ccgmpc.sets", "ccgmpc.data", "ccgmpc.runtime", "ccgmpc.plant")
THIRD_PARTY_NUMERICS = ("numpy", "scipy", "clarabel", "osqp", "qoco", "h5py")
"""Third-party packages onboard code may import (solvers, arrays, the cache format)."""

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


def _onboard_may_reach(target: str, graph: Graph) -> bool:
    if target.split(".")[0] != "ccgmpc":
        return _is_stdlib(target) or _within(target, THIRD_PARTY_NUMERICS)
    local = _resolve(target, graph) or target
    return local == "ccgmpc" or _within(local, (*ONBOARD_MAY_REACH, *ONBOARD))


def package_of(module: str) -> str:
    """The entry of :data:`ALLOWED` a module belongs to (the longest matching prefix)."""
    return max((p for p in ALLOWED if _within(module, (p,))), key=len)


def violations(graph: Graph) -> list[str]:
    """Every edge of ``graph`` that breaks a layer rule, one line each."""
    out = []
    for module in sorted(graph):
        if _within(module, ONBOARD):
            out += [
                f"{module} (onboard) reaches {target} (imported by {via})"
                for target, via in reachable(module, graph).items()
                if not _onboard_may_reach(target, graph)
            ]
        allowed = ALLOWED[package_of(module)]
        for target in graph[module]:
            if target.split(".")[0] == "ccgmpc" and target != "ccgmpc":
                local = _resolve(target, graph) or target
                if local != "ccgmpc" and not _within(local, allowed):
                    out.append(f"{module} imports {target} (not allowed for {package_of(module)})")
    return sorted(set(out))


def package_graph(graph: Graph) -> dict[str, set[str]]:
    """Package → the other packages its modules import."""
    out: dict[str, set[str]] = {}
    for module, targets in graph.items():
        here = package_of(module)
        out.setdefault(here, set())
        for target in targets:
            local = _resolve(target, graph)
            if local is not None and package_of(local) not in (here, "ccgmpc"):
                out[here].add(package_of(local))
    return out


def cycle(edges: Mapping[str, Iterable[str]]) -> list[str] | None:
    """One cycle of the directed graph ``edges``, or None (depth-first search)."""
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in edges.get(node, ()):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        state[node] = 2
        path.pop()
        return None

    for node in sorted(edges):
        if node not in state and (found := visit(node)):
            return found
    return None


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


BAD_EDGES = [
    ("ccgmpc.sets.ccg", "ccgmpc.data.conic"),
    ("ccgmpc.data.design", "ccgmpc.design.model"),
    ("ccgmpc.design.model", "ccgmpc.offline.compile"),
    ("ccgmpc.offline.pipeline", "ccgmpc.runtime.controller"),
    ("ccgmpc.runtime.checks", "ccgmpc.design.designer"),
    ("ccgmpc.plant.interface", "ccgmpc.flight.loop"),
    ("ccgmpc.plotting", "ccgmpc.runtime.controller"),
    ("ccgmpc.flight.loop", "ccgmpc.sim.linear"),
    ("ccgmpc.flight.mission", "ccgmpc.design.spec"),
    ("ccgmpc.sim.linear", "ccgmpc.offline.pipeline"),
    ("ccgmpc.studies.common", "ccgmpc.cli.app"),
    ("ccgmpc.export.c_library", "ccgmpc.offline.compile"),
    ("ccgmpc", "ccgmpc.runtime"),
]
"""One edge each rule forbids: (importing module, imported module)."""


def test_there_is_a_rule_for_every_package() -> None:
    graph = import_graph()
    top = {".".join(m.split(".")[:2]) for m in graph}
    assert top <= set(ALLOWED), top - set(ALLOWED)
    assert {package_of(module) for module, _ in BAD_EDGES} == set(ALLOWED) - {"ccgmpc.cli"}


@pytest.mark.parametrize(("module", "target"), BAD_EDGES)
def test_the_check_catches_a_synthetic_bad_edge(module: str, target: str) -> None:
    found = violations(_graph_with(**{module.replace(".", "__"): (target,)}))
    assert any(line.startswith(module) and target in line for line in found), found


def test_onboard_code_never_reaches_the_offline_side() -> None:
    """flight.vehicle → (synthetic) flight.mission → data.documents → pydantic: transitive."""
    graph = _graph_with(ccgmpc__flight__vehicle=("ccgmpc.flight.mission",))
    found = violations(graph)
    assert any(line.startswith("ccgmpc.flight.vehicle (onboard)") for line in found), found


def test_the_packages_form_no_cycle() -> None:
    assert cycle(package_graph(import_graph())) is None


def test_the_cycle_check_finds_a_cycle() -> None:
    graph = _graph_with(ccgmpc__plant__frames=("ccgmpc.sim.wind",))
    assert cycle(package_graph(graph)) is not None
    assert cycle({"a": ["b"], "b": ["c"], "c": ["a"]}) == ["a", "b", "c", "a"]
    assert cycle({"a": ["b"], "b": [], "c": ["a"]}) is None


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
