"""``aimmcal study`` as one call: many simulated calibrations, their results document, the ``--out``
files (all, or none), ``--json`` and the store record (docs/study.md).

:func:`study` reads the study (a file or a preset; an on-line preset writes its workshop files into
``--out``, else into a folder that lives as long as the study), expands its runs, runs them
(:func:`aimmcal.study.run_study`) and writes the results. A failure is recorded in the store with its
cause and propagates.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.session.recording import open_store, record_failure

__all__ = ["StudyRequest", "StudySession", "study"]

#: The files ``--out`` receives besides the plots.
STUDY_FILES = ("results.json", "runs.csv", "study.yaml")


@dataclass(frozen=True)
class StudyRequest:
    """What ``aimmcal study`` is asked to do: a ``study_file`` or a ``preset`` (exactly one), at most
    ``runs`` runs, the engine (``workers``, ``scheduler``, ``start_method``), the study ``seed``
    (None: the study's), the outputs and the store."""

    study_file: str | None = None
    preset: str | None = None
    runs: int | None = None
    workers: int | None = None
    scheduler: str | None = None
    start_method: str | None = None
    seed: int | None = None
    json_path: str | None = None
    out_dir: str | None = None
    db_path: str | None = None
    store: bool = True


@dataclass(frozen=True, eq=False)
class StudySession(Result):
    """What :func:`study` did: the ``spec``, the engine's ``outcome`` (:class:`aimmcal.study.StudyOutcome`),
    the results ``document``, the ``files`` written into ``--out`` (name → path), the store's ``run_id``
    and ``store_path`` (None without a store)."""

    spec: object
    outcome: object
    document: dict
    files: dict
    run_id: int | None
    store_path: Path | None

    @property
    def online(self) -> bool:
        """An on-line study (``aimmcal run`` over workshop layouts), not the paper experiment's."""
        return getattr(self.spec, "experiment", "paper") == "online"

    @property
    def success(self) -> bool:
        return True  # a study whose runs fail reports them in the document; a session that fails raises

    @property
    def status(self) -> str:
        return "ok"

    @property
    def message(self) -> str:
        return f"{self.document['n_runs']} runs, {len(self.document['failed'])} failed"


def _check(request: StudyRequest) -> None:
    """A file or a preset, and the ``--out``/``--json`` checks (the path rule is the caller's)."""
    from aimmcal.io.outdir import check_outputs

    if (request.study_file is None) == (request.preset is None):
        raise DataError("give either a study file or --preset NAME (not both)", source="study")
    check_outputs(request.out_dir, request.json_path)


def _spec(request: StudyRequest, stack: contextlib.ExitStack):
    import dataclasses
    import tempfile

    from aimmcal.study import PRESETS, load_study, preset

    if request.preset is not None:
        folder = None
        if PRESETS.get(request.preset, {}).get("experiment") == "online":
            # its workshop files go into --out (else into a folder that lives as long as the study)
            folder = request.out_dir or stack.enter_context(tempfile.TemporaryDirectory(prefix="aimmcal-study-"))
        spec = preset(request.preset, folder=folder)
    else:
        spec = load_study(request.study_file)
    return spec if request.seed is None else dataclasses.replace(spec, seed=request.seed)


def write_study_files(spec, outcome, doc: dict, text: str, folder: str) -> dict[str, str]:
    """``results.json`` (``text``), ``runs.csv``, ``study.yaml`` and the summary plots into ``folder``:
    every file, or none. Returns ``{name: path}``."""
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.outdir import files_into
    from aimmcal.report.study_plots import plot_layouts, plot_study
    from aimmcal.study import runs_csv

    online = getattr(spec, "experiment", "paper") == "online"
    d = Path(folder)
    files = {"results": str(d / "results.json"), "runs": str(d / "runs.csv"), "study": str(d / "study.yaml")}
    axes = [] if online else [a for a in ("noise_mm", "poses") if len(spec.axis_values(a)) > 1] or ["noise_mm"]
    title = f"Study {spec.name}: {len(outcome.runs)} runs"
    with files_into(d) as stage:
        atomic_write_text(stage / "results.json", text)
        atomic_write_text(stage / "runs.csv", runs_csv(outcome.runs))
        atomic_write_text(stage / "study.yaml", spec.text)
        if online:
            plot_layouts(doc["runs"], stage / "error_per_layout.png", title=title)
            files["error_per_layout"] = str(d / "error_per_layout.png")
        for a in axes:
            name = "error_vs_noise.png" if a == "noise_mm" else "error_vs_poses.png"
            plot_study(doc["runs"], a, stage / name, title=title)
            files[name.removesuffix(".png")] = str(d / name)
    return files


def study_measurements(outcome, *, online: bool) -> dict[str, np.ndarray]:
    """The arrays of a study the store keeps: per run its index, seed and headline errors (NaN: failed)."""

    def column(key: str) -> np.ndarray:
        return np.array([np.nan if r.values[key] is None else r.values[key] for r in outcome.runs], dtype=float)

    return {
        "index": np.array([r.index for r in outcome.runs], dtype=np.int64),
        "seed": np.array([r.seed for r in outcome.runs], dtype=np.int64),
        "before_mean_mm": column("before_mean_mm"),
        "after_mean_mm": column("after_mean_mm"),
        "predicted_mean_mm": column("predicted_after_mean_mm" if online else "predicted_mean_mm"),
    }


def _workers_text(outcome) -> str:
    return f"{outcome.workers} worker{'s' if outcome.workers != 1 else ''}"


def _run_and_write(spec, run_specs, request: StudyRequest, store, *, progress):
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.study import run_study, study_document

    with progress(len(run_specs)) as advance:
        outcome = run_study(
            run_specs, workers=request.workers, scheduler=request.scheduler, progress=advance, start_method=request.start_method
        )
    doc = study_document(spec, outcome, preset=request.preset)
    text = json.dumps(doc, indent=2, allow_nan=True) + "\n"
    files = write_study_files(spec, outcome, doc, text, request.out_dir) if request.out_dir else {}
    if request.json_path:
        atomic_write_text(request.json_path, text)
    run_id = None
    if store is not None:
        run_id = store.record_run(
            workshop_yaml=spec.text,
            seed=spec.seed,
            measurements=study_measurements(outcome, online=getattr(spec, "experiment", "paper") == "online"),
            results=doc,
            outputs={k: str(Path(v).resolve()) for k, v in files.items()},
            message=f"study {spec.name}: {len(outcome.runs)} runs, {outcome.engine}, {_workers_text(outcome)}",
        )
    return outcome, doc, files, run_id


def _no_progress(total: int):
    return contextlib.nullcontext(None)


def study(
    request: StudyRequest,
    *,
    progress: Callable[[int], contextlib.AbstractContextManager] | None = None,
    on_start: Callable[[str], None] | None = None,
) -> StudySession:
    """Run ``aimmcal study`` (module docs). ``progress(total)``: a context manager giving the engine's
    ``advance(done, total)`` callback (or None) while the runs run; ``on_start(line)``: told the study's
    name, run count, seed and engine before they start."""
    from aimmcal.study import expand
    from aimmcal.study.engine import engine_for

    _check(request)
    with contextlib.ExitStack() as stack:
        spec = _spec(request, stack)
        run_specs = expand(spec, request.runs)
        if on_start is not None:
            engine = engine_for(request.workers, request.scheduler)
            on_start(f"study {spec.name}: {len(run_specs)} runs, seed {spec.seed}, engine {engine}")
        store = open_store(request.db_path, enabled=request.store)
        try:
            outcome, doc, files, run_id = _run_and_write(spec, run_specs, request, store, progress=progress or _no_progress)
        except BaseException as exc:
            record_failure(store, spec.text, spec.seed, exc)
            raise
        finally:
            if store is not None:
                store.close()
    return StudySession(
        spec=spec, outcome=outcome, document=doc, files=files, run_id=run_id, store_path=None if store is None else store.path
    )
