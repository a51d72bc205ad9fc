"""Designed vs random calibration poses in the paper setting, over seeds and noise draws (docs/design.md).

Not a benchmark (``run_all`` only runs ``bench_*.py``) and not a test: the measurement behind the
results table of docs/design.md. For every seed it draws, exactly as ``aimmcal experiment paper``
does, the random calibration poses and the 200 validation poses from ``default_rng(seed)``, and a
designed set from ``default_rng([seed, 1])`` (:func:`aimmcal.design.design_poses`, 5000 candidates,
200 task configurations, criterion I). Each set of calibration poses is then measured ``--draws``
times on the paper's truth with σ = 0.1 mm per axis (noise generator ``default_rng([seed, 2, d])``)
and identified with ``identify_joint``; the table gives the mean validation error after calibration
averaged over seeds and draws, the calibration's own predicted mean, the design-time prediction at
the validation poses (nominal model, true σ), and for designs the distance to the relaxation bound
and the share of poses near limits and singularities.

``python bench/study_design.py [--seeds 10] [--draws 20] [--candidates 5000]`` prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from aimmcal.design import PoolLimits, design_poses, design_problem, pose_flags, predicted_errors
from aimmcal.evaluation import evaluate
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations
from aimmcal.simulation.tcp import measure_tcp

SIGMA = 0.1
VALIDATION = 200


def cases(safe: PoolLimits) -> list[tuple[str, int, PoolLimits | None]]:
    return [("random", 50, None), ("I", 50, None), ("I", 40, None), ("I", 37, None), ("I", 50, safe), ("I", 40, safe)]


def run(seeds: int, draws: int, candidates: int) -> list[dict]:
    nominal, truth = kuka_kr500(), kuka_kr500_paper_truth()
    rows = []
    for seed in range(seeds):
        for crit, n, lim in cases(PoolLimits.safe(nominal)):
            rng = np.random.default_rng(seed)
            q_cal = sample_configurations(nominal, n, rng)
            q_val = sample_configurations(nominal, VALIDATION, rng)
            row: dict = {"seed": seed, "design": crit, "n": n, "safe": lim is not None}
            if crit != "random":
                s = design_poses(
                    nominal, n, np.random.default_rng([seed, 1]), criterion=crit, candidates=candidates, limits=lim, sigma_mm=SIGMA
                )
                q_cal = s.design.q
                row.update(
                    design_rms_mm=s.design_rms_mm,
                    bound_rms_mm=s.bound.lower_bound_rms_mm,
                    relaxed_mean_mm=s.bound.relaxed_mean_mm,
                    design_seconds=s.design.seconds,
                )
            prob = design_problem(nominal, q_cal, task_q=q_val, sigma_mm=SIGMA)
            e_val, _ = predicted_errors(prob, np.arange(n))
            row["predicted_at_design_mm"] = float(e_val.mean())
            row["near"] = pose_flags(nominal, q_cal).shares()
            after, pred = [], []
            p_val = measure_tcp(truth, q_val, rng, noise_mm=0.0).p_world
            for d in range(draws):
                m = measure_tcp(truth, q_cal, np.random.default_rng([seed, 2, d]), noise_mm=SIGMA)
                res = identify_joint(nominal, Measurements(q=m.q, p_world=m.p_world, source="study"))
                after.append(evaluate(nominal, res.model, q_val, p_val).after.mean)
                pred.append(float(res.predicted_error_mm(q_val).mean()))
            row.update(after_mean_mm=float(np.mean(after)), predicted_after_mm=float(np.mean(pred)), after_per_draw=after)
            rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["design"], r["n"], r["safe"]), []).append(r)
    out = [
        "| calibration poses | pool | after, mean (mm) | predicted by the calibration | predicted at design time "
        "| achieved / predicted | design RMS vs bound | near a limit | near elbow / wrist sing. | design time (s) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for (crit, n, safe), rs in groups.items():
        a = np.array([r["after_mean_mm"] for r in rs])
        per_seed_sem = a.std(ddof=1) / np.sqrt(a.size) if a.size > 1 else float("nan")
        p = np.mean([r["predicted_after_mm"] for r in rs])
        pd = np.mean([r["predicted_at_design_mm"] for r in rs])
        near = {
            k: np.mean([r["near"][k] for r in rs]) for k in ("near_limit_any", "near_elbow_singularity", "near_wrist_singularity")
        }
        if crit == "random":
            bound, secs = "–", "–"
        else:
            above = np.mean([r["design_rms_mm"] / r["bound_rms_mm"] - 1 for r in rs])
            bound = (
                f"{np.mean([r['design_rms_mm'] for r in rs]):.4f} vs {np.mean([r['bound_rms_mm'] for r in rs]):.4f}"
                f" (+{100 * above:.1f} %)"
            )
            secs = f"{np.mean([r['design_seconds'] for r in rs]):.1f}"
        out.append(
            f"| {'random' if crit == 'random' else 'designed ' + crit} {n} | {'safe' if safe else 'standard'} | "
            f"{a.mean():.4f} ± {per_seed_sem:.4f} | {p:.4f} | {pd:.4f} | {a.mean() / pd:.3f} | {bound} | "
            f"{100 * near['near_limit_any']:.0f} % | {100 * near['near_elbow_singularity']:.0f} % / "
            f"{100 * near['near_wrist_singularity']:.0f} % | {secs} |"
        )
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--draws", type=int, default=20)
    parser.add_argument("--candidates", type=int, default=5000)
    parser.add_argument("--json", help="also write the per-seed rows here")
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = run(args.seeds, args.draws, args.candidates)
    print(table(rows))
    print(
        f"\n{args.seeds} seeds × {args.draws} noise draws, {args.candidates} candidates; "
        f"± is the standard error over seeds; {time.perf_counter() - t0:.0f} s"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
