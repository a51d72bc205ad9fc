"""Benchmark of ``aimmcal study``: the paper-noise preset on each engine, same process, interleaved rounds.

Not part of the test suite. ``study --preset paper-noise --runs 24`` (and ``--runs 96``) is executed through
the library (:func:`aimmcal.study.run_study`, what the command calls) in rounds; each round runs every
variant once, in the same order: in-process (``--workers 1``), a local cluster of 2 forked processes
(``--workers 2``, the default start method), the same with ``spawn``, and an existing cluster — a
``dask scheduler`` and a ``dask worker --nworkers 2 --nthreads 1`` started by this benchmark on 127.0.0.1
(``--scheduler``). Every variant's per-run results are compared with the in-process ones (all fields
but ``seconds``). Reported: best and median wall time (cluster start or connection included), start-up,
computing (first run submitted to last result), and the speed-up of each variant over in-process as the
ratio of medians and of bests. The load average is recorded, and before each round the *machine ceiling*:
the throughput of two concurrent pure-Python busy loops over one alone (2.00 with two free cores). The
machine is shared; two workers can only be faster than one when a second core is free.

Run ``python bench/bench_study.py`` (Markdown on stdout) or ``python bench/bench_study.py --out
docs/benchmarks.md`` (rewrites the section between ``<!-- bench:study:start -->`` and
``<!-- bench:study:end -->``).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import platform
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _common  # noqa: E402, I001

START = "<!-- bench:study:start -->"
END = "<!-- bench:study:end -->"
INTRO = "# Benchmarks\n"


def _comparable(outcome) -> list[dict]:
    return [{k: v for k, v in r.to_dict().items() if k not in ("seconds", "cpu_seconds")} for r in outcome.runs]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def dask_pair(workers: int = 2):
    """A ``dask scheduler`` and a ``dask worker`` (``workers`` processes, 1 thread each) on 127.0.0.1; yields the address."""
    from distributed import Client

    exe = Path(sys.executable).parent / "dask"
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    src = str(HERE.parent / "src")
    env = {
        **os.environ,
        "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", ""),
        "OPENBLAS_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
    procs = [
        subprocess.Popen(
            [str(exe), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", "127.0.0.1:0"], **quiet
        )
    ]
    try:
        time.sleep(1.0)
        procs.append(
            subprocess.Popen(
                [
                    str(exe),
                    "worker",
                    address,
                    "--nworkers",
                    str(workers),
                    "--nthreads",
                    "1",
                    "--host",
                    "127.0.0.1",
                    "--dashboard-address",
                    "127.0.0.1:0",
                    "--death-timeout",
                    "60",
                ],
                **quiet,
            )
        )
        with Client(address, timeout=60) as client:
            client.wait_for_workers(workers, timeout=120)
        yield address
    finally:
        for p in reversed(procs):  # only the processes started here, by their own pid
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _spin(n: int = 15_000_000) -> int:
    x = 0
    for i in range(n):
        x += i
    return x


def ceiling() -> float:
    """What the machine gives two processes right now: throughput of 2 concurrent busy loops / 1 loop alone.

    2.0 on two free cores; on a shared machine it falls with the other jobs (a snapshot: the load moves within seconds)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    t0 = time.perf_counter()
    _spin()
    one = time.perf_counter() - t0
    procs = [ctx.Process(target=_spin) for _ in range(2)]
    t0 = time.perf_counter()
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    return 2 * one / (time.perf_counter() - t0)


def _row(name: str, outs: list, base: list | None) -> str:
    wall = [o.wall_seconds for o in outs]
    comp = [o.compute_seconds for o in outs]
    start = [o.startup_seconds for o in outs]
    cpu = [sum(r.cpu_seconds for r in o.runs) / len(o.runs) for o in outs]
    own = [sum(r.seconds for r in o.runs) / len(o.runs) for o in outs]
    cells = [
        name,
        f"{min(wall):.2f}",
        f"{statistics.median(wall):.2f}",
        f"{statistics.median(start):.2f}",
        f"{min(comp):.2f}",
        f"{statistics.median(comp):.2f}",
        f"{statistics.median(cpu):.3f}",
        f"{statistics.median(own):.3f}",
    ]
    if base is None:
        cells += ["1", "1"]
    else:
        bw, bc = [o.wall_seconds for o in base], [o.compute_seconds for o in base]
        cells += [
            f"{statistics.median(bw) / statistics.median(wall):.2f} / {min(bw) / min(wall):.2f}",
            f"{statistics.median(bc) / statistics.median(comp):.2f} / {min(bc) / min(comp):.2f}",
        ]
    return "| " + " | ".join(cells) + " |"


