"""Inverse kinematics: ``solve_ik`` (closed form in a branch + Newton) against ``inverse_kinematics`` (LM), one process.

Not part of the test suite. Two calibrated arms, neither with a spherical wrist any more:

* the KR 500 of Jian et al.'s Table 3 (``kuka-kr500-paper-truth``: β, twist and offset errors);
* a UR10e with calibration-sized errors drawn once (seeded): every joint's θ, α, β ~ N(0, 1 mrad),
  d, a ~ N(0, 0.5 mm), the base and tool likewise (UR's own factory deltas are of this size).

Targets: FK of joints drawn uniformly inside the limits (every target reachable), N = 20 000 and
100 000, plus subsets near the boundaries (the elbow or the wrist sine below 0.01: a stretched or
folded elbow — the workspace edge — and a straight wrist). Each method gets what a program gives:

* ``solve_ik``: the branch of the drawing joints (no start); a row counts as solved when it is
  within 1e-6 mm / 1e-8 rad, inside the limits and in that branch (``solved``);
* ``inverse_kinematics`` (the IK of ``main`` before this change): a start within ±0.3 rad of the
  drawing joints (uniform per joint), the same tolerances; solved = ``solved``, and "branch kept"
  additionally asks for the drawing joints' branch.

Times are CPU seconds (``time.process_time``), best of ``--repeats`` alternating rounds in one process
(single BLAS thread); the ratio is old / new per target. Run ``python bench/bench_ik.py [--repeats 3]``
or ``--out docs/benchmarks.md`` (rewrites the section between ``<!-- bench:ik:start -->`` / ``end``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402  (bench/_common.py: shared helpers)

START = "<!-- bench:ik:start -->"
END = "<!-- bench:ik:end -->"
INTRO = "# Benchmarks\n"
TOL_MM, TOL_RAD = 1e-6, 1e-8


def calibrated_ur10e(rng: np.random.Generator):
    """A UR10e with calibration-sized errors on every parameter (module docs)."""
    from aimmcal.kinematics import PRESETS

    m = PRESETS["ur10e"]()
    angular = np.array([n.endswith((".theta", ".alpha", ".beta", ".rx", ".ry", ".rz")) for n in m.parameter_names])
    dx = np.where(angular, rng.normal(0.0, 1e-3, m.n_parameters), rng.normal(0.0, 0.5, m.n_parameters))
    return m.with_parameters(m.parameters + dx, name="ur10e (calibrated)")


def _draw(model, rng, n):
    lo, hi = model.joint_limits.T
    return rng.uniform(lo, hi, size=(n, model.n_joints))


def _timed(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


def _rates(model, q, T, new, old):
    from aimmcal.kinematics import forward_kinematics
    from aimmcal.kinematics.ik import ik_branch

    want = ik_branch(model, q)
    ok = new.solved
    Tn = forward_kinematics(model, new.q[ok])
    pos = np.linalg.norm(Tn[:, :3, 3] - T[ok, :3, 3], axis=1)  # checked here, not taken from the result
    old_branch = old.solved & (ik_branch(model, old.q) == want)
    return {
        "new": ok.mean(),
        "new_pos_max": pos.max() if pos.size else np.nan,
        "new_rot_max": new.orientation_error_rad[ok].max() if ok.any() else np.nan,
        "branch_kept": (new.branch[ok] == want[ok]).mean(),
        "old": old.solved.mean(),
        "old_branch": old_branch.mean(),
        "failed": int((~ok).sum()),
        "statuses": {str(s): int((new.statuses == s).sum()) for s in np.unique(new.statuses[~ok])},
        "stages": {str(s): int((new.stage == s).sum()) for s in np.unique(new.stage[ok]) if s != "newton"},
    }


def run(repeats: int) -> str:
    from aimmcal.kinematics import forward_kinematics, kuka_kr500_paper_truth
    from aimmcal.kinematics._ik_analytic import boundary_sines, ideal_arm
    from aimmcal.kinematics.ik import ik_branch, inverse_kinematics, solve_ik

    rng = np.random.default_rng(21)
    models = [kuka_kr500_paper_truth(), calibrated_ur10e(rng)]
    lines = [
        "## Inverse kinematics (`bench_ik.py`)",
        "",
        "`solve_ik` (closed form of the ideal arm on the target corrected by the calibrated model's deviation, "
        "then Newton on the calibrated model, fallbacks for the rest) against `inverse_kinematics` (LM from a "
        "start within ±0.3 rad) on the same reachable targets; solved = within 1e-6 mm / 1e-8 rad inside the "
        "limits (for `solve_ik` also in the drawing joints' branch). CPU time, best of "
        f"{repeats}, one BLAS thread. Machine: {_common.cpu_model()}.",
        "",
        "| arm | targets | solve_ik solved | max error (mm / rad) | branch kept | µs / target | "
        "inverse_kinematics solved (branch kept) | µs / target | ratio old / new |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    for m in models:
        for n in (20_000, 100_000):
            q = _draw(m, rng, n)
            T = forward_kinematics(m, q)
            b = ik_branch(m, q)
            q0 = q + rng.uniform(-0.3, 0.3, q.shape)
            t_new, t_old = np.inf, np.inf
            new = old = None
            for _ in range(repeats):  # alternating rounds
                tn, new = _timed(lambda: solve_ik(m, T, branch=b), 1)  # noqa: B023
                to, old = _timed(lambda: inverse_kinematics(m, T, q0, tol_mm=TOL_MM, tol_rad=TOL_RAD), 1)  # noqa: B023
                t_new, t_old = min(t_new, tn), min(t_old, to)
            r = _rates(m, q, T, new, old)
            lines.append(
                f"| {m.name} | {n} | {100 * r['new']:.3f} % ({r['failed']} not) | {r['new_pos_max']:.1e} / "
                f"{r['new_rot_max']:.1e} | {100 * r['branch_kept']:.2f} % | {1e6 * t_new / n:.1f} | "
                f"{100 * r['old']:.2f} % ({100 * r['old_branch']:.2f} %) | {1e6 * t_old / n:.1f} | "
                f"{t_old / t_new:.2f} |"
            )
            if n == 100_000:
                bs = np.abs(boundary_sines(ideal_arm(m), q))
                fail = ~new.solved
                notes.append(
                    f"* {m.name}, 100 000 targets: not solved {r['statuses'] or 'none'}; of those "
                    f"{int((fail & (bs[:, 1] < 0.01)).sum())} have a straight wrist (|sin φ5| < 0.01), "
                    f"{int((fail & (bs[:, 0] < 0.01)).sum())} a stretched or folded elbow; solved by a "
                    f"fallback stage: {r['stages'] or 'none'}."
                )
                for label, rows in (("straight wrist", bs[:, 1] < 0.01), ("elbow at the edge", bs[:, 0] < 0.01)):
                    k = int(rows.sum())
                    kept = (old.solved[rows] & (ik_branch(m, old.q[rows]) == b[rows])).mean()
                    notes.append(
                        f"  * {label} ({k} targets): solve_ik {100 * new.solved[rows].mean():.2f} %, "
                        f"inverse_kinematics {100 * old.solved[rows].mean():.2f} % "
                        f"(branch kept {100 * kept:.2f} %)"
                    )
    return "\n".join([*lines, "", *notes]) + "\n"


def main(out: str | None = None, *, repeats: int = 3) -> None:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        body = run(repeats)
    print(body)
    if out is not None:
        _common.write_section(out, body, start=START, end=END, intro=INTRO)
        print(f"[bench_ik] wrote the IK section of {out}", file=sys.stderr)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    main(args.out, repeats=args.repeats)
