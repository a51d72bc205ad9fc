"""The error budget of the simulated workshop: every error source the twin draws, with its figure.

The twin (:mod:`aimmcal.simulation.twin`) draws the as-built world and every device report from
the workshop's design values, their tolerances and this budget; the estimator never sees it. A
budget is a frozen value: a profile (``paper-spec``, the default of ``aimmcal run``, or
``ideal``: a rigid, perfectly repeatable arm and sensor noise only)
with optional per-source overrides from the ``errors:`` section of a workshop file or a YAML file
given to ``aimmcal run --errors FILE``.

Every source can be switched off on its own by setting its figure to 0 (or ``enabled: false``
for the compliance and thermal models). The figures, their published sources and how each is
simulated are listed in ``docs/workshop.md`` (section "Error budget").

File units: µm, mm, degrees, µrad, kg, K, ppm, N·m/rad, minutes — each key says its unit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aimmcal.errors import DataError

PROFILES = ("paper-spec", "paper-max", "ideal")


@dataclass(frozen=True)
class ArmErrors:
    """Non-geometric behaviour of the as-built arm (the twin's, richer than any fitted model).

    Attributes
    ----------
    repeatability_urad : float
        Per-visit random joint error σ (µrad, each joint): the arm never returns exactly to a
        commanded pose. Sized so that the ISO 9283 RP of the simulated KR500 is ≈ ±0.08 mm
        (data sheet, KR 500 R2830); the twin computes and reports the RP it gives.
    encoder_lsb_urad : float
        Joint position quantisation step (µrad): true joint = commanded ± half a step.
    compliance : bool
        Joint elasticity under gravity of distributed link masses and the payload.
    joint_stiffness_Nm_per_rad : 6 floats
        Joint stiffness k_j (N·m/rad), order of the values identified on heavy KUKA arms
        (Dumas et al. 2011, KR240-2; Jubien et al. 2014, KR500: 10^6–10^7 N·m/rad).
    stiffness_nonlinearity : float
        Softening of the joint stiffness with load: k_eff = k / (1 + ε |τ| / τ_ref) with
        τ_ref = 10 kN·m (gear backlash and bearing compliance make real stiffness load-dependent).
    link_masses_kg : 6 floats
        As-built link masses; each is spread over ``mass_points`` point masses along the link.
    mass_points : int
    payload_kg, payload_com_mm : float, 3 floats
        As-built end-effector mass and its centre of mass in the flange frame (off the flange
        axis). The robot file documents a nominal payload; the twin's differs within tolerance.
    thermal : bool
        Thermal growth of the links over the run.
    expansion_per_K : float
        Linear expansion coefficient of the structure (1/K); 11.5e-6 for steel / cast iron.
    warmup_K, warmup_minutes : float
        Temperature rise of the structure after start: ΔT(t) = warmup_K · (1 − exp(−t/τ)).
    minutes_per_visit : float
        Simulated time of one commanded move with settling and reading (the guidance's small
        corrections and the leave-and-return of repeated visits are moves too).
    lost_motion_urad, lost_motion_preload_Nm : 6 floats
        Reducer lost motion (full width at the output, µrad) by approach direction, and the gravity
        moment above which it no longer shows (:mod:`aimmcal.simulation.joint_errors`).
    visit_correlation : float
        AR(1) coefficient in [0, 1) of the visit error from one move to the next (marginal σ =
        ``repeatability_urad``).
    gear_error_urad : 6 floats
        Periodic transmission error of each reducer, peak-to-peak bound (µrad): amplitude
        ``A = value / 3`` of ``A (sin q + ½ sin 2q)`` with phases fixed per as-built arm.
    link_bending, link_EI_Nmm2 : bool, 6 floats
        Euler–Bernoulli bending of the links under own weight and outboard loads; bending stiffness
        EI per link (N·mm²) (:mod:`aimmcal.simulation.link_bending`).
    joint_heating, motor_heating_K, duty_cycle, motor_heating_minutes, heated_length_mm
        Motor heating per joint: steady rise at full duty (K), the duty cycle, time constant, and
        the length of the link housing it heats (:mod:`aimmcal.simulation.thermal_state`).
    thermal_gradient_K_per_m : float
        Vertical temperature gradient of the hall over the arm (K/m).
    platform_height_mm, hall_drift_K_per_h : float
        The platform under the arm's base (steel) grows with the hall's drift (K/h).
    """

    repeatability_urad: float = 14.0
    encoder_lsb_urad: float = 2.0
    compliance: bool = True
    joint_stiffness_Nm_per_rad: tuple[float, ...] = (5.0e7, 2.5e7, 1.5e7, 4.0e6, 3.0e6, 2.0e6)
    stiffness_nonlinearity: float = 0.05
    link_masses_kg: tuple[float, ...] = (650.0, 420.0, 310.0, 60.0, 40.0, 15.0)
    mass_points: int = 5
    payload_kg: float = 130.0
    payload_com_mm: tuple[float, float, float] = (40.0, -25.0, 240.0)
    thermal: bool = True
    expansion_per_K: float = 11.5e-6
    warmup_K: float = 2.0
    warmup_minutes: float = 45.0
    minutes_per_visit: float = 0.25
    # physics the estimator does not share (figures in docs/error-budget.md, "The arm's other physics")
    lost_motion_urad: tuple[float, ...] = (145.0,) * 6
    lost_motion_preload_Nm: tuple[float, ...] = (147.0, 210.0, 94.0, 47.0, 47.0, 24.0)
    visit_correlation: float = 0.5
    gear_error_urad: tuple[float, ...] = (145.0,) * 6
    link_bending: bool = True
    link_EI_Nmm2: tuple[float, ...] = (3.4e14, 7.3e13, 1.0e15, 1.3e13, 1.0e15, 5.0e12)
    joint_heating: bool = True
    motor_heating_K: tuple[float, ...] = (12.0, 12.0, 10.0, 8.0, 8.0, 6.0)
    duty_cycle: float = 0.3
    motor_heating_minutes: float = 60.0
    heated_length_mm: float = 300.0
    thermal_gradient_K_per_m: float = 1.0
    platform_height_mm: float = 600.0
    hall_drift_K_per_h: float = 0.5


@dataclass(frozen=True)
class TrackerBudget:
    """Laser tracker errors (paper: Leica AT960, distance module < 10 µm over the range).

    Tolerances (``*_um`` of centring and nests) are data-sheet maxima, σ = tolerance / 2
    (:class:`aimmcal.metrology.tracker.TrackerErrors`, figures in ``docs/error-budget.md``):
    ``distance_sigma_um`` interferometer/ADM σ; ``smr_centring_um`` optical-centre offset of each
    SMR placement (standard 1.5-in SMR, 0.0005 in); ``nest_repeatability_um`` re-seating;
    ``air_temperature_K`` / ``air_pressure_hPa`` σ of the weather data → a per-tracker distance
    scale error (NIST shop-floor refractive index: −0.96 ppm/K, +0.27 ppm/hPa);
    ``air_drift_K_per_h``: drift of the air along the beams after the weather data were taken
    (:func:`aimmcal.simulation.thermal_state.tracker_air_scale_ppm`).
    """

    distance_sigma_um: float = 5.0
    smr_centring_um: float = 12.7
    nest_repeatability_um: float = 5.0
    air_temperature_K: float = 1.0
    air_pressure_hPa: float = 1.0
    air_drift_K_per_h: float = 0.5

    def tracker_errors(self):
        from aimmcal.metrology.tracker import TrackerErrors

        return TrackerErrors(
            self.distance_sigma_um / 1000.0,
            self.smr_centring_um / 1000.0,
            self.nest_repeatability_um / 1000.0,
            self.air_temperature_K,
            self.air_pressure_hPa,
        )


@dataclass(frozen=True)
class StationBudget:
    """Base-station errors (paper: Keyence IL laser displacement sensors, 10 µm full range).

    ``lds_sigma_um``: sensor reading σ; ``geometry_tolerance_um``: the as-built sensor beams and
    SMR nests differ from the certificate within this tolerance (σ = tol/2; the estimator gets the
    certificate and its uncertainty); ``target_tolerance_um``: the same for the target's sphere
    centres; ``installation_mm`` / ``installation_deg``: σ of the station's as-installed pose
    about the layout drawing (the network measures it); ``thermal_K``: temperature change of the
    stations (steel, 11.5e-6/K) between certification and use; ``stand_height_mm`` /
    ``stand_drift_K_per_h``: the steel stand under each station grows with the hall's drift
    (:func:`aimmcal.simulation.thermal_state.vertical_growth_mm`).
    """

    lds_sigma_um: float = 5.0
    geometry_tolerance_um: float = 10.0
    target_tolerance_um: float = 5.0
    installation_mm: float = 2.0
    installation_deg: float = 0.2
    thermal_K: float = 1.0
    stand_height_mm: float = 1000.0
    stand_drift_K_per_h: float = 0.5


@dataclass(frozen=True)
class VisionBudget:
    """Camera and mounting errors: true intrinsics and mountings differ from the design.

    ``focal_rel``: relative σ of fx, fy; ``principal_px``: σ of cx, cy (camera calibration
    uncertainty); ``mounting``: the CCD (±0.5 mm, ±10′) and marker (±0.2 mm, ±30′) mountings
    within ISO 2768-1 class m (on) or exact (off).
    """

    focal_rel: float = 0.002
    principal_px: float = 0.5
    mounting: bool = True


@dataclass(frozen=True)
class ErrorBudget:
    """All error sources of the simulated workshop (see module docs)."""

    profile: str = "paper-spec"
    arm: ArmErrors = field(default_factory=ArmErrors)
    trackers: TrackerBudget = field(default_factory=TrackerBudget)
    stations: StationBudget = field(default_factory=StationBudget)
    vision: VisionBudget = field(default_factory=VisionBudget)

    @classmethod
    def named(cls, profile: str) -> ErrorBudget:
        """A built-in profile: ``paper-spec`` (default), ``paper-max`` (every figure at its data-sheet
        maximum: tracker ADM and LDS σ = the stated 10 µm, the reducers' full lost motion and
        transmission error, a harsher hall) or ``ideal``."""
        if profile == "paper-spec":
            return cls()
        if profile == "paper-max":
            return cls(
                profile="paper-max",
                arm=ArmErrors(
                    lost_motion_urad=(291.0,) * 6,
                    gear_error_urad=(291.0,) * 6,
                    visit_correlation=0.8,
                    duty_cycle=0.5,
                    thermal_gradient_K_per_m=1.5,
                    hall_drift_K_per_h=1.0,
                ),
                trackers=TrackerBudget(distance_sigma_um=10.0, air_drift_K_per_h=1.0),
                stations=StationBudget(lds_sigma_um=10.0, stand_drift_K_per_h=1.0),
            )
        if profile == "ideal":
            return cls(
                profile="ideal",
                arm=ArmErrors(
                    repeatability_urad=0.0,
                    encoder_lsb_urad=0.0,
                    compliance=False,
                    thermal=False,
                    lost_motion_urad=(0.0,) * 6,
                    visit_correlation=0.0,
                    gear_error_urad=(0.0,) * 6,
                    link_bending=False,
                    joint_heating=False,
                    thermal_gradient_K_per_m=0.0,
                    hall_drift_K_per_h=0.0,
                ),
                trackers=TrackerBudget(
                    distance_sigma_um=5.0,
                    smr_centring_um=0.0,
                    nest_repeatability_um=0.0,
                    air_temperature_K=0.0,
                    air_pressure_hPa=0.0,
                    air_drift_K_per_h=0.0,
                ),
                stations=StationBudget(
                    lds_sigma_um=2.0,
                    geometry_tolerance_um=0.0,
                    target_tolerance_um=0.0,
                    installation_mm=0.0,
                    installation_deg=0.0,
                    thermal_K=0.0,
                    stand_drift_K_per_h=0.0,
                ),
                vision=VisionBudget(focal_rel=0.0, principal_px=0.0, mounting=False),
            )
        raise DataError(
            f"unknown error profile {profile!r} (expected one of {', '.join(PROFILES)} or a YAML file)", source="--errors"
        )

    def replace(self, **sections: Mapping[str, Any]) -> ErrorBudget:
        """A copy with some fields of some sections replaced, e.g. ``replace(arm={"thermal": False})``."""
        new = {}
        for name, values in sections.items():
            part = getattr(self, name)
            new[name] = dataclasses.replace(part, **values)
        return dataclasses.replace(self, **new)

    def only(self, source: str) -> ErrorBudget:
        """The ``ideal`` world plus one source of this budget (``"arm.compliance"``, ``"trackers.air_temperature_K"``…)."""
        off = dataclasses.replace(ErrorBudget.named("ideal"), profile=f"ideal+{source}")
        section, key = source.split(".", 1)
        if section not in _SECTIONS or key not in {f.name for f in dataclasses.fields(_SECTIONS[section])}:
            raise DataError(f"unknown error source {source!r}", source="errors")
        keep = {key: getattr(getattr(self, section), key)}
        if section == "arm" and key == "compliance":
            keep.update(
                {
                    k: getattr(self.arm, k)
                    for k in (
                        "joint_stiffness_Nm_per_rad",
                        "stiffness_nonlinearity",
                        "link_masses_kg",
                        "payload_kg",
                        "payload_com_mm",
                    )
                }
            )
        if section == "trackers" and key == "air_temperature_K":
            keep["air_pressure_hPa"] = self.trackers.air_pressure_hPa
        if section == "stations" and key == "installation_mm":
            keep["installation_deg"] = self.stations.installation_deg
        if section == "arm" and key == "thermal":
            keep.update({k: getattr(self.arm, k) for k in ("expansion_per_K", "warmup_K", "warmup_minutes")})
        for k in _PARAMETERS.get(source, ()):
            keep[k] = getattr(getattr(self, section), k)
        return off.replace(**{section: keep})

    def without(self, source: str) -> ErrorBudget:
        """This budget with one source switched off (its switch at the ``ideal`` value), the others kept:
        the leave-one-out companion of :meth:`only`.

        >>> spec = ErrorBudget()
        >>> spec.without("arm.gear_error_urad").arm.gear_error_urad
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        >>> "arm.gear_error_urad" in spec.without("arm.gear_error_urad").sources()
        False
        """
        section, key = source.split(".", 1) if "." in source else (source, "")
        if section not in _SECTIONS or key not in _SWITCHES.get(section, ()):
            raise DataError(f"unknown error source {source!r}", source="errors")
        off = getattr(getattr(ErrorBudget.named("ideal"), section), key)
        return dataclasses.replace(self.replace(**{section: {key: off}}), profile=f"{self.profile}-{source}")

    def to_dict(self) -> dict[str, Any]:
        """The budget as the content of an ``errors:`` section (file units)."""
        d: dict[str, Any] = {"profile": self.profile}
        for name in _SECTIONS:
            d[name] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(getattr(self, name)).items()}
        return d

    def sources(self) -> list[str]:
        """Names of the sources that are switched on."""
        on = []
        for name in _SECTIONS:
            for f in dataclasses.fields(_SECTIONS[name]):
                v = getattr(getattr(self, name), f.name)
                if f.name in _SWITCHES.get(name, ()) and _is_on(v):
                    on.append(f"{name}.{f.name}")
        return on

    def source_figures(self) -> dict[str, dict[str, Any]]:
        """Each switched-on source by its short name (``lost_motion``, ``link_bending``…): its figure
        (file units), unit, published reference, the budget key, and whether the twin applies it
        (``simulated``; two hall terms are functions the twin does not call yet)."""
        on = set(self.sources())
        out = {}
        for short, (key, unit, ref) in SOURCE_INFO.items():
            if key not in on:
                continue
            section, k = key.split(".", 1)
            fig_key = _FIGURE_OF.get(key, k)
            v = getattr(getattr(self, section), fig_key)
            out[short] = {
                "figure": list(v) if isinstance(v, tuple) else v,
                "unit": unit,
                "reference": ref,
                "key": f"{section}.{fig_key}",
                "simulated": key not in NOT_APPLIED,
            }
        return out


def _is_on(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    if isinstance(v, tuple):
        return any(x != 0 for x in v)
    return v != 0


_SECTIONS = {"arm": ArmErrors, "trackers": TrackerBudget, "stations": StationBudget, "vision": VisionBudget}
#: The keys that switch a source on or off (the others parametrise a model).
_SWITCHES = {
    "arm": (
        "repeatability_urad",
        "encoder_lsb_urad",
        "compliance",
        "thermal",
        "lost_motion_urad",
        "visit_correlation",
        "gear_error_urad",
        "link_bending",
        "joint_heating",
        "thermal_gradient_K_per_m",
        "hall_drift_K_per_h",
    ),
    "trackers": ("distance_sigma_um", "smr_centring_um", "nest_repeatability_um", "air_temperature_K", "air_drift_K_per_h"),
    "stations": (
        "lds_sigma_um",
        "geometry_tolerance_um",
        "target_tolerance_um",
        "installation_mm",
        "thermal_K",
        "stand_drift_K_per_h",
    ),
    "vision": ("focal_rel", "principal_px", "mounting"),
}
#: What :meth:`ErrorBudget.only` keeps beside a new source's switch (the figures that parametrise it).
_PARAMETERS = {
    "arm.lost_motion_urad": ("lost_motion_preload_Nm", "link_masses_kg", "payload_kg", "payload_com_mm"),
    "arm.visit_correlation": ("repeatability_urad",),  # a correlation of a visit error that is there
    "arm.link_bending": ("link_EI_Nmm2", "link_masses_kg", "payload_kg", "payload_com_mm"),
    "arm.joint_heating": ("motor_heating_K", "duty_cycle", "motor_heating_minutes", "heated_length_mm", "expansion_per_K"),
    "arm.thermal_gradient_K_per_m": ("expansion_per_K",),
    "arm.hall_drift_K_per_h": ("platform_height_mm", "expansion_per_K"),
    "stations.stand_drift_K_per_h": ("stand_height_mm",),
}
#: The budget key whose value is a source's figure, where it is not the switch itself.
_FIGURE_OF = {
    "arm.compliance": "joint_stiffness_Nm_per_rad",
    "arm.thermal": "warmup_K",
    "arm.link_bending": "link_EI_Nmm2",
    "arm.joint_heating": "motor_heating_K",
}
#: Sources the budget draws but the twin does not apply yet (they enter at the twin's stations and
#: trackers: docs/error-budget.md, "Wiring left to the twin").
NOT_APPLIED: frozenset[str] = frozenset()
#: short name -> (budget switch, unit of the figure, published reference). Full citations: docs/error-budget.md.
SOURCE_INFO: dict[str, tuple[str, str, str]] = {
    "repeatability": (
        "arm.repeatability_urad",
        "µrad (σ per joint)",
        "KUKA KR 500 R2830 data sheet: pose repeatability ±0.08 mm (ISO 9283)",
    ),
    "encoder_quantisation": ("arm.encoder_lsb_urad", "µrad (step)", "engineering figure (motor-side encoder through the gear)"),
    "joint_compliance": (
        "arm.compliance",
        "N·m/rad (stiffness per joint)",
        "Dumas et al. 2011 (KR240-2); Jubien et al. 2014 (KR500): 1e6–1e7 N·m/rad",
    ),
    "uniform_warmup": ("arm.thermal", "K (structure rise)", "steel 11.5e-6/K; engineering warm-up figure"),
    "lost_motion": (
        "arm.lost_motion_urad",
        "µrad (full width per joint)",
        "Nabtesco RV-N catalogue: lost motion ≤ 1 arcmin (291 µrad) at ±3 % rated torque; paper-spec: half",
    ),
    "correlated_joint_error": (
        "arm.visit_correlation",
        "AR(1) coefficient per move",
        "engineering figure (ISO 9283 §7.2.4 position drift: visit errors are not independent)",
    ),
    "gear_periodic_error": (
        "arm.gear_error_urad",
        "µrad (peak-to-peak bound per joint)",
        "RV reducers: angular transmission error ≤ 1 arcmin (291 µrad); paper-spec: half",
    ),
    "link_bending": (
        "arm.link_bending",
        "N·mm² (EI per link)",
        "Klimchik et al. 2014 (link compliance of heavy KUKA arms); EI of cast-steel sections",
    ),
    "joint_heating": (
        "arm.joint_heating",
        "K (per joint at full duty, × duty_cycle)",
        "Heisel et al. 1997 CIRP Annals 46/1 (robot thermal behaviour); engineering figures",
    ),
    "thermal_gradient": ("arm.thermal_gradient_K_per_m", "K/m (vertical)", "ISO/TR 16015:2003 (gradients); hall stratification"),
    "platform_growth": ("arm.hall_drift_K_per_h", "K/h (hall drift)", "steel 11.5e-6/K × platform height"),
    "stand_growth": ("stations.stand_drift_K_per_h", "K/h (hall drift)", "steel 11.5e-6/K × stand height"),
    "tracker_air_drift": (
        "trackers.air_drift_K_per_h",
        "K/h (air drift)",
        "NIST EMToolbox shop-floor formula −0.96 ppm/K; Leica AT500/AT960 manual §2.5.4 (≈ 1 ppm/K)",
    ),
    "tracker_distance_noise": ("trackers.distance_sigma_um", "µm (σ)", "Leica AT960 ADM MPE ±10 µm; paper §V"),
    "smr_centring": ("trackers.smr_centring_um", "µm (tolerance)", "FARO SMR specification, 1.5-in standard grade"),
    "nest_repeatability": ("trackers.nest_repeatability_um", "µm (tolerance)", "engineering figure"),
    "tracker_air_scale": ("trackers.air_temperature_K", "K (σ of the weather data)", "NIST EMToolbox shop-floor formula"),
    "lds_noise": ("stations.lds_sigma_um", "µm (σ)", "Keyence IL, the paper §V: 10 µm within the full range"),
    "station_geometry": ("stations.geometry_tolerance_um", "µm (tolerance)", "CMM certificate, engineering figure"),
    "target_geometry": ("stations.target_tolerance_um", "µm (tolerance)", "CMM certificate, engineering figure"),
    "station_installation": ("stations.installation_mm", "mm (σ)", "layout drawing vs as installed"),
    "station_thermal": ("stations.thermal_K", "K", "steel 11.5e-6/K"),
    "camera_focal": ("vision.focal_rel", "relative σ", "checkerboard calibration 0.1–0.3 %"),
    "camera_principal": ("vision.principal_px", "px (σ)", "checkerboard calibration"),
    "camera_mounting": ("vision.mounting", "bool", "ISO 2768-1 class m"),
}


def budget_from_dict(data: Any, source: str = "errors") -> ErrorBudget:
    """An :class:`ErrorBudget` from an ``errors:`` mapping: ``profile`` plus per-section overrides."""
    if data is None:
        return ErrorBudget()
    if isinstance(data, str):
        return ErrorBudget.named(data)
    if not isinstance(data, dict):
        raise DataError(f"expected a mapping or a profile name, got {type(data).__name__}", source=source)
    bad = set(data) - {"profile", *_SECTIONS}
    if bad:
        raise DataError(f"unknown key(s) {sorted(bad)} (expected profile, {', '.join(_SECTIONS)})", source=source)
    base = ErrorBudget.named(str(data.get("profile", "paper-spec")))
    changes: dict[str, dict[str, Any]] = {}
    for name, cls in _SECTIONS.items():
        if name not in data:
            continue
        sec = data[name]
        where = f"{source}.{name}"
        if not isinstance(sec, dict):
            raise DataError(f"expected a mapping, got {type(sec).__name__}", source=where)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = set(sec) - set(fields)
        if unknown:
            raise DataError(f"unknown key(s) {sorted(unknown)} (expected some of {sorted(fields)})", source=where)
        vals = {}
        for k, v in sec.items():
            default = getattr(getattr(base, name), k)
            vals[k] = _coerce(v, default, f"{where}.{k}")
        changes[name] = vals
    out = base.replace(**changes)
    if not out.arm.visit_correlation < 1.0:
        raise DataError(f"expected a number in [0, 1), got {out.arm.visit_correlation!r}", source=f"{source}.arm.visit_correlation")
    return out


def _coerce(v: Any, default: Any, where: str) -> Any:
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise DataError(f"expected true or false, got {v!r}", source=where)
        return v
    if isinstance(default, tuple):
        a = np.asarray(v, dtype=float) if isinstance(v, list) else None
        if a is None or a.shape != (len(default),) or not np.isfinite(a).all() or (a < 0).any() and where.endswith("_kg"):
            raise DataError(f"expected a list of {len(default)} finite numbers, got {v!r}", source=where)
        return tuple(float(x) for x in a)
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v < 0:
        raise DataError(f"expected a finite number >= 0, got {v!r}", source=where)
    if isinstance(default, int) and not isinstance(default, bool):
        if int(v) != v or v < 1:
            raise DataError(f"expected a positive integer, got {v!r}", source=where)
        return int(v)
    return float(v)
