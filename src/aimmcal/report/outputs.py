"""Turning an :class:`~aimmcal.workflow.online.OnlineRun` into files: results JSON, robot file,
URDF, per-pose CSVs, plots and the HTML report (all written atomically).

A run with a truth (the twin's, or a simulated cell's scores): :func:`results_document`,
:func:`write_outputs`, :func:`write_report`. A real cell's run (held-out measured errors, no truth):
:func:`submit_measured_figures`, :func:`write_measured_report`. The session
(:mod:`aimmcal.session`) calls them; nothing else below the command line imports :mod:`aimmcal.report`.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from aimmcal.identification.data import Measurements
from aimmcal.identification.parameter_table import parameter_rows
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.measurements import write_measurements
from aimmcal.io.robot_file import save_robot
from aimmcal.io.urdf import save_base_pose, save_urdf
from aimmcal.report.background import FigureWorkers
from aimmcal.transforms import Array
from aimmcal.workflow.online import OnlineRun

#: The scores of a run against a truth: :class:`aimmcal.simulation.scoring.Scores` (the twin's) or a
#: simulated cell's (:mod:`aimmcal.cell.scoring`); the report reads their fields and imports neither.
Scores = Any


def _stats(s, *, per_pose: bool = True) -> dict:
    return s.to_dict(per_pose=per_pose)


def _measurements_section(run: OnlineRun) -> dict:
    """``measurements``: planned, measured, repeated, not measured (why), guidance corrections, the plan."""
    ms = run.measurements
    corr = np.array([m.corrections for m in ms if m.p_world is not None], dtype=float)
    return {
        "planned": len(ms),
        "measured": len(run.data),
        "count": len(run.data),
        "repeats": sum(m.repeat_of is not None and m.p_world is not None for m in ms),
        "not_measured": [
            {
                "station": m.station,
                "turn": m.rotation,
                "guidance": m.guidance_status,
                "reason": m.reason,
            }
            for m in ms
            if m.p_world is None
        ],
        "corrections_mean": float(corr.mean()) if corr.size else None,
        "corrections_max": int(corr.max()) if corr.size else None,
        "stations": sorted({m.station for m in ms if m.p_world is not None}),
        "plan": run.summary.get("plan", "all"),
        "configurations": sum(m.repeat_of is None for m in ms),
        "predicted_rms_mm_after_each": run.summary.get("predicted_rms_mm"),
        "plan_status": run.summary.get("status"),
        # stations of the first workstation for which the planning found no reachable configuration
        "unplanned_stations": sorted(
            {st.name for st in run.workshop.stations_at(run.workshop.workstations[0].name)} - {m.station for m in ms}
        ),
    }


def _identifiability_section(r) -> dict:
    """``identifiability``: rank, structural rank, what the configurations left undetermined, fixed parameters."""
    rep = r.identifiability
    return {
        "rank": rep.rank,
        "n_parameters": r.nominal.n_parameters,
        "structural_rank": rep.structural_rank,
        "limited_by_configurations": rep.limited_by_configurations,
        "condition_number": rep.condition_number,
        "fixed": {f.name: f.reason for f in rep.fixed},
        "note": (
            "every structurally identifiable parameter was determined by the planned configurations"
            if rep.limited_by_configurations == 0
            else f"the spread of configurations leaves {rep.limited_by_configurations} structurally identifiable "
            "parameter(s) undetermined; they were fixed at nominal"
        ),
    }


def variance_section(v) -> dict:
    """``variance_test``: the χ² test of the variance factor, before and after any re-weighting."""
    return {
        "dof": v.dof,
        "chi2": v.chi2,
        "significance": v.significance,
        "passed": v.passed,
        "reweighted": v.reweighted,
        "initial_variance_factor": v.initial_variance_factor,
        "initial_p_value": v.initial_p_value,
        "verdict": v.verdict,
        "groups": None if v.groups is None else v.groups.as_list(),
        "group_correction": None if v.groups is None else v.groups.correction,
        "groups_not_tested": None if v.groups is None else list(v.groups.notes),
    }


def _task_volume_section(spec) -> dict | None:
    """``task_volume`` of the first workstation (platform frame, mm), or None."""
    if spec.task_box_platform is None:
        return None
    return {
        "frame": f"platform at {spec.name} (nominal parking pose)",
        "units": "mm",
        "min": [float(v) for v in spec.task_box_platform[0]],
        "max": [float(v) for v in spec.task_box_platform[1]],
    }


def _optional_sections(run: OnlineRun, scores: Scores) -> dict:
    """``joint_space``, ``geometric_only`` and ``second_station``, where the run and its scores have them."""
    doc = {}
    if scores.joint_space is not None and run.predicted_joint_space_mm is not None:
        doc["joint_space"] = {
            "poses": len(run.joint_space_q),
            "before": _stats(scores.joint_space["before"], per_pose=False),
            **{k: _stats(v, per_pose=False) for k, v in scores.joint_space.items() if k != "before"},
            "predicted_after_mean_mm": float(run.predicted_joint_space_mm.mean()),
        }
    if scores.geometric_only is not None:
        doc["geometric_only"] = {"after": _stats(scores.geometric_only, per_pose=False)}
    if scores.second_after is not None and run.second_result is not None:
        doc["second_station"] = {
            "workstation": run.workshop.workstations[1].name,
            "measurements": int(sum(m.p_world is not None for m in run.second_measurements)),
            **_stats(scores.second_after),
            "before": _stats(scores.second_before, per_pose=False),
            "base_std_mm_deg": [float(v) for v in run.second_result.std],
        }
    return doc


def results_document(run: OnlineRun, scores: Scores, *, seed: int | None) -> dict:
    """The run's results as a JSON-serialisable document (``docs/workshop.md`` lists the keys)."""
    r = run.result
    v = run.variance
    doc = {
        "workshop": run.workshop.name,
        "robot": run.workshop.robot.name,
        "seed": seed,
        "units": {"length": "mm", "angle": "deg"},
        "before": _stats(scores.before),
        "after": _stats(scores.after),
        "compensated": {
            **_stats(scores.compensated),
            "not_compensated": list(run.uncompensated),
        },
        "reduction": 1.0 - scores.after.mean / scores.before.mean,
        "predicted_after_mean_mm": float(run.predicted_after_mm.mean()),
        "predicted_parameters_only_mean_mm": float(run.predicted_parameters_mm.mean()),
        "predicted_parametric_mean_mm": None if run.predicted_parametric_mm is None else float(run.predicted_parametric_mm.mean()),
        "model_inadequacy": None if run.inadequacy is None else run.inadequacy.to_dict(),
        "approach_deg": run.options.approach_deg,
        "predicted_error_budget_rms_mm": dict(run.predicted_budget_mm),
        "measurements": _measurements_section(run),
        "identifiability": _identifiability_section(r),
        "sigma_hat_mm": r.sigma_hat,
        "variance_factor": r.variance_factor,
        "chi2_p_value": v.p_value,
        "variance_test": variance_section(v),
        "variance_components": dict(v.components) if v.reweighted else None,
        "weighting": run.options.weighting,
        "errors": scores.errors,
        "iso9283": scores.iso9283,
        "non_geometric": [n for n in r.free if r.model.is_non_geometric(n)],
        "parameters": parameter_rows(r, scores.truth_at_first),
        "guidance": {
            "platform_error_mm": scores.platform_error_mm,
            "rough_base_error_mm": scores.base_error_mm,
            "ir_camera_position_error_mm_max": scores.ir_camera_position_error_mm_max,
        },
        "network": {"station_position_error_mm": scores.station_error_mm},
        "stages": [{"name": s.name, "seconds": s.seconds, "summary": s.summary} for s in run.stages],
        "scoring_note": "errors are against the digital twin's truth, which the estimator never read",
        "task_volume": _task_volume_section(run.workshop.workstations[0]),
    }
    doc.update(_optional_sections(run, scores))
    return doc


