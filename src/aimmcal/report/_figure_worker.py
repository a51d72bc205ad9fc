"""The figure process of :mod:`aimmcal.report.background`: draws the figures it is sent, in order.

Started as ``python -c`` with the caller's ``sys.path``; reads messages ``(module, name, args,
kwargs)`` from stdin (a reader thread takes them as they come, so the caller never waits on a
busy worker), calls ``module.name(*args, **kwargs)`` and answers each with ``("ok", None)`` or
``("error", exception)`` on its own copy of stdout (``print`` output goes to stderr). Ends at the
end of stdin. It runs at a lower priority (``nice`` 19), so its start takes what CPU the caller
leaves over.
"""

from __future__ import annotations

import importlib
import os
import pickle
import queue
import sys
import threading

os.environ["MPLBACKEND"] = "Agg"  # files only
if hasattr(os, "nice"):
    os.nice(19)  # the caller's work first: the workers start on what CPU is left over

import matplotlib.pyplot  # noqa: E402, F401  - imported while the caller works

import aimmcal.report.figures  # noqa: E402, F401
import aimmcal.report.plots  # noqa: E402, F401
from aimmcal.report.background import receive, send  # noqa: E402


def _reply(out, exc: BaseException) -> None:
    try:
        pickle.loads(pickle.dumps(exc))  # an exception that comes back as itself
        send(out, ("error", exc))
    except Exception:  # noqa: BLE001 - its text, then
        send(out, ("error", f"{type(exc).__name__}: {exc}"))


def serve() -> None:
    """Answer the caller's figures until stdin ends."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # stray prints to stderr, not into the replies
    sys.stdout = sys.stderr
    jobs: queue.Queue = queue.Queue()

    def read() -> None:
        while True:
            try:
                jobs.put(receive(sys.stdin.buffer))
            except (EOFError, OSError):
                jobs.put(None)
                return

    threading.Thread(target=read, daemon=True).start()
    while (job := jobs.get()) is not None:
        module, name, args, kwargs = job
        try:
            fn = importlib.import_module(module)
            for part in name.split("."):
                fn = getattr(fn, part)
            fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the caller
            _reply(out, exc)
        else:
            send(out, ("ok", None))
