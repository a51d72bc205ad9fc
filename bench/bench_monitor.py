"""Benchmark of ``aimmcal monitor``: a shift of 8 h at 4 checks per hour after the on-line calibration.

``python bench/bench_monitor.py [--out docs/benchmarks.md] [--seeds 1]`` or through
``bench/run_all.py`` (``main(out)``): prints Markdown; with ``out`` rewrites the section between
``<!-- bench:monitor:start -->`` / ``<!-- bench:monitor:end -->``. Per seed: the wall time of
:func:`aimmcal.simulation.shift.simulate_shift` split into the calibration (the full on-line procedure
at the first workstation: the baseline, timed in the same call) and the monitoring (32 checks of 5
station configurations, drift test, updates, the batch refit and the scoring), and of monitoring the
same checks from a check file (:func:`aimmcal.workflow.monitor.monitor_recorded`). One BLAS thread.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common  # noqa: E402

START, END = "<!-- bench:monitor:start -->", "<!-- bench:monitor:end -->"
INTRO = "# Benchmarks\n"


PLANS = (("all", None), ("designed, budget 30", {"plan": "designed", "budget": 30}))


def _one(ws, sim, seed: int, procedure) -> str:
    from aimmcal.io.checks import read_checks, write_checks
    from aimmcal.simulation.shift import simulate_shift
    from aimmcal.workflow.monitor import monitor_recorded

    s = simulate_shift(ws, sim, seed, hours=8, checks_per_hour=4, drift="thermal", procedure=procedure)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "checks.csv"
        write_checks(p, s.check_rows, s.run.result.model)
        t = time.perf_counter()
        monitor_recorded(s.run.result.model, read_checks(p, s.run.result.model), joint_sigma_rad=14e-6)
        rec = time.perf_counter() - t
    sec = s.seconds
    tr = s.with_update_mm.mean(), s.without_update_mm.mean()
    return (
        f"{len(s.run.data)} | {sec['calibration']:.1f} | {sec['monitoring']:.2f} | {sec['total']:.1f} | {rec:.2f} | "
        f"{sec['monitoring'] / sec['calibration']:.3f} | {tr[0]:.4f} / {tr[1]:.4f} |"
    )


def run(seeds: int = 1) -> str:
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.online import ProcedureOptions

    ws, sim = load_workshop_and_simulation(None)
    rows = []
    for seed in range(seeds):
        for label, proc in PLANS:
            with threadpool_limits(1):
                cells = _one(ws, sim, seed, None if proc is None else ProcedureOptions(**proc))
            rows.append(f"| {seed} | {label} | {cells}")
    return "\n".join(
        [
            "## Monitoring a shift (`aimmcal monitor`, 8 h × 4 checks/h)",
            "",
            f"Built-in workshop, `--drift thermal`, one BLAS thread; CPU: {_common.cpu_model()} (2 cores shared with other "
            "work: absolute times vary by ×2 with the load, the ratio less). The goal of issue 11 is < 20 s for the whole "
            "command; the calibration (the on-line procedure at the first workstation; `aimmcal monitor --plan designed "
            "--budget 30` for the reduced one) is the baseline, timed in the same call.",
            "",
            "| seed | calibration plan | calibration measurements | calibration (s) | monitoring: 32 checks, batch refit, "
            "scoring (s) | total (s) | the same checks from a check file (s) | monitoring / calibration | task-pose error "
            "with / without update (mm) |",
            "|---|---|---|---|---|---|---|---|---|",
            *rows,
        ]
    )


def main(out: str | None = None, seeds: int = 1) -> None:
    body = run(seeds)
    print(body)
    if out:
        _common.write_section(out, body, start=START, end=END, intro=INTRO)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--seeds", type=int, default=1)
    a = ap.parse_args()
    main(a.out, a.seeds)
