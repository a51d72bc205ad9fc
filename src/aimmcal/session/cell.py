"""The cell's wing of the session: ``aimmcal run --cell URL`` (docs/cell.md).

The devices and (a simulated cell's) truth are the cell's: nothing of :mod:`aimmcal.simulation` is
imported here. A simulated cell scores the run itself (``Simulation.Score``); a real cell has no
truth, and the run's folder holds the held-out measured errors instead
(:mod:`aimmcal.cell.measured`), the robot files, the report and the device recording.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from aimmcal.errors import AimmcalError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.session.recording import publish_staged, run_measurements

__all__ = ["load", "measured_outputs", "open_cell"]


def load(request):
    """The workshop of a run against a cell (its errors are the server's)."""
    from aimmcal.workflow.workshop import load_workshop

    if request.errors is not None:
        raise AimmcalError("--errors: the simulated cell's errors are the server's (aimmcal cell serve --errors)")
    return load_workshop(request.workshop)


def open_cell(request, ws, seed: int, stack: contextlib.ExitStack, progress):
    """Connect to the cell (closed with ``stack``); return ``(connection, seed, real cell?)``: without
    ``--seed``, a simulated cell's seed (``serve --seed K`` + ``run --cell`` = ``run --seed K``)."""
    from aimmcal.cell.client import cli_connection

    conn = stack.enter_context(cli_connection(request.cell, ws, progress))
    if request.seed is None and conn.simulation_seed is not None:
        seed = conn.simulation_seed
    return conn, seed, not conn.simulated  # no Simulation object: held-out measured errors instead of true ones


def measured_outputs(run, conn, verdict, uncertainty, *, request, seed: int, store, figures, progress):
    """The folder of a real cell's run (module docs), published and recorded; ``--json``. Returns
    ``(results document, run id, files)``."""
    from aimmcal.cell import measured
    from aimmcal.report import outputs
    from aimmcal.workflow.recorded import write_device_files

    progress("outputs: report, figures, robot files, results, device recording", 0.0)
    doc = measured.measured_results_document(run, seed=seed, cell=request.cell, plausibility=verdict.to_dict())
    if uncertainty is not None:
        doc["uncertainty_map"] = uncertainty.to_dict()

    def write(staging: Path):
        images = outputs.submit_measured_figures(run, staging, figures, uncertainty)
        files = measured.write_measured_outputs(run, staging)
        files.update(write_device_files(conn, run.ir_cameras, staging / "devices"))
        files["results"] = str(staging / "results.json")
        atomic_write_text(staging / "results.json", json.dumps(doc, indent=2) + "\n")
        figures.wait()  # the report embeds them
        files.update({k: str(v) for k, v in images.items()})
        files["report (HTML)"] = str(outputs.write_measured_report(run, doc, staging, images))
        return files, images

    def rewrite(staging: Path, d: dict, images) -> None:
        atomic_write_text(staging / "results.json", json.dumps(d, indent=2) + "\n")
        outputs.write_measured_report(run, d, staging, images)

    out = Path(request.out_dir)
    run_id, files = publish_staged(
        out,
        doc,
        write=write,
        rewrite=rewrite,
        store=store,
        record={"workshop_yaml": run.workshop.text, "seed": seed, "measurements": run_measurements(run)},
        force=request.force,
        on_error=lambda: figures.close(cancel=True),  # first: a worker still drawing would write into the removed folder
    )
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2) + "\n")
    progress(f"outputs: written to {out}", 1.0)
    return doc, run_id, files
