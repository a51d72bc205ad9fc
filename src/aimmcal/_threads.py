"""BLAS thread control around small dense solves.

With several OpenBLAS threads, the small dense factorisations inside
``scipy.optimize.least_squares`` run slower than with one (thread start-up and spinning
dominate matrices of a few hundred columns; ``bench/bench_core.py`` times both). Wrap such
solves in :func:`single_blas_thread`; large batched numpy work is left alone.

One :class:`threadpoolctl.ThreadpoolController` is built on first use and reused: building one
scans every loaded shared library, which thousands of small solves per run would repeat, while
limiting through an existing one does not. A controller knows only the
libraries loaded when it was built, so it is rebuilt when modules have been imported since
(``len(sys.modules)`` changed; native BLAS libraries arrive with imports).

Call it from the main thread: the OpenBLAS bundled with numpy 2.4 (0.3.31) ignores
``openblas_set_num_threads`` from any other thread (measured: the count read back is unchanged),
so a block in a worker thread limits nothing.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
from collections.abc import Callable, Iterator
from typing import ParamSpec, TypeVar

from threadpoolctl import ThreadpoolController

_CONTROLLER: list[tuple[int, ThreadpoolController]] = []  # at most one (modules seen, controller)


def _controller() -> ThreadpoolController:
    """The shared controller, rebuilt only when modules were imported since it was built."""
    n_modules = len(sys.modules)
    if not _CONTROLLER or _CONTROLLER[0][0] != n_modules:
        _CONTROLLER[:] = [(n_modules, ThreadpoolController())]
    return _CONTROLLER[0][1]


@contextlib.contextmanager
def single_blas_thread() -> Iterator[None]:
    """Limit BLAS/LAPACK libraries to one thread inside the ``with`` block (previous limits restored)."""
    with _controller().limit(limits=1, user_api="blas"):
        yield


#: Environment variable: at most this many CPUs for aimmcal's own threads and figure processes in a process.
ENV_CPUS = "AIMMCAL_CPUS"


def cpu_count() -> int:
    """CPUs aimmcal's own pipelines may use here: ``AIMMCAL_CPUS`` if set, else the CPUs this process may run on.

    The study engine's workers run with ``AIMMCAL_CPUS=1`` (one worker per CPU already).
    """
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    raw = os.environ.get(ENV_CPUS)
    if raw is None:
        return cpus
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        from aimmcal.errors import AimmcalError

        raise AimmcalError(f"{ENV_CPUS}={raw!r}: expected a whole number of CPUs >= 1")
    return min(n, cpus)


P = ParamSpec("P")
R = TypeVar("R")


def one_blas_thread(func: Callable[P, R]) -> Callable[P, R]:
    """Decorator: run ``func`` entirely inside :func:`single_blas_thread` (signature kept)."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with globals()["single_blas_thread"]():  # looked up per call, so a benchmark can swap it
            return func(*args, **kwargs)

    return wrapper
