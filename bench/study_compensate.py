"""A compensated robot program on the digital twin: the true arm's error at the compensated targets.

Not part of the test suite (a simulation by definition: it reads the twin's truth, as the scorer does).
The built-in workshop, ``aimmcal run --seed S``'s procedure (default S = 0, the paper-spec error profile);
then a program of ``--targets`` (default 1000) axis targets in WS1's task volume, drawn with the
controller's model (``task_configurations``, 5° inside the limits, its own seeded stream), compensated
with ``aimmcal.compensation.compensate(run's calibrated model, the controller's model, q_nominal=…)``.
Each program row is visited on the twin as written and as compensated (fresh visits, the arm's
repeatability drawn, each target approached through the run's pre-pose as its task program
is); the error is the true TCP against the program's intent ``FK_controller(q)``.
The run's own "after" figure (calibrated model's prediction vs truth on its task poses) is printed beside.

``python bench/study_compensate.py [--seed 0] [--targets 1000] [--out docs/benchmarks.md]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

START = "<!-- bench:compensate:start -->"
END = "<!-- bench:compensate:end -->"
INTRO = "# Benchmarks\n"


def run(seed: int, n_targets: int) -> str:
    from aimmcal.compensation import compensate
    from aimmcal.kinematics import forward_kinematics
    from aimmcal.simulation.scoring import score, task_visits
    from aimmcal.simulation.twin import DigitalTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow import online
    from aimmcal.workflow.task import task_configurations

    t0 = time.perf_counter()
    ws, sim = load_workshop_and_simulation(None)
    twin = DigitalTwin(ws, sim, seed)
    res = online.run_procedure(ws, twin.devices(), np.random.default_rng([seed, 0]), options=online.ProcedureOptions())
    scores = score(res, twin, np.random.default_rng([seed, 4]))
    ws1 = ws.workstations[0]
    q = task_configurations(
        res.controller,
        n_targets,
        np.random.default_rng([seed, 21]),
        T_world_platform=ws1.T_world_platform,
        box_platform=ws1.task_box_platform,
    )
    c = compensate(res.result.model, res.controller, q_nominal=q)
    intent = forward_kinematics(res.controller, q)[:, :3, 3]
    rng = np.random.default_rng([seed, 22])
    # the program approaches each target as the run's task program does (its pre-pose, scoring.task_visits)
    plain = np.linalg.norm(task_visits(twin, res, q, ws1.name, rng) - intent, axis=1)
    ok = c.solved
    comp = np.linalg.norm(task_visits(twin, res, c.q[ok], ws1.name, rng) - intent[ok], axis=1)
    seconds = time.perf_counter() - t0
    lines = [
        "## A compensated program on the twin (`study_compensate.py`)",
        "",
        f"Built-in workshop, `aimmcal run --seed {seed}`'s procedure and calibration; a program of {n_targets} axis "
        f"targets in WS1's task volume compensated by `aimmcal.compensation.compensate`; each row visited on the "
        f"twin as written and as compensated (true TCP against the program's intent, mm). {seconds:.0f} s.",
        "",
        "| | mean (mm) | max (mm) |",
        "|---|---|---|",
        f"| program as written (nominal controller) | {plain.mean():.3f} | {plain.max():.3f} |",
        f"| compensated ({int(ok.sum())} of {len(ok)} rows) | {comp.mean():.4f} | {comp.max():.4f} |",
        f'| the run\'s own "after" (its {len(scores.after.per_pose)} task poses, model vs '
        f"truth) | {scores.after.mean:.4f} | {scores.after.max:.4f} |",
        f"| the run's compensated task poses | {scores.compensated.mean:.4f} | {scores.compensated.max:.4f} |",
        "",
        f"Compensated / after (mean): {comp.mean() / scores.after.mean:.3f}; as written / compensated (mean): "
        f"{plain.mean() / comp.mean():.0f}×. Residual of the compensation by the calibrated model: max "
        f"{np.nanmax(c.residual_mm[ok]):.1e} mm; rows not compensated: {c.message}.",
    ]
    return "\n".join(lines) + "\n"


def main(out: str | None = None, *, seed: int = 0, targets: int = 1000) -> None:
    body = run(seed, targets)
    print(body)
    if out is not None:
        _common.write_section(out, body, start=START, end=END, intro=INTRO)
        print(f"[study_compensate] wrote its section of {out}", file=sys.stderr)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--targets", type=int, default=1000)
    args = ap.parse_args()
    main(args.out, seed=args.seed, targets=args.targets)
