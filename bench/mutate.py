"""A small mutation tester (issue 20 part 4): which one-token changes of a module do the tests miss?

For each target module it enumerates mutants of the code inside the chosen functions (every
function when none is named): an arithmetic operator swapped (``+``↔``-``, ``*``↔``/``, ``**``→``*``),
a comparison loosened or flipped (``<``↔``<=``, ``>``↔``>=``, ``==``↔``!=``), a number changed (0→1,
1→0, otherwise ×2), a unary minus dropped, ``and``↔``or``, ``True``↔``False``. Each mutant is the
module unparsed from the changed tree into a copy of ``src/`` (comments are lost, the code is the
same); the given tests run against that copy with ``pytest -x`` and a per-mutant timeout. A mutant is
*killed* when the tests fail (or time out), *survived* when they pass. The original must pass first.

    python bench/mutate.py --module simulation/trackers.py --function simulate_distance_readings \\
        --tests tests/simulation/test_twin_errors_pinned.py tests/metrology --budget-s 600

Prints one line per mutant and a JSON summary (``--json FILE``). Not a test: it runs the suite
many times; the time box (``--budget-s``) stops it and says how many mutants were left untried.
"""

from __future__ import annotations

import argparse
import ast
import copy
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SWAP_BIN = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult}
SWAP_CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq}


@dataclass(frozen=True)
class Mutant:
    index: int
    line: int
    function: str
    what: str


def _functions(tree: ast.Module, names: set[str]) -> list[ast.AST]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and (not names or node.name in names):
            out.append(node)
    return out


def _sites(tree: ast.Module, names: set[str]) -> list[tuple[ast.AST, str, str]]:
    """(node, function, description) of every mutable token inside the chosen functions, in order."""
    seen, sites = set(), []
    for fn in _functions(tree, names):
        for node in ast.walk(fn):
            if id(node) in seen:
                continue
            seen.add(id(node))
            if isinstance(node, ast.BinOp) and type(node.op) in SWAP_BIN:
                sites.append((node, fn.name, f"{type(node.op).__name__}->{SWAP_BIN[type(node.op)].__name__}"))
            elif isinstance(node, ast.Compare) and type(node.ops[0]) in SWAP_CMP:
                sites.append((node, fn.name, f"{type(node.ops[0]).__name__}->{SWAP_CMP[type(node.ops[0])].__name__}"))
            elif isinstance(node, ast.Constant) and type(node.value) in (int, float):
                sites.append((node, fn.name, f"{node.value!r}->{_number(node.value)!r}"))
            elif isinstance(node, ast.Constant) and isinstance(node.value, bool):
                sites.append((node, fn.name, f"{node.value}->{not node.value}"))
            elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
                sites.append((node, fn.name, "drop unary -"))
            elif isinstance(node, ast.BoolOp):
                sites.append((node, fn.name, f"{type(node.op).__name__}->{'Or' if isinstance(node.op, ast.And) else 'And'}"))
    return sites


def _number(v):
    return 1 if v == 0 else 0 if v == 1 else v * 2


class _Apply(ast.NodeTransformer):
    def __init__(self, target: int):
        self.target = target

    def generic_visit(self, node):
        node = super().generic_visit(node)
        if getattr(node, "_mut_id", None) != self.target:
            return node
        if isinstance(node, ast.BinOp):
            node.op = SWAP_BIN[type(node.op)]()
        elif isinstance(node, ast.Compare):
            node.ops = [SWAP_CMP[type(node.ops[0])]()] + node.ops[1:]
        elif isinstance(node, ast.Constant) and isinstance(node.value, bool):
            node.value = not node.value
        elif isinstance(node, ast.Constant):
            node.value = _number(node.value)
        elif isinstance(node, ast.UnaryOp):
            return node.operand
        elif isinstance(node, ast.BoolOp):
            node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        return node


def mutants(source: str, functions: set[str]) -> tuple[list[Mutant], ast.Module]:
    tree = ast.parse(source)
    sites = _sites(tree, functions)
    for i, (node, _, _) in enumerate(sites):
        node._mut_id = i  # type: ignore[attr-defined]
    return [Mutant(i, n.lineno, f, d) for i, (n, f, d) in enumerate(sites)], tree


def mutated_source(tree: ast.Module, index: int) -> str:
    t = copy.deepcopy(tree)
    _Apply(index).visit(t)
    return ast.unparse(ast.fix_missing_locations(t))


def run_tests(src: Path, tests: list[str], timeout: float) -> tuple[str, float]:
    env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")
    t = time.time()
    try:
        p = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
            cwd=ROOT,
            env=env,
            capture_output=True,
            timeout=timeout,
        )
        status = "survived" if p.returncode == 0 else "killed"
    except subprocess.TimeoutExpired:
        status = "killed (timeout)"
    return status, time.time() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--module", required=True, help="path under src/aimmcal, e.g. simulation/trackers.py")
    ap.add_argument("--function", action="append", default=[], help="mutate only inside these functions")
    ap.add_argument("--tests", nargs="+", required=True)
    ap.add_argument("--budget-s", type=float, default=600.0)
    ap.add_argument("--timeout-s", type=float, default=300.0)
    ap.add_argument("--only", type=int, nargs="*", help="mutant indices to run (default all)")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    path = ROOT / "src" / "aimmcal" / a.module
    ms, tree = mutants(path.read_text(), set(a.function))
    work = Path(tempfile.mkdtemp(prefix="aimmcal-mut-"))
    src = work / "src"
    shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__"))
    target = src / "aimmcal" / a.module
    status, dt = run_tests(src, a.tests, a.timeout_s)
    print(f"original: {status} in {dt:.0f} s; {len(ms)} mutants", flush=True)
    if status != "survived":
        print("the tests fail on the unmutated code: nothing to measure")
        return 1
    start, rows = time.time(), []
    todo = [m for m in ms if a.only is None or m.index in a.only]
    for m in todo:
        if time.time() - start > a.budget_s:
            break
        target.write_text(mutated_source(tree, m.index))
        status, dt = run_tests(src, a.tests, a.timeout_s)
        rows.append({**asdict(m), "status": status, "seconds": round(dt, 1)})
        print(f"#{m.index:3d} {a.module}:{m.line} {m.function} {m.what}: {status} ({dt:.0f} s)", flush=True)
    target.write_text(path.read_text())
    shutil.rmtree(work, ignore_errors=True)
    killed = sum(r["status"].startswith("killed") for r in rows)
    summary = {
        "module": a.module,
        "functions": a.function,
        "tests": a.tests,
        "mutants": len(ms),
        "tried": len(rows),
        "killed": killed,
        "survived": [r for r in rows if r["status"] == "survived"],
        "untried": len(todo) - len(rows),
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "survived"}))
    for r in summary["survived"]:
        print(f"SURVIVED #{r['index']} line {r['line']} {r['function']}: {r['what']}")
    if a.json:
        Path(a.json).write_text(json.dumps({**summary, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
