"""One guided station measurement: the approach, the CCD guidance, the station's readings.

A :class:`StationMeasurement` is what one visit of a base station gave: the joint values the arm
stood at, the TCP in the world with its covariance (and its parts), or the reason there is none.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from aimmcal.kinematics.model import KinematicModel
from aimmcal.metrology.base_station import measure_tcp
from aimmcal.metrology.network import NetworkCalibration
from aimmcal.result import Result
from aimmcal.transforms import Array, invert
from aimmcal.vision.guidance import GuidancePlan, NominalArm, guide_to_station
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.workshop import Workshop, rotated, station_designs

__all__ = [
    "FRAME_FLOOR_MM",
    "FRAME_LEG_MM",
    "FRAME_TARGETS",
    "GROSS_SIGMA0",
    "StationMeasurement",
    "approach",
    "frame_points",
    "from_readings",
    "link_repeats",
    "measure_at",
    "pre_pose",
    "read_station",
]


def pre_pose(q: Array, approach_rad: float) -> Array:
    """The pre-pose ``q − approach`` (rad, every joint; rows are configurations) from which ``q`` is
    approached with every joint moving upward (:attr:`ProcedureOptions.approach_deg`)."""
    return np.asarray(q, dtype=float) - float(approach_rad)


def approach(devices: Devices, q: Array, approach_rad: float) -> None:
    """Move to ``q`` through its pre-pose (approach 0: straight to ``q``)."""
    if approach_rad > 0:
        devices.move_to(pre_pose(q, approach_rad))
    devices.move_to(q)


@dataclass(frozen=True, eq=False)
class StationMeasurement(Result):
    """One guided measurement: where the arm was, what the station reported.

    ``success``: the station measured the TCP (``p_world`` is set); ``status`` ``"measured"`` or
    ``"not_measured"``; ``message``: :attr:`reason`.
    """

    station: str
    rotation: int
    q: Array
    p_world: Array | None
    covariance: Array | None
    corrections: int
    guidance_status: str
    reason: str
    contributions: dict | None = None  # "station_pose" and "sensor_readings" parts of the covariance (mm²)
    repeat_of: int | None = None  # index of the measurement this one repeats
    #: The measured TCP frame as three points (TCP, TCP + L·x, TCP + L·y of the TCP frame, world, mm)
    #: and their covariance parts: "sensor" (9, 9), "station_J" (9, 6) and "station_C" (6, 6) of the
    #: station's pose, for the orientation the stations measure (see :func:`frame_points`).
    frame: tuple | None = None

    @property
    def success(self) -> bool:
        return self.p_world is not None

    @property
    def status(self) -> str:
        return "measured" if self.success else "not_measured"

    @property
    def message(self) -> str:
        return self.reason


def guidance_plan(ws: Workshop, net: NetworkCalibration, station: str, k: int) -> GuidancePlan:
    """What the CCD guidance needs for station ``station`` and target turn ``k``: the station's pose
    from the network, the camera and the target's nominal measuring pose, the turned target."""
    st, tg = station_designs(ws)[station]
    return GuidancePlan(
        T_world_station=net.T_world_station[station].T,
        T_station_camera=ws.T_station_camera,
        T_station_target_goal=st.T_station_target_nominal,
        T_tcp_target=rotated(invert(tg.T_target_tcp), k, ws.rotations),
        T_target_marker=ws.T_target_marker,
    )


#: Length (mm) of the frame points' legs: the measured TCP orientation enters the fit as two points
#: 100 mm from the TCP along the TCP frame's x and y axes (targets ``frame_x``, ``frame_y``).
FRAME_LEG_MM = 100.0
FRAME_TARGETS = ("frame_x", "frame_y")
FRAME_FLOOR_MM = 1e-3


