"""Global calibration of the measurement network (paper IV.B, Figs. 7 and 10): entry point (a).

Pipeline: every observation station (4+ trackers) is self-calibrated from its distances
(:func:`~aimmcal.metrology.multilateration.self_calibrate`); the stations are tied together by
their common points (:func:`~aimmcal.metrology.transfer.station_transfer` for two,
:func:`~aimmcal.metrology.adjustment.adjust_stations` for more); each base station's SMRs, measured
by some observation station, give ``T_world_station`` with covariance
(:func:`~aimmcal.metrology.base_station.locate_station`).

The **world frame** is the gauge frame of the reference observation station, unless
``world_points`` (monuments with known world coordinates measured by the reference station) are
given, in which case ``T_world_reference`` is fitted to them first.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError
from aimmcal.metrology.base_station import BaseStation, locate_station
from aimmcal.metrology.multilateration import DistanceReadings, NetworkSolution, self_calibrate
from aimmcal.metrology.transfer import PointSet, UncertainPose, adjust_stations, station_transfer
from aimmcal.result import Result

__all__ = ["NetworkCalibration", "calibrate_network", "network_point_set"]


def network_point_set(solution: NetworkSolution, name: str = "") -> PointSet:
    """The points of a self-calibrated station as a :class:`PointSet` with their covariances."""
    return PointSet(solution.point_ids, solution.point_positions, solution.point_covariances, name)


@dataclass(frozen=True)
class NetworkCalibration(Result):
    """Result of :func:`calibrate_network` (a failed step raises, so ``success`` is always True).

    Attributes
    ----------
    reference : str
        The observation station whose gauge frame is (or is tied to) the world.
    solutions : dict str -> NetworkSolution
        Per observation station, in its own gauge frame.
    T_world_observation : dict str -> UncertainPose
        Pose of each observation station's gauge frame in the world.
    T_world_station : dict str -> UncertainPose
        Pose of each base station in the world with covariance (rad, mm; world-frame perturbation).
    smr_observer : dict str -> str
        Which observation station measured each base station's SMRs.
    """

    reference: str
    solutions: dict[str, NetworkSolution]
    T_world_observation: dict[str, UncertainPose]
    T_world_station: dict[str, UncertainPose]
    smr_observer: dict[str, str]

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "calibrated"

    @property
    def message(self) -> str:
        return f"{len(self.solutions)} observation stations, {len(self.T_world_station)} base stations located"


def calibrate_network(
    observations: Mapping[str, DistanceReadings],
    base_stations: Sequence[BaseStation],
    *,
    reference: str | None = None,
    offsets: bool = False,
    world_points: PointSet | None = None,
    initial_trackers: Mapping[str, np.ndarray] | None = None,
    smr_point_covariance: np.ndarray | None = None,
) -> NetworkCalibration:
    """Calibrate the whole network and give ``T_world_station`` for every base station.

    Parameters
    ----------
    observations : mapping name -> DistanceReadings
        Distance readings of each observation station; point ids name physical SMR positions
        (common points are those with the same id in several stations). Each base station's SMR
        ids must all be read by at least one observation station.
    base_stations : sequence of BaseStation
    reference : str, optional
        Observation station defining the world (default: the first).
    offsets : bool
        Estimate per-tracker distance offsets.
    world_points : PointSet, optional
        Monuments with known world coordinates (and covariances) read by the reference station.
    initial_trackers : mapping name -> (m, 3) array, optional
        Approximate tracker positions for stations where the closed-form start is not possible.
    smr_point_covariance : (3, 3) array, optional
        Extra covariance (mm^2) of each base-station SMR about its nest point — the SMR's centring
        and the nest's re-seating, invisible to the distances
        (:meth:`~aimmcal.metrology.tracker.TrackerErrors.point_covariance`). Added to the SMRs'
        world covariances before ``T_world_station`` is fitted. Default none.

    Returns
    -------
    NetworkCalibration

    Raises
    ------
    DataError
        Unknown reference, stations without >= 3 common points, SMRs nobody measured, and every
        error of the underlying steps.
    """
    names = list(observations)
    if not names:
        raise DataError("no observation stations given", source="calibrate_network")
    ref = names[0] if reference is None else reference
    if ref not in observations:
        raise DataError(f"reference {ref!r} not among the observation stations {names}", source="calibrate_network")
    init = dict(initial_trackers or {})
    sols = {n: self_calibrate(observations[n], offsets=offsets, initial_trackers=init.get(n)) for n in names}
    sets = {n: network_point_set(s, n) for n, s in sols.items()}
    T_world_ref = _world_from_reference(world_points, sets[ref])
    T_ref_obs = _tie_stations(sets, ref)
    T_world_obs = {n: T_world_ref.compose(T_ref_obs[n]) for n in names}
    poses, observer = {}, {}
    for bs in base_stations:
        n = _observer_of(bs, sols, ref)
        poses[bs.name] = _locate_base_station(bs, sols[n], T_world_obs[n], smr_point_covariance)
        observer[bs.name] = n
    return NetworkCalibration(ref, sols, T_world_obs, poses, observer)


def _identity_pose() -> UncertainPose:
    return UncertainPose(np.eye(4), np.zeros((6, 6)))


def _world_from_reference(world_points: PointSet | None, reference: PointSet) -> UncertainPose:
    """``T_world_reference``: fitted to the monuments the reference station read, else the identity."""
    if world_points is None:
        return _identity_pose()
    in_ref = set(reference.ids)
    common = [i for i in world_points.ids if i in in_ref]
    return station_transfer(world_points, reference, ids=common).pose


def _tie_stations(sets: Mapping[str, PointSet], ref: str) -> dict[str, UncertainPose]:
    """``T_ref_observation`` of every station from the common points: one transfer for two
    stations, the joint adjustment for more."""
    names = list(sets)
    if len(names) == 1:
        return {ref: _identity_pose()}
    if len(names) > 2:
        return adjust_stations(sets, ref).poses
    other = names[1] if names[0] == ref else names[0]
    in_other = set(sets[other].ids)
    common = [i for i in sets[ref].ids if i in in_other]
    if len(common) < 3:
        raise DataError(f"stations {ref} and {other} share {len(common)} points, need >= 3", source="calibrate_network")
    return {ref: _identity_pose(), other: station_transfer(sets[ref], sets[other], ids=common).pose}


def _observer_of(bs: BaseStation, sols: Mapping[str, NetworkSolution], ref: str) -> str:
    """The first observation station (the reference first) that read all of ``bs``'s SMRs."""
    names = list(sols)
    for n in [ref] + [x for x in names if x != ref]:
        if set(bs.smr_ids) <= set(sols[n].point_ids):
            return n
    raise DataError(
        f"base station {bs.name}: SMRs {list(bs.smr_ids)} are not all read by any one observation station",
        source="calibrate_network",
    )


def _locate_base_station(
    bs: BaseStation, sol: NetworkSolution, T_world_obs: UncertainPose, smr_point_covariance: np.ndarray | None
) -> UncertainPose:
    """``T_world_station`` from the station's SMRs as ``sol`` measured them, in the world, with their
    joint covariance (plus ``smr_point_covariance`` per SMR)."""
    local = sol.point_positions[sol.point_index(bs.smr_ids)]
    C_local = sol.joint_point_covariance(bs.smr_ids)
    p_world, C_world = T_world_obs.transform_points_joint(local, C_local)
    if smr_point_covariance is not None:
        Cp = np.asarray(smr_point_covariance, dtype=float)
        if Cp.shape != (3, 3) or not np.isfinite(Cp).all():
            raise DataError(f"smr_point_covariance must be a finite (3, 3) array, got {Cp.shape}", source="calibrate_network")
        C_world = C_world + np.kron(np.eye(len(bs.smr_ids)), Cp)
    blocks = np.stack([C_world[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(len(bs.smr_ids))])
    smr = PointSet(bs.smr_ids, p_world, blocks, "world")
    return locate_station(bs, smr, joint_covariance=C_world)
