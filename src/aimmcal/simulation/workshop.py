"""The twin's sections of a workshop file: ``simulation:`` (the as-built arm, the platform's parking
error, the cameras' pixel noise) and ``errors:`` (the error budget, :mod:`aimmcal.simulation.budget`).

:func:`load_workshop_and_simulation` reads a workshop file once and returns the
:class:`~aimmcal.workflow.workshop.Workshop` (design values, for the procedure) and the
:class:`Simulation` (what only the twin may know). Keys are documented in ``docs/workshop.md``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.robot_file import load_robot
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.presets import kuka_kr500_paper_truth
from aimmcal.simulation.budget import ErrorBudget, budget_from_dict
from aimmcal.workflow.workshop import Workshop, _parse, _robot_ref, read_workshop_file, simulation_values

__all__ = ["Simulation", "load_workshop_and_simulation", "simulation_from_dict"]


@dataclass(frozen=True, eq=False)
class Simulation:
    """What only the digital twin knows: the as-built arm and the error budget (mm, rad)."""

    truth: KinematicModel
    budget: ErrorBudget
    parking_error_mm: float
    parking_error_rad: float
    ir_pixel_sigma: float
    ccd_pixel_sigma: float


def simulation_from_dict(
    data: Any, source: str = "workshop", *, errors: Any = None, folder: Path | None = None, robot: KinematicModel | None = None
) -> Simulation | None:
    """The ``simulation:`` and ``errors:`` sections of a workshop file (None without a truth).

    ``errors`` (a profile name, a mapping or an :class:`ErrorBudget`) overrides the file's section;
    ``robot`` (default: the workshop's, parsed from ``data``) is the structure the truth must have.
    """
    if robot is None:
        robot = _parse(data, source, "", folder=folder).robot
    sim = data.get("simulation", {})
    values = simulation_values(sim, source)
    truth_name = sim.get("truth")
    try:
        truth = (
            None
            if truth_name is None
            else (kuka_kr500_paper_truth() if truth_name == "paper" else load_robot(_robot_ref(truth_name, folder)))
        )
    except DataError as exc:
        raise DataError(str(exc), source=f"{source}: simulation.truth") from None
    if truth is not None and truth.parameter_names != robot.parameter_names:
        raise DataError(f"truth robot {truth.name!r} does not have the structure of {robot.name!r}", source=f"{source}: simulation")
    if isinstance(errors, ErrorBudget):
        budget = errors
    else:
        budget = budget_from_dict(data.get("errors") if errors is None else errors, f"{source}: errors")
    return (
        None
        if truth is None
        else Simulation(
            truth=truth,
            budget=budget,
            parking_error_mm=values["parking_error_mm"],
            parking_error_rad=float(np.deg2rad(values["parking_error_deg"])),
            ir_pixel_sigma=values["ir_pixel_sigma"],
            ccd_pixel_sigma=values["ccd_pixel_sigma"],
        )
    )


def load_workshop_and_simulation(path: str | os.PathLike[str] | None, *, errors: Any = None) -> tuple[Workshop, Simulation | None]:
    """The workshop (for the procedure) and its simulation (for the twin only) from one file (the
    built-in workshop for ``None``); ``errors`` as in :func:`simulation_from_dict`."""
    data, source, text, folder = read_workshop_file(path)
    ws = _parse(data, source, text, folder=folder)
    return ws, simulation_from_dict(data, source, errors=errors, folder=folder, robot=ws.robot)