def frame_points(ws: Workshop, net: NetworkCalibration, station: str, k: int, tp) -> tuple:
    """The measured TCP frame as three world points and the parts of their covariance.

    The station measures the target's whole pose (``tp.pose``: ``T_station_target`` with its
    6×6 covariance); the TCP frame follows from the end-effector design, turned with the target.
    The points ``TCP``, ``TCP + L x̂``, ``TCP + L ŷ`` carry the orientation to a position-only fit.
    Returns ``(points (3, 3), {"sensor": (9, 9), "station_J": (9, 6), "station_C": (6, 6)})``.
    """
    _, tg = station_designs(ws)[station]
    T_target_tcp = invert(rotated(invert(tg.T_target_tcp), k, ws.rotations))
    legs = np.array([[0.0, 0.0, 0.0], [FRAME_LEG_MM, 0.0, 0.0], [0.0, FRAME_LEG_MM, 0.0]])
    p_target = legs @ T_target_tcp[:3, :3].T + T_target_tcp[:3, 3]
    p_station, C_station = tp.pose.transform_points_joint(p_target)
    T_ws = net.T_world_station[station]
    R = T_ws.T[:3, :3]
    Rb = np.kron(np.eye(3), R)
    J = T_ws.point_jacobian(p_station).reshape(9, 6)
    points = p_station @ R.T + T_ws.T[:3, 3]
    return points, {"sensor": Rb @ C_station @ Rb.T, "station_J": J, "station_C": T_ws.covariance}


#: A reading set whose sphere centres disagree with the target's rigid layout by more than this
#: σ0 (≈ 1 expected; at most 2.9 over the 259 sets of a default run) holds a gross reading error
#: (a displacement sensor millimetres off): it is excluded and reported, never fitted.
GROSS_SIGMA0 = 10.0


def from_readings(
    ws: Workshop,
    net: NetworkCalibration,
    station: str,
    k: int,
    q: Array,
    readings,
    corrections: int,
    status: str,
    repeat_of: int | None = None,
) -> StationMeasurement:
    """The measurement of station ``station`` (target turn ``k``) from its laser ``readings`` with the
    arm at ``q``: the TCP in the world and its covariance, or why there is none (not measurable, a
    gross reading error, :data:`GROSS_SIGMA0`)."""
    st, tg = station_designs(ws)[station]
    m = measure_tcp(st, tg, net.T_world_station[station], readings)
    if not m.success:
        return StationMeasurement(station, k, q, None, None, corrections, status, m.message, repeat_of=repeat_of)
    s0 = m.target.sigma0
    if np.isfinite(s0) and s0 > GROSS_SIGMA0:
        why = (
            f"gross reading error: the readings disagree with the target's sphere layout by σ0 = {s0:.3g} "
            f"(≈ 1 expected, bound {GROSS_SIGMA0:g}); excluded"
        )
        return StationMeasurement(station, k, q, None, None, corrections, status, why, repeat_of=repeat_of)
    return StationMeasurement(
        station,
        k,
        q,
        m.p_world,
        m.covariance,
        corrections,
        status,
        "measured",
        m.contributions,
        repeat_of,
        frame_points(ws, net, station, k, m.target),
    )


def read_station(
    ws: Workshop,
    net: NetworkCalibration,
    devices: Devices,
    station: str,
    k: int,
    q: Array,
    corrections: int,
    status: str,
    repeat_of: int | None = None,
) -> StationMeasurement:
    """:func:`from_readings` of the readings the station gives now (the arm at rest at ``q``)."""
    return from_readings(ws, net, station, k, q, devices.station_readings(station, k), corrections, status, repeat_of)


def measure_at(
    devices: Devices,
    ws: Workshop,
    net: NetworkCalibration,
    controller: KinematicModel,
    station: str,
    k: int,
    q_start: Array,
    approach_rad: float = 0.0,
) -> StationMeasurement:
    """Guide the arm from ``q_start`` into the station's measurable volume (CCD, the controller's
    model) and read the station; with ``approach_rad`` the guided pose is reached again from its
    pre-pose first. A guidance that fails gives a measurement without a TCP, naming why."""

    def read(q: Array):
        devices.move_to(q)
        return devices.ccd_reading(station, k)

    g = guide_to_station(
        NominalArm(controller), read, guidance_plan(ws, net, station, k), q_start, max_corrections=ws.max_corrections
    )
    if not g.success:
        return StationMeasurement(station, k, np.asarray(q_start), None, None, g.corrections, g.status, g.message)
    if approach_rad > 0:  # the guided pose, reached again from its pre-pose
        approach(devices, g.q[-1], approach_rad)
    return read_station(ws, net, devices, station, k, g.q[-1], g.corrections, g.status)


def link_repeats(ms: list[StationMeasurement]) -> list[StationMeasurement]:
    """Mark recorded measurements whose joint values repeat an earlier one's (the same visit target)."""
    seen: dict[tuple, int] = {}
    out = []
    for i, m in enumerate(ms):
        key = (m.station, m.rotation, tuple(np.round(np.asarray(m.q), 9)))
        out.append(replace(m, repeat_of=seen[key]) if key in seen else m)
        seen.setdefault(key, i)
    return out
