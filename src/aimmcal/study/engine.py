"""Engines that execute a study's runs: in this process, on a local Dask cluster, or on an existing one.

=============  ==========================================================================
``engine``     where the runs execute
=============  ==========================================================================
in-process     ``workers=1`` and no scheduler: a loop in this process, no Dask involved.
local          ``workers=N > 1`` (default: the CPUs this process may use): a
               ``distributed.LocalCluster`` of N worker *processes* with one thread each,
               on 127.0.0.1 (every port, the HTTP one too, chosen free), started here and closed when the study ends.
               Workers are forked by default on Linux (``start_method="fork"``): they
               start with aimmcal already imported, in ~0.2 s instead of the ~1.5–3 s of
               ``"spawn"`` (a fresh interpreter importing numpy, scipy, distributed and
               aimmcal), which is the difference between a gain and a loss for a study of
               a few seconds. Dask supports both; pass ``"spawn"`` if the calling process
               holds threads or libraries that do not survive a fork.
dask           ``scheduler="tcp://HOST:PORT"``: an existing Dask distributed cluster
               (``dask scheduler`` + ``dask worker``); its workers must be able to
               ``import aimmcal`` (same version: functions travel by reference).
=============  ==========================================================================

Every engine calls :func:`aimmcal.study.task.run_one` on the same
:class:`~aimmcal.study.grid.RunSpec` (or :class:`~aimmcal.study.online.OnlineRunSpec`) values;
each run fixes BLAS to one thread itself (and the
local cluster's workers also start with ``OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1`` and
``AIMMCAL_CPUS=1``),
so a run's result is the same bits whatever the engine. Results come back as they finish
(``distributed.as_completed``, reported through ``progress``) and are returned sorted by index.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.study.grid import RunSpec
from aimmcal.study.task import RunResult, run_one

__all__ = [
    "DEFAULT_START_METHOD",
    "ENGINES",
    "START_METHODS",
    "WORKER_ENV",
    "StudyOutcome",
    "default_workers",
    "engine_for",
    "run_study",
]

#: The values of :attr:`StudyOutcome.engine`.
ENGINES = ("in-process", "local", "dask")

#: Environment of the local cluster's worker processes: one BLAS/OpenMP thread each, and no threads
#: of aimmcal's own pipelines (``aimmcal._threads.cpu_count``): the workers already fill the CPUs.
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "AIMMCAL_CPUS": "1"}

#: How the local cluster starts its workers (see module docs): fork where the platform has it safely.
DEFAULT_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"

#: The accepted values of ``start_method``.
START_METHODS = ("fork", "spawn")

#: Seconds to wait for an existing scheduler to answer.
CONNECT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class StudyOutcome(Result):
    """The runs of a study (sorted by index) and how they were executed.

    A failed run is an entry, not a failed study: ``success`` is True when every run succeeded,
    ``status`` ``"ok"`` or ``"failed_runs"``, ``message`` counts them.

    ``wall_seconds`` = ``startup_seconds`` (cluster start or connection, workers importing
    aimmcal) + ``compute_seconds`` (first run submitted to last result) + closing.
    ``workers`` is the number of worker threads that ran the study (1 in-process).
    """

    runs: tuple[RunResult, ...]
    engine: str
    workers: int
    scheduler: str | None
    wall_seconds: float
    startup_seconds: float
    compute_seconds: float

    @property
    def success(self) -> bool:
        return all(r.success for r in self.runs)

    @property
    def status(self) -> str:
        return "ok" if self.success else "failed_runs"

    @property
    def message(self) -> str:
        return f"{sum(r.success for r in self.runs)} of {len(self.runs)} runs succeeded"


def default_workers() -> int:
    """The CPUs this process may run on (the local cluster's default size)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def engine_for(workers: int | None, scheduler: str | None) -> str:
    """The engine :func:`run_study` chooses for these arguments (one of :data:`ENGINES`)."""
    if scheduler is not None:
        return "dask"
    return "in-process" if (default_workers() if workers is None else workers) == 1 else "local"


def _warm() -> bool:
    """Import what a run needs (on a worker, before the clock of the computation starts)."""
    import aimmcal.experiments.paper  # noqa: F401
    import aimmcal.study.online_task  # noqa: F401
    import aimmcal.workflow.online  # noqa: F401

    return True


def _in_process(runs: Sequence[RunSpec], progress: Callable[[int, int], None] | None) -> list[RunResult]:
    out = []
    for r in runs:
        out.append(run_one(r))
        if progress:
            progress(len(out), len(runs))
    return out


def _on_client(client, runs: Sequence[RunSpec], progress: Callable[[int, int], None] | None) -> list[RunResult]:
    from distributed import as_completed

    futures = client.map(run_one, list(runs), pure=False)
    out = []
    try:
        for fut in as_completed(futures):
            out.append(fut.result())  # a bug in a run is raised here, with the worker's traceback
            if progress:
                progress(len(out), len(runs))
    except BaseException:
        client.cancel(futures)
        raise
    return out


def _connect(address: str):
    from distributed import Client

    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise DataError(f"cannot reach a Dask scheduler at {address!r} ({text[:200]})", source="--scheduler") from None


def run_study(
    runs: Sequence[RunSpec],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    start_method: str | None = None,
) -> StudyOutcome:
    """Execute ``runs`` on the engine chosen by ``workers`` and ``scheduler`` (see module docs).

    Parameters
    ----------
    runs : sequence of RunSpec
        From :func:`aimmcal.study.grid.expand`.
    workers : int, optional
        1: in this process; N > 1: a local cluster of N processes; default :func:`default_workers`
        (in-process when that is 1). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://127.0.0.1:8786``).
    progress : callable(done, total), optional
        Called after each finished run.
    start_method : {"fork", "spawn"}, optional
        How the local cluster starts its worker processes; default :data:`DEFAULT_START_METHOD`.

    Returns
    -------
    StudyOutcome
    """
    t0 = time.perf_counter()
    start_method = DEFAULT_START_METHOD if start_method is None else start_method
    if start_method not in START_METHODS:
        raise DataError(f"expected one of {', '.join(START_METHODS)}, got {start_method!r}", source="--start-method")
    if scheduler is None:
        workers = default_workers() if workers is None else workers
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise DataError(f"expected an integer >= 1, got {workers!r}", source="--workers")
    address = None
    if scheduler is not None:
        engine = "dask"
        results, n, address, t1, t2 = _run_on_scheduler(scheduler, runs, progress)
    elif workers == 1:
        engine, n = "in-process", 1
        t1 = time.perf_counter()
        results = _in_process(runs, progress)
        t2 = time.perf_counter()
    else:
        engine, n = "local", workers
        results, t1, t2 = _run_on_local_cluster(workers, start_method, runs, progress)
    return StudyOutcome(
        runs=tuple(sorted(results, key=lambda r: r.index)),
        engine=engine,
        workers=int(n),
        scheduler=address,
        wall_seconds=time.perf_counter() - t0,
        startup_seconds=t1 - t0,
        compute_seconds=t2 - t1,
    )


def _run_on_scheduler(
    scheduler: str, runs: Sequence[RunSpec], progress: Callable[[int, int], None] | None
) -> tuple[list[RunResult], int, str, float, float]:
    """The runs on an existing Dask scheduler: results, its worker threads, its address and the
    clock at the first submission and after the last result."""
    client = _connect(scheduler)
    try:
        n = sum(client.nthreads().values())
        if n == 0:
            raise DataError(f"the scheduler at {scheduler!r} has no workers", source="--scheduler")
        client.run(_warm)
        address = str(client.scheduler.address)
        t1 = time.perf_counter()
        results = _on_client(client, runs, progress)
        t2 = time.perf_counter()
    finally:
        client.close()
    return results, n, address, t1, t2


def _run_on_local_cluster(
    workers: int, start_method: str, runs: Sequence[RunSpec], progress: Callable[[int, int], None] | None
) -> tuple[list[RunResult], float, float]:
    """The runs on a local cluster of ``workers`` single-threaded processes: results and the clock
    at the first submission and after the last result."""
    import dask
    from distributed import Client, LocalCluster

    with (
        dask.config.set({"distributed.worker.multiprocessing-method": start_method}),
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
            env=dict(WORKER_ENV),
        ) as cluster,
        Client(cluster) as client,
    ):
        client.run(_warm)
        t1 = time.perf_counter()
        results = _on_client(client, runs, progress)
        t2 = time.perf_counter()
    return results, t1, t2
