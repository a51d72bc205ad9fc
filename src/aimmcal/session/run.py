"""``aimmcal run`` as one call: the on-line calibration in the simulated workshop or against a cell.

:func:`run` takes a :class:`RunRequest` (what the command line says) and returns a
:class:`RunSession`; the command prints it. In order:

1. the path rule and the ``--out`` check, before any work (a user's files are never lost);
2. the workshop, and the devices: the digital twin in process (:mod:`aimmcal.session.simulated`,
   the one place of the session that builds the twin) or an OPC UA cell (:mod:`aimmcal.session.cell`);
3. the procedure (:func:`aimmcal.workflow.online.run_procedure`) and the plausibility gate;
4. the scores against the truth where one exists (the twin's, or a simulated cell's scorer); a real
   cell has none: held-out measured errors instead;
5. the optional uncertainty map, the results document, the ``--out`` folder (staged, published
   whole) and the store record (:func:`aimmcal.session.recording.publish_staged`), ``--json``.

A failure at any step (bad input, a bug, Ctrl-C) is recorded in the store with its cause and
propagates.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import AimmcalError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.result import Completed
from aimmcal.session.gate import plausibility_gate
from aimmcal.session.recording import open_store, publish_staged, read_workshop_text, record_failure, run_measurements

__all__ = ["RunRequest", "RunSession", "run"]

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class RunRequest:
    """What ``aimmcal run`` is asked to do (the options of ``aimmcal run --help``; None: the default).

    ``workshop``: the workshop file (None: the built-in one); ``cell``: an ``opc.tcp://`` URL to run
    against instead of the in-process twin; ``store``: record the run in the store at ``db_path``;
    ``record``: also write the device replies into ``OUT/devices/``; ``uncertainty_draws``: map the
    predicted TCP error, checked by this many Monte Carlo refits; ``transmission``: also try the
    per-joint transmission harmonics in the model selection (``ProcedureOptions.transmission``).
    """

    workshop: str | None = None
    out_dir: str = "aimmcal-run"
    json_path: str | None = None
    seed: int | None = None
    db_path: str | None = None
    store: bool = True
    record: bool = False
    errors: str | None = None
    weighting: str = "full"
    vce: bool = True
    plan: str | None = None
    budget: int | None = None
    visits: int | None = None
    target_mm: float | None = None
    uncertainty_draws: int | None = None
    orientation: bool = False
    transmission: bool = False
    allow_large_changes: bool = False
    force: bool = False
    cell: str | None = None


@dataclass(frozen=True, eq=False)
class RunSession(Completed):
    """What :func:`run` did: the procedure's ``run`` (an :class:`~aimmcal.workflow.online.OnlineRun`), its
    results ``document`` (``results.json``), the published ``out_dir`` and ``files`` (name → absolute path),
    the store's ``run_id`` and ``store_path`` (None without a store), the ``seed`` used, the plausibility
    ``verdict``; ``measured``: a real cell's run (held-out measured errors, no truth)."""

    run: object
    document: dict
    verdict: object
    out_dir: Path
    files: dict
    run_id: int | None
    store_path: Path | None
    seed: int
    measured: bool

    @property
    def message(self) -> str:
        return f"report: {self.out_dir / 'report.html'}"


def _quiet(message: str, fraction: float) -> None:
    pass


def errors_file(errors: str | None) -> str | None:
    """The file ``--errors`` names, or None (a profile name, or none)."""
    return errors if errors not in (None, "ideal", "paper-spec", "paper-max") else None


def check_run_paths(request: RunRequest) -> None:
    """The ``--out``/``--json`` checks of a run, before any work (the path rule,
    :func:`aimmcal.io.paths.check_paths`, is the caller's: the command line applies it to its arguments)."""
    from aimmcal.io.outdir import check_output_file, check_output_folder

    check_output_folder(request.out_dir, replace=True, force=request.force)  # never lose a user's files
    if request.json_path:
        check_output_file(request.json_path)


def procedure_options(ws, request: RunRequest, *, measured: bool):
    """The procedure's options: the request's, else the workshop's ``procedure:`` section; a real cell's
    run holds out :data:`aimmcal.cell.measured.VALIDATION_FRACTION` of the measurements."""
    from aimmcal.workflow import online

    plan = request.plan or ws.plan
    budget = ws.plan_budget if request.budget is None else request.budget
    target_mm = ws.measurement_target_mm if request.target_mm is None else request.target_mm
    if plan == "all" and (budget is not None or target_mm is not None):
        raise AimmcalError("--budget and --target-mm need --plan designed")
    opts = online.ProcedureOptions(
        weighting=request.weighting,
        vce=request.vce,
        orientation=request.orientation,
        transmission=request.transmission,
        plan=plan,
        budget=budget,
        measurement_target_mm=target_mm,
        visits=request.visits,
    )
    if measured:
        from aimmcal.cell.measured import VALIDATION_FRACTION

        opts = dataclasses.replace(opts, validation_fraction=VALIDATION_FRACTION)
    return opts


def _procedure(ws, devices, seed: int, opts, figures, progress: Progress):
    """The on-line procedure on ``devices``; the figure workers start once the IR cameras are calibrated
    (that stage keeps both CPUs busy), ready with matplotlib when the figures are due."""
    from aimmcal.workflow import online

    def on_stage(s) -> None:
        if s.name == "camera exterior calibration":
            figures.start()

    return online.run_procedure(ws, devices, np.random.default_rng([seed, 0]), options=opts, progress=progress, on_stage=on_stage)


