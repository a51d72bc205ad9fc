"""Stage 6, evaluation and compensation: the calibration's predicted error where the task is.

The predicted TCP error on planned task configurations (in the workstation's task volume when it
has one, :mod:`aimmcal.workflow.task`): the calibrated model's parameter uncertainty, the arm's
repeatability at that visit and the model inadequacy from held-out stations
(:mod:`aimmcal.workflow.inadequacy`); its budget by covariance component; the **compensation**
(joint targets from the calibrated model); with ``validation_fraction`` > 0, measured errors on the
held-out measurements.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.kinematics.fk import forward_kinematics, identification_jacobian, joint_jacobian
from aimmcal.kinematics.ik import IKResult, inverse_kinematics
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array
from aimmcal.workflow.inadequacy import Inadequacy, held_out_stations
from aimmcal.workflow.stages.chain import StageResult, stage
from aimmcal.workflow.stages.identification import Identification
from aimmcal.workflow.stages.options import ProcedureOptions
from aimmcal.workflow.task import workstation_task_configurations
from aimmcal.workflow.variance import predicted_error_budget, rescaled
from aimmcal.workflow.workshop import Workshop

__all__ = ["Evaluation", "compensation", "evaluation_stage", "predicted_error_mm", "validation_errors"]


@dataclass(frozen=True, eq=False)
class Evaluation(StageResult):
    """The predicted task-pose errors, their budget and the compensation at the task poses."""

    stage = "evaluation"

    identification: Identification
    task_q: Array  # task configurations (N, n_joints)
    desired: Array  # the task poses as the controller plans them (N, 4, 4)
    compensation: IKResult  # joint targets from the calibrated model
    joint_variance_rad2: float  # the arm's per-visit joint variance in the prediction (0: not predicted)
    inadequacy: Inadequacy | None  # from held-out stations (None: not estimated)
    predicted_after_mm: Array  # E‖δp‖ at the task poses, every term (N,)
    predicted_parametric_mm: Array  # the same without the model inadequacy (N,)
    predicted_parameters_mm: Array  # the parameter uncertainty alone (N,)
    budget_mm: dict  # RMS task-pose error by covariance component (empty: diagonal weights)
    validation_before_mm: Array | None  # ‖measured − nominal‖ at the held-out measurements (None: none)
    validation_after_mm: Array | None  # ‖measured − calibrated‖ there

    @property
    def inadequacy_mm2(self) -> float:
        return self.inadequacy.variance_mm2 if self.inadequacy is not None else 0.0

    @property
    def message(self) -> str:
        inad = self.inadequacy
        held = (
            ""
            if inad is None
            else f" (parametric {self.predicted_parametric_mm.mean():.4f}, model inadequacy {inad.sigma_mm:.4f} mm per axis)"
        )
        comp = self.compensation
        return (
            f"predicted task-pose error {self.predicted_after_mm.mean():.4f} mm{held}; "
            f"{comp.solved.sum()} of {len(self.task_q)} task poses compensated"
        )


def predicted_error_mm(
    result: CalibrationResult, q: Array, joint_variance_rad2: float, *, samples: int = 4000, inadequacy_mm2: float = 0.0
) -> Array:
    """``E‖δp‖`` at each configuration with ``δp ~ N(0, J Σ Jᵀ + σ_q² J_q J_qᵀ + σ_m² I)``: the
    calibrated model's parameter uncertainty, at that visit the arm's own repeatability, and the
    model inadequacy per axis (:mod:`aimmcal.workflow.inadequacy`; 0: none)."""
    C = result.predicted_tcp_covariance(q)
    if inadequacy_mm2 > 0:
        C = C + inadequacy_mm2 * np.eye(3)
    if joint_variance_rad2 > 0:
        _, Jq = joint_jacobian(result.model, q)
        C = C + joint_variance_rad2 * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3])
    w = np.clip(np.linalg.eigvalsh(C), 0.0, None)
    z2 = np.random.default_rng(0).standard_normal((samples, 3)) ** 2
    return np.sqrt(np.einsum("nk,sk->ns", w, z2)).mean(axis=-1)


def compensation(controller: KinematicModel, model: KinematicModel, task_q: Array) -> tuple[Array, IKResult]:
    """The task poses as the controller plans them ``(N, 4, 4)`` and the joint targets that reach them
    by the calibrated ``model``; refused (:class:`~aimmcal.errors.IdentificationError`) when its
    inverse kinematics fails at every task pose."""
    desired = forward_kinematics(controller, task_q)
    comp = inverse_kinematics(model, desired, task_q, tol_mm=1e-6, tol_rad=1e-9)
    if not comp.solved.any():
        raise IdentificationError("compensation: inverse kinematics of the calibrated model failed at every task pose")
    return desired, comp


def _inadequacy(ident: Identification, opt: ProcedureOptions) -> Inadequacy | None:
    """The model inadequacy from held-out stations with the final structure and weights (data rows:
    one per measurement, or three with the orientation's frame points); None: not estimated."""
    comps = ident.components
    if not (opt.inadequacy and comps and opt.weighting == "full"):
        return None
    acq = ident.acquisition
    st_rows = np.array([m.station for m in acq.measurements if m.p_world is not None])
    if len(acq.data) != len(st_rows):
        st_rows = np.repeat(st_rows, len(acq.data) // len(st_rows))
    if ident.validation is not None:
        st_rows = st_rows[np.isin(acq.data.rows, ident.data.rows)]
    if opt.transmission:  # each fold chooses its terms again (the choice was made on every station)
        from aimmcal.workflow.stages.identification import SelectingFit

        fit = SelectingFit.of(ident, opt)
    else:
        fit = replace(ident.structure, start=ident.result.model)
    return held_out_stations(fit, rescaled(ident.data, comps, ident.variance.components), st_rows)


def _budget(ident: Identification, task_q: Array, joint_variance_rad2: float | None, inad: Inadequacy | None) -> dict:
    """RMS task-pose error by covariance component (:func:`~aimmcal.workflow.variance.predicted_error_budget`),
    with the arm's visit (``joint_variance_rad2``; None: without it) and the model inadequacy."""
    if not ident.components:
        return {}
    result = ident.result
    _, Jq = joint_jacobian(result.model, task_q)
    visit = joint_variance_rad2 * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3]) if joint_variance_rad2 is not None else None
    Jt = identification_jacobian(result.model, task_q)[..., result.model.index(list(result.free))]
    budget = predicted_error_budget(result, ident.components, ident.variance.components, Jt, visit)
    if inad is not None:
        budget["model_inadequacy"] = float(np.sqrt(3.0 * inad.variance_mm2))
        budget["total"] = float(np.hypot(budget["total"], budget["model_inadequacy"]))
    return budget


