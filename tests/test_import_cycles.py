"""No import circles among the package's modules (issue 24): ``deploy.export`` and ``deploy.runtime`` imported each
other until their shared file format moved to ``deploy.format``; this keeps every such circle from coming back.

The graph is read from the source (``ast``), not by importing: every ``import`` / ``from ... import`` of an
``endomotion`` module, at module level or inside a function (a deferred import is a circle all the same), except
under ``if TYPE_CHECKING:``. ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to
``pkg`` (its ``__init__``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "endomotion"


def _modules(src: Path = SRC, package: str = PACKAGE) -> dict[str, tuple[Path, bool]]:
    """``{dotted name: (file, is a package)}`` of every module of ``package``."""
    out = {}
    for f in sorted((src / package).rglob("*.py")):
        parts = list(f.relative_to(src).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (f, is_pkg)
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(name: str, path: Path, is_pkg: bool, modules: dict, package: str = PACKAGE) -> set[str]:
    """The package's modules that module ``name`` imports."""
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for other in child.orelse:
                    visit_node(other)
            else:
                visit_node(child)

    def visit_node(node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == package)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parent = base[: len(base) - (node.level - 1)]
                mod = ".".join(parent + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] == package:
                out.update(f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names)
        else:
            visit(node)

    visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return {m for m in out if m in modules and m != name}


def import_graph(src: Path = SRC, package: str = PACKAGE) -> dict[str, set[str]]:
    modules = _modules(src, package)
    return {name: _imports(name, path, is_pkg, modules, package) for name, (path, is_pkg) in modules.items()}


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return cycles


def _path(graph: dict[str, set[str]], cycle: list[str]) -> str:
    """One circle through the component's first module, for the failure message: ``a -> b -> a``."""
    members, start = set(cycle), cycle[0]
    seen, trail = {start: None}, [start]
    while trail:
        nxt = []
        for v in trail:
            for w in sorted(graph[v] & members):
                if w == start:
                    hops = [v]
                    while seen[hops[-1]] is not None:
                        hops.append(seen[hops[-1]])
                    return " -> ".join([*reversed(hops), start])
                if w not in seen:
                    seen[w] = v
                    nxt.append(w)
        trail = nxt
    return ", ".join(cycle)


def test_the_graph_is_read():
    graph = import_graph()
    assert {"endomotion.deploy.export", "endomotion.deploy.runtime", "endomotion.deploy.format"} <= set(graph)
    assert {"endomotion.deploy.format", "endomotion.deploy.runtime"} <= graph["endomotion.deploy.export"]
    assert "endomotion.estimation.deep.checkpoint" in graph["endomotion.deploy.export"]  # an import in a function


def test_the_deploy_modules_depend_one_way():
    graph = import_graph()
    assert "endomotion.deploy.export" not in graph["endomotion.deploy.runtime"]
    assert not graph["endomotion.deploy.format"] & {"endomotion.deploy.export", "endomotion.deploy.runtime"}


def test_no_import_circle_in_the_package():
    graph = import_graph()
    cycles = import_cycles(graph)
    assert not cycles, "import circles: " + "; ".join(_path(graph, c) for c in cycles)


@pytest.mark.parametrize("edges, want", [
    ({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d"}}, [["a", "b", "c"]]),
])
def test_cycles_are_found(edges, want):
    assert import_cycles(edges) == want


def test_a_circle_is_found_in_source(tmp_path):
    pkg = tmp_path / PACKAGE / "sub"
    pkg.mkdir(parents=True)
    (tmp_path / PACKAGE / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import x\n")
    (pkg / "b.py").write_text("def f():\n    from . import a\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import y\n")
    graph = import_graph(tmp_path)
    assert graph[f"{PACKAGE}.sub.c"] == set()
    assert import_cycles(graph) == [[f"{PACKAGE}.sub.a", f"{PACKAGE}.sub.b"]]
    assert _path(graph, import_cycles(graph)[0]) == f"{PACKAGE}.sub.a -> {PACKAGE}.sub.b -> {PACKAGE}.sub.a"