def uncertainty(run, draws: int | None, seed: int, progress: Progress):
    """The uncertainty map of ``run`` checked by ``draws`` Monte Carlo refits, or None without ``draws``."""
    if draws is None:
        return None
    from aimmcal.uncertainty_map import uncertainty_map

    mapping = f"uncertainty map: {draws} Monte Carlo refits"
    progress(mapping, 0.0)
    arm_sigma = run.options.arm_repeatability_urad * 1e-6 * np.sqrt(run.variance.components.get("arm", 1.0))
    umap = uncertainty_map(
        run.result, run.data, run.task_q, np.random.default_rng([seed, 6]), joint_sigma_rad=arm_sigma, draws=draws
    )
    progress(mapping, 1.0)
    return umap


def _scored_outputs(run, scores, verdict, umap, *, devices, request: RunRequest, seed: int, store, figures, progress):
    """The folder of a run with a truth (results document, report, figures, robot files, CSVs, the
    device recording with ``record``), published and recorded; ``--json``. Returns (doc, run id, files)."""
    from aimmcal.report import outputs

    progress("outputs: report, figures, robot files, CSVs", 0.0)
    doc = outputs.results_document(run, scores, seed=seed)
    if umap is not None:
        doc["uncertainty_map"] = umap.to_dict()
    doc["plausibility"] = verdict.to_dict()

    def write(staging: Path):
        files, images = outputs.write_outputs(run, scores, doc, staging, uncertainty=umap, figures=figures)
        if request.record:
            from aimmcal.workflow.recorded import write_device_files

            files.update(write_device_files(devices, run.ir_cameras, staging / "devices"))
        return files, images

    out = Path(request.out_dir)
    run_id, files = publish_staged(
        out,
        doc,
        write=write,
        rewrite=lambda staging, d, images: outputs.write_report(run, d, staging, images),
        store=store,
        record={"workshop_yaml": run.workshop.text, "seed": seed, "measurements": run_measurements(run)},
        force=request.force,
        on_error=lambda: figures.close(cancel=True),  # first: a worker still drawing would write into the removed folder
    )
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2) + "\n")
    progress(f"outputs: written to {out}", 1.0)
    return doc, run_id, files


def _load(request: RunRequest):
    """The workshop and, for the twin, its simulation (None against a cell: the cell has the devices and,
    a simulated one, the truth)."""
    if request.cell:
        from aimmcal.session import cell

        return cell.load(request), None
    from aimmcal.session import simulated

    return simulated.load(request)


def _open_devices(request: RunRequest, ws, sim, seed: int, stack: contextlib.ExitStack, progress: Progress):
    """The devices (the twin, or a connection to the cell), the seed and whether it is a real cell."""
    if request.cell:
        from aimmcal.session import cell

        return cell.open_cell(request, ws, seed, stack, progress)
    from aimmcal.session import simulated

    return simulated.twin(ws, sim, seed), seed, False


def _score(request: RunRequest, run, devices, seed: int, progress: Progress):
    scoring = "scoring: the held-out task poses against the twin's truth"
    progress(scoring, 0.0)
    if request.cell:
        scores = devices.score(run)
    else:
        from aimmcal.session import simulated

        scores = simulated.score_run(run, devices, seed)
    progress(scoring, 1.0)
    return scores


def run(request: RunRequest, *, progress: Progress | None = None, warn: Callable[[str], None] | None = None) -> RunSession:
    """Run ``aimmcal run`` (module docs); ``progress(message, fraction)`` sees every stage, ``warn`` every
    plausibility warning (default: stderr)."""
    from aimmcal.io.text import MAX_YAML_BYTES
    from aimmcal.report.background import FigureWorkers

    progress = progress or _quiet
    check_run_paths(request)
    seed = 0 if request.seed is None else request.seed
    raw_text = read_workshop_text(request.workshop, MAX_YAML_BYTES)
    store = open_store(request.db_path, enabled=request.store)
    figures = FigureWorkers(start=False)
    ws_text = raw_text
    try:
        ws, sim = _load(request)
        ws_text = ws.text
        with contextlib.ExitStack() as stack:
            devices, seed, measured = _open_devices(request, ws, sim, seed, stack, progress)
            opts = procedure_options(ws, request, measured=measured)
            res = _procedure(ws, devices.devices(), seed, opts, figures, progress)
            # the gate is the session's, not the procedure's (a library caller judges the fit itself)
            verdict = plausibility_gate(
                res.result, res.data, res.validation, allow_large_changes=request.allow_large_changes, source=ws.source, warn=warn
            )
            scores = None if measured else _score(request, res, devices, seed, progress)
            umap = uncertainty(res, request.uncertainty_draws, seed, progress)
            common = {"request": request, "seed": seed, "store": store, "figures": figures, "progress": progress}
            if measured:
                from aimmcal.session import cell

                doc, run_id, files = cell.measured_outputs(res, devices, verdict, umap, **common)
            else:
                doc, run_id, files = _scored_outputs(res, scores, verdict, umap, devices=devices, **common)
    except BaseException as exc:  # any failure, bad input or bug or Ctrl-C, is recorded with its cause
        record_failure(store, ws_text or raw_text or f"(unreadable workshop {request.workshop})", seed, exc)
        raise
    finally:
        figures.close(cancel=True)
        if store is not None:
            store.close()
    return RunSession(
        run=res,
        document=doc,
        verdict=verdict,
        out_dir=Path(request.out_dir),
        files=files,
        run_id=run_id,
        store_path=None if store is None else store.path,
        seed=seed,
        measured=measured,
    )
