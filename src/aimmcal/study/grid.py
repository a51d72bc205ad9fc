"""Grid expansion: a study becomes a list of runs, each with its own seed.

Run ``index`` belongs to replicate ``index // cells`` and grid cell ``index % cells``, the cells
being the Cartesian product of :data:`~aimmcal.study.spec.AXES` (``noise_mm`` varies fastest).
Replicates are the outer loop, so the first ``n`` runs of a study cover every cell as evenly as
``n`` allows and a study cut to ``--runs n`` is a prefix of the full one (same indices, seeds and
results). The seed of run ``index`` is :func:`run_seed` ``(study seed, index)``, so a run's result
depends only on the study seed, its index and its parameters — never on the engine, the number
of workers or the order in which runs finish.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError
from aimmcal.study.spec import AXES, FleetSpec, StudySpec

__all__ = ["RunSpec", "expand", "run_seed"]


def run_seed(study_seed: int, index: int) -> int:
    """The seed of run ``index``: 53 bits of ``SeedSequence([study_seed, index])`` (exact in JSON).

    The value is what ``aimmcal experiment paper --seed`` takes, so one run can be re-run alone.

    Examples
    --------
    >>> run_seed(0, 0) == run_seed(0, 0) != run_seed(0, 1)
    True
    """
    state = np.random.SeedSequence([int(study_seed), int(index)]).generate_state(1, dtype=np.uint64)[0]
    return int(state >> np.uint64(11))


@dataclass(frozen=True)
class RunSpec:
    """One simulated calibration of a study: everything a worker needs, nothing it must look up.

    ``noise_mm`` is the σ per world axis (mm); ``robot`` is ``"paper"`` or ``"fleet-<k>"``.
    """

    index: int
    seed: int
    replicate: int
    noise_mm: float
    poses: int
    design: str
    robot: str
    validation: int
    candidates: int
    orientation_noise_deg: float
    methods: tuple[str, ...]
    study_seed: int
    fleet: FleetSpec | None = None

    @property
    def params(self) -> dict:
        """The grid values of this run (and its replicate): the JSON ``params`` object."""
        return {
            "noise_mm": self.noise_mm,
            "poses": self.poses,
            "design": self.design,
            "robot": self.robot,
            "replicate": self.replicate,
        }


def expand(spec: StudySpec, runs: int | None = None) -> tuple:
    """The runs of ``spec`` in index order; ``runs`` cuts the study to its first ``runs`` runs
    (replicates added as needed, see module docs). An on-line study
    (:class:`~aimmcal.study.online.OnlineStudySpec`) gives :class:`~aimmcal.study.online.OnlineRunSpec` values."""
    online = getattr(spec, "experiment", "paper") == "online"
    n_cells = spec.cells if online else math.prod(len(spec.axis_values(a)) for a in AXES)
    if not n_cells:
        raise DataError("the grid has no cell (an empty fleet?)", source=f"{spec.source}: grid")
    if runs is not None:
        if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
            raise DataError(f"expected an integer >= 1, got {runs!r}", source="--runs")
        total = runs
    else:
        total = spec.replicates * n_cells
    if online:
        from aimmcal.study.online import expand_online

        return expand_online(spec, total)
    cells = list(itertools.product(*(spec.axis_values(a) for a in AXES)))
    out = []
    for index in range(total):
        replicate, cell = divmod(index, len(cells))
        values = dict(zip(AXES, cells[cell], strict=True))
        out.append(
            RunSpec(
                index=index,
                seed=run_seed(spec.seed, index),
                replicate=replicate,
                noise_mm=float(values["noise_mm"]),
                poses=int(values["poses"]),
                design=str(values["design"]),
                robot=str(values["robot"]),
                validation=spec.validation,
                candidates=spec.candidates,
                orientation_noise_deg=spec.orientation_noise_deg,
                methods=tuple(spec.methods),
                study_seed=spec.seed,
                fleet=spec.fleet,
            )
        )
    return tuple(out)
