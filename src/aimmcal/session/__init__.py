"""One call per command: the session wires a command's library calls together.

Each command of the command line parses its arguments into a request, makes one call here and
prints the result:

| command | call | result |
|---|---|---|
| ``aimmcal run`` (the twin in process, or ``--cell URL``) | :func:`run` (:class:`RunRequest`) | :class:`RunSession` |
| ``aimmcal process`` (recorded device files) | :func:`process` (:class:`ProcessRequest`) | :class:`ProcessSession` |
| ``aimmcal study`` | :func:`study` (:class:`StudyRequest`) | :class:`StudySession` |

A session owns what lies between the library and the files: the path rule and the ``--out`` checks
before any work, the plausibility gate (:func:`plausibility_gate`), the scoring where a truth exists,
the results document, the staging and publishing of ``--out``, and the store record of every run,
failed ones too (:mod:`aimmcal.session.recording`). It is the one layer below the command line that
imports :mod:`aimmcal.report`.

The truth boundary: only :mod:`aimmcal.session.simulated` (the twin and its scorer) imports
:mod:`aimmcal.simulation`, inside its functions; importing the session, a ``process`` session and a
run against a cell load no simulation module.

>>> from aimmcal.session import RunRequest
>>> RunRequest(seed=1, store=False).out_dir
'aimmcal-run'
"""

from __future__ import annotations

from aimmcal.session.gate import plausibility_gate
from aimmcal.session.recorded import ProcessRequest, ProcessSession, process
from aimmcal.session.run import RunRequest, RunSession, run
from aimmcal.session.study import StudyRequest, StudySession, study

__all__ = [
    "ProcessRequest",
    "ProcessSession",
    "RunRequest",
    "RunSession",
    "StudyRequest",
    "StudySession",
    "plausibility_gate",
    "process",
    "run",
    "study",
]
