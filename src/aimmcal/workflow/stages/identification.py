"""Stage 5, identification and model selection: the complete parameter set, identified on site.

Generalised least squares with the measurement covariance ``C = C_station + C_sensor + C_arm``
(:mod:`aimmcal.workflow.stages.weighting`). The variance factor is tested (χ²,
:attr:`~aimmcal.workflow.stages.options.ProcedureOptions.significance`); when the test fails, the
arm's component is re-weighted by variance-component estimation and the fit repeated
(:func:`aimmcal.workflow.variance.weighted_fit`). The model's structure is chosen on the data:

1. with a documented load, the joints' gravity compliances are tried and kept when identifiable
   and significant (:func:`compliance_joints`);
2. with compliances, the payload's centre of mass across the flange axis (``payload.x/y``) is
   fitted from the trial's compliances on, and kept when the data determine it;
3. each kept compliance must stay significant in the final fit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, identify_joint
from aimmcal.identification.pipeline import split_measurements
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array
from aimmcal.workflow.stages.acquisition import Acquisition
from aimmcal.workflow.stages.chain import StageResult, stage
from aimmcal.workflow.stages.options import VCE_FIXED, ProcedureOptions
from aimmcal.workflow.variance import VarianceTest, by_group, rescaled, weighted_fit

__all__ = ["Identification", "ModelFit", "compliance_joints", "identification_stage", "significant"]


@dataclass(frozen=True, eq=False)
class ModelFit:
    """The fit of one model structure to some data (callable: ``fit(data) -> CalibrationResult``).

    ``nominal``'s geometric parameters (and ``extra`` names, e.g. the payload's) from ``start``, with
    the gravity compliances of ``joints`` (1-based). A fit the data cannot carry names the
    workstation whose stations gave too few configurations.
    """

    nominal: KinematicModel
    start: KinematicModel
    workstation: str
    joints: tuple[int, ...] = ()
    extra: tuple[str, ...] = ()

    def __call__(self, data: Measurements) -> CalibrationResult:
        cands = [*self.nominal.geometric_parameter_names, *self.extra] if self.extra else None
        try:
            return identify_joint(self.nominal, data, initial=self.start, compliance=self.joints or None, candidates=cands)
        except IdentificationError as exc:
            raise IdentificationError(f"{exc} (the stations at {self.workstation} gave too few configurations)") from None


@dataclass(frozen=True, eq=False)
class Identification(StageResult):
    """The calibrated model, its variance test and the structure chosen."""

    stage = "identification"

    acquisition: Acquisition
    data: Measurements  # the fit's data (the validation held out)
    components: Mapping[str, Array]  # the fit data's covariance by component (mm²)
    validation: Measurements | None  # the held-out measurements (``validation_fraction`` > 0)
    result: CalibrationResult
    variance: VarianceTest
    structure: ModelFit  # the final fit's structure (compliances, payload), from where it started
    geometric: CalibrationResult | None  # the geometric-only fit, for comparison (with compliances)

    @property
    def joints(self) -> tuple[int, ...]:
        return self.structure.joints

    @property
    def message(self) -> str:
        rep = self.result.identifiability
        return (
            f"rank {rep.rank} of {self.result.nominal.n_parameters} (structural {rep.structural_rank}), "
            f"compliance of joints {', '.join(map(str, self.joints)) or 'none'}; variance factor "
            f"{self.variance.variance_factor:.2f} ({self.variance.verdict})"
        )


def significant(r: CalibrationResult, name: str, k: float) -> bool:
    """Whether parameter ``name`` was identified and is at least ``k`` standard uncertainties from 0."""
    return name in r.free and abs(r.estimate[r.free.index(name)]) >= k * r.std_of(name)


def compliance_joints(opt: ProcedureOptions, fit: ModelFit, data: Measurements) -> tuple[tuple[int, ...], CalibrationResult | None]:
    """The joints whose compliance is identified (see :attr:`ProcedureOptions.compliance`) and the
    trial fit of every candidate joint that chose them (None when none was needed)."""
    if opt.compliance is not None:
        return tuple(opt.compliance), None
    nominal = fit.nominal
    if nominal.load is None:
        return (), None
    candidates = tuple(j + 1 for j in range(1, nominal.n_joints) if nominal.joint_types[j] == "revolute")
    r = replace(fit, joints=candidates)(data)
    return tuple(j for j in candidates if significant(r, f"joint{j}.c", opt.compliance_significance)), r


def held_out(acq: Acquisition, opt: ProcedureOptions) -> tuple[Measurements, Mapping[str, Array], Measurements | None]:
    """The fit's data, its covariance components and the validation measurements held out
    (``validation_fraction`` of them, seeded by ``opt.seed``; None: none held out)."""
    if opt.validation_fraction <= 0:
        return acq.data, acq.components, None
    data, validation = split_measurements(
        acq.data, None, validation_fraction=opt.validation_fraction, rng=np.random.default_rng(opt.seed)
    )
    rows3 = np.repeat(np.isin(acq.data.rows, data.rows), 3)
    return data, {k: c[np.ix_(rows3, rows3)] for k, c in acq.components.items()}, validation


def _weighted(fit: ModelFit, data: Measurements, comps: Mapping[str, Array], opt: ProcedureOptions):
    """:func:`~aimmcal.workflow.variance.weighted_fit` of ``fit`` with the options' test and re-weighting."""
    return weighted_fit(fit, data, comps, significance=opt.significance, vce=opt.vce and bool(comps), fixed=VCE_FIXED)


