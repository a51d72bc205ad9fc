"""The choices of the on-line procedure (:class:`ProcedureOptions`) and their defaults."""

from __future__ import annotations

from dataclasses import dataclass, replace

from aimmcal.workflow.workshop import Workshop

__all__ = [
    "APPROACH_DEG",
    "DEFAULT_ARM_REPEATABILITY_URAD",
    "VCE_FIXED",
    "ProcedureOptions",
    "resolved_options",
]

#: Components held at their stated scale by the re-weighting: figures that come from certificates
#: and the network's own adjustment (sensor noise, station and target geometry, station poses). Only
#: the arm's repeatability — a prior from the data sheet — is estimated: the station-shared
#: component is seen through a dozen stations whose shifts the fit partly absorbs, too few to
#: scale it (its estimate scatters widely and makes the prediction optimistic).
VCE_FIXED = ("sensor", "target", "station")


#: Prior σ of the arm's per-visit joint error when the robot file declares none (µrad).
DEFAULT_ARM_REPEATABILITY_URAD = 10.0


#: Default pre-pose offset of the unidirectional approach (deg per joint; ≫ a reducer's lost motion, ~0.01°).
APPROACH_DEG = 0.5


@dataclass(frozen=True)
class ProcedureOptions:
    """Choices of the procedure (the workshop file's ``procedure:`` section gives some of them).

    Attributes
    ----------
    arm_repeatability_urad : float or None
        Prior σ of the arm's random joint error per visit (µrad). None (default): the robot file's
        ``repeatability_urad``, else :data:`DEFAULT_ARM_REPEATABILITY_URAD` (10 µrad, what the KR500's
        ISO 9283 RP of ±0.08 mm gives). Re-estimated by variance-component estimation.
    visits : int or None
        Visits of every measured configuration at the first workstation (the arm leaves and comes
        back between them): the repeatability is measured, not only assumed, and averaged. None
        (default): the workshop's ``procedure.visits`` (3 unless the file says otherwise).
    vce : bool
        Re-weight by variance-component estimation when the χ² test of the variance factor fails.
    significance : float
        Significance level of the two-sided χ² test of the variance factor.
    weighting : {"full", "diagonal", "station"}
        ``full``: station + sensor + arm components; ``station``: no arm term;
        ``diagonal``: per-measurement σ only.
    validation_fraction : float
        Share of the first workstation's measurements held out for a measured validation.
    seed : int
        Seed of the hold-out.
    compliance : tuple of int or None
        Joints (1-based) whose gravity compliance is identified. None (default): every revolute
        joint after the first is tried when the workshop documents a load, and kept when it is
        identifiable and significant (``|c| ≥ compliance_significance · σ_c``); ``()``: none.
    compliance_significance : float
    transmission : bool
        Off by default: on the built-in workshop it takes the task-volume error down only a little and
        makes the prediction optimistic, the held-out inadequacy shrinking more than the error
        (measured in docs/error-budget.md). On: try a transmission error per revolute joint
        (:mod:`aimmcal.kinematics.transmission`: the harmonics ``jointJ.sinH``/``cosH`` of orders 1 and 2
        of the joint angle, a reducer's periodic angular error) on the structure chosen for the
        compliances and the payload, and keep each term that is identifiable, significant (its
        amplitudes' Mahalanobis length at the χ² quantile of ``|z| ≥ transmission_significance``),
        plausible (amplitude ``≤ transmission_max_arcmin``) and determined (each amplitude's standard
        uncertainty ``≤ transmission_std_arcmin``), alone and in the fit with the terms.
    transmission_significance : float
    transmission_max_arcmin, transmission_std_arcmin : float
        Twice and a quarter of the ≈ 1′ angular transmission error precision robot reducers are
        catalogued with (docs/identification.md): a larger fitted harmonic, or one known only that
        loosely, trades with the joint's offset and scale over the range the joint turned.
    payload : bool
        With compliances identified, also identify the payload's centre of mass across the flange
        axis (``payload.x``, ``payload.y``, starting from the documented one): the gravity moments of
        a payload off the flange axis turn with the wrist, which one compliance per joint on the
        documented centre of mass cannot follow (docs/workshop.md). ``payload.z`` stays documented.
    payload_std_mm : float
        The fitted centre of mass is kept only when both coordinates are determined to this standard
        uncertainty (mm) or better; otherwise the fit is repeated with the documented one.
    plan : {"all", "designed"}
        ``all``: every configuration the planner finds (stations × turns × branches); ``designed``:
        the same candidates ordered by the I criterion over task configurations of the workstation
        (:func:`aimmcal.design.plan_measurements`), measured until the predicted RMS task error
        reaches ``measurement_target_mm`` or ``budget`` configurations were measured.
    budget, measurement_target_mm : int, float
        The designed plan's limits (configurations; mm).
    orientation : bool
        Use the orientation the stations measure (the TCP frame as three points, targets
        ``frame_x`` and ``frame_y`` of the model; with ``weighting="full"`` only). Off by default: it
        makes the prediction optimistic and the run longer (``aimmcal run --orientation`` shows both).
    approach_deg : float
        Unidirectional approach (as the ISO 9283 test cycle reaches each pose from the same side):
        every measured pose is reached from a pre-pose ``approach_deg`` below it in every joint (each
        joint arrives moving upward), so a reducer's lost motion sits on the same flank at every
        measurement — a joint-space bias the joint zero (and, where gravity preloads the gear, the
        compliance) absorbs, not a random ±b/2 by the previous move. The task program approaches its
        poses the same way (:func:`aimmcal.workflow.stages.measurement.pre_pose`; the scorer visits the
        task poses so). 0: no pre-pose (the arm comes from wherever the previous move left it).
    inadequacy : bool
        Estimate the model inadequacy from held-out stations (:mod:`aimmcal.workflow.inadequacy`,
        with ``weighting="full"``) and add it to the predicted task-pose error; the parametric
        prediction alone stays in :attr:`aimmcal.workflow.online.OnlineRun.predicted_parametric_mm`.
    """

    arm_repeatability_urad: float | None = None
    visits: int | None = None
    vce: bool = True
    significance: float = 0.05
    weighting: str = "full"
    validation_fraction: float = 0.0
    seed: int = 0
    compliance: tuple[int, ...] | None = None
    compliance_significance: float = 3.0
    transmission: bool = False
    transmission_significance: float = 3.0
    transmission_max_arcmin: float = 2.0
    transmission_std_arcmin: float = 0.25
    payload: bool = True
    payload_std_mm: float = 20.0
    orientation: bool = False
    plan: str = "all"
    budget: int | None = None
    measurement_target_mm: float | None = None
    approach_deg: float = APPROACH_DEG
    inadequacy: bool = True


def resolved_options(ws: Workshop, options: ProcedureOptions | None) -> ProcedureOptions:
    """``options`` (default :class:`ProcedureOptions`) with what they leave None filled in: the visits
    from the workshop's ``procedure.visits``; the arm's repeatability prior from the robot file's
    ``repeatability_urad``, else 10 µrad."""
    opt = options or ProcedureOptions()
    if opt.visits is None:
        opt = replace(opt, visits=ws.visits)
    if opt.arm_repeatability_urad is None:
        declared = ws.arm_repeatability_urad
        opt = replace(opt, arm_repeatability_urad=DEFAULT_ARM_REPEATABILITY_URAD if declared is None else float(declared))
    return opt
