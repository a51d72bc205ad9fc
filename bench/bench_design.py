"""Benchmark of measurement-pose design: N = 50 from 5000 candidates, and the vectorised scoring step vs a loop.

Not part of the test suite. The speed figure is a *ratio* against a naive baseline measured in the same
process: scoring every candidate of the pool for one greedy/exchange step by recomputing the criterion
from scratch (``tr W (M + X_cᵀX_c)⁻¹`` with a fresh 27×27 inverse per candidate, a Python loop) against
:func:`aimmcal.design.add_scores` (rank-3 Woodbury updates, vectorised over the pool). Both are checked
against each other. Absolute times of the whole design (pool, set-up, greedy + exchange, bound) are given
as best and median wall time and as CPU time of this process, because the machine is shared.

Run ``python bench/bench_design.py`` (Markdown on stdout) or ``python bench/bench_design.py --out
docs/benchmarks.md`` (rewrites the section between ``<!-- bench:design:start -->`` and
``<!-- bench:design:end -->``).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from threadpoolctl import threadpool_limits

from aimmcal.design import add_scores, candidate_pool, design_problem, relaxation_bound, select_design
from aimmcal.kinematics import kuka_kr500, sample_configurations

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402, I001

START = "<!-- bench:design:start -->"
END = "<!-- bench:design:end -->"
INTRO = "# Benchmarks\n"
N = 50
K = 5000
TASK = 200
SEED = 0


def _stats(times: list[float]) -> str:
    return f"{min(times):.2f} | {statistics.median(times):.2f}"


def machine_info(load_start: tuple[float, ...]) -> str:
    cores = os.cpu_count()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    return "\n".join(
        [
            f"- Date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
            f"- CPU: {_common.cpu_model()}; {cores} logical CPUs ({usable} usable); load average (1/5/15 min) "
            + " / ".join(f"{x:.2f}" for x in load_start)
            + " at the start, "
            + " / ".join(f"{x:.2f}" for x in os.getloadavg())
            + " at the end",
            f"- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}; "
            "BLAS limited to 1 thread (`threadpool_limits(1)`)",
        ]
    )


def naive_scores(M: np.ndarray, X: np.ndarray, W: np.ndarray) -> np.ndarray:
    """The baseline: the I criterion after adding each candidate, recomputed from scratch (a loop)."""
    base = np.trace(W @ np.linalg.inv(M))
    out = np.empty(X.shape[0])
    for c in range(X.shape[0]):
        out[c] = np.trace(W @ np.linalg.inv(M + X[c].T @ X[c])) - base
    return out


def run(repeats: int) -> tuple[str, dict[str, float]]:
    load_start = os.getloadavg()
    t_start = time.perf_counter()
    model = kuka_kr500()
    phases: dict[str, list[float]] = {
        "pool (5000 candidates)": [],
        "set-up (Jacobians, scaling)": [],
        "greedy + exchange": [],
        "relaxation bound": [],
    }
    cpu_design, design = [], None
    for _ in range(repeats):
        rng = np.random.default_rng(SEED)
        t0 = time.perf_counter()
        pool = candidate_pool(model, K, rng)
        task = sample_configurations(model, TASK, rng)
        t1 = time.perf_counter()
        prob = design_problem(model, pool, task_q=task)
        t2 = time.perf_counter()
        c0 = time.process_time()
        design = select_design(prob, N, criterion="I")
        cpu_design.append(time.process_time() - c0)
        t3 = time.perf_counter()
        bound = relaxation_bound(prob, N)
        t4 = time.perf_counter()
        for key, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            phases[key].append(dt)
    total = [sum(v[i] for v in phases.values()) for i in range(repeats)]
    design_only = [phases["set-up (Jacobians, scaling)"][i] + phases["greedy + exchange"][i] for i in range(repeats)]
    evaluations = N + design.sweeps * N  # full-pool scoring steps: greedy picks + one per design point per sweep

    # one scoring step: vectorised vs loop, on the information of the design's first 30 points
    M = prob.information(design.indices[:30])
    Minv = np.linalg.inv(M)
    vec_t, loop_t = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        s_vec = add_scores("I", M, Minv, prob.X, prob.W)
        vec_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        s_loop = naive_scores(M, prob.X, prob.W)
        loop_t.append(time.perf_counter() - t0)
    err = float(np.max(np.abs(s_vec - s_loop)) / np.max(np.abs(s_loop)))
    ratio = min(loop_t) / min(vec_t)

    other = []
    for crit in ("D", "A", "E"):
        t0 = time.perf_counter()
        d = select_design(prob, N, criterion=crit)
        other.append(f"| {crit} | {time.perf_counter() - t0:.2f} | {d.sweeps} | {d.swaps} |")

    rows = "\n".join(f"| {k} | {_stats(v)} |" for k, v in phases.items())
    body = f"""## Measurement-pose design

Written by `bench/bench_design.py` (repeats = {repeats}; run time {time.perf_counter() - t_start:.0f} s). See docs/design.md.

### Machine

{machine_info(load_start)}

### 1. I-optimal design, N = {N} from {K} candidates (KR500, 27 free parameters, {TASK} task configurations)

| phase | best (s) | median (s) |
| --- | ---: | ---: |
{rows}
| **total** | {_stats(total)} |

Design proper (set-up + greedy + exchange): **best {min(design_only):.2f} s**, median {statistics.median(design_only):.2f} s
(CPU time of greedy + exchange: best {min(cpu_design):.2f} s); {design.sweeps} exchange sweeps, {design.swaps} swaps,
{evaluations} full-pool scoring steps; the bound took {bound.iterations} multiplicative iterations (gap {bound.gap:.1e}).
Predicted RMS task error {design.predicted_rms_mm[-1]:.4f} mm, bound {bound.lower_bound_rms_mm:.4f} mm.

### 2. One scoring step over the pool: rank-3 updates vs recomputing from scratch

| implementation | best (ms) | median (ms) |
| --- | ---: | ---: |
| `add_scores("I", …)` (vectorised Woodbury) | {1e3 * min(vec_t):.1f} | {1e3 * statistics.median(vec_t):.1f} |
| loop: `tr W (M + X_cᵀX_c)⁻¹` per candidate | {1e3 * min(loop_t):.0f} | {1e3 * statistics.median(loop_t):.0f} |

**Speed-up of a step: {ratio:.0f}×** (best times); largest difference {err:.1e} of the largest score. A design
built on the loop would take about {evaluations} × {min(loop_t):.2f} s ≈ {evaluations * min(loop_t):.0f} s for the
scoring alone (extrapolated, not run).

### 3. Other criteria (same pool, one run each)

| criterion | greedy + exchange (s) | sweeps | swaps |
| --- | ---: | ---: | ---: |
{chr(10).join(other)}
"""
    return body, {"design_best_s": min(design_only), "step_ratio": ratio}


def write_section(path: str | os.PathLike[str], body: str) -> None:
    _common.write_section(path, body, start=START, end=END, intro=INTRO)


def main(out: str | None = None, *, repeats: int = 3) -> dict[str, float]:
    """Run the benchmark, print the Markdown, and with ``out`` rewrite that file's design section."""
    with threadpool_limits(1):
        body, summary = run(repeats)
    print(body)
    if out is not None:
        write_section(out, body)
        print(f"\n[bench_design] wrote the design section of {out}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="Markdown file whose design section is rewritten")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    main(args.out, repeats=args.repeats)
