"""A fleet of as-built arms: the nominal KR500 with every build error drawn from its tolerance.

Which parameters are perturbed is the paper's choice: those that its Table-3 "theoretical" arm
(:func:`aimmcal.kinematics.presets.kuka_kr500_paper_truth`) moves from nominal — the base pose,
the tool offset, every joint's θ, d, a, α, and β of joint 2 (the parallel pair 2–3, where the
Hayati model uses β instead of d). Each moved parameter gets ``N(0, (tolerance / 2)²)``: the
tolerances are ± bounds read at coverage factor 2, lengths in mm and angles in degrees
(converted to rad here). Member ``k`` of the fleet of study seed ``s`` is drawn from
``SeedSequence([s, FLEET_STREAM, k])``: the same arm whatever the grid, the run order or the
fleet size.
"""

from __future__ import annotations

import numpy as np

from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.presets import kuka_kr500, kuka_kr500_paper_truth
from aimmcal.study.spec import FleetSpec
from aimmcal.transforms import Array

__all__ = ["FLEET_STREAM", "fleet_robot", "fleet_sigma"]

#: Second entropy word of every fleet draw (keeps fleet draws apart from the run seeds ``[s, index]``).
FLEET_STREAM = 0x666C656574  # "fleet"


def fleet_sigma(fleet: FleetSpec, nominal: KinematicModel | None = None) -> Array:
    """σ of each parameter of ``nominal`` (mm or rad, in ``parameter_names`` order); 0 where not perturbed."""
    nominal = kuka_kr500() if nominal is None else nominal
    moved = np.abs(kuka_kr500_paper_truth().parameters - nominal.parameters) > 0
    sigma = np.zeros(nominal.n_parameters)
    for i, name in enumerate(nominal.parameter_names):
        if name.startswith("base."):
            tol = np.deg2rad(fleet.base_deg) if nominal.is_angular(name) else fleet.base_mm
        elif name.startswith("tool."):
            tol = fleet.tool_mm
        else:
            tol = np.deg2rad(fleet.angle_deg) if nominal.is_angular(name) else fleet.length_mm
        sigma[i] = tol / 2.0 if moved[i] else 0.0
    return sigma


def fleet_robot(fleet: FleetSpec, study_seed: int, k: int) -> KinematicModel:
    """Member ``k`` (0-based) of the fleet of ``study_seed`` (see module docs).

    Examples
    --------
    >>> f = FleetSpec(size=2)
    >>> a, b = fleet_robot(f, 0, 0), fleet_robot(f, 0, 0)
    >>> bool(np.array_equal(a.parameters, b.parameters)), a.name
    (True, 'kuka-kr500-fleet-0')
    """
    nominal = kuka_kr500()
    rng = np.random.default_rng(np.random.SeedSequence([int(study_seed), FLEET_STREAM, int(k)]))
    dx = fleet_sigma(fleet, nominal) * rng.standard_normal(nominal.n_parameters)
    return nominal.with_parameters(nominal.parameters + dx, name=f"kuka-kr500-fleet-{k}")
