"""Stage 1, the network: tracker distances → ``T_world_station`` of every base station.

The trackers give distances; their uncertainty is the device's published figure (the workshop's
``network.distance_noise_um``). Self-calibration and station transfer locate every base station in
the world with its covariance (:func:`aimmcal.metrology.calibrate_network`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aimmcal.metrology.network import NetworkCalibration, calibrate_network
from aimmcal.metrology.tracker import TRACKER_ERRORS_PAPER_SPEC
from aimmcal.metrology.transfer import PointSet
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.stages.chain import StageResult, stage
from aimmcal.workflow.workshop import Workshop, station_designs

__all__ = ["Network", "monument_points", "network_stage"]


@dataclass(frozen=True, eq=False)
class Network(StageResult):
    """The base stations located in the world (``calibration.T_world_station``)."""

    stage = "network"

    calibration: NetworkCalibration
    stations: int  # base stations located
    worst_mm: float  # the largest position uncertainty √tr C_p of a base station (mm)

    @property
    def message(self) -> str:
        return f"{self.stations} base stations located, largest position uncertainty {self.worst_mm:.4f} mm"


def monument_points(ws: Workshop) -> PointSet:
    """The workshop's monuments ``M1 …`` as world points (1 µm² per axis: the reference's own)."""
    n = len(ws.monuments)
    return PointSet(
        tuple(f"M{i + 1}" for i in range(n)), ws.monuments, np.broadcast_to(np.eye(3) * 1e-6, (n, 3, 3)).copy(), "world"
    )


@stage("network")
def network_stage(ws: Workshop, devices: Devices) -> Network:
    """Calibrate the tracker network from the devices' distances and locate every base station."""
    designs = station_designs(ws)
    distances = {name: r.with_sigma(ws.distance_noise_mm) for name, r in devices.tracker_distances().items()}
    net = calibrate_network(
        distances,
        [designs[s.name][0] for s in ws.stations],
        reference=ws.reference,
        world_points=monument_points(ws),
        smr_point_covariance=TRACKER_ERRORS_PAPER_SPEC.point_covariance(),
    )
    worst = max(float(np.sqrt(np.trace(net.T_world_station[s.name].covariance[3:, 3:]))) for s in ws.stations)
    return Network(net, len(ws.stations), worst)
