"""Identification from full TCP poses (position and orientation), e.g. a laser tracker with a
6-DoF probe or a base station that reports ``T_station_target``.

Residuals per pose: the position difference ``p_meas − p_model`` (mm) divided by ``sigma_mm`` and
the rotation ``log(R_meas · R_modelᵀ)`` (rad, world frame) divided by ``orientation_sigma_rad``;
the Jacobian is the analytic pose Jacobian (:func:`aimmcal.kinematics.identification_jacobian`
with ``kind="pose"``), exact at a zero residual. The model must carry a 6-DoF tool (``tool.rx``,
``tool.ry``, ``tool.rz``): the measured TCP frame's orientation on the flange is itself unknown.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from aimmcal._threads import one_blas_thread
from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, covariance_from_jacobian
from aimmcal.identification.identifiability import analyze_identifiability
from aimmcal.kinematics.fk import chain_transform, identification_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array


def with_six_dof_tool(model: KinematicModel, data: Measurements) -> KinematicModel:
    """``model`` with a 6-DoF tool whose rotation is the mean measured flange-to-TCP rotation.

    The tool point is kept; the rotation is the chordal mean of ``R_flangeᵀ · R_measured`` over
    the poses (the model's base must already be in the measurements' world frame).
    """
    if not data.has_orientation:
        raise IdentificationError(f"{data.source}: orientations are needed to initialise a 6-DoF tool")
    if model.n_tool_elements == 6:
        return model
    R_flange = Rotation.from_matrix(chain_transform(model, "world", "flange", data.q)[:, :3, :3])
    rot = (R_flange.inv() * Rotation.from_matrix(data.R_world)).mean()
    joints = [model.joint_spec(j) for j in range(model.n_joints)]
    return KinematicModel.from_joints(
        model.name,
        joints,
        base=[model[n] for n in model.base_parameter_names],
        tool=[model["tool.x"], model["tool.y"], model["tool.z"], *rot.as_euler("XYZ")],
        tools={t: [model[f"tool[{t}].{a}"] for a in "xyz"] for t in model.targets},
        load=model.load,
        compliance={j + 1: c for j, c in enumerate(model.compliance_vector()) if c != 0.0},
        transmission=model.transmission_values(),
    )


def _pose_residuals(model: KinematicModel, data: Measurements, params: Array) -> tuple[Array, Array]:
    T = chain_transform(model, "world", "tcp", data.q, parameters=params)
    dp = data.p_world - T[:, :3, 3]
    dphi = Rotation.from_matrix(data.R_world @ np.swapaxes(T[:, :3, :3], 1, 2)).as_rotvec()
    return dp, dphi


def _check_pose_request(nominal: KinematicModel, data: Measurements, orientation_sigma_rad: float) -> None:
    data.check_for(nominal.n_joints)
    if data.target is not None:
        raise IdentificationError(f"{data.source}: identify_pose fits one tool point; rows with targets need identify_joint")
    if not data.has_orientation:
        raise IdentificationError(f"{data.source}: pose identification needs measured orientations (R_world)")
    if nominal.n_tool_elements != 6:
        raise IdentificationError(
            f"{nominal.name}: pose identification needs a 6-DoF tool (tool.rx, tool.ry, tool.rz): "
            "the measured frame's orientation on the flange is unknown"
        )
    if not (np.isfinite(orientation_sigma_rad) and orientation_sigma_rad > 0):
        raise IdentificationError(f"orientation_sigma_rad must be finite and > 0, got {orientation_sigma_rad}")


def _position_sigmas(data: Measurements, sigma_mm: float | None) -> Array:
    """Per-row position σ ``(N,)`` (mm): ``sigma_mm``, else the data's, else 1."""
    if sigma_mm is not None:
        return np.full(len(data), float(sigma_mm))
    if data.sigma_mm is not None:
        return np.asarray(data.sigma_mm, dtype=float)
    return np.ones(len(data))