def run(repeats: int = 3, sizes: tuple[int, ...] = (24, 96)) -> tuple[str, dict]:
    import distributed
    import scipy

    from aimmcal.study import expand, preset, run_study

    load_start = os.getloadavg()
    spec = preset("paper-noise")
    run_study(expand(spec, 2), workers=1)  # imports and first-call costs out of the timings
    lines = [
        "## Studies on Dask (`bench_study.py`)",
        "",
        f"- Date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- CPU: {_common.cpu_model()}; {os.cpu_count()} logical CPUs ({len(os.sched_getaffinity(0))} usable); "
        "load average (1/5/15 min) " + " / ".join(f"{x:.2f}" for x in load_start) + " at the start, END_LOAD at the end",
        f"- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"dask/distributed {distributed.__version__}; every run under one BLAS thread",
        f"- `study --preset paper-noise` (KR500, Table-3 truth, 50 random poses, 200 validation poses, joint and "
        f"paper methods, σ = 0.01 … 0.5 mm), {repeats} interleaved rounds per size",
        "",
    ]
    summary: dict[str, float] = {}
    identical = True
    with dask_pair(2) as address:
        for n in sizes:
            runs = expand(spec, n)
            variants = {
                "in-process (`--workers 1`)": {"workers": 1},
                "local, 2 forked processes (`--workers 2`)": {"workers": 2},
                "local, 2 spawned processes (`--workers 2 --start-method spawn`)": {"workers": 2, "start_method": "spawn"},
                "`dask scheduler` + `dask worker --nworkers 2` (`--scheduler`)": {"scheduler": address},
            }
            if n != sizes[0]:
                variants = {k: v for i, (k, v) in enumerate(variants.items()) if i in (0, 1, 3)}
            outs: dict[str, list] = {k: [] for k in variants}
            ceilings = []
            for _ in range(repeats):
                ceilings.append(ceiling())
                for name, kwargs in variants.items():
                    outs[name].append(run_study(runs, **kwargs))
            ref = _comparable(outs[next(iter(variants))][0])
            same = all(_comparable(o) == ref for v in outs.values() for o in v)
            identical &= same
            lines += [
                f"### {n} runs (per-run results identical on every engine: {'yes' if same else 'NO'})",
                "",
                "| engine | wall best / s | wall median / s | start-up median / s | computing best / s | "
                "computing median / s | CPU per run / s | wall per run / s | speed-up, wall (median / best) | "
                "speed-up, computing (median / best) |",
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            ]
            ceiling_text = ", ".join(f"{c:.2f}" for c in ceilings)
            base = None
            for name in variants:
                lines.append(_row(name, outs[name], base))
                base = base or outs[name]
            lines += [
                "",
                f"Machine ceiling in each round (two busy-loop processes' throughput / one's; 2.00 = two free "
                f"cores): {ceiling_text}.",
            ]
            summary[f"ceiling_median_{n}"] = statistics.median(ceilings)
            one, two = outs[next(iter(variants))], outs[list(variants)[1]]
            summary[f"wall_speedup_{n}"] = statistics.median(o.wall_seconds for o in one) / statistics.median(
                o.wall_seconds for o in two
            )
            summary[f"compute_speedup_{n}"] = statistics.median(o.compute_seconds for o in one) / statistics.median(
                o.compute_seconds for o in two
            )
            lines.append("")
    lines += [
        " ".join(
            [
                "Speed-up = in-process time / the row's time. CPU per run is the CPU time of the thread that ran it",
                "(the same on every engine when nothing is wrong); wall per run is its elapsed time on its worker, which",
                "exceeds the CPU time by however much the other jobs on the machine took. Start-up is the cluster's start",
                "(or the connection to the existing scheduler) and every worker importing aimmcal; the existing cluster's",
                "processes were started before the rounds, so its start-up is only the connection. Computing is first run",
                "submitted to last result. With other engineers' jobs on the 2 cores (see the load average), two workers",
                "get less than two free cores and the ratio falls towards 1; the machine ceiling, measured just before each",
                "round, says how much of a second core was free at that moment (the load moves within seconds).",
            ]
        )
    ]
    summary["identical"] = float(identical)
    body = "\n".join(lines).replace("END_LOAD", " / ".join(f"{x:.2f}" for x in os.getloadavg()))
    return body, summary


def main(out: str | None = None, *, repeats: int = 3) -> dict[str, float]:
    """Run the benchmark, print the Markdown, and with ``out`` rewrite that file's study section."""
    body, summary = run(repeats)
    print(body)
    if out is not None:
        _common.write_section(out, body, start=START, end=END, intro=INTRO)
        print(f"\n[bench_study] wrote the study section of {out}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="Markdown file whose study section is rewritten")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    main(args.out, repeats=args.repeats)
