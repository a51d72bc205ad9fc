"""Benchmark of an on-line study: ``aimmcal study --preset layouts`` in-process and on 2 forked workers.

Not part of the test suite. The ``layouts`` preset (``aimmcal run``'s procedure in the digital twin of the
built-in workshop and of the same with 6 instead of 12 stations at workstation 1, ``paper-spec`` errors, plan
``all``, 3 seeds: 6 runs) is executed through the library (:func:`aimmcal.study.run_study`, what the command
calls) in interleaved rounds: in-process (``--workers 1``), then a local cluster of 2 forked processes
(``--workers 2``). Every round's per-run results are compared with the first in-process ones (all fields but
``seconds`` and ``cpu_seconds``). Reported: best and median wall time, CPU and wall per run, the speed-up as
the ratio of medians and of bests, the machine ceiling before each round (``bench_study.ceiling``), and the
per-layout table of the results.

Run ``python bench/bench_study_online.py`` (Markdown on stdout) or ``python bench/bench_study_online.py --out
docs/benchmarks.md`` (rewrites the section between ``<!-- bench:study-online:start -->`` and
``<!-- bench:study-online:end -->``).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _common  # noqa: E402, I001
from bench_study import _comparable, _row, ceiling  # noqa: E402

START = "<!-- bench:study-online:start -->"
END = "<!-- bench:study-online:end -->"
INTRO = "# Benchmarks\n"


def _layout_table(doc: dict) -> list[str]:
    def f(v, d=3):
        return "—" if v is None else f"{v:.{d}f}"

    lines = [
        "| workshop | stations | runs | after mean / mm (mean ± std, min … max) | predicted / mm | before / mm | "
        "2nd station / mm | measurements | minutes | variance factor | plausible |",
        "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in doc["summary"]:
        a = row["after_mean_mm"]
        lines.append(
            f"| {row['workshop']} | {doc['workshops'][row['workshop']]['stations']} | {row['succeeded']} of "
            f"{row['runs']} | {f(a['mean'])} ± {f(a['std'])} ({f(a['min'])} … {f(a['max'])}) | "
            f"{f(row['predicted_after_mean_mm'])} | {f(row['before_mean_mm'], 2)} | "
            f"{f(row['second_station_mean_mm'])} | {f(row['measurements'], 0)} | {f(row['run_minutes'], 0)} | "
            f"{f(row['variance_factor'], 2)} | {row['plausible']} |"
        )
    return lines


def _stretch(outcome) -> float:
    return sum(r.seconds for r in outcome.runs) / sum(r.cpu_seconds for r in outcome.runs)


def _makespan(costs: list[float], workers: int) -> float:
    """Finish time of ``costs`` handed out in order, each to the first worker that is free."""
    free = [0.0] * workers
    for c in costs:
        k = free.index(min(free))
        free[k] += c
    return max(free)


def run(repeats: int = 2) -> tuple[str, dict]:
    import distributed
    import scipy

    from aimmcal.study import expand, preset, run_study, study_document

    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-layouts-") as folder:
        spec = preset("layouts", folder=folder)
        runs = expand(spec)
        variants = {"in-process (`--workers 1`)": {"workers": 1}, "local, 2 forked processes (`--workers 2`)": {"workers": 2}}
        outs: dict[str, list] = {k: [] for k in variants}
        ceilings = []
        for _ in range(repeats):
            ceilings.append(ceiling())
            for name, kwargs in variants.items():
                outs[name].append(run_study(runs, **kwargs))
        doc = study_document(spec, outs[next(iter(variants))][0], preset="layouts")
    ref = _comparable(outs[next(iter(variants))][0])
    same = all(_comparable(o) == ref for v in outs.values() for o in v)
    lines = [
        "## On-line study over workshop layouts (`bench_study_online.py`)",
        "",
        f"- Date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- CPU: {_common.cpu_model()}; {os.cpu_count()} logical CPUs ({len(os.sched_getaffinity(0))} usable); "
        "load average (1/5/15 min) " + " / ".join(f"{x:.2f}" for x in load_start) + " at the start, END_LOAD at the end",
        f"- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"dask/distributed {distributed.__version__}; every run under one BLAS thread",
        f"- `study --preset layouts` ({len(runs)} runs: `aimmcal run` in 2 layouts × 3 seeds, paper-spec, plan all), "
        f"{repeats} interleaved rounds",
        "",
        f"Per-run results identical on both engines in every round: {'yes' if same else 'NO'}.",
        "",
        "| engine | wall best / s | wall median / s | start-up median / s | computing best / s | computing median / s | "
        "CPU per run / s | wall per run / s | speed-up, wall (median / best) | speed-up, computing (median / best) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    base = None
    for name in variants:
        lines.append(_row(name, outs[name], base))
        base = base or outs[name]
    lines += [
        "",
        "Machine ceiling in each round (two busy-loop processes' throughput / one's; 2.00 = two free cores): "
        + ", ".join(f"{c:.2f}" for c in ceilings)
        + ".",
        "",
        "Results (the first in-process round):",
        "",
    ]
    lines += _layout_table(doc)
    one, two = outs[next(iter(variants))], outs[list(variants)[1]]
    cpu = [r.cpu_seconds for r in one[0].runs]
    lines += [
        "",
        f"CPU per run (first in-process round, s): {', '.join(f'{c:.1f}' for c in cpu)}. Runs of unequal length "
        f"do not split evenly: handed out in index order to the first free of two workers, the ideal speed-up on "
        f"two free cores would be {sum(cpu) / _makespan(cpu, 2):.2f}. Wall per run over CPU per run says how much "
        f"of a core the runs got: {statistics.median(_stretch(o) for o in one):.2f}× in-process, "
        f"{statistics.median(_stretch(o) for o in two):.2f}× on the 2 workers (Σ wall / Σ CPU of the runs, median "
        f"over the rounds; 1.00 = a whole core each).",
    ]
    speedup = statistics.median(o.wall_seconds for o in one) / statistics.median(o.wall_seconds for o in two)
    summary = {"identical": float(same), "ceiling_median": statistics.median(ceilings), "wall_speedup": speedup}
    body = "\n".join(lines).replace("END_LOAD", " / ".join(f"{x:.2f}" for x in os.getloadavg()))
    return body, summary


def main(out: str | None = None, *, repeats: int = 2) -> dict[str, float]:
    """Run the benchmark, print the Markdown, and with ``out`` rewrite that file's on-line study section."""
    body, summary = run(repeats)
    print(body)
    if out is not None:
        _common.write_section(out, body, start=START, end=END, intro=INTRO)
        print(f"\n[bench_study_online] wrote the on-line study section of {out}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="Markdown file whose on-line study section is rewritten")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    main(args.out, repeats=args.repeats)
