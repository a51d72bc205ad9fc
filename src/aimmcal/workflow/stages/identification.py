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
3. each kept compliance must stay significant in the final fit;
4. with :attr:`~aimmcal.workflow.stages.options.ProcedureOptions.transmission`, each revolute joint's
   transmission harmonics of orders :data:`TRANSMISSION_ORDERS` (:mod:`aimmcal.kinematics.transmission`)
   are tried on that structure and kept when identifiable, significant, plausible and determined
   (:func:`transmission_terms`, :func:`term_kept`); each kept term must stay so in the final fit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2, norm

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

__all__ = [
    "TRANSMISSION_ORDERS",
    "Identification",
    "ModelFit",
    "SelectingFit",
    "compliance_joints",
    "identification_stage",
    "significant",
    "term_kept",
    "term_significant",
    "transmission_terms",
]

#: Harmonic orders of the transmission terms tried per joint: the eccentricity of the output stage
#: (order 1, once per turn) and a two-lobed error (order 2).
TRANSMISSION_ORDERS = (1, 2)


@dataclass(frozen=True, eq=False)
class ModelFit:
    """The fit of one model structure to some data (callable: ``fit(data) -> CalibrationResult``).

    ``nominal``'s geometric parameters (and ``extra`` names, e.g. the payload's) from ``start``, with
    the gravity compliances of ``joints`` (1-based) and the transmission harmonics ``terms`` ((joint,
    order) pairs). A fit the data cannot carry names the workstation whose stations gave too few
    configurations.
    """

    nominal: KinematicModel
    start: KinematicModel
    workstation: str
    joints: tuple[int, ...] = ()
    extra: tuple[str, ...] = ()
    terms: tuple[tuple[int, int], ...] = ()

    def __call__(self, data: Measurements) -> CalibrationResult:
        cands = [*self.nominal.geometric_parameter_names, *self.extra] if self.extra else None
        start = self.start.with_transmission(self.terms) if self.start.transmission_terms != self.terms else self.start
        try:
            return identify_joint(
                self.nominal,
                data,
                initial=start,
                compliance=self.joints or None,
                candidates=cands,
                transmission=self.terms or None,
            )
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
    def terms(self) -> tuple[tuple[int, int], ...]:
        return self.structure.terms

    @property
    def message(self) -> str:
        rep = self.result.identifiability
        terms = ", ".join(f"{j}/{h}" for j, h in self.terms)
        return (
            f"rank {rep.rank} of {self.result.nominal.n_parameters} (structural {rep.structural_rank}), "
            f"compliance of joints {', '.join(map(str, self.joints)) or 'none'}"
            + (f", transmission terms (joint/order) {terms}" if terms else "")
            + f"; variance factor {self.variance.variance_factor:.2f} ({self.variance.verdict})"
        )


def significant(r: CalibrationResult, name: str, k: float) -> bool:
    """Whether parameter ``name`` was identified and is at least ``k`` standard uncertainties from 0."""
    return name in r.free and abs(r.estimate[r.free.index(name)]) >= k * r.std_of(name)


def term_significant(r: CalibrationResult, term: tuple[int, int], k: float) -> bool:
    """Whether transmission term ``(joint, order)`` was identified and is significant: the Mahalanobis
    length of its free amplitudes (``sin``, ``cos``) reaches the χ² quantile with the tail probability
    of ``|z| ≥ k`` for one parameter (so a term is held to the compliances' standard whatever its
    free amplitudes, one or two)."""
    return _term_score(r, term, k) >= 1.0


def _term_columns(r: CalibrationResult, term: tuple[int, int]) -> list[int]:
    j, h = term
    return [r.free.index(n) for n in (f"joint{j}.sin{h}", f"joint{j}.cos{h}") if n in r.free]


def _term_score(r: CalibrationResult, term: tuple[int, int], k: float) -> float:
    """The squared Mahalanobis length of the term's free amplitudes over its χ² threshold (0: none free)."""
    idx = _term_columns(r, term)
    if not idx:
        return 0.0
    x = r.estimate[idx]
    d2 = float(x @ np.linalg.solve(r.covariance[np.ix_(idx, idx)], x))
    return d2 / chi2.isf(2.0 * norm.sf(k), len(idx))


