"""The house's rules, read off the source: no module imports another in a cycle; ``sim``
and ``bridge`` never import each other; ``planner`` imports neither; ``sim`` imports of
``planner`` only the leaf modules both ends of the wire share (``docs/architecture.md``).
Every import is counted, those inside functions and under ``TYPE_CHECKING`` too."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planner", "sim", "bridge", "tools", "benchmarks")
#: what sim may take from planner: the wire's shared leaves
WIRE_LEAVES = {"planner.mavlink_dialect", "planner.geodetic", "planner.signing_key",
               "planner.angles"}


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def _graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in modules.items():
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            graph[name].update(t for t in targets if t in modules and t != name)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(sorted(part))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_module_imports_another_in_a_cycle():
    modules = _modules()
    assert len(modules) > 100   # the walk found the packages
    assert _cycles(_graph(modules)) == []


def test_the_packages_import_only_downward():
    graph = _graph(_modules())
    edges = {(a.split(".")[0], b.split(".")[0]) for a, bs in graph.items() for b in bs}
    assert ("sim", "bridge") not in edges and ("bridge", "sim") not in edges
    assert not {e for e in edges if e[0] == "planner" and e[1] != "planner"}
    assert not {e for e in edges if e[1] in ("tools", "benchmarks") and e[0] in
                ("planner", "sim", "bridge")}
    from_sim = {b for a, bs in graph.items() if a.startswith("sim") for b in bs
                if b.startswith("planner")}
    assert from_sim and from_sim <= WIRE_LEAVES | {"planner"}, from_sim - WIRE_LEAVES


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
