"""The code habits of the tree hold (docs/architecture.md, "Habits"), checked on the source text.

- every ``>>>`` example in ``src/`` is a doctest the test run collects;
- no project history in the comments and docstrings of ``src/`` ("issue 8", "earlier versions");
- no measured speed figure in them unless it names the bench that measures it;
- no wall-clock time in an ``assert`` of the tests;
- ``# fmt: skip`` / ``# fmt: off`` only for a table, and saying so.
"""

from __future__ import annotations

import ast
import doctest
import importlib
import io
import re
import tokenize
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "aimmcal"
TESTS = ROOT / "tests"


def _sources(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _texts(path: Path) -> list[tuple[int, str]]:
    """``(line, text)`` of every comment and docstring of ``path``."""
    source = path.read_text(encoding="utf-8")
    out = [
        (tok.start[0], tok.string) for tok in tokenize.generate_tokens(io.StringIO(source).readline) if tok.type == tokenize.COMMENT
    ]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            doc = ast.get_docstring(node, clean=False)
            if doc is not None:
                out.append((node.body[0].lineno, doc))
    return out


def _violations(paths, pattern: re.Pattern, allow: re.Pattern | None = None) -> list[str]:
    found = []
    for p in paths:
        for line, text in _texts(p):
            for m in pattern.finditer(text):
                if allow is None or not allow.search(text):
                    found.append(f"{p.relative_to(ROOT)}:{line}: {m.group(0)!r}")
    return found


# --------------------------------------------------------------------------------------
# docstring examples


def test_the_test_run_collects_the_doctests_of_src():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "--doctest-modules" in config["addopts"].split()
    assert "src/aimmcal" in config["testpaths"]


# a process's script with side effects on import (it renices itself): not collected, so no examples
NOT_COLLECTED = {"aimmcal.report._figure_worker"}


@pytest.mark.parametrize("path", _sources(SRC), ids=lambda p: str(p.relative_to(SRC)))
def test_every_example_is_a_collected_doctest(path):
    written = sum(1 for line in path.read_text(encoding="utf-8").splitlines() if line.lstrip().startswith(">>>"))
    name = _module_name(path)
    if name in NOT_COLLECTED:
        assert written == 0, f"{name} is not collected for doctests: its {written} examples never run"
        return
    if written == 0:
        return
    module = importlib.import_module(name)
    found = sum(len(t.examples) for t in doctest.DocTestFinder().find(module))
    # a ">>>" in a comment, a plain string or a nested function's docstring is no doctest
    assert found == written, f"{path.relative_to(ROOT)}: {written} '>>>' lines, {found} of them doctests"


# --------------------------------------------------------------------------------------
# comments and docstrings of src/

HISTORY = re.compile(r"\bissue\s*#?\d+|\bearlier versions?\b|\bas before issue\b|\bprevious versions?\b", re.I)
SPEED = re.compile(r"\d+(?:\.\d+)?\s*[×x]\s*(?:faster|slower)\b|[~≈]\s*\d+(?:\.\d+)?\s*(?:ms|µs|us)\b", re.I)


def test_no_project_history_in_src():
    assert _violations(_sources(SRC), HISTORY) == []


def test_no_speed_figure_in_src_without_its_bench():
    assert _violations(_sources(SRC), SPEED, allow=re.compile(r"\bbench")) == []


@pytest.mark.parametrize(
    "text, pattern, bad",
    [
        ("# as before issue 8", HISTORY, True),
        ("the iid error of earlier versions", HISTORY, True),
        ("a reissued command", HISTORY, False),
        ("about 4× faster than np.cos", SPEED, True),
        ("3x faster", SPEED, True),
        ("~0.3 ms per call", SPEED, True),
        ("4–8× fewer pixels", SPEED, False),
        ("a 3×3 matrix", SPEED, False),
    ],
)
def test_the_patterns_find_what_they_are_for(text, pattern, bad):
    assert bool(pattern.search(text)) is bad


# --------------------------------------------------------------------------------------
# tests: no wall-clock asserts

CLOCKS = {"perf_counter", "perf_counter_ns", "time", "time_ns", "monotonic", "monotonic_ns", "process_time"}


def _is_clock_call(node: ast.AST) -> bool:
    if not isinstance(node, ast.Call):
        return False
    f = node.func
    return (isinstance(f, ast.Attribute) and f.attr in CLOCKS and isinstance(f.value, ast.Name) and f.value.id == "time") or (
        isinstance(f, ast.Name) and f.id in CLOCKS - {"time"}
    )


def wall_clock_asserts(source: str) -> list[int]:
    """Lines of the asserts of ``source`` that compare a clock reading or a name computed from one."""
    tree = ast.parse(source)
    timed: set[str] = set()
    nodes = sorted((n for n in ast.walk(tree) if isinstance(n, ast.Assign | ast.AugAssign | ast.Assert)), key=lambda n: n.lineno)
    bad = []
    for n in nodes:
        value = n.test if isinstance(n, ast.Assert) else n.value
        uses = any(_is_clock_call(x) or (isinstance(x, ast.Name) and x.id in timed) for x in ast.walk(value))
        if isinstance(n, ast.Assert):
            if uses:
                bad.append(n.lineno)
        elif uses:
            targets = n.targets if isinstance(n, ast.Assign) else [n.target]
            timed |= {x.id for t in targets for x in ast.walk(t) if isinstance(x, ast.Name)}
    return bad


def test_no_wall_clock_assert_in_the_tests():
    found = [f"{p.relative_to(ROOT)}:{line}" for p in _sources(TESTS) for line in wall_clock_asserts(p.read_text(encoding="utf-8"))]
    assert found == []


def test_wall_clock_asserts_are_found():
    src = "import time\nt0 = time.perf_counter()\nrun()\ndt = time.perf_counter() - t0\nassert dt < 0.5\nassert calls < 9\n"
    assert wall_clock_asserts(src) == [5]
    assert wall_clock_asserts("from time import monotonic\nassert monotonic() - start < 1\n") == [2]
    assert wall_clock_asserts("old = 3\nassert old < 4\n") == []


# --------------------------------------------------------------------------------------
# formatter markers

FMT = re.compile(r"#\s*fmt:\s*(skip|off)\b")


def test_fmt_markers_only_for_tables():
    found = []
    for p in _sources(SRC) + _sources(TESTS) + _sources(ROOT / "bench"):
        for line, text in _texts(p):
            if FMT.search(text) and "table" not in text.lower():
                found.append(f"{p.relative_to(ROOT)}:{line}: {text.strip()}")
    assert found == [], "a '# fmt: skip' or '# fmt: off' says it keeps a table aligned ('# fmt: off - aligned table')"
