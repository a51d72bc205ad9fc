"""Stage 3, driving mode: the platform parked at the first workstation, located by the IR array.

The IR cameras locate the platform's balls → a rough ``T_world_base`` (eq. 1); the controller's
model is the robot file's nominal model (with the documented load) at that base.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aimmcal.errors import NotMeasurableError
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array
from aimmcal.vision.ir_array import PlatformMarkers, locate_platform
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.stages.cameras import Cameras
from aimmcal.workflow.stages.chain import StageResult, stage
from aimmcal.workflow.stages.measurement import FRAME_LEG_MM, FRAME_TARGETS
from aimmcal.workflow.stages.options import ProcedureOptions
from aimmcal.workflow.workshop import Workshop

__all__ = ["Driving", "driving_stage", "locate", "nominal_model"]


@dataclass(frozen=True, eq=False)
class Driving(StageResult):
    """The platform at ``workstation``: its rough base pose and the models the procedure fits."""

    stage = "driving mode"

    cameras: Cameras
    workstation: str
    T_world_base: Array  # rough, from the IR array (4, 4)
    nominal: KinematicModel  # the robot file's model (with the load, and frame targets with orientation)
    controller: KinematicModel  # the nominal model at the rough base

    @property
    def message(self) -> str:
        return f"platform at {self.workstation} located by the IR array"


def locate(devices: Devices, ws: Workshop, cameras: tuple, workstation: str) -> Array:
    """Drive the platform to ``workstation`` and locate it by the IR array: ``T_world_base`` (4, 4)."""
    devices.drive_to(workstation)
    fix = locate_platform(cameras, devices.ir_detections(), PlatformMarkers(ws.balls_platform, ws.T_platform_base))
    return fix.require(NotMeasurableError).T_world_base


def nominal_model(ws: Workshop, options: ProcedureOptions) -> KinematicModel:
    """The robot file's model with the documented load; with the measured orientation
    (``orientation`` and ``weighting="full"``) also the frame points' targets ``frame_x``, ``frame_y``."""
    nominal = ws.robot if ws.load is None else ws.robot.with_load(ws.load)
    if options.orientation and options.weighting == "full":
        tool = np.array([nominal[n] for n in ("tool.x", "tool.y", "tool.z")])
        nominal = nominal.with_targets(
            {FRAME_TARGETS[0]: tool + [FRAME_LEG_MM, 0.0, 0.0], FRAME_TARGETS[1]: tool + [0.0, FRAME_LEG_MM, 0.0]}
        )
    return nominal


@stage("driving mode", needs=Cameras)
def driving_stage(cameras: Cameras, ws: Workshop, devices: Devices, options: ProcedureOptions) -> Driving:
    """Park at the first workstation and locate the platform; the controller's model at that base."""
    workstation = ws.workstations[0].name
    T_world_base = locate(devices, ws, cameras.cameras, workstation)
    nominal = nominal_model(ws, options)
    return Driving(cameras, workstation, T_world_base, nominal, nominal.with_base(T_world_base))