def _csv_text(header: list[str], rows: list[list]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return out.getvalue()


def _compensated_all(run: OnlineRun, scores: Scores) -> Array:
    """The compensated error (mm) of every task pose, NaN where the compensation failed."""
    out = np.full(len(run.task_q), np.nan)
    done = np.setdiff1d(np.arange(len(run.task_q)), np.asarray(run.uncompensated, dtype=int))
    out[done] = scores.compensated.per_pose
    return out


def task_volume_footprint(spec) -> Array | None:
    """The (4, 2) world x-y corners (mm) of a workstation's task volume seen from above, or None (no task volume)."""
    if spec.task_box_platform is None:
        return None
    (x0, y0, _), (x1, y1, _) = spec.task_box_platform
    corners = np.array([[x0, y0, 0.0, 1.0], [x1, y0, 0.0, 1.0], [x1, y1, 0.0, 1.0], [x0, y1, 0.0, 1.0]])
    return (corners @ np.asarray(spec.T_world_platform).T)[:, :2]


def workshop_layout_arguments(ws, rough_base: dict[str, Array]) -> dict:
    """The keyword arguments of :func:`aimmcal.report.figures.plot_workshop_layout` for workshop ``ws`` with the
    platform's located base poses ``rough_base`` (``{workstation: T_world_base}``)."""
    hall = (0.0, float(ws.hall_mm[0]), 0.0, float(ws.hall_mm[1]))
    stations = [
        (
            s.name,
            (float(s.T_world_station[0, 3]), float(s.T_world_station[1, 3])),
            float(np.arctan2(s.T_world_station[1, 2], s.T_world_station[0, 2])),
        )
        for s in ws.stations
    ]
    trackers = [(f"{k}{i + 1}", (float(p[0]), float(p[1]))) for k, v in ws.trackers.items() for i, p in enumerate(v)]
    workstations = [(w.name, (float(w.T_world_platform[0, 3]), float(w.T_world_platform[1, 3]))) for w in ws.workstations]
    poses = [
        (
            f"base {k}",
            (float(T[0, 3]), float(T[1, 3])),
            float(np.arctan2(T[1, 0], T[0, 0])),
        )
        for k, T in rough_base.items()
    ]
    cameras = [
        (
            c.name,
            (float(c.T_world_camera[0, 3]), float(c.T_world_camera[1, 3])),
            float(np.arctan2(c.T_world_camera[1, 2], c.T_world_camera[0, 2])),
        )
        for c in ws.ir_cameras
    ]
    volumes = [(w.name, task_volume_footprint(w)) for w in ws.workstations if w.task_box_platform is not None]
    return {
        "hall_mm": hall,
        "stations": stations,
        "trackers": trackers,
        "workstations": workstations,
        "platform_poses": poses,
        "cameras": cameras,
        "task_volumes": volumes,
    }


def _submit_figures(
    run: OnlineRun,
    scores: Scores,
    comp_all: Array,
    d: Path,
    figures: FigureWorkers,
    uncertainty,
) -> dict[str, Path]:
    """Send the run's figures to ``figures`` (``comp_all``: :func:`_compensated_all`); return ``{caption: path}``
    in the report's order."""
    from aimmcal.report.figures import plot_error_histogram
    from aimmcal.report.plots import plot_errors_per_pose

    images = {}
    figures.submit(
        plot_errors_per_pose,
        scores.before.per_pose,
        {"after": scores.after.per_pose, "compensated": comp_all},
        d / "errors_per_pose.png",
        title="Task-pose position error before/after on-site calibration",
    )
    images["Task-pose errors before / after calibration (cf. Fig. 15)"] = d / "errors_per_pose.png"
    figures.submit(
        plot_error_histogram,
        scores.before.per_pose,
        scores.after.per_pose,
        scores.compensated.per_pose,
        d / "error_histogram.png",
    )
    images["Error histogram"] = d / "error_histogram.png"
    submit_estimate_figures(run, d, figures, images, uncertainty)
    return images


def submit_estimate_figures(
    run: OnlineRun,
    d: Path,
    figures: FigureWorkers,
    images: dict[str, Path],
    uncertainty=None,
) -> None:
    """Send the figures that need no truth to ``figures`` (added to ``images``): the uncertainty map (if
    given), the designed plan's predicted curve (if planned) and the workshop's top view (nominal layout,
    task volumes, the run's rough bases). A simulated and a real cell's run draw these alike."""
    from aimmcal.report.figures import plot_predicted_curve, plot_workshop_layout

    if uncertainty is not None:
        from aimmcal.report.maps import plot_uncertainty_map

        figures.submit(plot_uncertainty_map, uncertainty, d / "uncertainty_map.png")
        images["Uncertainty map: predicted TCP error over the task workspace"] = d / "uncertainty_map.png"
    curve = run.summary.get("predicted_rms_mm")
    if curve:
        figures.submit(plot_predicted_curve, curve, d / "designed_plan.png")
        images["Designed plan: predicted RMS task error after each configuration"] = d / "designed_plan.png"
    figures.submit(
        plot_workshop_layout,
        d / "workshop_layout.png",
        **workshop_layout_arguments(run.workshop, run.rough_base),
    )
    images["Workshop layout (top view)"] = d / "workshop_layout.png"


def _write_robot_files(run: OnlineRun, d: Path) -> dict[str, str]:
    """The calibrated robot (YAML, URDF in metres) and its base pose at the first workstation."""
    ws = run.workshop
    model = run.result.model.with_parameters(run.result.model.parameters, name=f"{ws.robot.name}-calibrated-on-site")
    save_robot(
        model,
        d / "calibrated_robot.yaml",
        description=f"calibrated on site by aimmcal run ({ws.name})",
    )
    save_urdf(model, d / "calibrated_robot.urdf")
    save_base_pose(model, d / "calibrated_base.yaml", parent="world")
    return {
        "calibrated robot (YAML)": str(d / "calibrated_robot.yaml"),
        "calibrated robot (URDF, metres)": str(d / "calibrated_robot.urdf"),
        "calibrated base pose at the first workstation (YAML)": str(d / "calibrated_base.yaml"),
    }


def _write_calibrate_measurements(run: OnlineRun, d: Path) -> dict[str, str]:
    """``measurements.csv`` in the calibrate format. That format refuses repeated joint values (a duplicated
    row is usually a mistake): the repeated visits are left out here and listed in station_measurements.csv."""
    ws = run.workshop
    ok = [m for m in run.measurements if m.p_world is not None and m.repeat_of is None]
    write_measurements(
        d / "measurements.csv",
        ws.robot,
        Measurements(
            q=np.array([m.q for m in ok]),
            p_world=np.array([m.p_world for m in ok]),
            sigma_mm=np.sqrt([np.trace(m.covariance) / 3 for m in ok]),
        ),
        comment=f"station measurements of aimmcal run ({ws.name}), repeats left out; loads with aimmcal calibrate",
    )
    return {"measurements (calibrate format)": str(d / "measurements.csv")}


def _station_measurements_csv(run: OnlineRun) -> str:
    """``station_measurements.csv``: every guided measurement (joints in degrees, TCP in mm, σ, guidance)."""
    rows = [
        [
            m.station,
            m.rotation,
            *[f"{v:.9f}" for v in np.rad2deg(m.q)],
            *([f"{v:.6f}" for v in m.p_world] if m.p_world is not None else ["", "", ""]),
            f"{np.sqrt(np.trace(m.covariance) / 3):.6f}" if m.covariance is not None else "",
            m.corrections,
            m.guidance_status,
            m.reason,
            "" if m.repeat_of is None else m.repeat_of + 1,
        ]
        for m in run.measurements
    ]
    n = run.workshop.robot.n_joints
    header = [
        "station",
        "turn",
        *[f"q{j}_deg" for j in range(1, n + 1)],
        "x_mm",
        "y_mm",
        "z_mm",
        "sigma_mm",
    ]
    return _csv_text([*header, "corrections", "guidance", "result", "repeat_of"], rows)


def _nan_cells(v: Array) -> list[str]:
    return ["" if np.isnan(x) else f"{x:.9f}" for x in v]


def _task_poses_csv(run: OnlineRun, scores: Scores, comp_all: Array) -> str:
    """``task_poses.csv``: each task pose's errors before/after/compensated and the compensated commands,
    as model joints and as the controller's own axis values (A1 … for a KUKA)."""
    from aimmcal.kinematics.controller import ControllerMapping, to_controller

    ws = run.workshop
    n = ws.robot.n_joints
    mapping = ws.controller or ControllerMapping.identity(n)
    comp_model = np.where(run.compensation.solved[:, None], run.compensation.q, np.nan)
    comp_axes = np.where(
        run.compensation.solved[:, None],
        to_controller(mapping, run.compensation.q),
        np.nan,
    )
    unit = ["deg" if t == "revolute" else "mm" for t in ws.robot.joint_types]
    conv = np.array([np.rad2deg(1.0) if t == "revolute" else 1.0 for t in ws.robot.joint_types])
    rows = [
        [
            *[f"{v:.9f}" for v in np.rad2deg(q)],
            f"{b:.6f}",
            f"{a:.6f}",
            "" if np.isnan(c) else f"{c:.6f}",
            *_nan_cells(cm * conv),
            *_nan_cells(ca * conv),
        ]
        for q, b, a, c, cm, ca in zip(
            run.task_q,
            scores.before.per_pose,
            scores.after.per_pose,
            comp_all,
            comp_model,
            comp_axes,
            strict=True,
        )
    ]
    header = [
        *[f"q{j}_deg" for j in range(1, n + 1)],
        "before_mm",
        "after_mm",
        "compensated_mm",
        *[f"compensated_q{j}_{u}" for j, u in zip(range(1, n + 1), unit, strict=True)],
        *[f"compensated_{name}_{u}" for name, u in zip(mapping.names, unit, strict=True)],
    ]
    return _csv_text(header, rows)


def write_outputs(
    run: OnlineRun,
    scores: Scores,
    doc: dict,
    out_dir: str | Path,
    *,
    uncertainty=None,
    figures: FigureWorkers | None = None,
) -> tuple[dict[str, str], dict[str, Path]]:
    """Write every output file of a run into ``out_dir``; return ``({name: path}, {figure caption: path})``.

    ``uncertainty``: an :class:`aimmcal.uncertainty_map.UncertaintyMap` to plot as ``uncertainty_map.png``.
    ``figures``: worker processes that draw the figures while the other files are written
    (:class:`aimmcal.report.background.FigureWorkers`; default: drawn here, the same files).
    """
    d = Path(out_dir)
    comp_all = _compensated_all(run, scores)
    images = _submit_figures(run, scores, comp_all, d, figures or FigureWorkers(0), uncertainty)
    files = {**_write_robot_files(run, d), **_write_calibrate_measurements(run, d)}
    atomic_write_text(d / "station_measurements.csv", _station_measurements_csv(run))
    files["guided measurements (per pose)"] = str(d / "station_measurements.csv")
    atomic_write_text(d / "task_poses.csv", _task_poses_csv(run, scores, comp_all))
    files["task-pose errors (per pose)"] = str(d / "task_poses.csv")
    if figures is not None:
        figures.wait()  # the report embeds them
    files.update({k: str(v) for k, v in images.items()})
    files.update(write_report(run, doc, d, images))
    return files, images


def _variance_rows(doc: dict) -> list[list[str]]:
    """The report's table of the variance-factor test (and the re-scaled components)."""
    vt = doc["variance_test"]
    rows = [
        ["variance factor (final)", f"{doc['variance_factor']:.3f}"],
        [
            "χ² two-sided p-value",
            f"{doc['chi2_p_value']:.3g} (significance {vt['significance']})",
        ],
        ["verdict", vt["verdict"]],
        [
            "variance factor as stated",
            f"{vt['initial_variance_factor']:.3f} (p = {vt['initial_p_value']:.3g})",
        ],
    ]
    for k, v in (doc.get("variance_components") or {}).items():
        rows.append([f"component {k} re-scaled by", f"{v:.3f}"])
    groups = vt.get("groups") or []
    if groups:
        bad = sorted((g for g in groups if not g["success"]), key=lambda g: g["p_value"])
        rows.append(["residual groups failing", f"{len(bad)} of {len(groups)} ({vt['group_correction']}-corrected)"])
        rows += [[f"  {g['grouping']} {g['group']}", _group_cell(g)] for g in bad]
    return rows


def _group_cell(g: dict) -> str:
    """A failing residual group: its variance factor, or the common offset an offset test found."""
    if g.get("offset_mm"):
        return f"common offset ({', '.join(f'{v:+.3f}' for v in g['offset_mm'])}) mm (p = {g['p_value']:.2g})"
    return f"variance factor {g['variance_factor']:.2f} (p = {g['p_value']:.2g})"


#: The report's names of the predicted error budget's summary rows.
_BUDGET_NAMES = {
    "parameters": "all of the above, through the parameters",
    "visit": "the arm's scatter at the task visit",
    "total": "total",
}


def _task_volume_rows(doc: dict) -> list[list[str]]:
    """The report's rows of the task volume against the whole joint space (after, mean and predicted)."""
    js = doc.get("joint_space") or {}
    rows = [
        [
            "after, task poses in the volume",
            f"{doc['after']['mean_mm']:.4f}",
            f"{doc['predicted_after_mean_mm']:.4f}",
        ]
    ]
    if js:
        rows.append(
            [
                f"after, {js['poses']} poses over the whole joint space",
                f"{js['after']['mean_mm']:.4f}",
                f"{js['predicted_after_mean_mm']:.4f}",
            ]
        )
    return rows


def report_tables(doc: dict) -> dict[str, tuple[list[str], list[list[str]]]]:
    """The tables of a run's report (title → (header, rows)) from its results document ``doc``."""
    e = doc["errors"]
    tables = {
        "Measurement covariance: test of the variance factor": (
            ["", "value"],
            _variance_rows(doc),
        ),
        f"Error budget of the simulated workshop (profile {e['profile']})": (
            ["source / figure", "value"],
            [[k, _budget_cell(e[k])] for k in e],
        ),
    }
    pb = doc.get("predicted_error_budget_rms_mm") or {}
    if pb:
        tables["Predicted task-pose error by source (RMS over the task poses, adds in quadrature)"] = (
            ["source", "RMS / mm"],
            [[_BUDGET_NAMES.get(k, k), f"{v:.4f}"] for k, v in pb.items()],
        )
    if doc.get("iso9283"):
        iso = doc["iso9283"]
        tables["ISO 9283 pose accuracy and repeatability (30 cycles at P1…P5, worst pose)"] = (
            ["commanded by", "AP / mm", "RP / mm"],
            [[k, f"{iso[k]['AP_mm']:.4f}", f"{iso[k]['RP_mm']:.4f}"] for k in ("before", "after")],
        )
    if doc.get("task_volume"):
        tv = doc["task_volume"]
        box = f"min {tv['min']}, max {tv['max']} mm in the {tv['frame']}"
        tables[f"Where the calibration holds: the task volume ({box}) against the whole joint space"] = (
            ["", "mean / mm", "predicted / mm"],
            _task_volume_rows(doc),
        )
    if "geometric_only" in doc:
        g = doc["geometric_only"]["after"]
        tables["Geometric model only (same measurements)"] = (
            ["", "mean / mm", "max / mm"],
            [["after, geometric only", f"{g['mean_mm']:.4f}", f"{g['max_mm']:.4f}"]],
        )
    return tables


def write_report(run: OnlineRun, doc: dict, out_dir: str | Path, images: dict[str, Path]) -> dict[str, str]:
    """Write ``results.json`` and ``report.html`` (embedding ``images``: caption → PNG) into ``out_dir``.

    Called by :func:`write_outputs`; again by ``aimmcal run`` once the run store has given the run
    its id (``doc["run_id"]``, named in the report's header). Returns ``{name: path}``.
    """
    from aimmcal.report.html import write_html_report

    d = Path(out_dir)
    ws = run.workshop
    atomic_write_text(d / "results.json", json.dumps(doc, indent=2) + "\n")
    report = write_html_report(
        d / "report.html",
        title=f"aimmcal on-line calibration — {ws.name}",
        results=doc,
        images=images,
        workshop_yaml=ws.text,
        tables=report_tables(doc),
        meta={
            "workshop": ws.name,
            "robot": ws.robot.name,
            **({"run": doc["run_id"]} if "run_id" in doc else {}),
            "date (UTC)": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
            "seed": doc["seed"],
            "status": "ok",
        },
    )
    return {"results (JSON)": str(d / "results.json"), "report (HTML)": str(report)}


def _budget_cell(v) -> str:
    """One cell of the report's error-budget table: a name, a list of names, the sources map
    (``name figure unit``; a source the twin does not apply yet is marked), or a number."""
    if isinstance(v, str):
        return v
    if isinstance(v, list):
        return ", ".join(str(x) for x in v)
    if isinstance(v, dict):

        def fig(f):
            return "/".join(f"{x:g}" for x in f) if isinstance(f, list) else (str(f) if isinstance(f, bool) else f"{f:g}")

        return "; ".join(
            f"{k} {fig(s['figure'])} {s['unit']}" + ("" if s.get("simulated", True) else " (not applied)") for k, s in v.items()
        )
    return f"{v:.4g}"


def submit_measured_figures(run: OnlineRun, staging: Path, figures: FigureWorkers, uncertainty=None) -> dict[str, Path]:
    """The figures of a real-cell run that need no truth, sent to ``figures`` (a FigureWorkers);
    returns ``{caption: path}`` in the report's order: the held-out measured errors per
    configuration and their histogram, the uncertainty map (``uncertainty``, optional), the designed
    plan's predicted curve, the workshop's top view."""
    from aimmcal.report.figures import plot_error_histogram
    from aimmcal.report.plots import plot_errors_per_pose

    before, after = (
        np.asarray(run.validation_before_mm, float),
        np.asarray(run.validation_after_mm, float),
    )
    images: dict[str, Path] = {}
    figures.submit(
        plot_errors_per_pose,
        before,
        {"after": after},
        staging / "errors_per_pose.png",
        title="Measured TCP error on held-out configurations before/after on-site calibration",
    )
    images["Held-out measured configurations: TCP errors before / after calibration (include the measurement error)"] = (
        staging / "errors_per_pose.png"
    )
    figures.submit(
        plot_error_histogram,
        before,
        after,
        None,
        staging / "error_histogram.png",
        title="Measured TCP error per held-out configuration",
    )
    images["Error histogram (held-out measured configurations)"] = staging / "error_histogram.png"
    submit_estimate_figures(run, staging, figures, images, uncertainty)
    return images


def write_measured_report(run: OnlineRun, doc: dict, staging: Path, images: dict[str, Path]) -> Path:
    """``report.html`` of a real-cell run: the held-out measured errors, parameters, stages, ``images``."""
    from aimmcal.report.html import write_html_report

    ws = run.workshop
    m = doc["measurements"]
    tables = {
        "Measured TCP errors on held-out configurations (no truth: they include the measurement error)": (
            ["", "mean / mm", "max / mm", "configurations"],
            [
                [
                    k,
                    f"{doc[k]['mean_mm']:.4f}",
                    f"{doc[k]['max_mm']:.4f}",
                    str(m["held_out"]),
                ]
                for k in ("before", "after")
            ],
        )
    }
    return write_html_report(
        staging / "report.html",
        title=f"aimmcal on-line calibration (real cell) — {ws.name}",
        results=doc,
        images=images,
        workshop_yaml=ws.text,
        tables=tables,
        meta={
            "workshop": ws.name,
            "robot": ws.robot.name,
            "cell": doc["cell"],
            **({"run": doc["run_id"]} if "run_id" in doc else {}),
            "date (UTC)": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
            "status": "ok",
        },
    )
