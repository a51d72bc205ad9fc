"""The simulated run's wing of the session: the digital twin, its error budget and its scorer.

The one module of :mod:`aimmcal.session` that imports :mod:`aimmcal.simulation` (inside its
functions: importing the session loads no simulation module); :func:`aimmcal.session.run.run`
calls it for a run without ``--cell``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aimmcal.errors import AimmcalError

__all__ = ["errors_argument", "load", "score_run", "twin"]


def errors_argument(errors: str | None):
    """``--errors``: a profile name or a YAML file holding an ``errors:`` mapping (or the mapping itself)."""
    from aimmcal.simulation.budget import PROFILES

    if errors is None or errors in PROFILES:
        return errors
    from aimmcal.io.yaml_io import load_yaml

    p = Path(errors)
    if not p.is_file():
        raise AimmcalError(f"--errors: {errors!r} is neither {', '.join(PROFILES)} nor a file")
    data = load_yaml(p)
    return data.get("errors", data) if isinstance(data, dict) else data


def load(request):
    """The workshop and its simulation (the twin's truth) of ``request`` (a :class:`~aimmcal.session.run.RunRequest`)."""
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    ws, sim = load_workshop_and_simulation(request.workshop, errors=errors_argument(request.errors))
    if sim is None:
        raise AimmcalError(
            f"{ws.source}: no 'simulation.truth': real-device runs start from files "
            "(see docs/workshop.md), the simulated workshop needs a truth"
        )
    return ws, sim


def twin(ws, sim, seed: int):
    """The digital twin of workshop ``ws`` with the as-built world of ``sim`` drawn from ``seed``."""
    from aimmcal.simulation.twin import DigitalTwin

    return DigitalTwin(ws, sim, seed)


def score_run(run, digital_twin, seed: int):
    """The scores of ``run`` against the twin's truth (:func:`aimmcal.simulation.scoring.score`)."""
    from aimmcal.simulation.scoring import score

    return score(run, digital_twin, np.random.default_rng([seed, 4]))
