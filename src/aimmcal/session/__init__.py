"""One call per command: the session wires a command's library calls together.

Each command of the command line parses its arguments into a request, makes one call here and
prints the result:

| command | call | result |
|---|---|---|
| ``aimmcal run`` (the twin in process, or ``--cell URL``) | :func:`run` (:class:`RunRequest`) | :class:`RunSession` |
| ``aimmcal process`` (recorded device files) | :func:`process` (:class:`ProcessRequest`) | :class:`ProcessSession` |
| ``aimmcal study`` | :func:`study` (:class:`StudyRequest`) | :class:`StudySession` |
| ``aimmcal calibrate`` | :func:`aimmcal.session.calibrate.calibrate` | :class:`~aimmcal.session.calibrate.CalibrateSession` |
| ``aimmcal calibrate-chain`` | :func:`aimmcal.session.chain.calibrate_chain` | :class:`~aimmcal.session.chain.ChainSession` |
| ``aimmcal design`` | :func:`aimmcal.session.design.design` | :class:`~aimmcal.session.design.DesignSession` |
| ``aimmcal experiment paper`` | :func:`aimmcal.session.paper.paper` | :class:`~aimmcal.session.paper.PaperSession` |
| ``aimmcal monitor`` | :func:`aimmcal.session.monitor.monitor_session` | :class:`~aimmcal.session.monitor.MonitorSession` |
| ``aimmcal export`` | :func:`aimmcal.session.export.export` | :class:`~aimmcal.session.export.ExportSession` |
| ``aimmcal iso9283``, ``uncertainty-map`` | :mod:`aimmcal.session.iso` | ``ISO9283Session``, ``UncertaintyMapSession`` |
| ``aimmcal compensate`` | :func:`aimmcal.session.compensate.compensate` | :class:`~aimmcal.session.compensate.CompensateSession` |
| ``aimmcal experiment network|base-station|guidance`` | :mod:`aimmcal.session.experiments` | ``ExperimentSession`` |

A session owns what lies between the library and the files: the ``--out`` checks before any work
(a user's files are never lost), the plausibility gate (:func:`plausibility_gate`), the scoring where
a truth exists, the results document, the staging and publishing of ``--out``, and the store record
of every run, failed ones too (:mod:`aimmcal.session.recording`). A session that fails raises; a
result it returns has ``success`` true. It is the one layer below the command line that imports
:mod:`aimmcal.report`. The path rule (:func:`aimmcal.io.paths.check_paths`: an output that is an
input, a device, a FIFO …) is the command line's first call on its own arguments (docs/safety.md).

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
