"""Stage 2, the camera exterior calibration: the IR cameras' poses in the world (eq. 7).

A live cell gives each camera's images of the calibration boards on the stations and their poses
are solved (:func:`aimmcal.vision.calibrate_ir_cameras`); a recording gives the cameras as the
recorded run calibrated them.
"""

from __future__ import annotations

from dataclasses import dataclass

from aimmcal.vision.exterior import calibrate_ir_cameras
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.stages.chain import StageResult, stage
from aimmcal.workflow.stages.network import Network
from aimmcal.workflow.workshop import Workshop

__all__ = ["Cameras", "camera_stage"]


@dataclass(frozen=True, eq=False)
class Cameras(StageResult):
    """The IR cameras with their exterior poses, and the network they were calibrated after."""

    stage = "camera exterior calibration"

    network: Network
    cameras: tuple
    recorded: bool  # as a recording gave them (not solved from board images)

    @property
    def message(self) -> str:
        if self.recorded:
            return f"{len(self.cameras)} IR cameras (recorded calibration)"
        return f"{len(self.cameras)} IR cameras, eq. 7 from their board images"


@stage("camera exterior calibration", needs=Network)
def camera_stage(network: Network, ws: Workshop, devices: Devices) -> Cameras:
    """The IR cameras' exterior poses: from their board images (a live cell), or as recorded."""
    board_views = getattr(devices, "ir_board_views", None)
    if board_views is not None:
        return Cameras(network, tuple(calibrate_ir_cameras(ws.ir_cameras, board_views)), recorded=False)
    return Cameras(network, tuple(devices.ir_cameras()), recorded=True)
