"""The measurement covariance of the on-line fit, by component, and the fit's data.

``C = C_station + C_sensor + C_arm (+ C_target)``: station pose errors shared by all measurements of
a station, each measurement's sensor errors, the arm's repeatability ``J_q Σ_q J_qᵀ`` per visit, the
target's certificate shared by every measurement (:func:`covariance_components`; for the measured
orientation's frame points :func:`frame_components`). :func:`weighted_data` gives the fit's
:class:`~aimmcal.identification.data.Measurements` with the covariance the options choose.
"""

from __future__ import annotations

import numpy as np

from aimmcal.errors import IdentificationError, NotMeasurableError
from aimmcal.identification.data import Measurements
from aimmcal.kinematics.fk import joint_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array, skew
from aimmcal.workflow.stages.measurement import FRAME_FLOOR_MM, FRAME_TARGETS, StationMeasurement
from aimmcal.workflow.stages.options import ProcedureOptions

__all__ = ["block_diag", "covariance_components", "frame_components", "to_measurements", "weighted_data"]


def _sigma(cov: Array) -> Array:
    """The per-axis σ ``√(tr C / 3)`` of covariances ``(..., 3, 3)`` (mm)."""
    return np.sqrt(np.trace(cov, axis1=-2, axis2=-1) / 3.0)


def covariance_components(ms: list[StationMeasurement], controller: KinematicModel, joint_sigma_rad: float) -> dict[str, Array]:
    """The measurement covariance ``(3N, 3N)`` of the stacked TCP positions, by component (mm²).

    * ``station`` — all measurements at one station share that station's pose error
      (``T_world_station`` from the network): its contribution, averaged over the station's
      measurements (they lie within a few mm of each other), fills every block of the station;
    * ``sensor`` — each measurement's own sensor contribution on its diagonal block;
    * ``arm`` — the arm's repeatability per visit, ``σ_q² J_p J_pᵀ`` (``J_p`` the positional
      joint Jacobian of the controller's model), on the diagonal blocks;
    * ``target`` — the sphere target's certificate uncertainty, shared by every measurement.

    The station blocks hold the station's pose (network) and geometry (certificate) uncertainty.
    """
    n = len(ms)
    stations = np.array([m.station for m in ms])
    C_st = np.zeros((3 * n, 3 * n))
    for name in dict.fromkeys(stations):
        idx = np.flatnonzero(stations == name)
        shared = np.mean(
            [ms[i].contributions["station_pose"] + ms[i].contributions.get("station_geometry", 0.0) for i in idx], axis=0
        )
        rows = (3 * idx[:, None] + np.arange(3)).ravel()
        C_st[np.ix_(rows, rows)] = np.kron(np.ones((idx.size, idx.size)), shared)
    blocks = np.array([m.contributions["sensor_readings"] for m in ms])
    _, J = joint_jacobian(controller, np.array([m.q for m in ms]))
    Jp = J[:, :3, :]
    arm = joint_sigma_rad**2 * np.einsum("nij,nkj->nik", Jp, Jp)
    out = {"station": C_st, "sensor": block_diag(blocks), "arm": block_diag(arm)}
    if all("target_geometry" in m.contributions for m in ms):
        # one target for every measurement: its as-built geometry is a systematic error shared by all
        # (turned with the target; averaged here like the station blocks)
        out["target"] = np.kron(np.ones((n, n)), np.mean([m.contributions["target_geometry"] for m in ms], axis=0))
    return out


def block_diag(blocks: Array) -> Array:
    """The ``(3N, 3N)`` block-diagonal matrix of ``(N, 3, 3)`` blocks."""
    n = blocks.shape[0]
    C = np.zeros((3 * n, 3 * n))
    idx = np.arange(n)
    C.reshape(n, 3, n, 3)[idx, :, idx, :] = blocks
    return C


def to_measurements(ms: list[StationMeasurement], source: str, *, covariance: Array | None = None) -> Measurements:
    """The measured ones of ``ms`` as :class:`Measurements` (positions, σ, full covariance)."""
    ok = [m for m in ms if m.p_world is not None]
    if not ok:
        raise NotMeasurableError(
            f"{source}: no station became measurable (guidance: "
            f"{', '.join(sorted({m.guidance_status for m in ms})) or 'no reachable configuration'})"
        )
    sig = np.maximum(_sigma(np.array([m.covariance for m in ok])), 1e-6)
    if covariance is not None:
        sig = np.maximum(np.sqrt(np.diag(covariance).reshape(-1, 3).mean(axis=1)), 1e-6)
    return Measurements(
        q=np.array([m.q for m in ok]),
        p_world=np.array([m.p_world for m in ok]),
        sigma_mm=sig,
        source=source,
        covariance_mm2=covariance,
    )


