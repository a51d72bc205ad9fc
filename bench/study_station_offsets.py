"""Are the stations' fitted offsets the stations' errors or the calibrated model's? (docs/identification.md)

Not a benchmark (``run_all`` only runs ``bench_*.py``) and not a test: the truth-side check behind the
"station offsets" paragraph of docs/identification.md. For each seed it runs the on-line procedure as
``aimmcal run --seed S [--errors P]`` does (procedure rng ``[S, 0]``), takes the common offset per
station that the residual-group test estimated from the measurements (``variance.groups``, grouping
``station offset``), and applies the same estimator to the calibrated model's own error at the
measured poses — the twin's true TCP (noise-free visits through the pre-pose, at the end of the run)
minus the calibrated model's, which holds no station error at all. A high correlation says the
offsets are what the arm model lacks at each station's cluster of poses.

``python bench/study_station_offsets.py [--errors paper-max] [--seeds 0 1]`` prints a Markdown table.
"""

from __future__ import annotations

import argparse

import numpy as np


def station_offsets(errors: str | None, seed: int) -> dict:
    """Fitted and truth-side offsets ``(n_stations, 3)`` (mm), their correlation and RMS."""
    from aimmcal.identification.residual_groups import residual_group_test
    from aimmcal.kinematics.fk import tcp_position
    from aimmcal.simulation.scoring import task_visits
    from aimmcal.simulation.twin import DigitalTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.online import covariance_components, run_procedure

    ws, sim = load_workshop_and_simulation(None, errors=errors)
    twin = DigitalTwin(ws, sim, seed)
    run = run_procedure(ws, twin.devices(), np.random.default_rng([seed, 0]))
    ok = [m for m in run.measurements if m.p_world is not None]
    st = np.repeat([m.station for m in ok], 3)
    err = task_visits(twin, run, run.data.q, ws.workstations[0].name, None) - tcp_position(run.result.model, run.data.q)
    comps = covariance_components(ok, run.controller, run.options.arm_repeatability_urad * 1e-6)
    C = sum(run.variance.components.get(k, 1.0) * Q for k, Q in comps.items())
    axes = np.tile(np.arange(3), len(ok))
    truth = residual_group_test(run.result.jacobian, err.ravel(), C, {"station": st}, offsets=("station",), axes=axes)

    def offsets(groups) -> dict:
        return {t.group: np.array(t.offset) for t in groups if t.grouping == "station offset" and t.offset}

    fitted, model = offsets(run.variance.groups.groups), offsets(truth.groups)
    names = [s for s in dict.fromkeys(st) if s in fitted and s in model]
    A = np.array([fitted[s] for s in names])
    B = np.array([model[s] for s in names])
    failing = sum(not t.success for t in run.variance.groups.groups if t.grouping == "station offset")
    return {
        "corr": float(np.corrcoef(A.ravel(), B.ravel())[0, 1]),
        "rms_fitted": float(np.sqrt((A**2).mean())),
        "rms_model": float(np.sqrt((B**2).mean())),
        "failing": failing,
        "stations": len(names),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--errors", default=None, help="error profile (default: paper-spec)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    a = ap.parse_args()
    print("| profile, seed | stations | offsets failing (Holm) | RMS fitted / mm | RMS model error's / mm | correlation |")
    print("|---|---|---|---|---|---|")
    for s in a.seeds:
        r = station_offsets(a.errors, s)
        print(
            f"| {a.errors or 'paper-spec'} {s} | {r['stations']} | {r['failing']} | {r['rms_fitted']:.3f} | "
            f"{r['rms_model']:.3f} | {r['corr']:.2f} |"
        )


if __name__ == "__main__":
    main()
