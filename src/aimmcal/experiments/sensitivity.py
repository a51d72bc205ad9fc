"""How much each simulated error source, and each estimator choice, costs the on-line calibration.

:func:`run_case` runs the on-line procedure in the twin with one error budget and one set of
procedure options, and scores it; :func:`sensitivity_cases` lists the standard study: the ideal
world, each source of ``paper-spec`` alone on top of it, all of them together, each left out of
``paper-spec`` (what a source costs in the full world, where the others' errors mask or add to it), and
the estimator choices (diagonal weights, station-correlated, + arm repeatability, + VCE) under ``paper-spec``.
``aimmcal experiment sensitivity`` prints and writes the table (``docs/workshop.md`` holds one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aimmcal.simulation.budget import NOT_APPLIED, ErrorBudget
from aimmcal.simulation.scoring import score
from aimmcal.simulation.twin import DigitalTwin
from aimmcal.simulation.workshop import Simulation
from aimmcal.workflow.online import ProcedureOptions, run_procedure
from aimmcal.workflow.workshop import Workshop


@dataclass(frozen=True)
class Case:
    label: str
    budget: ErrorBudget
    options: ProcedureOptions


def sensitivity_cases() -> list[Case]:
    """The ideal world, each paper-spec source alone, all together, and the estimator choices."""
    full = ErrorBudget()
    cases = [Case("ideal (no source)", ErrorBudget.named("ideal"), ProcedureOptions())]
    for src in full.sources():
        if src in ErrorBudget.named("ideal").sources() or src in NOT_APPLIED:  # a source the twin would not apply costs nothing
            continue
        cases.append(Case(f"ideal + {src}", full.only(src), ProcedureOptions()))
    cases.append(Case("paper-spec (all sources)", full, ProcedureOptions()))
    ideal = set(ErrorBudget.named("ideal").sources())
    for src in full.sources():
        if src not in ideal:  # leave one out: what the source costs in the full world
            cases.append(Case(f"paper-spec without {src}", full.without(src), ProcedureOptions()))
    cases += [
        Case("paper-spec, diagonal weights", full, ProcedureOptions(weighting="diagonal", vce=False)),
        Case("paper-spec, station-correlated", full, ProcedureOptions(weighting="station", vce=False)),
        Case("paper-spec, + arm repeatability", full, ProcedureOptions(weighting="full", vce=False)),
        Case("paper-spec, + repeatability + VCE", full, ProcedureOptions(weighting="full", vce=True)),
        Case("paper-spec, + transmission terms", full, ProcedureOptions(transmission=True)),
    ]
    return cases


def run_case(ws: Workshop, sim: Simulation, case: Case, seed: int) -> dict:
    """One scored run: after-calibration errors, prediction, variance factor."""
    from dataclasses import replace

    twin = DigitalTwin(ws, replace(sim, budget=case.budget), seed)
    run = run_procedure(ws, twin.devices(), np.random.default_rng([seed, 0]), options=case.options)
    s = score(run, twin, np.random.default_rng([seed, 4]))
    out = {
        "case": case.label,
        "seed": seed,
        "after_mean_mm": s.after.mean,
        "after_max_mm": s.after.max,
        "predicted_mm": float(run.predicted_after_mm.mean()),
        "variance_factor": run.result.variance_factor,
        "initial_variance_factor": run.variance.initial_variance_factor,
        "chi2_passed": run.variance.passed,
    }
    if s.geometric_only is not None:
        out["geometric_only_mean_mm"] = s.geometric_only.mean
    if s.second_after is not None:
        out["second_mean_mm"] = s.second_after.mean
    if s.joint_space is not None and run.predicted_joint_space_mm is not None:  # with a task volume
        out["joint_space_mean_mm"] = s.joint_space["after"].mean
        out["joint_space_predicted_mm"] = float(run.predicted_joint_space_mm.mean())
    return out


def summarise(rows: list[dict]) -> list[dict]:
    """Per case: mean and worst after-calibration error over the seeds, mean prediction and variance factors."""
    out = []
    for label in dict.fromkeys(r["case"] for r in rows):
        rs = [r for r in rows if r["case"] == label]
        out.append(
            {
                "case": label,
                "seeds": len(rs),
                "after_mean_mm": float(np.mean([r["after_mean_mm"] for r in rs])),
                "after_worst_seed_mm": float(np.max([r["after_mean_mm"] for r in rs])),
                "predicted_mm": float(np.mean([r["predicted_mm"] for r in rs])),
                "initial_variance_factor": float(np.mean([r["initial_variance_factor"] for r in rs])),
                "variance_factor": float(np.mean([r["variance_factor"] for r in rs])),
                **(
                    {k: float(np.mean([r[k] for r in rs])) for k in ("joint_space_mean_mm", "joint_space_predicted_mm")}
                    if all("joint_space_mean_mm" in r for r in rs)
                    else {}
                ),
            }
        )
    return out


def _vf(v: float) -> str:
    return "—" if not np.isfinite(v) else f"{v:.2f}"


def markdown_table(summary: list[dict]) -> str:
    """The summary as a Markdown table; with a task volume, the whole joint space's columns too."""
    joint = all("joint_space_mean_mm" in s for s in summary)
    head = (
        "| case | after mean / mm | worst seed / mm | predicted / mm | variance factor (stated → final) |"
        + (" whole joint space / mm | predicted there / mm |" if joint else "")
        + "\n|---|---|---|---|---|"
        + ("---|---|" if joint else "")
        + "\n"
    )
    return head + "".join(
        f"| {s['case']} | {s['after_mean_mm']:.4f} | {s['after_worst_seed_mm']:.4f} | "
        f"{s['predicted_mm']:.4f} | {_vf(s['initial_variance_factor'])} → {_vf(s['variance_factor'])} |"
        + (f" {s['joint_space_mean_mm']:.4f} | {s['joint_space_predicted_mm']:.4f} |" if joint else "")
        + "\n"
        for s in summary
    )


def run_study(
    ws: Workshop, sim: Simulation, seeds: list[int], cases: list[Case] | None = None, progress: Callable[[str], None] | None = None
) -> list[dict]:
    rows = []
    for case in cases or sensitivity_cases():
        for seed in seeds:
            rows.append(run_case(ws, sim, case, seed))
            if progress:
                progress(f"{case.label}, seed {seed}: after {rows[-1]['after_mean_mm']:.4f} mm")
    return rows
