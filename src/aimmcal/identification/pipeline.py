"""Calibration of a robot from one measurement set: split, initialise, identify, evaluate.

This is what ``aimmcal calibrate`` runs on a real measurement file:

1. refuse duplicated configurations (they add no information and usually mean a copy error),
   and a degenerate design: fewer distinct configurations (joints equal within
   :data:`DISTINCT_DEG`) than the structurally identifiable parameters need (three position
   equations each), or after the fit a rank below half the structural rank;
2. split into calibration and validation rows (the file's ``split`` column, or a seeded
   hold-out of ``validation_fraction``);
3. initialise base and tool point from positions (the file's world frame may be anything,
   e.g. a tracker's), see :mod:`aimmcal.identification.base_tool`; with several targets, from
   the rows of the most measured target (its point and the base; the others keep their
   nominal points);
4. identify (``"joint"`` or ``"paper"``), optionally with a robust loss;
5. refuse gross outliers (a row whose residual exceeds ``outlier_sigma`` robust standard
   deviations) unless the robust loss was asked for, which down-weights and reports them;
6. judge the fit with the plausibility gate (:mod:`aimmcal.identification.plausibility`):
   non-convergence, parameter changes beyond physical bounds, a base beyond the measured
   volume or residuals far above the measurement σ raise unless ``allow_large_changes``;
7. evaluate on the validation rows: ``before`` with the nominal model as given,
   ``before_aligned`` with the nominal arm after the base/tool initialisation (the usual
   "nominal accuracy" figure when the nominal base is unknown), ``after`` calibrated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError, IdentificationError
from aimmcal.evaluation import ErrorStats, position_errors
from aimmcal.identification.base_tool import fit_base_tool_positions
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, identify_joint
from aimmcal.identification.paper import identify_paper
from aimmcal.identification.plausibility import PlausibilityVerdict, check_plausibility
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array

#: Configurations whose joints all agree within this many degrees count as one (a repeated configuration).
DISTINCT_DEG = 0.01


def check_design(nominal: KinematicModel, cal: Measurements, *, per_row: int = 3) -> None:
    """Refuse a degenerate design: too few distinct configurations for the structurally
    identifiable parameters (``per_row`` equations per configuration), naming the file."""
    from aimmcal.identification.identifiability import structural_rank

    step = np.deg2rad(DISTINCT_DEG)
    distinct = int(np.unique(np.round(np.asarray(cal.q) / step), axis=0).shape[0])
    need = structural_rank(nominal, kind="pose" if per_row == 6 else "position")
    if distinct * per_row < need:
        raise DataError(
            f"degenerate design: the {len(cal)} calibration rows hold only {distinct} distinct configuration"
            f"{'s' if distinct != 1 else ''} (joints equal within {DISTINCT_DEG:g}°), {per_row * distinct} equations for "
            f"{need} identifiable parameters; measure at least {-(-need // per_row)} different configurations",
            source=cal.source,
        )


@dataclass(frozen=True, eq=False)
class CalibrationRun(Result):
    """Result of :func:`calibrate`.

    ``success``, ``status`` and ``message`` are those of the plausibility verdict when there is one,
    else those of the fit (properties).
    """

    result: CalibrationResult
    calibration: Measurements
    validation: Measurements
    before: ErrorStats
    before_aligned: ErrorStats
    after: ErrorStats
    predicted_after_mm: Array
    plausibility: PlausibilityVerdict | None = None
    base_tool_fitted: bool = True
    warnings: tuple[str, ...] = ()

    @property
    def _verdict(self) -> Result:
        return self.result if self.plausibility is None else self.plausibility

    @property
    def success(self) -> bool:
        return bool(self.result.success and self._verdict.success)

    @property
    def status(self) -> str:
        return self._verdict.status

    @property
    def message(self) -> str:
        return self._verdict.message


def split_measurements(
    data: Measurements, split: np.ndarray | None, *, validation_fraction: float, rng: np.random.Generator
) -> tuple[Measurements, Measurements]:
    """Calibration and validation subsets, from a split column or a seeded random hold-out."""
    if split is not None:
        cal = split == "calibration"
        if not cal.any() or cal.all():
            raise DataError("the split column must mark both calibration and validation rows", source=data.source)
        return data.subset(cal), data.subset(~cal)
    if not 0 < validation_fraction < 1:
        raise DataError(f"validation fraction must be in (0, 1), got {validation_fraction}", source="--validation-fraction")
    n = len(data)
    n_val = int(round(validation_fraction * n))
    if n_val < 1 or n - n_val < 1:
        raise DataError(f"{n} rows are too few to hold out {validation_fraction:.0%} for validation", source=data.source)
    perm = rng.permutation(n)
    return data.subset(np.sort(perm[n_val:])), data.subset(np.sort(perm[:n_val]))


def calibrate(
    nominal: KinematicModel,
    data: Measurements,
    *,
    rng: np.random.Generator,
    split: np.ndarray | None = None,
    validation_fraction: float = 0.25,
    method: str = "joint",
    robust: bool = False,
    outlier_sigma: float = 8.0,
    sigma_mm: float | None = None,
    orientation_sigma_rad: float | None = None,
    compliance: tuple[int, ...] | None = None,
    payload: bool = False,
    allow_large_changes: bool = False,
) -> CalibrationRun:
    """Run the whole calibration of one measurement set (see module docs).

    ``method="pose"`` uses the measured orientations too (:func:`~aimmcal.identification.pose.identify_pose`,
    with a 6-DoF tool initialised from the data); ``sigma_mm`` (default: the file's ``sigma_mm``
    column, else 0.05 mm) and ``orientation_sigma_rad`` (default 0.01°) weigh the two kinds of
    residual against each other. ``compliance`` (1-based joints) frees their joint compliances
    (``method="joint"`` only, see :func:`~aimmcal.identification.fit.identify_joint`). ``payload``
    also frees the payload's centre of mass across the flange axis (``payload.x``, ``payload.y``;
    needs ``compliance`` and a load with a payload mass): a second fit from the first one's
    compliances, since the centre's columns are proportional to them (``docs/robots.md``).
    ``allow_large_changes`` accepts a fit that the plausibility gate finds implausible (never
    one that did not converge); ``warnings`` of the run then list the problems.
    """
    _check_request(nominal, data, method, compliance, payload)
    codes = None if data.target is None else nominal.target_codes(data.target, source=data.source, rows=data.rows)
    cal, val = split_measurements(data, split, validation_fraction=validation_fraction, rng=rng)
    check_design(nominal, cal, per_row=6 if method == "pose" else 3)
    notes: list[str] = []
    init, why = _initial_base_tool(nominal, cal)
    if why is not None:
        notes.append(f"base/tool not initialised from the data ({why}): the fit starts from the nominal base and tool")
    loss = "soft_l1" if robust else "linear"
    result = _fit(nominal, init, cal, method, loss, compliance, payload, sigma_mm, orientation_sigma_rad, notes, data.source)
    _check_degenerate(result, data.source)
    if not robust:
        _check_outliers(result, cal, outlier_sigma, data.source)
    verdict = check_plausibility(nominal, result, cal, validation=val, sigma_mm=sigma_mm).require(
        allow_large_changes=allow_large_changes, source=data.source
    )
    notes.extend(verdict.warnings)
    notes.extend(f"accepted (--allow-large-changes): {p.message}" for p in verdict.problems)
    vt = None if codes is None else nominal.target_codes(val.target)
    return CalibrationRun(
        result=result,
        calibration=cal,
        validation=val,
        before=ErrorStats.of(position_errors(nominal, val.q, val.p_world, target=vt)),
        before_aligned=ErrorStats.of(position_errors(init, val.q, val.p_world, target=vt)),
        after=ErrorStats.of(position_errors(result.model, val.q, val.p_world, target=vt)),
        predicted_after_mm=result.predicted_error_mm(val.q, target=vt),
        plausibility=verdict,
        base_tool_fitted=why is None,
        warnings=tuple(notes),
    )


def _check_request(
    nominal: KinematicModel, data: Measurements, method: str, compliance: tuple[int, ...] | None, payload: bool
) -> None:
    """The data fit the robot, no pose is repeated, and the options go together."""
    data.check_for(nominal.n_joints)
    dups = data.duplicate_rows()
    if dups:
        a, b = dups[0]
        raise DataError(f"rows {a} and {b} have the same joint values (duplicate pose)", source=data.source)
    if method != "joint" and (compliance or data.target is not None or payload):
        what = "--compliance" if compliance else "--payload" if payload else "a target column"
        raise DataError(f"{what} needs --method joint", source=data.source)
    if payload and not compliance:
        raise DataError("--payload needs --compliance (the centre of mass acts through the joint compliances)", source="--payload")
    if payload and not nominal.payload_parameter_names:
        raise DataError("--payload needs a robot file whose load: gives a payload mass (payload_kg > 0)", source=nominal.name)


def _fit(
    nominal: KinematicModel,
    init: KinematicModel,
    cal: Measurements,
    method: str,
    loss: str,
    compliance: tuple[int, ...] | None,
    payload: bool,
    sigma_mm: float | None,
    orientation_sigma_rad: float | None,
    notes: list[str],
    source: str,
) -> CalibrationResult:
    """The identification ``method`` from the initial model ``init`` (a note appended to ``notes`` where due)."""
    if method == "joint":
        result = identify_joint(nominal, cal, initial=init, loss=loss, compliance=compliance)
        if payload:  # the centre of mass from the first fit's compliances (its columns are proportional to them)
            candidates = [*nominal.geometric_parameter_names, "payload.x", "payload.y"]
            result = identify_joint(nominal, cal, initial=result.model, loss=loss, compliance=compliance, candidates=candidates)
        return result
    if method == "paper":
        if not cal.has_orientation:
            notes.append(
                "--method paper without orientation columns (r11..r33): stage 1 is the position fit, not AX=YB; "
                "the result is the joint fit's"
            )
        return identify_paper(init, cal)
    if method == "pose":
        if not cal.has_orientation:
            raise DataError("--method pose needs measured orientations (the r11..r33 columns)", source=source)
        from aimmcal.identification.pose import identify_pose, with_six_dof_tool

        s_mm = sigma_mm if sigma_mm is not None else (None if cal.sigma_mm is not None else 0.05)
        return identify_pose(
            with_six_dof_tool(init, cal), cal, sigma_mm=s_mm, orientation_sigma_rad=orientation_sigma_rad or float(np.deg2rad(0.01))
        )
    raise DataError(f"unknown method {method!r} (expected joint, paper or pose)", source="--method")


def _check_degenerate(result: CalibrationResult, source: str) -> None:
    """Refuse a fit whose configurations determine less than half the structurally identifiable parameters."""
    rep = result.identifiability
    if 0 <= rep.structural_rank and 2 * rep.rank < rep.structural_rank:
        raise IdentificationError(
            f"{source}: degenerate design: the calibration configurations determine only {rep.rank} of the "
            f"{rep.structural_rank} structurally identifiable parameters (repeated or too similar configurations); "
            "not reported as a calibration"
        )


def _check_outliers(result: CalibrationResult, cal: Measurements, outlier_sigma: float, source: str) -> None:
    """Refuse a plain fit with a residual beyond ``outlier_sigma`` robust (MAD) standard deviations."""
    r = np.linalg.norm(result.residuals, axis=1)
    comp = result.residuals.ravel()
    scale = 1.4826 * np.median(np.abs(comp - np.median(comp)))
    limit = max(outlier_sigma * scale * np.sqrt(3.0), 1e-6)
    if (r > limit).any():
        worst = int(np.argmax(r))
        raise DataError(
            f"gross outlier: residual {r[worst]:.3f} mm is more than {outlier_sigma:g} robust standard deviations "
            f"(σ ≈ {scale:.4f} mm per axis); check the row or use --robust to down-weight it",
            source=f"{source}:{int(cal.rows[worst])}",
        )


def _initial_base_tool(nominal: KinematicModel, cal: Measurements) -> tuple[KinematicModel, str | None]:
    """Base and tool point from positions; with targets, base and the most measured target's point.

    Returns the initial model and None, or the nominal and why the data could not initialise it.
    """
    try:
        if cal.target is None:
            return fit_base_tool_positions(nominal, cal).model, None
        codes = nominal.target_codes(cal.target)
        k = int(np.argmax(np.bincount(codes, minlength=len(nominal.targets) + 1)))
        names = [nominal.parameter_names[i] for i in nominal.target_point_table()[k]]
        point = [nominal[n] for n in names]
        fit = fit_base_tool_positions(nominal.with_tool(np.array(point)), cal.subset(codes == k))
        return nominal.with_base(fit.T_world_base).with_parameters(dict(zip(names, fit.tool_point, strict=True))), None
    except IdentificationError as exc:
        return nominal, str(exc).split(": ", 1)[-1]
