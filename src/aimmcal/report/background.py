"""Figures drawn in worker processes while the caller goes on writing its other outputs.

A matplotlib figure is pure Python work (the GIL is held throughout), so a thread cannot draw it
beside other work; a process can. :class:`FigureWorkers` starts ``processes`` fresh Python
interpreters (:mod:`aimmcal.report._figure_worker`, with the caller's ``sys.path``) as soon as it
is made (or at :meth:`FigureWorkers.start`); they import matplotlib (Agg backend: files only)
and the plotting modules while the caller works, so neither the start nor matplotlib's import
(~0.6 s) waits on anyone. Nothing of the caller is copied (no fork), and nothing of the caller's
``__main__`` is run.

:meth:`FigureWorkers.submit` sends a plotting function (module-level, named by module and name)
and its arguments (arrays, tuples, paths) to a worker, in turn; :meth:`FigureWorkers.wait`
returns when every figure is written and re-raises the first failure with its own type and
message (or as :class:`FigureError` when it cannot be rebuilt). A worker that dies is reported by
its exit code and the last line it wrote on stderr. With ``processes=0`` — or
``AIMMCAL_FIGURE_PROCESSES=0`` — each figure is drawn at once in the caller: the same files, byte
for byte.

The messages between the processes are pickles of this package's own objects over the workers'
pipes: no file is unpickled.
"""

from __future__ import annotations

import json
import os
import pickle
import struct
import subprocess
import sys
import tempfile
from collections.abc import Callable

from aimmcal._threads import cpu_count
from aimmcal.errors import AimmcalError

#: Environment variable: the number of figure processes (``0``: draw in the calling process).
ENV = "AIMMCAL_FIGURE_PROCESSES"
_HEADER = struct.Struct("<Q")
_BOOT = "import sys, json; sys.path[:0] = json.loads(sys.argv[1]); from aimmcal.report._figure_worker import serve; serve()"


class FigureError(AimmcalError):
    """A figure that a worker process could not draw (its exception could not be sent back as itself)."""


def default_processes() -> int:
    """Figure processes to use: ``AIMMCAL_FIGURE_PROCESSES``, else 2 with 2 or more CPUs
    (:func:`aimmcal._threads.cpu_count`), else 0."""
    raw = os.environ.get(ENV)
    if raw is not None:
        try:
            n = int(raw)
        except ValueError:
            raise AimmcalError(f"{ENV}={raw!r}: expected a whole number of processes (0: draw in this process)") from None
        if not 0 <= n <= 16:
            raise AimmcalError(f"{ENV}={raw!r}: expected 0 to 16 processes")
        return n
    return 2 if cpu_count() >= 2 else 0


def send(stream, obj: object) -> None:
    """One message: its length, then its pickle."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def receive(stream) -> object:
    """The next message of :func:`send`; ``EOFError`` at the end of the stream."""
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError
    (n,) = _HEADER.unpack(head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError
    return pickle.loads(data)  # noqa: S301 - our own worker's reply over its pipe, never a file


def _last_line(log) -> str:
    """``": <the last line the worker wrote on stderr>"``, or nothing."""
    try:
        log.seek(0, os.SEEK_END)
        log.seek(max(0, log.tell() - 4096))
        lines = [ln for ln in log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    except (OSError, ValueError):
        return ""
    return f": {lines[-1].strip()}" if lines else ""


class FigureWorkers:
    """Worker processes for figures (see module docs). Use as a context manager, or call :meth:`close`.

    Parameters
    ----------
    processes : int, optional
        Number of worker processes; default :func:`default_processes`. ``0`` draws in the caller.
    start : bool
        Start the workers at once (default), or at :meth:`start` / the first :meth:`submit` — for a
        caller that wants its own busiest stretch (all CPUs at work) over before they boot.
    """

    def __init__(self, processes: int | None = None, *, start: bool = True) -> None:
        self.processes = default_processes() if processes is None else int(processes)
        if self.processes < 0:
            raise ValueError(f"processes must be >= 0, got {processes}")
        self._procs: list[subprocess.Popen] = []
        self._errs: list = []
        self._pending: list[list[str]] = []  # per worker: the figures it has not answered yet
        self._next = 0
        self._started = False
        if start:
            self.start()

    def start(self) -> None:
        """Start the workers now (once; :meth:`submit` starts them if this was not called)."""
        if self._started:
            return
        self._started = True
        env = {**os.environ, "MPLBACKEND": "Agg", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        paths = json.dumps([p for p in sys.path if p])
        self._errs = [tempfile.TemporaryFile() for _ in range(self.processes)]  # a dying worker's last words
        self._procs = [
            subprocess.Popen(
                [sys.executable, "-c", _BOOT, paths], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, env=env
            )
            for err in self._errs
        ]
        self._pending = [[] for _ in self._procs]

    def submit(self, fn: Callable[..., object], /, *args: object, **kwargs: object) -> None:
        """Draw ``fn(*args, **kwargs)`` (a module-level function that writes its file) in a worker."""
        self.start()
        if not self._procs:
            fn(*args, **kwargs)
            return
        i = min(range(len(self._procs)), key=lambda k: (len(self._pending[k]), (k - self._next) % len(self._procs)))
        self._next = (i + 1) % len(self._procs)
        name = f"{fn.__module__}.{fn.__qualname__}"
        try:
            send(self._procs[i].stdin, (fn.__module__, fn.__qualname__, args, kwargs))
        except (BrokenPipeError, OSError):
            raise FigureError(f"figure {name}: the figure process exited (code {self._procs[i].poll()})") from None
        self._pending[i].append(name)

    def wait(self) -> None:
        """Return when every submitted figure is written; re-raise the first failure."""
        first: BaseException | None = None
        for proc, pending, log in zip(self._procs, self._pending, self._errs, strict=True):
            while pending:
                name = pending.pop(0)
                try:
                    status, payload = receive(proc.stdout)
                except EOFError:
                    pending.clear()
                    err = FigureError(f"figure {name}: the figure process exited (code {proc.wait()}){_last_line(log)}")
                    first = first or err
                    break
                if status != "ok" and first is None:
                    first = payload if isinstance(payload, BaseException) else FigureError(f"figure {name}: {payload}")
        if first is not None:
            raise first

    def close(self, *, cancel: bool = False) -> None:
        """Stop the workers: after the submitted figures, or at once with ``cancel``."""
        for proc in self._procs:
            if cancel:
                proc.kill()
            elif proc.stdin:
                try:
                    proc.stdin.close()
                except OSError:
                    proc.kill()
        for proc in self._procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            for s in (proc.stdin, proc.stdout):
                if s and not s.closed:
                    try:
                        s.close()
                    except OSError:
                        pass
        for log in self._errs:
            log.close()
        self._procs, self._pending, self._errs = [], [], []
        self._started = True  # closed: figures submitted from now on are drawn in the caller

    def __enter__(self) -> FigureWorkers:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)