def _term_strength(r: CalibrationResult, term: tuple[int, int], opt: ProcedureOptions) -> float:
    """:func:`_term_score`, 0 for a term of implausible amplitude or loosely determined (:func:`term_kept`)."""
    idx = _term_columns(r, term)
    if not idx:
        return 0.0
    arcmin = np.rad2deg(1.0) * 60.0
    j, h = term
    amplitude = float(np.hypot(r.model[f"joint{j}.sin{h}"], r.model[f"joint{j}.cos{h}"])) * arcmin
    if amplitude > opt.transmission_max_arcmin or float(r.std[idx].max()) * arcmin > opt.transmission_std_arcmin:
        return 0.0
    return _term_score(r, term, opt.transmission_significance)


def term_kept(r: CalibrationResult, term: tuple[int, int], opt: ProcedureOptions) -> bool:
    """A transmission term is kept when it is significant (:func:`term_significant`), of a plausible
    amplitude (``√(s² + c²) ≤ transmission_max_arcmin``) and determined (each free amplitude's standard
    uncertainty ``≤ transmission_std_arcmin``): a large, loosely determined harmonic of a joint that
    turns little trades with its offset and scale and does not carry over to other poses."""
    return _term_strength(r, term, opt) >= 1.0


def transmission_terms(opt: ProcedureOptions, fit: ModelFit, data: Measurements) -> tuple[tuple[int, int], ...]:
    """The transmission terms kept (see :attr:`ProcedureOptions.transmission`): each candidate — every
    revolute joint, orders :data:`TRANSMISSION_ORDERS` — tried alone on ``fit``'s structure (together,
    the orders of one joint over the range it turned trade with each other and with its offset, and
    none would stand out) and kept by :func:`term_kept`; then, fitted together, the weakest is dropped
    until every one left is kept (backward elimination)."""
    nominal = fit.nominal
    if not opt.transmission:
        return ()
    candidates = [(j + 1, h) for j in range(nominal.n_joints) if nominal.joint_types[j] == "revolute" for h in TRANSMISSION_ORDERS]
    terms = [t for t in candidates if term_kept(replace(fit, terms=(t,))(data), t, opt)]
    while len(terms) > 1:
        r = replace(fit, terms=tuple(terms))(data)
        strength = [_term_strength(r, t, opt) for t in terms]
        if min(strength) >= 1.0:
            break
        terms.pop(int(np.argmin(strength)))
    return tuple(terms)


@dataclass(frozen=True, eq=False)
class SelectingFit:
    """A fit that chooses its transmission terms on the data it is given (:func:`transmission_terms` on
    ``base``, a structure without terms) and fits them: the held-out stations' fits
    (:mod:`aimmcal.workflow.inadequacy`) then see the choice's own variance, not only the amplitudes'."""

    base: ModelFit
    options: ProcedureOptions

    def __call__(self, data: Measurements) -> CalibrationResult:
        terms = transmission_terms(self.options, self.base, data)
        return replace(self.base, terms=terms, start=self.base.start.with_transmission(terms))(data)

    @classmethod
    def of(cls, ident: Identification, options: ProcedureOptions) -> SelectingFit:
        """The choice on ``ident``'s final structure without its terms, from its calibrated values."""
        return cls(replace(ident.structure, terms=(), start=ident.result.model.with_transmission(())), options)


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


def _with_transmission(
    structure: ModelFit, result: CalibrationResult, variance: VarianceTest, data, comps, opt: ProcedureOptions
) -> tuple[CalibrationResult, VarianceTest, ModelFit]:
    """The fit with the transmission terms chosen (:func:`transmission_terms`, on the data as re-weighted
    by the structure's fit), re-weighted itself; a term not kept in it is dropped and the fit repeated
    (the structure's own fit when no term is left)."""
    if not opt.transmission:
        return result, variance, structure
    weighted = rescaled(data, comps, variance.components) if comps else data
    terms = transmission_terms(opt, replace(structure, start=result.model), weighted)
    while terms:
        fit = replace(structure, start=result.model.with_transmission(terms), terms=terms)
        result_t, variance_t = _weighted(fit, data, comps, opt)
        kept = tuple(t for t in terms if term_kept(result_t, t, opt))
        if kept == terms:
            return result_t, variance_t, fit
        terms = kept
    return result, variance, structure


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
    result, variance, structure = _with_transmission(structure, result, variance, data, comps, options)
    variance = by_group(variance, result, comps, acq, data, options.approach_deg)
    geometric = base(rescaled(data, comps, variance.components) if comps else data) if structure.joints or structure.terms else None
    return Identification(acq, data, comps, validation, result, variance, structure, geometric)
