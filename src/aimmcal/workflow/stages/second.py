"""Stage 7, moving on: at the second workstation only ``T_world_base`` is re-estimated.

The platform drives on and is located again by the IR array; the arm's calibrated parameters carry
over, and a few measurements (``second_station_measurements`` of the workshop, one visit each)
re-estimate the base alone. A workshop with one workstation skips the stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, identify_joint
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.stages.acquisition import Progress, acquire
from aimmcal.workflow.stages.chain import StageResult, stage
from aimmcal.workflow.stages.driving import locate
from aimmcal.workflow.stages.evaluation import Evaluation
from aimmcal.workflow.stages.measurement import StationMeasurement
from aimmcal.workflow.stages.options import ProcedureOptions
from aimmcal.workflow.stages.weighting import weighted_data
from aimmcal.workflow.task import workstation_task_configurations
from aimmcal.workflow.variance import rescaled
from aimmcal.workflow.workshop import Workshop

__all__ = ["SecondWorkstation", "second_workstation_stage"]


@dataclass(frozen=True, eq=False)
class SecondWorkstation(StageResult):
    """The base re-estimated at the second workstation (``workstation`` None: there is none)."""

    stage = "second workstation"

    evaluation: Evaluation
    workstation: str | None = None
    T_world_base: Array | None = None  # rough, from the IR array (4, 4)
    measurements: tuple[StationMeasurement, ...] = ()
    data: Measurements | None = None
    result: CalibrationResult | None = None  # the base alone identified
    controller: KinematicModel | None = None  # the calibrated arm at the rough base
    task_q: Array | None = None  # the second workstation's task configurations

    @property
    def status(self) -> str:
        return "skipped" if self.workstation is None else "done"

    @property
    def message(self) -> str:
        if self.workstation is None:
            return "one workstation: nothing to move to"
        return f"{self.workstation}: base re-estimated from {len(self.data)} measurements"


@stage("second workstation", needs=Evaluation)
def second_workstation_stage(
    ev: Evaluation,
    ws: Workshop,
    devices: Devices,
    options: ProcedureOptions,
    rng: np.random.Generator,
    progress: Progress | None = None,
) -> SecondWorkstation:
    """Drive to the second workstation, measure a few stations with the calibrated arm, re-estimate
    the base (the components weighted as re-estimated at the first workstation)."""
    if len(ws.workstations) < 2:
        return SecondWorkstation(ev)
    ident = ev.identification
    first = ident.acquisition.driving
    ws2 = ws.workstations[1].name
    T_world_base = locate(devices, ws, first.cameras.cameras, ws2)
    arm = ident.result.model.with_base(T_world_base)
    ms, _ = acquire(
        devices,
        ws,
        first.cameras.network.calibration,
        arm,
        ws2,
        rng,
        limit=ws.second_station_measurements,
        visits=1,
        progress=progress,
        approach_rad=np.deg2rad(options.approach_deg),
    )
    data, comps = weighted_data(ms, arm, options, f"{ws.name}:{ws2}")
    if comps and ident.variance.reweighted:  # the components as re-estimated at the first workstation
        data = rescaled(data, comps, ident.variance.components)
    result = identify_joint(arm, data, free=list(arm.base_parameter_names))
    q2 = workstation_task_configurations(ws, ws2, arm, rng)
    return SecondWorkstation(ev, ws2, T_world_base, tuple(ms), data, result, arm, q2)