def _payload_start(
    base: ModelFit, trial: CalibrationResult | None, joints: tuple[int, ...], payload: tuple[str, ...]
) -> KinematicModel:
    """Where the fit with the payload starts: the trial's values, less the compliances it found
    insignificant (the payload's columns are ``c_j ∂τ_j/∂c``, zero at ``c = 0``)."""
    if not payload or trial is None:
        return base.start
    names = trial.model.compliance_parameter_names
    return trial.model.with_parameters({n: 0.0 for n in names if int(n[len("joint") :].split(".")[0]) not in joints})


def _final_structure(
    base: ModelFit, start: KinematicModel, joints: tuple[int, ...], payload: tuple[str, ...], data, comps, opt: ProcedureOptions
) -> tuple[CalibrationResult, VarianceTest, ModelFit]:
    """The final fit, its variance test and structure: the payload dropped when the data do not
    determine it (``payload_std_mm``), then the compliances that are not significant in it."""
    fit = replace(base, start=start, joints=joints, extra=payload)
    result, variance = _weighted(fit, data, comps, opt)
    if payload and not all(n in result.free and result.std_of(n) <= opt.payload_std_mm for n in payload):
        # a centre of mass the data do not determine (small compliances: its columns are c-sized) only
        # adds variance: keep the documented one
        payload = ()
        fit = replace(base, joints=joints)
        result, variance = _weighted(fit, data, comps, opt)
    if opt.compliance is None and joints:
        # the trial chose the compliances on the documented centre of mass; with the centre of mass
        # fitted, a compliance whose moment comes mostly from it (joint 4 under an off-axis payload)
        # trades against it: each compliance kept must be significant in the final fit as well
        weak = tuple(j for j in joints if not significant(result, f"joint{j}.c", opt.compliance_significance))
        if weak:
            joints = tuple(j for j in joints if j not in weak)
            start = start.with_parameters({f"joint{j}.c": 0.0 for j in weak})
            fit = replace(base, start=start, joints=joints, extra=payload if joints else ())
            result, variance = _weighted(fit, data, comps, opt)
    return result, variance, fit


@stage("identification", needs=Acquisition)
def identification_stage(acq: Acquisition, options: ProcedureOptions) -> Identification:
    """Identify the model on the first workstation's data and choose its structure (module docs)."""
    drv = acq.driving
    data, comps, validation = held_out(acq, options)
    base = ModelFit(drv.nominal, drv.controller, drv.workstation)
    joints, trial = compliance_joints(options, base, data)
    # across the flange axis only (payload.x, payload.y): along it, the moment it adds is nearly
    # proportional to the one the compliances already scale
    payload = tuple(n for n in drv.nominal.payload_parameter_names if n != "payload.z") if options.payload and joints else ()
    start = _payload_start(base, trial, joints, payload)
    result, variance, structure = _final_structure(base, start, joints, payload, data, comps, options)
    variance = by_group(variance, result, comps, acq, data, options.approach_deg)
    geometric = base(rescaled(data, comps, variance.components) if comps else data) if structure.joints else None
    return Identification(acq, data, comps, validation, result, variance, structure, geometric)