def frame_components(ms: list[StationMeasurement], controller: KinematicModel, joint_sigma_rad: float) -> dict[str, Array]:
    """:func:`covariance_components` for the frame points: ``(9N, 9N)`` per component (mm²).

    The station blocks are exact: measurements ``i``, ``j`` at one station share its pose error,
    ``J_i C_ws J_jᵀ``, plus its geometry (certificate) error, common to the three points; the
    arm term uses each point's own joint Jacobian (``J_v − [p − p_tcp]× J_ω``).
    """
    n = len(ms)
    stations = np.array([m.station for m in ms])
    C_st = np.zeros((9 * n, 9 * n))
    for name in dict.fromkeys(stations):
        idx = np.flatnonzero(stations == name)
        J = np.concatenate([ms[i].frame[1]["station_J"] for i in idx])  # (9k, 6)
        C = ms[idx[0]].frame[1]["station_C"]
        geo = np.mean([ms[i].contributions.get("station_geometry", np.zeros((3, 3))) for i in idx], axis=0)
        rows = (9 * idx[:, None] + np.arange(9)).ravel()
        C_st[np.ix_(rows, rows)] = J @ C @ J.T + np.kron(np.ones((3 * idx.size, 3 * idx.size)), geo)
    sensor = np.zeros((9 * n, 9 * n))
    arm = np.zeros((9 * n, 9 * n))
    _, Jq = joint_jacobian(controller, np.array([m.q for m in ms]))
    for i, m in enumerate(ms):  # per measurement blocks (a few hundred)
        sl = slice(9 * i, 9 * i + 9)
        # the three points of one rigid frame have 6, not 9, independent coordinates: a 1 µm floor per
        # coordinate keeps the covariance regular (the fitted frame targets absorb the rigid constraints)
        sensor[sl, sl] = m.frame[1]["sensor"] + np.eye(9) * FRAME_FLOOR_MM**2
        d = m.frame[0] - m.frame[0][0]
        Jp = np.concatenate([Jq[i, :3] - skew(dv) @ Jq[i, 3:] for dv in d])  # (9, n)
        arm[sl, sl] = joint_sigma_rad**2 * Jp @ Jp.T
    out = {"station": C_st, "sensor": sensor, "arm": arm}
    if all("target_geometry" in m.contributions for m in ms):
        tgt = np.mean([m.contributions["target_geometry"] for m in ms], axis=0)
        out["target"] = np.kron(np.ones((3 * n, 3 * n)), tgt)
    return out


def weighted_data(
    ms: list[StationMeasurement], controller: KinematicModel, options: ProcedureOptions, source: str
) -> tuple[Measurements, dict[str, Array]]:
    """The measured ones of ``ms`` as the fit's data and its covariance components (mm²).

    ``options.weighting``: ``full`` (every component; with ``orientation`` the frame points),
    ``station`` (no arm term) or ``diagonal`` (per-measurement σ only, no components). None
    measured: :class:`~aimmcal.errors.NotMeasurableError` naming the guidance statuses.
    """
    ok = [m for m in ms if m.p_world is not None]
    if not ok:
        to_measurements(ms, source)  # raises with the guidance statuses
    if options.orientation and options.weighting == "full":
        comps = frame_components(ok, controller, options.arm_repeatability_urad * 1e-6)
        C = sum(comps.values())
        data = Measurements(
            q=np.repeat(np.array([m.q for m in ok]), 3, axis=0),
            p_world=np.concatenate([m.frame[0] for m in ok]),
            sigma_mm=np.sqrt(np.diagonal(C).reshape(-1, 3).mean(axis=1)),
            source=source,
            covariance_mm2=C,
            target=np.tile(["", *FRAME_TARGETS], len(ok)),
        )
        return data, comps
    comps = covariance_components(ok, controller, options.arm_repeatability_urad * 1e-6)
    if options.weighting == "station":
        comps.pop("arm")
    elif options.weighting == "diagonal":
        d = np.diagonal(sum(comps.values())).reshape(-1, 3).mean(axis=1)
        return Measurements(
            q=np.array([m.q for m in ok]), p_world=np.array([m.p_world for m in ok]), sigma_mm=np.sqrt(d), source=source
        ), {}
    elif options.weighting != "full":
        raise IdentificationError(f"unknown weighting {options.weighting!r} (expected full, station or diagonal)")
    return to_measurements(ok, source, covariance=sum(comps.values())), comps
