"""The simulated cell: the digital twin's devices and its scorer behind a :class:`CellServer`.

The twin is built exactly as the in-process ``aimmcal run`` builds it (``DigitalTwin(ws, sim,
seed)``, ``twin.devices()``), and ``Simulation.Score`` scores with ``default_rng([seed, 4])``
as that run does, so ``aimmcal cell serve --seed K`` with ``aimmcal run --cell URL --seed K``
reproduces ``aimmcal run --seed K``. This is the one module of the cell that knows the twin; the
client (:mod:`aimmcal.cell.client`) imports nothing of :mod:`aimmcal.simulation`.
"""

from __future__ import annotations

import numpy as np

from aimmcal.cell.scoring import run_view, scores_fields
from aimmcal.cell.server import CellServer

#: The twin's calls that take milliseconds (the IR array's exterior calibration and the scoring take seconds).
INLINE_CALLS = frozenset({"tracker_distances", "drive_to", "ir_detections", "move_to", "ccd_reading", "station_readings"})


def simulated_cell(
    ws, sim, seed: int, *, endpoint: str, latency_s: float = 0.0, faults=(), security=None, simulation: bool = True
) -> CellServer:
    """A :class:`CellServer` in front of ``DigitalTwin(ws, sim, seed)``; ``simulation=False``: without the
    ``Simulation`` object, as a real cell (no scorer, no seed)."""
    from aimmcal.simulation.scoring import score
    from aimmcal.simulation.twin import DigitalTwin

    twin = DigitalTwin(ws, sim, seed)

    def scorer(request: dict) -> dict:
        return scores_fields(score(run_view(ws, request), twin, np.random.default_rng([seed, 4])))

    return CellServer(
        workshop_name=ws.name,
        workshop_text=ws.text,
        observation_stations=tuple(ws.trackers),
        base_stations=tuple(s.name for s in ws.stations),
        devices=twin.devices(),
        scorer=scorer if simulation else None,
        endpoint=endpoint,
        latency_s=latency_s,
        faults=faults,
        security=security,
        seed=seed if simulation else None,
        inline_calls=INLINE_CALLS,
    )
