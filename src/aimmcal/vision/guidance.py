"""Guidance loop: from the rough ``T_world_base`` into the base station's measurable volume.

Sec. III.C / IV.C (machining mode): the controller knows only its *nominal* kinematics, the
rough ``T_world_base`` from the IR array (eq. 1) and the station calibration (``T_world_station``,
the CCD's mounting ``T_station_camera``). It commands the arm, reads the CCD's marker
measurement and the station's "all sensors in range" signal, and corrects its command from
what the CCD reports, until the station can measure (µm level).

Correction rule. At step k the controller commanded the TCP pose ``A_k`` and believes the
marker is at ``b_k = A_k · T_tcp_target · T_target_marker``; the CCD reports it at ``m_k`` (in
the world through ``T_world_station · T_station_camera``). The discrepancy ``D_k = m_k · b_k⁻¹``
(position from the centre, tilt from the marker normal; the rotation about the normal is not
observable and left at zero) is the arm's and base's error, nearly constant over the small
moves of the guidance. The next command aims the marker at the goal ``g`` through that error:
``A_{k+1} = D_k⁻¹ · g · (T_tcp_target · T_target_marker)⁻¹``.

The loop only sees device reports (:class:`CellReading`); the simulator's truth stays in the
simulator (:mod:`aimmcal.simulation.vision`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, check_transform, homogeneous, invert, translation
from aimmcal.vision.marker import MarkerObservation

__all__ = [
    "ArmController",
    "CellReading",
    "GuidancePlan",
    "GuidanceResult",
    "NominalArm",
    "guide_to_station",
    "rotation_between",
]


class ArmController(Protocol):
    """What the AIMM controller computes: nominal kinematics with its current base estimate."""

    def solve(self, T_world_tcp: Array, q0: Array) -> tuple[Array, bool]:
        """Joint values (rad) that put the nominal TCP at ``T_world_tcp`` (4, 4); success flag."""
        ...


@dataclass(frozen=True)
class NominalArm:
    """:class:`ArmController` over an :mod:`aimmcal.kinematics` model (nominal, rough base).

    Attributes
    ----------
    model : aimmcal.kinematics.KinematicModel
        E.g. ``kuka_kr500().with_base(T_world_base_rough)``.
    """

    model: object

    def solve(self, T_world_tcp: Array, q0: Array) -> tuple[Array, bool]:
        from aimmcal.kinematics import inverse_kinematics

        res = inverse_kinematics(self.model, T_world_tcp, q0, tol_mm=1e-4, tol_rad=1e-7)  # type: ignore[arg-type]
        return np.asarray(res.q, dtype=float), bool(res.success)

    def tcp(self, q: ArrayLike) -> Array:
        """Nominal ``T_world_tcp`` (4, 4) at ``q``."""
        from aimmcal.kinematics import forward_kinematics

        return forward_kinematics(self.model, q)  # type: ignore[arg-type]


@dataclass(frozen=True)
class CellReading:
    """What the devices report with the arm at rest at some joint values.

    Attributes
    ----------
    marker : MarkerObservation
        The station CCD's measurement of the marker (camera frame), possibly not ok.
    station_in_range : bool
        Every laser displacement sensor of the station reads within its range.
    """

    marker: MarkerObservation
    station_in_range: bool


@dataclass(frozen=True)
class GuidancePlan:
    """Everything the controller knows about the station and the end-effector (mm).

    Attributes
    ----------
    T_world_station : (4, 4) array
        Station pose from the metrology network.
    T_station_camera : (4, 4) array
        The CCD's mounting on the station (OpenCV camera frame).
    T_station_target_goal : (4, 4) array
        The nominal measuring pose of the target (centre of the measurable volume).
    T_tcp_target : (4, 4) array
        Nominal (CAD) pose of the ceramic target group on the end-effector.
    T_target_marker : (4, 4) array
        Nominal (CAD) pose of the ring marker on the target group.
    approach_standoff_mm : float
        The first command stops this far before the goal, backed off along the station's +z
        (away from the sensors), so a large initial error cannot hit the station.
    """

    T_world_station: Array
    T_station_camera: Array
    T_station_target_goal: Array
    T_tcp_target: Array
    T_target_marker: Array
    approach_standoff_mm: float = 30.0

    def __post_init__(self) -> None:
        for name in ("T_world_station", "T_station_camera", "T_station_target_goal", "T_tcp_target", "T_target_marker"):
            object.__setattr__(self, name, check_transform(getattr(self, name), name))
        if not self.approach_standoff_mm >= 0:
            raise DataError(f"approach_standoff_mm must be >= 0, got {self.approach_standoff_mm}", source="GuidancePlan")

    @property
    def T_world_camera(self) -> Array:
        """``T_world_station · T_station_camera``."""
        return self.T_world_station @ self.T_station_camera

    @property
    def T_world_marker_goal(self) -> Array:
        """Where the marker is when the target is at the goal: ``T_world_station · T_station_target_goal · T_target_marker``."""
        return self.T_world_station @ self.T_station_target_goal @ self.T_target_marker

    @property
    def T_tcp_marker(self) -> Array:
        return self.T_tcp_target @ self.T_target_marker


@dataclass(frozen=True)
class GuidanceResult(Result):
    """Result of :func:`guide_to_station`.

    Attributes
    ----------
    success : bool
        The station reported every sensor in range.
    status : str
        ``"in_range"``, ``"marker_not_found"``, ``"marker_partly_out_of_view"``,
        ``"marker_inconsistent"``, ``"ik_failed"`` or ``"max_corrections"``.
    corrections : int
        Commands issued after the first one (the CCD-based corrections).
    q : (k, n_joints) array
        Joint values of every command, in order.
    commands : (k, 4, 4) array
        Commanded nominal TCP poses ``T_world_tcp`` (mm).
    marker_world : (k, 3) array
        Marker centre in the world as measured by the CCD after each command (NaN if not ok).
    station_in_range : (k,) bool array
    message : str
    """

    success: bool
    status: str
    corrections: int
    q: Array
    commands: Array
    marker_world: Array
    station_in_range: Array
    message: str


def rotation_between(a: ArrayLike, b: ArrayLike) -> Array:
    """Smallest rotation (3, 3) taking unit vector ``a`` to unit vector ``b`` (Rodrigues)."""
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        if c > 0:
            return np.eye(3)
        raise DataError("opposite vectors: the rotation axis is undetermined", source="rotation_between")
    k = v / s
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)


def guide_to_station(
    controller: ArmController,
    cell: Callable[[Array], CellReading],
    plan: GuidancePlan,
    q_start: ArrayLike,
    *,
    max_corrections: int = 6,
    correct_tilt: bool = True,
) -> GuidanceResult:
    """Bring the target into the station's measurable volume, guided by the CCD (Sec. IV.C).

    Parameters
    ----------
    controller : ArmController
        Nominal kinematics with the rough ``T_world_base`` (eq. 1).
    cell : callable
        ``cell(q) -> CellReading``: move to ``q`` (rad), then read the CCD and the station.
    plan : GuidancePlan
    q_start : (n_joints,) array_like
        Start of the first inverse kinematics (selects the arm's branch).
    max_corrections : int
        Give up after this many CCD corrections.
    correct_tilt : bool
        Also correct the orientation error seen in the marker normal.

    Returns
    -------
    GuidanceResult
        Never raises for a failed guidance: ``success`` False with the reason.
    """
    if max_corrections < 0:
        raise DataError(f"max_corrections must be >= 0, got {max_corrections}", source="guide_to_station")
    G = plan.T_world_marker_goal
    T_marker_tcp = invert(plan.T_tcp_marker)
    T_world_camera = plan.T_world_camera
    back = plan.T_world_station[:3, 2] * plan.approach_standoff_mm
    aim = translation(back) @ G @ T_marker_tcp  # first command: before the goal
    q = np.asarray(q_start, dtype=float)
    qs, cmds, mw, rng_ok = [], [], [], []

    def result(success: bool, status: str, message: str) -> GuidanceResult:
        n_joints = q.shape[-1]
        return GuidanceResult(
            success=success,
            status=status,
            corrections=max(len(cmds) - 1, 0),
            q=np.array(qs).reshape(-1, n_joints),
            commands=np.array(cmds).reshape(-1, 4, 4),
            marker_world=np.array(mw).reshape(-1, 3),
            station_in_range=np.array(rng_ok, dtype=bool),
            message=message,
        )

    for k in range(max_corrections + 1):
        q_new, ok = controller.solve(aim, q)
        if not ok:
            return result(False, "ik_failed", f"command {k}: inverse kinematics did not converge")
        q = q_new
        reading = cell(q)
        qs.append(q)
        cmds.append(aim)
        obs = reading.marker
        rng_ok.append(bool(reading.station_in_range))
        mw.append(apply(T_world_camera, obs.position_camera) if obs.success else np.full(3, np.nan))
        if reading.station_in_range:
            return result(True, "in_range", f"in range after {len(cmds) - 1} corrections")
        if not obs.success:
            return result(False, f"marker_{obs.status}", f"command {k}: {obs.message}")
        if k == max_corrections:
            break
        believed = aim @ plan.T_tcp_marker
        measured = _marker_pose_world(T_world_camera, obs, believed, correct_tilt)
        D = measured @ invert(believed)
        aim = invert(D) @ G @ T_marker_tcp
    return result(False, "max_corrections", f"not in range after {max_corrections} corrections")


def _marker_pose_world(T_world_camera: Array, obs: MarkerObservation, believed: Array, tilt: bool) -> Array:
    """Measured marker pose in the world: CCD centre and normal, in-plane rotation from ``believed``."""
    p = apply(T_world_camera, obs.position_camera)
    R = believed[:3, :3]
    if tilt:
        n = T_world_camera[:3, :3] @ obs.normal_camera
        R = rotation_between(R[:, 2], n) @ R
    return homogeneous(R, p)