def validation_errors(validation: Measurements, controller: KinematicModel, model: KinematicModel) -> tuple[Array, Array]:
    """``‖p_meas − p(q)‖`` at the held-out measurements by the controller's and by the calibrated model (mm)."""
    before = np.linalg.norm(validation.p_world - forward_kinematics(controller, validation.q)[:, :3, 3], axis=1)
    after = np.linalg.norm(validation.p_world - forward_kinematics(model, validation.q)[:, :3, 3], axis=1)
    return before, after


@stage("evaluation", needs=Identification)
def evaluation_stage(ident: Identification, ws: Workshop, options: ProcedureOptions, rng: np.random.Generator) -> Evaluation:
    """Predict the error at the first workstation's task poses (drawn from ``rng``) and compensate them."""
    drv = ident.acquisition.driving
    result = ident.result
    # task poses in the workstation's task volume (or over the joint space), 5° inside the joint limits
    task_q = workstation_task_configurations(ws, drv.workstation, drv.controller, rng)
    desired, comp = compensation(drv.controller, result.model, task_q)
    arm_var = (options.arm_repeatability_urad * 1e-6) ** 2 * ident.variance.components.get("arm", 1.0)
    joint_var = arm_var if options.weighting == "full" else 0.0
    inad = _inadequacy(ident, options)
    inad_var = inad.variance_mm2 if inad is not None else 0.0
    validation = (None, None)
    if ident.validation is not None:
        validation = validation_errors(ident.validation, drv.controller, result.model)
    return Evaluation(
        ident,
        task_q,
        desired,
        comp,
        joint_var,
        inad,
        predicted_error_mm(result, task_q, joint_var, inadequacy_mm2=inad_var),
        predicted_error_mm(result, task_q, joint_var),
        result.predicted_error_mm(task_q),
        _budget(ident, task_q, arm_var if options.weighting == "full" else None, inad),
        *validation,
    )
