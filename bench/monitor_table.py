"""The monitor's table of docs/monitor.md ("Measured"): one calibration per seed, then every drift kind's
shift from a fork of the calibrated twin (:func:`aimmcal.simulation.shift.fork_twin`; the same shifts as
``aimmcal monitor --seed S --drift KIND --drift-k K``, without calibrating five times).

    PYTHONPATH=src OPENBLAS_NUM_THREADS=1 python bench/monitor_table.py run --seeds 0-9 --out rows.jsonl
    ... run --seeds 0-9 --remeasure-every 0 --out rows0.jsonl  # the checks against the calibration's network
    python bench/monitor_table.py table rows.jsonl          # the markdown table and the goals

Goals (issue 20 part 3): an *event* is a shift whose drift's effect at the task poses exceeds 2x the
calibration's own error (``drift.effect_2x_h``); it is *detected* when the first alarm after the onset
comes at most 1 h after ``effect_2x_h``; false alarms are the alarms of the ``none`` shifts per check;
tracking: the drifting shift's mean task-pose error with the update over the same seed's ``none`` shift's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

SHIFTS = (("none", 0.0), ("thermal", 3.0), ("thermal", 8.7), ("thermal-gradient", 3.0), ("thermal-gradient", 8.7))


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def run(seeds: list[int], out_path: str, hours: float, checks_per_hour: int, remeasure_every: int = 1) -> None:
    from aimmcal.simulation.shift import DRIFT_K, calibrate_shift, fork_twin, run_shift, shift_document
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.monitor import MonitorOptions

    options = MonitorOptions(remeasure_every=remeasure_every)

    ws, sim = load_workshop_and_simulation(None)
    with open(out_path, "a", encoding="utf-8") as out:
        for seed in seeds:
            t0 = time.perf_counter()
            twin, cal = calibrate_shift(ws, sim, seed)
            t_cal = time.perf_counter() - t0
            for kind, K in SHIFTS:
                s = run_shift(
                    fork_twin(twin),
                    cal,
                    seed,
                    hours=hours,
                    checks_per_hour=checks_per_hour,
                    drift=kind,
                    drift_K=K or DRIFT_K,
                    options=options,
                    calibration_s=t_cal,
                )
                d = shift_document(s, seed=seed)
                d.pop("series", None)
                d["tracking"] = {k: v for k, v in d["tracking"].items() if not isinstance(v, list)}
                out.write(json.dumps({"seed": seed, "kind": kind, "K": K, "doc": d}) + "\n")
                out.flush()
                print(seed, kind, K, d["alarms_h"], d["drift"]["effect_2x_h"], file=sys.stderr, flush=True)


def summarise(rows: list[dict]) -> dict:
    """Per (kind, K): the goals' figures from the rows of :func:`run`."""
    none = {r["seed"]: r["doc"] for r in rows if r["kind"] == "none"}
    out: dict = {"false_alarms": sum(len(d["alarms_h"]) for d in none.values()), "checks": sum(d["checks"] for d in none.values())}
    for r in rows:
        if r["kind"] == "none":
            continue
        d, base = r["doc"], none.get(r["seed"])
        on, e2x = d["drift"]["onset_h"], d["drift"]["effect_2x_h"]
        after = [a for a in d["alarms_h"] if a >= on]
        first = after[0] if after else None
        row = {
            "seed": r["seed"],
            "onset_h": on,
            "effect_2x_h": e2x,
            "first_alarm_after_onset_h": first,
            "alarms_before_onset": sum(a < on for a in d["alarms_h"]),
            "delay_h": None if (e2x is None or first is None) else first - e2x,
            "detected": None if e2x is None else (first is not None and first <= e2x + 1.0),
            "with_mm": d["tracking"]["with_update_mean_mm"],
            "without_mm": d["tracking"]["without_update_mean_mm"],
            "none_with_mm": None if base is None else base["tracking"]["with_update_mean_mm"],
            "calibration_mm": d["drift"]["calibration_error_mm"],
            "effect_end_mm": d["drift"]["effect_end_mm"],
        }
        row["ratio"] = None if base is None else row["with_mm"] / row["none_with_mm"]
        out.setdefault(f"{r['kind']} {r['K']:g} K", []).append(row)
    return out


def _f(x, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def _yes(x) -> str:
    return "—" if x is None else ("yes" if x else "NO")


def table(path: str) -> None:
    rows = [json.loads(line) for line in open(path, encoding="utf-8") if line.strip()]
    s = summarise(rows)
    print(f"no drift: {s['false_alarms']} false alarms in {s['checks']} checks")
    for key, rs in s.items():
        if not isinstance(rs, list):
            continue
        rs.sort(key=lambda r: r["seed"])
        print(f"\n**{key}**\n")
        print(
            "| seed | onset (h) | effect 2x (h) | first alarm after onset (h) | delay (h) | detected | alarms before onset"
            " | with / without update (mm) | no-drift shift with update (mm) | ratio |"
        )
        print("|---:|---:|---:|---:|---:|---|---:|---|---:|---:|")
        for r in rs:
            print(
                f"| {r['seed']} | {r['onset_h']:.2f} | {_f(r['effect_2x_h'], '.2f')} | "
                f"{_f(r['first_alarm_after_onset_h'], '.2f')} | {_f(r['delay_h'], '+.2f')} | {_yes(r['detected'])} | "
                f"{r['alarms_before_onset']} | "
                f"{r['with_mm']:.4f} / {r['without_mm']:.4f} | {_f(r['none_with_mm'], '.4f')} | {_f(r['ratio'], '.3f')} |"
            )
        ev = [r for r in rs if r["detected"] is not None]
        ratios = [r["ratio"] for r in rs if r["ratio"] is not None]
        print(
            f"\nevents {len(ev)} of {len(rs)}; detected within 1 h {sum(r['detected'] for r in ev)} of {len(ev)}; "
            f"tracking ratio max {max(ratios):.3f} (mean {sum(ratios) / len(ratios):.3f})"
        )


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--seeds", default="0-9")
    r.add_argument("--out", required=True)
    r.add_argument("--hours", type=float, default=8.0)
    r.add_argument("--checks-per-hour", type=int, default=4)
    r.add_argument("--remeasure-every", type=int, default=1, help="re-measure the stations every N checks (0: never)")
    t = sub.add_parser("table")
    t.add_argument("rows")
    a = p.parse_args(argv)
    if a.cmd == "run":
        run(_seeds(a.seeds), a.out, a.hours, a.checks_per_hour, a.remeasure_every)
    else:
        table(a.rows)


if __name__ == "__main__":
    main()