@dataclass(frozen=True, eq=False)
class _PoseProblem:
    """Whitened pose residuals ``(δp / σ_p, δφ / σ_φ)`` ``(6N,)`` of the free parameters ``x`` (columns ``idx``)."""

    start: KinematicModel
    data: Measurements
    idx: Array
    base: Array
    sp: Array
    so: float

    def params(self, x: Array) -> Array:
        p = self.base.copy()
        p[self.idx] = x
        return p

    def fun(self, x: Array) -> Array:
        dp, dphi = _pose_residuals(self.start, self.data, self.params(x))
        return np.concatenate([dp / self.sp[:, None], dphi / self.so], axis=1).ravel()

    def jac(self, x: Array) -> Array:
        J = identification_jacobian(self.start, self.data.q, kind="pose", parameters=self.params(x))[:, :, self.idx]
        J = np.concatenate([J[:, :3] / self.sp[:, None, None], J[:, 3:] / self.so], axis=1)
        return -J.reshape(-1, len(self.idx))


@one_blas_thread
def identify_pose(
    nominal: KinematicModel,
    data: Measurements,
    *,
    orientation_sigma_rad: float,
    sigma_mm: float | None = None,
    free: Sequence[str] | None = None,
    initial: KinematicModel | None = None,
    max_nfev: int = 200,
) -> CalibrationResult:
    """Fit all parameters identifiable from full poses (module docs).

    Parameters
    ----------
    nominal : KinematicModel
        With a 6-DoF tool.
    data : Measurements
        With ``R_world`` (measured TCP orientations).
    orientation_sigma_rad : float
        Standard uncertainty of each measured rotation component (rad).
    sigma_mm : float, optional
        Position uncertainty per axis (mm); default ``data.sigma_mm`` or 1.
    free, initial, max_nfev
        As in :func:`aimmcal.identification.fit.identify_joint`.

    Returns
    -------
    CalibrationResult
        ``residuals`` are the position residuals (N, 3) mm; ``sigma_hat`` their per-axis RMS.
    """
    _check_pose_request(nominal, data, orientation_sigma_rad)
    start = nominal if initial is None else initial
    report = analyze_identifiability(start, data.q, kind="pose", candidates=free)
    names = report.free if free is None else tuple(n for n in nominal.parameter_names if n in set(free))
    idx = np.array(nominal.index(list(names)), dtype=int)
    need = max(len(idx), report.structural_rank if free is None else 0)
    if 6 * len(data) < need:
        raise IdentificationError(
            f"{data.source}: {len(data)} usable poses give {6 * len(data)} equations for {need} identifiable "
            f"parameters; need at least {int(np.ceil(need / 6))} poses"
        )
    problem = _PoseProblem(start, data, idx, start.parameters.copy(), _position_sigmas(data, sigma_mm), orientation_sigma_rad)
    sol = least_squares(
        problem.fun,
        problem.base[idx],
        jac=problem.jac,
        x_scale="jac",
        method="trf",
        max_nfev=max_nfev,
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
    )
    model = start.with_parameters(problem.params(sol.x))
    dp, _ = _pose_residuals(model, data, model.parameters)
    cov, s = covariance_from_jacobian(-problem.jac(sol.x), sol.fun, len(idx))
    J = identification_jacobian(model, data.q)[:, :, idx].reshape(-1, len(idx))
    return CalibrationResult(
        method="pose",
        nominal=nominal,
        model=model,
        free=names,
        estimate=sol.x.copy(),
        std=np.sqrt(np.diag(cov)),
        covariance=cov,
        residuals=dp,
        sigma_hat=float(np.sqrt((dp**2).sum() / max(dp.size - len(idx) // 2, 1))),
        variance_factor=float(s**2),
        identifiability=report,
        jacobian=J,
        iterations=int(sol.nfev),
        solver_status=int(sol.status),
        message=str(sol.message),
        success=bool(sol.status > 0),
    )
