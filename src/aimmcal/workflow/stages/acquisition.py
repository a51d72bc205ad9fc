"""Stage 4, machining mode: the guided acquisition of station measurements at a workstation.

For each planned configuration (:mod:`aimmcal.workflow.stages.planning`): CCD-guided approach into a
station's measurable volume, station readings → TCP in the world with its covariance. Every
measured configuration is visited again (the arm leaves and comes back, ``visits`` in all), so
that the arm's repeatability is measured and averaged. A recording gives its visits in order.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from aimmcal.identification.data import Measurements
from aimmcal.kinematics.model import KinematicModel
from aimmcal.metrology.network import NetworkCalibration
from aimmcal.transforms import Array
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.stages.chain import StageResult, stage
from aimmcal.workflow.stages.driving import Driving
from aimmcal.workflow.stages.measurement import (
    StationMeasurement,
    from_readings,
    link_repeats,
    measure_at,
    pre_pose,
    read_station,
)
from aimmcal.workflow.stages.options import ProcedureOptions
from aimmcal.workflow.stages.planning import Job, designed_order, station_jobs
from aimmcal.workflow.stages.weighting import weighted_data
from aimmcal.workflow.workshop import Workshop

__all__ = ["Acquisition", "Progress", "acquire", "acquisition_stage", "measure_jobs"]

Progress = Callable[[str, float], None]


@dataclass(frozen=True, eq=False)
class Acquisition(StageResult):
    """The first workstation's measurements, the fit's data and its covariance components."""

    stage = "machining mode"

    driving: Driving
    measurements: tuple[StationMeasurement, ...]  # every visit, measured or not
    data: Measurements  # the measured ones (before any hold-out)
    components: Mapping[str, Array]  # the data's covariance by component (mm²), empty: diagonal weights
    plan: Mapping  # the designed plan's log (empty with ``plan="all"``)
    stations: int  # stations at the workstation

    @property
    def message(self) -> str:
        return f"{len(self.data)} of {len(self.measurements)} configurations measured at {self.stations} stations"


def _repeat_visits(
    devices: Devices,
    ws: Workshop,
    net: NetworkCalibration,
    m: StationMeasurement,
    q_start: Array,
    first: int,
    visits: int,
    approach_rad: float,
) -> list[StationMeasurement]:
    """The ``visits − 1`` further visits of the measured ``m`` (index ``first``): leave (to the pre-pose,
    or back to the planned start ``q_start``), come back, read."""
    out = []
    for _ in range(visits - 1):
        devices.move_to(pre_pose(m.q, approach_rad) if approach_rad > 0 else q_start)
        devices.move_to(m.q)
        out.append(read_station(ws, net, devices, m.station, m.rotation, m.q, 0, "repeat", repeat_of=first))
    return out


def measure_jobs(
    devices: Devices,
    ws: Workshop,
    net: NetworkCalibration,
    controller: KinematicModel,
    jobs: list[Job],
    *,
    limit: int | None,
    visits: int,
    progress: Progress | None,
    approach_rad: float = 0.0,
) -> list[StationMeasurement]:
    """Guide and read each job in turn (:func:`~aimmcal.workflow.stages.measurement.measure_at`), each
    measured one ``visits`` times in all; with a ``limit``, until that many were measured."""
    out: list[StationMeasurement] = []
    done = 0
    total = len(jobs) if limit is None else limit
    for i, (name, k, q) in enumerate(jobs):
        m = measure_at(devices, ws, net, controller, name, k, q, approach_rad)
        out.append(m)
        done += m.p_world is not None
        if m.p_world is not None:
            out += _repeat_visits(devices, ws, net, m, q, len(out) - 1, visits, approach_rad)
        if progress:
            progress(f"guided measurements: {done}/{total} ({name})", min(done / total, 1.0) if limit else (i + 1) / total)
        if limit is not None and done >= limit:
            break
    return out


def acquire(
    devices: Devices,
    ws: Workshop,
    net: NetworkCalibration,
    controller: KinematicModel,
    workstation: str,
    rng: np.random.Generator,
    *,
    limit: int | None,
    visits: int,
    progress: Progress | None,
    design: ProcedureOptions | None = None,
    approach_rad: float = 0.0,
) -> tuple[list[StationMeasurement], dict]:
    """The station measurements at a workstation, guided live or as recorded, and the plan's log.

    A live cell is steered: planned configurations (drawn from ``rng``; with ``design.plan ==
    "designed"`` ordered and cut by the I-optimal plan), CCD guidance, readings; every measured
    configuration is visited ``visits`` times in all (the arm leaves and comes back; with
    ``approach_rad`` every reading's visit comes from the pose's pre-pose). A recording gives its
    visits in order (each reading set with the joint values the controller reported).
    """
    recorded = devices.recorded_visits(workstation)
    if recorded is not None:
        return link_repeats(
            [from_readings(ws, net, station, k, q, readings, 0, "recorded") for station, k, q, readings in recorded]
        ), {}
    jobs = station_jobs(ws, net, controller, workstation, rng, limit)
    log: dict = {}
    if design is not None and design.plan == "designed" and jobs:
        jobs, log = designed_order(ws, net, controller, workstation, jobs, design, visits)
    ms = measure_jobs(devices, ws, net, controller, jobs, limit=limit, visits=visits, progress=progress, approach_rad=approach_rad)
    return ms, log


@stage("machining mode", needs=Driving)
def acquisition_stage(
    driving: Driving,
    ws: Workshop,
    devices: Devices,
    options: ProcedureOptions,
    rng: np.random.Generator,
    progress: Progress | None = None,
) -> Acquisition:
    """Measure at the first workstation with the controller's model; the fit's weighted data."""
    net = driving.cameras.network.calibration
    ms, plan = acquire(
        devices,
        ws,
        net,
        driving.controller,
        driving.workstation,
        rng,
        limit=None,
        visits=options.visits,
        progress=progress,
        design=options,
        approach_rad=np.deg2rad(options.approach_deg),
    )
    data, comps = weighted_data(ms, driving.controller, options, f"{ws.name}:{driving.workstation}")
    return Acquisition(driving, tuple(ms), data, comps, plan, len(ws.stations_at(driving.workstation)))
