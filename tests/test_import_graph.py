"""The import graph of the four packages, read with `ast`: arrows run one way.

Layers, lowest first: `schemas` (the contract), then `datagen` (produces data) and `pipelines`
(consumes it) side by side, then `workflows` on top of `datagen`. No package imports one above
it or beside it, except that `pipelines` may use the producer's public `datagen.geometry`; there
are no cycles between subpackages (`datagen.jobs`, `pipelines.image`, ...), and inference,
deformation and evaluation never import training. Run this file as a script to print the graph.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("schemas", "datagen", "pipelines", "workflows")
# What each top-level package may import besides itself.
ALLOWED = {"schemas": set(), "datagen": {"schemas"}, "pipelines": {"schemas", "datagen.geometry"},
           "workflows": {"schemas", "datagen"}}
NEVER = {("pipelines.inference", "pipelines.training"), ("pipelines.deform", "pipelines.training"),
         ("pipelines.evaluation", "pipelines.training")}
# Known exceptions (file, imported package), each to be removed once it is fixed: none.
EXCEPTIONS: set[tuple[str, str]] = set()

Edges = dict[str, dict[str, set[str]]]


def package(module: str) -> str:
    """The subpackage a module belongs to: its first two name parts."""
    return ".".join(module.split(".")[:2])


def imports() -> Edges:
    """package -> imported package -> the files (relative to the repository) that import it."""
    graph: Edges = defaultdict(lambda: defaultdict(set))
    for root in ROOTS:
        for path in sorted((REPO / root).rglob("*.py")):
            relative = path.relative_to(REPO)
            here = package(".".join(relative.with_suffix("").parts))
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    there = package(name)
                    if name.split(".")[0] in ROOTS and there != here:
                        graph[here][there].add(relative.as_posix())
    return graph


def without_exceptions(graph: Edges) -> dict[str, set[str]]:
    """The package graph, less the edges that only EXCEPTIONS files make."""
    return {src: {dst for dst, files in dsts.items()
                  if any((f, dst) not in EXCEPTIONS for f in files)}
            for src, dsts in graph.items()}


def upward(graph: dict[str, set[str]]) -> list[str]:
    """Edges from a package to one it may not import."""
    found = []
    for src, dsts in sorted(graph.items()):
        top = src.split(".")[0]
        for dst in sorted(dsts):
            if dst.split(".")[0] == top:
                if (src, dst) in NEVER:
                    found.append(f"{src} -> {dst}")
            elif not any(dst == ok or dst.startswith(ok + ".") for ok in ALLOWED[top]):
                found.append(f"{src} -> {dst}")
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected set of two or more packages (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            members = []
            while True:
                member = stack.pop()
                members.append(member)
                if member == node:
                    break
            if len(members) > 1:
                found.append(sorted(members))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_no_package_imports_one_above_or_beside_it() -> None:
    assert upward(without_exceptions(imports())) == []


def test_there_are_no_cycles_between_packages() -> None:
    assert cycles(without_exceptions(imports())) == []


def test_every_known_exception_is_still_needed() -> None:
    graph = imports()
    stale = [(f, dst) for f, dst in sorted(EXCEPTIONS)
             if f not in graph.get(package(f.removesuffix(".py").replace("/", ".")), {})
             .get(dst, set())]
    assert stale == [], "remove these lines from EXCEPTIONS"


if __name__ == "__main__":
    edges = without_exceptions(imports())
    for source in sorted(edges):
        print(f"{source} -> {', '.join(sorted(edges[source])) or '-'}")
    problems = upward(edges) + [" <-> ".join(c) for c in cycles(edges)]
    print(f"{len(edges)} packages, {len(problems)} problems", *problems, sep="\n")
    sys.exit(1 if problems else 0)
