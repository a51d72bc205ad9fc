"""The package-level import graph of ``src/aimmcal``: no cycle between packages, the layers' rules.

The graph is read from the source with :mod:`ast` (every ``import`` / ``from … import`` of every
module, including the ones inside functions), one node per sub-package or top-level module of
``aimmcal``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import aimmcal

ROOT = Path(aimmcal.__file__).parent
#: Below the command line, only these import ``report`` (tables, figures, the HTML report).
REPORT_USERS = {"session", "cli", "experiments", "study"}
#: Only these import the truth's wing ``simulation`` (the session of a simulated run, experiments and
#: studies, which are simulations by definition, and ``cell.simulated``, the twin as a cell).
SIMULATION_USERS = {"session", "cli", "experiments", "study", "cell"}


def _package(path: Path) -> str:
    rel = path.relative_to(ROOT).parts
    return rel[0].removesuffix(".py")


def _imported(node: ast.AST, module: list[str], is_init: bool) -> list[str]:
    """Absolute dotted names an import node refers to (relative imports resolved)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        if not node.level:
            return [node.module or ""]
        package = ["aimmcal", *module] if is_init else ["aimmcal", *module[:-1]]
        base = package[: len(package) - (node.level - 1)]
        return [".".join(base + ([node.module] if node.module else []))]
    return []


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """``{package: packages it imports}`` over every module under ``root`` (self-edges dropped)."""
    graph: dict[str, set[str]] = {}
    for path in sorted(root.rglob("*.py")):
        src = _package(path)
        module = list(path.relative_to(root).with_suffix("").parts)
        is_init = module[-1] == "__init__"
        if is_init:
            module = module[:-1]
        graph.setdefault(src, set())
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            for name in _imported(node, module, is_init):
                parts = name.split(".")
                if (
                    parts[0] == "aimmcal"
                    and len(parts) > 1
                    and parts[1] != src
                    and ((root / parts[1]).is_dir() or (root / f"{parts[1]}.py").is_file())
                ):
                    graph[src].add(parts[1])
    return graph


def cycles_through(graph: dict[str, set[str]], node: str) -> list[list[str]]:
    """Every simple cycle ``[node, …, node]`` of ``graph`` (depth-first)."""
    found: list[list[str]] = []

    def walk(path: list[str]) -> None:
        for nxt in sorted(graph.get(path[-1], ())):
            if nxt == node:
                found.append([*path, node])
            elif nxt not in path:
                walk([*path, nxt])

    walk([node])
    return found


def test_graph_sees_known_edges():
    graph = import_graph()
    assert "kinematics" in graph["io"]  # io's formats build models
    assert "io" in graph["workflow"]
    assert "transforms" in graph["kinematics"]


def test_cycle_finder_on_a_toy_graph():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set()}
    assert cycles_through(graph, "a") == [["a", "b", "c", "a"]]
    assert cycles_through(graph, "d") == []


def test_no_cycle_between_packages():
    graph = import_graph()
    bad = {p: [" -> ".join(c) for c in cycles_through(graph, p)] for p in graph}
    assert bad == {p: [] for p in graph}


def test_report_is_imported_only_from_the_edges():
    graph = import_graph()
    assert {p for p, deps in graph.items() if "report" in deps} <= REPORT_USERS


def test_simulation_is_imported_only_where_a_truth_belongs():
    graph = import_graph()
    assert {p for p, deps in graph.items() if "simulation" in deps} <= SIMULATION_USERS


def test_kinematics_imports_no_file_layer():
    assert import_graph()["kinematics"] <= {"errors", "transforms", "result", "_threads"}
