"""The calibrated parameters as table rows (Table 3 of the paper): nominal, estimate, uncertainty.

Shared by every command that reports a calibration (``run``, ``process``, ``calibrate``, ``paper``);
a truth, when a simulation knows one, is only a column.
"""

from __future__ import annotations

import numpy as np

from aimmcal.identification.fit import CalibrationResult
from aimmcal.kinematics.model import KinematicModel

__all__ = ["parameter_rows"]


def parameter_rows(result: CalibrationResult, truth: KinematicModel | None = None) -> list[dict]:
    """Table-3-like rows: name, unit, nominal, estimate, std, truth, fixed reason (display units: mm, deg)."""
    rows = []
    nominal = result.nominal
    for name in nominal.parameter_names:
        ang = nominal.is_angular(name)
        k = np.rad2deg(1.0) if ang else 1.0
        unit = "deg" if ang else "mm"
        if nominal.is_compliance(name):
            k, unit = 1e6, "µrad/(N·m)"
        elif nominal.is_transmission(name):
            k, unit = 1e6, "µrad"
        free = name in result.free
        moved = abs(result.model[name] - nominal[name]) > 1e-12
        rows.append(
            {
                "name": name,
                "unit": unit,
                "nominal": nominal[name] * k,
                "estimate": result.model[name] * k,
                "std": result.std_of(name) * k if free else None,
                # a rigid truth has no compliance or transmission parameter: the twin's are not of the fitted form
                "truth": truth[name] * k if truth is not None and name in truth.parameter_names else None,
                "fixed": None if free else result.identifiability.reason(name),
                "moved": bool(moved),
            }
        )
    return rows
