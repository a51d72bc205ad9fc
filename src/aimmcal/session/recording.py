"""Where a session's results go: the run store (a record of every run, failed ones too) and the
``--out`` folder (staged beside it, published whole, or nothing).

:func:`publish_staged` is the one sequence of ``aimmcal run`` (simulated, or against a cell): write
every file into a staging folder, record the run in the store, and inside the store's transaction
put the run's id into the results and publish the folder — a folder that cannot be published leaves
no record, a failure removes the staging folder. :func:`record_failure` records a failed session.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from aimmcal.errors import AimmcalError
from aimmcal.io import outdir
from aimmcal.io.atomic import with_path
from aimmcal.io.store import RunStore

__all__ = ["open_store", "publish_staged", "read_workshop_text", "record_failure", "run_measurements"]


def open_store(db_path: str | os.PathLike[str] | None, *, enabled: bool = True) -> RunStore | None:
    """The run store at ``db_path`` (default: :func:`aimmcal.io.store.default_db_path`), or None when not ``enabled``."""
    return RunStore(db_path) if enabled else None


def record_failure(store: RunStore | None, text: str, seed: int | None, exc: BaseException) -> None:
    """Record the failed session ``exc`` (any failure: bad input, a bug, Ctrl-C) with its cause."""
    if store is not None:
        store.record_failure(text, seed, "interrupted by the user" if isinstance(exc, KeyboardInterrupt) else exc)


def read_workshop_text(path: str | os.PathLike[str] | None, max_bytes: int) -> str:
    """The text of the workshop file ``path`` as read before any check (for the failure record), or ``""``."""
    if path and Path(path).is_file() and Path(path).stat().st_size <= max_bytes:
        return Path(path).read_text(encoding="utf-8", errors="replace")
    return ""


def run_measurements(run) -> dict[str, np.ndarray]:
    """The arrays of an on-line run the store keeps: the calibration measurements and the task poses."""
    return {"q_rad": run.data.q, "p_world_mm": run.data.p_world, "sigma_mm": run.data.sigma_mm, "task_q_rad": run.task_q}


def _final_paths(files: Mapping[str, str], staging: Path, out: Path) -> dict[str, str]:
    """``files`` (in ``staging``) at their published place in ``out`` (absolute)."""
    outside = [v for v in files.values() if not Path(v).resolve().is_relative_to(staging.resolve())]
    if outside:
        raise AimmcalError(f"{out}: refusing output paths outside the folder: {outside}")
    return {k: str(out.resolve() / Path(v).relative_to(staging)) for k, v in files.items()}


def publish_staged(
    out: Path,
    doc: dict,
    *,
    write: Callable[[Path], tuple[dict[str, str], dict[str, Path]]],
    rewrite: Callable[[Path, dict, dict[str, Path]], None],
    store: RunStore | None,
    record: Mapping,
    force: bool = False,
    on_error: Callable[[], None] = lambda: None,
) -> tuple[int | None, dict[str, str]]:
    """Write a run's folder ``out`` through a staging folder and record it (module docs).

    ``write(staging)`` writes every file and returns ``({name: path}, {figure caption: path})``;
    ``rewrite(staging, doc, images)`` writes again what names the run once ``doc["run_id"]`` is set;
    ``record``: the keyword arguments of :meth:`~aimmcal.io.store.RunStore.record_run` besides
    ``results``, ``outputs``, ``status`` and ``before_commit``. ``on_error`` runs first on a failure
    (e.g. stop the figure workers that write into the staging folder). Returns ``(run id or None,
    {name: published path})``.
    """
    staging = outdir.stage_folder(out)
    try:
        files, images = write(staging)
        final = _final_paths(files, staging, out)

        def finish(new_id: int | None) -> None:
            if new_id is not None:
                doc["run_id"] = new_id
                rewrite(staging, doc, images)
            outdir.publish(staging, out, force=force)

        if store is None:
            finish(None)
            return None, final
        run_id = store.record_run(**record, results=doc, outputs=final, status="ok", before_commit=finish)
        return run_id, final
    except BaseException as exc:
        on_error()
        shutil.rmtree(staging, ignore_errors=True)
        raise with_path(exc, out) from exc.__cause__  # a full disk names --out
