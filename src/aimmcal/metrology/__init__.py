"""Measurement network (paper section IV): laser trackers, multilateration, station transfer, base stations.

Modules (one concept each; see ``docs/metrology.md``):

* :mod:`~aimmcal.metrology.tracker` — eq. (3), tracker specifications (MPE -> sigma), noisy readings;
* :mod:`~aimmcal.metrology.distances` — the distance readings of an observation station and the gauge;
* :mod:`~aimmcal.metrology.multilateration` — eqs. (4)-(5), self-calibration of an observation station;
* :mod:`~aimmcal.metrology.precision` — the predicted precision of a planned station layout;
* :mod:`~aimmcal.metrology.uncertain` — :class:`UncertainPose`, :class:`PointSet`, joint point covariances;
* :mod:`~aimmcal.metrology.transfer` — eq. (6), station transfer between two stations;
* :mod:`~aimmcal.metrology.adjustment` — the joint adjustment of several stations;
* :mod:`~aimmcal.metrology.station_model` — the base-station fixture: design, certified
  geometry, measurability (the as-built geometry, thermal growth and simulated readings are
  :mod:`aimmcal.simulation.stations`');
* :mod:`~aimmcal.metrology.base_station` — from readings to sphere centres, target pose, TCP in world
  (re-exports the fixture model);
* :mod:`~aimmcal.metrology.network` — entry point (a): calibrate the network -> ``T_world_station``;
* :mod:`~aimmcal.metrology.files` — CSV formats for real readings.

The two workshop entry points are :func:`calibrate_network` (a) and :func:`measure_tcp` (b).
"""

from aimmcal.metrology.base_station import (
    BaseStation,
    SensorReadings,
    SphereTarget,
    TcpMeasurement,
    certified_station,
    certified_target,
    design_base_station,
    locate_station,
    locate_target,
    measurable,
    measurable_volume,
    measure_tcp,
)
from aimmcal.metrology.multilateration import (
    DistanceReadings,
    NetworkPrecision,
    NetworkSolution,
    network_precision,
    self_calibrate,
)
from aimmcal.metrology.network import NetworkCalibration, calibrate_network
from aimmcal.metrology.tracker import AT960, IGPS, TRACKER_ERRORS_PAPER_SPEC, TrackerErrors, TrackerSpec
from aimmcal.metrology.transfer import JointPointCovariance, PointSet, UncertainPose, adjust_stations, station_transfer

__all__ = [
    "AT960",
    "IGPS",
    "JointPointCovariance",
    "BaseStation",
    "DistanceReadings",
    "NetworkCalibration",
    "NetworkPrecision",
    "NetworkSolution",
    "PointSet",
    "SensorReadings",
    "SphereTarget",
    "TRACKER_ERRORS_PAPER_SPEC",
    "TcpMeasurement",
    "TrackerErrors",
    "TrackerSpec",
    "UncertainPose",
    "adjust_stations",
    "calibrate_network",
    "certified_station",
    "certified_target",
    "design_base_station",
    "locate_station",
    "locate_target",
    "measurable",
    "measurable_volume",
    "measure_tcp",
    "network_precision",
    "self_calibrate",
    "station_transfer",
]
