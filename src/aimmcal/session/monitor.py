"""The ``aimmcal monitor`` session: check the request, run a simulated shift or a recorded check file,
write its outputs (folder, JSON, check file, run database) and say what came out.

:func:`monitor_session` is everything :func:`aimmcal.cli.cmd_monitor.monitor_command` does after
parsing its arguments and checking their paths (the CLI does that too, the path rule of docs/safety.md wants it in
the callback); it returns a :class:`MonitorSession` whose :meth:`MonitorSession.lines` the CLI
prints.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from aimmcal.errors import AimmcalError
from aimmcal.io.text import MAX_YAML_BYTES
from aimmcal.result import Result
from aimmcal.workflow.monitor import MonitorOptions


@dataclass(frozen=True)
class MonitorRequest:
    """What ``aimmcal monitor`` was asked (the CLI's options; ``drift_K`` None: the default 8.7 K)."""

    workshop: str | None = None
    hours: float = 8.0
    checks_per_hour: int = 4
    per_check: int = 5
    drift: str = "none"
    onset_h: float | None = None
    drift_K: float | None = None
    seed: int = 0
    checks_path: str | None = None
    robot: str | None = None
    repeatability_urad: float = 10.0
    prior_mm: float = 0.05
    prior_urad: float = 20.0
    plan: str = "all"
    budget: int | None = None
    remeasure_every: int = 1
    record_path: str | None = None
    json_path: str | None = None
    out_dir: str | None = None
    db_path: str | None = None
    no_db: bool = False
    force: bool = False

    def validate(self) -> None:
        """Raise :class:`~aimmcal.errors.AimmcalError` for options that do not go together."""
        if self.checks_path and not self.robot:
            raise AimmcalError("--checks needs --robot (the calibrated robot file the checks are tested against)")
        if self.robot and not self.checks_path:
            raise AimmcalError("--robot goes with --checks (a simulated shift calibrates its own robot)")
        simulated_only = (
            self.drift != "none",
            self.onset_h is not None,
            self.drift_K is not None,
            bool(self.record_path),
            self.plan != "all",
            self.budget is not None,
            self.remeasure_every != 1,
        )
        if self.checks_path and any(simulated_only):
            raise AimmcalError(
                "--drift, --onset-h, --drift-k, --plan, --budget, --remeasure-every and --record-checks are for a simulated shift, "
                "not with --checks"
            )
        if self.budget is not None and self.plan != "designed":
            raise AimmcalError("--budget needs --plan designed")
        if self.onset_h is not None and self.onset_h >= self.hours:  # before the calibration of the shift, not after it
            raise AimmcalError(f"--onset-h: must be in [0, {self.hours:g}) hours of the shift (--hours), got {self.onset_h:g}")


@dataclass(frozen=True, eq=False)
class MonitorSession(Result):
    """What a monitor session produced: the results document, the files written."""

    doc: dict
    files: dict = field(default_factory=dict)
    out_dir: str | None = None

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "alarm" if self.doc["alarms_h"] else "no_alarm"

    @property
    def message(self) -> str:
        return self.lines()[0]

    def lines(self) -> list[str]:
        """The lines the CLI prints."""
        doc = self.doc
        first = doc["first_alarm_h"]
        out = [
            f"{doc['checks']} checks, {len(doc['alarms_h'])} alarm(s)"
            + (f", first at {first:.2f} h" if first is not None else "")
            + f" (stated false-alarm rate {100 * doc['drift_test']['false_alarm_rate']:.2f} % of checks)"
        ]
        if doc.get("tracking"):
            tr, dr = doc["tracking"], doc["drift"]
            out.append(
                f"drift {dr['kind']}"
                + (f" from {dr['onset_h']:.2f} h, {dr['magnitude_mm']:.3f} mm at the TCP" if dr["onset_h"] is not None else "")
                + (f", 2x the calibration's error at {dr['effect_2x_h']:.2f} h" if dr.get("effect_2x_h") is not None else "")
                + f"; task-pose error with the update {tr['with_update_mean_mm']:.4f} mm, without "
                f"{tr['without_update_mean_mm']:.4f} mm; recursive vs batch "
                f"{doc['recursive_vs_batch_max_mm']:.2e} mm"
            )
        if self.out_dir:
            out.append(f"plots and results in {self.out_dir}")
        return out


def _check_outputs(req: MonitorRequest) -> None:
    from aimmcal.io.outdir import check_output_file, check_output_folder
    from aimmcal.io.paths import check_paths

    check_paths(
        inputs=[req.workshop, req.checks_path, req.robot],
        replaced_folders=[req.out_dir],
        outputs=[req.json_path, req.record_path],
        db=req.db_path,
        no_db=req.no_db,
        force=req.force,
    )
    if req.out_dir:
        check_output_folder(req.out_dir, replace=True, force=req.force)
    for f in (req.json_path, req.record_path):
        if f:
            check_output_file(f)


def _raw_workshop(path: str | None) -> str:
    if path and Path(path).is_file() and Path(path).stat().st_size <= MAX_YAML_BYTES:
        return Path(path).read_text(encoding="utf-8", errors="replace")
    return ""


def monitor_session(req: MonitorRequest, *, progress: Callable | None = None) -> MonitorSession:
    """Run the session of ``req`` (see module docs); ``progress`` a context manager factory yielding a
    ``(text, fraction)`` callback (the CLI's progress bar; None: silent)."""
    from aimmcal.io.store import RunStore

    req.validate()
    _check_outputs(req)
    options = MonitorOptions(per_check=req.per_check, remeasure_every=req.remeasure_every)
    raw = _raw_workshop(req.workshop)
    label = raw or f"(monitor {req.checks_path or req.workshop or 'built-in'})"
    seed = None if req.checks_path else req.seed
    store = None if req.no_db else RunStore(req.db_path)
    try:
        if req.checks_path:
            doc, plots, measurements, final = recorded(req, options)
        else:
            doc, plots, measurements, shift = simulated(req, options, progress)
            final = shift.monitor.state.model
            if req.record_path:
                from aimmcal.io.checks import write_checks

                write_checks(req.record_path, shift.check_rows, shift.run.result.model)
        files = write_folder(req, doc, plots, final) if req.out_dir else {}
        if req.json_path:
            from aimmcal.io.atomic import atomic_write_text

            atomic_write_text(req.json_path, json.dumps(doc, indent=2) + "\n")
        if store is not None:
            store.record_run(workshop_yaml=label, seed=seed, measurements=measurements, results=doc, outputs=files)
    except BaseException as exc:
        if store is not None:
            store.record_failure(label, seed, "interrupted by the user" if isinstance(exc, KeyboardInterrupt) else exc)
        raise
    finally:
        if store is not None:
            store.close()
    return MonitorSession(doc, files, req.out_dir)


def write_folder(req: MonitorRequest, doc: dict, plots: dict, final) -> dict:
    """Write the monitored robot, the plots and results.json into ``--out`` (staged, then published)."""
    import matplotlib

    from aimmcal.io.atomic import atomic_write_text, with_path
    from aimmcal.io.outdir import publish, stage_folder
    from aimmcal.io.robot_file import save_robot

    matplotlib.use("Agg")
    out = Path(req.out_dir)
    staging = stage_folder(out)
    files = {}
    try:
        save_robot(
            final,
            staging / "monitored_robot.yaml",
            description="the model at the end of the monitoring (aimmcal monitor, docs/monitor.md)",
        )
        files["monitored_robot.yaml"] = str(out.resolve() / "monitored_robot.yaml")
        for name, draw in plots.items():
            draw(staging / name)
            files[name] = str(out.resolve() / name)
        atomic_write_text(staging / "results.json", json.dumps(doc, indent=2) + "\n")
        files["results.json"] = str(out.resolve() / "results.json")
        publish(staging, out, force=req.force)
    except BaseException as exc:
        shutil.rmtree(staging, ignore_errors=True)
        raise with_path(exc, out) from exc.__cause__  # a full disk names --out
    return files


def simulated(req: MonitorRequest, options: MonitorOptions, progress: Callable | None = None):
    """The simulated shift of ``req``: (document, plots, measurements for the database, the shift)."""
    import contextlib

    from aimmcal.report.monitor import plot_checks, plot_tracking
    from aimmcal.simulation.shift import DRIFT_K, shift_document, simulate_shift
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.online import ProcedureOptions

    ws, sim = load_workshop_and_simulation(req.workshop)
    if sim is None:
        raise AimmcalError(f"{ws.source}: no 'simulation.truth': a simulated shift needs a truth (or give --checks)")
    with progress() if progress else contextlib.nullcontext() as callback:
        s = simulate_shift(
            ws,
            sim,
            req.seed,
            hours=req.hours,
            checks_per_hour=req.checks_per_hour,
            drift=req.drift,
            onset_h=req.onset_h,
            drift_K=DRIFT_K if req.drift_K is None else req.drift_K,
            options=options,
            procedure=ProcedureOptions(plan=req.plan, budget=req.budget),
            progress=callback,
        )
    doc = shift_document(s, seed=req.seed)
    mon = s.monitor
    plots = {
        "monitor_checks.png": lambda p: plot_checks(mon, p, onset_h=s.hall.onset_h),
        "monitor_tracking.png": lambda p: plot_tracking(
            mon.time_h, s.with_update_mm, s.without_update_mm, p, alarms_h=mon.alarms_h, onset_h=s.hall.onset_h
        ),
    }
    meas = {
        "time_h": mon.time_h,
        "thermal_score": mon.thermal_score,
        "with_update_mm": s.with_update_mm,
        "without_update_mm": s.without_update_mm,
    }
    return doc, plots, meas, s


def recorded(req: MonitorRequest, options: MonitorOptions):
    """A recorded check file against ``--robot``: (document, plots, measurements, the final model)."""
    from aimmcal.io.checks import read_checks
    from aimmcal.io.robot_file import load_robot
    from aimmcal.report.monitor import plot_checks
    from aimmcal.workflow.monitor import monitor_document, monitor_recorded

    model = load_robot(req.robot)
    checks = read_checks(req.checks_path, model)
    mon = monitor_recorded(
        model,
        checks,
        joint_sigma_rad=req.repeatability_urad * 1e-6,
        sigma_mm=req.prior_mm,
        sigma_rad=req.prior_urad * 1e-6,
        options=options,
    )
    doc = monitor_document(
        mon,
        extra={
            "checks_file": str(req.checks_path),
            "robot": model.name,
            "prior": {"sigma_mm": req.prior_mm, "sigma_urad": req.prior_urad},
            "repeatability_urad": req.repeatability_urad,
        },
    )
    plots = {"monitor_checks.png": lambda p: plot_checks(mon, p)}
    return doc, plots, {"time_h": mon.time_h, "thermal_score": mon.thermal_score}, mon.state.model
