"""A simulated closed chain: two as-built arms bolted flange to flange, measured only by their joints.

The twin's truth is a :class:`~aimmcal.kinematics.loop.ClosedChain` drawn from the nominal one
within tolerances (:func:`as_built_chain`). For a commanded arm-1 configuration the loop is closed
through the *true* geometry by solving arm 2's joints (inverse kinematics of the true arm 2 onto the
true ``Y⁻¹ T_base1_flange1(q1) X``, :func:`close_loop`); each arm then *reports* its joints with a
reading error (:func:`simulate_chain_measurements`).

Joint-reading noise. UR's data sheet gives the UR10e pose repeatability as ±0.05 mm (ISO 9283;
Universal Robots, "UR10e technical specifications"). Read as a 3σ bound at the arm's 1300 mm
reach that is a joint error of σ ≈ 0.05 / 3 / 1300 rad ≈ 13 µrad per joint
(:data:`UR10E_JOINT_NOISE_URAD`), the default here. It is the only error source of the simulated
rows: the twin's chain has no compliance unless asked (``compliance``), so the fit's model holds
the truth and recovery can be checked against it.

Only this package knows the truth; the procedure (:mod:`aimmcal.identification.chain`) imports
nothing from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.identification.chain import ChainMeasurements
from aimmcal.kinematics.loop import ClosedChain, close_loop_joints
from aimmcal.transforms import Array

#: Joint-reading σ (µrad) from the UR10e data-sheet repeatability ±0.05 mm over 1300 mm, read as 3σ.
UR10E_JOINT_NOISE_URAD = 0.05 / 3.0 / 1300.0 * 1e6

#: A closed configuration of UR's dual-robot fixture (robot pair 119 + 118, first row of
#: ``chainMeasurement.dat``; rad): a start for :func:`ur_pair_configurations`.
UR_PAIR_START = (
    (0.18468333780765533, -1.315452889805176, -2.444808006286621, -0.9424987000278016, 1.6059141159057617, 0.13425037264823914),
    (0.8585097789764404, -1.5354754862240334, -2.2736945152282715, -1.0248676103404541, 1.7394144535064697, 0.7033584117889404),
)


@dataclass(frozen=True)
class ChainTolerances:
    """How far the as-built chain is from the nominal one (σ of a normal draw per parameter).

    Attributes
    ----------
    length_mm : float
        Each arm's ``a``, ``d`` (mm).
    angle_mrad : float
        Each arm's ``theta``, ``alpha``, ``beta`` (mrad). UR's factory deltas of the six UR10e of the
        dataset reach tens of mrad on ``theta`` (zero offsets); 5 mrad is the default.
    connector_mm, connector_mrad, fixture_mm, fixture_mrad : float
        The connector's and the fixture's six corrections.
    compliance_rad_per_Nm : float
        σ of each joint's compliance (rad/(N·m)); 0 (none) by default.
    """

    length_mm: float = 0.5
    angle_mrad: float = 5.0
    connector_mm: float = 0.5
    connector_mrad: float = 2.0
    fixture_mm: float = 1.0
    fixture_mrad: float = 2.0
    compliance_rad_per_Nm: float = 0.0

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (np.isfinite(v) and v >= 0):
                raise DataError(f"{k} must be a finite number >= 0, got {v!r}", source="chain tolerances")

    def sigma(self, chain: ClosedChain) -> Array:
        """σ per loop parameter ``(p,)`` (mm, rad, rad/(N·m))."""
        out = np.empty(chain.n_parameters)
        for i, n in enumerate(chain.parameter_names):
            ang = chain.is_angular(n)
            if chain.is_compliance(n):
                out[i] = self.compliance_rad_per_Nm
            elif n.startswith("connector."):
                out[i] = self.connector_mrad * 1e-3 if ang else self.connector_mm
            elif n.startswith("base2."):
                out[i] = self.fixture_mrad * 1e-3 if ang else self.fixture_mm
            else:
                out[i] = self.angle_mrad * 1e-3 if ang else self.length_mm
        return out


def as_built_chain(
    nominal: ClosedChain,
    tolerances: ChainTolerances,
    rng: np.random.Generator,
    *,
    only: list[str] | tuple[str, ...] | None = None,
    hold: dict[str, float] | None = None,
) -> ClosedChain:
    """The true chain: every parameter (or those in ``only``) drawn ``N(nominal, σ²)``; ``hold`` sets values."""
    s = tolerances.sigma(nominal)
    if only is not None:
        mask = np.zeros(nominal.n_parameters, dtype=bool)
        mask[nominal.index(list(only))] = True
        s = np.where(mask, s, 0.0)
    p = nominal.parameters + s * rng.standard_normal(nominal.n_parameters)
    truth = nominal.with_parameters(p)
    return truth.with_parameters(hold) if hold else truth


def close_loop(
    truth: ClosedChain, q1: ArrayLike, q2_start: ArrayLike, *, tau1: ArrayLike | None = None, tau2: ArrayLike | None = None
) -> Array:
    """Arm 2's true joint readings ``(N, n2)`` that close the loop of ``truth`` for arm 1's readings ``q1``
    (:func:`~aimmcal.kinematics.loop.close_loop_joints`); DataError naming the first row it cannot close."""
    q2, ok = close_loop_joints(truth, q1, q2_start, tau1, tau2)
    if not ok.all():
        raise DataError(f"the loop does not close at row {int(np.flatnonzero(~ok)[0]) + 1} (start too far)", source="close_loop")
    return q2


def ur_pair_configurations(n: int, rng: np.random.Generator, *, spread_rad: float = 0.35) -> tuple[Array, Array]:
    """``n`` arm-1 configurations around :data:`UR_PAIR_START` (uniform ±``spread_rad`` per joint) and
    the matching arm-2 starts (rad)."""
    if n < 1:
        raise DataError(f"n must be >= 1, got {n}", source="ur_pair_configurations")
    q1 = np.asarray(UR_PAIR_START[0]) + rng.uniform(-spread_rad, spread_rad, (n, 6))
    return q1, np.tile(np.asarray(UR_PAIR_START[1]), (n, 1))


def closed_configurations(
    truth: ClosedChain, n: int, rng: np.random.Generator, *, spread_rad: float = 0.35, rail_stroke_mm: float | None = None
) -> tuple[Array, Array]:
    """``n`` arm-1 configurations around :data:`UR_PAIR_START` at which ``truth``'s loop closes, and
    the arm-2 starts; with ``rail_stroke_mm`` a first (rail) joint uniform ±stroke (mm) is added.

    Draws in batches and keeps the configurations the inverse kinematics closes from the start."""
    q1s, q2s = [], []
    have = 0
    for _ in range(20):
        m = 2 * (n - have) + 8
        q1, q2 = ur_pair_configurations(m, rng, spread_rad=spread_rad)
        if rail_stroke_mm is not None:
            q1 = np.column_stack([rng.uniform(-rail_stroke_mm, rail_stroke_mm, m), q1])
        _, ok = close_loop_joints(truth, q1, q2)
        q1s.append(q1[ok])
        q2s.append(q2[ok])
        have += int(ok.sum())
        if have >= n:
            break
    if have < n:
        raise DataError(f"only {have} of {n} configurations close the loop", source="closed_configurations")
    return np.concatenate(q1s)[:n], np.concatenate(q2s)[:n]


def simulate_chain_measurements(
    truth: ClosedChain,
    q1: ArrayLike,
    q2_start: ArrayLike,
    rng: np.random.Generator,
    *,
    joint_noise_urad: float = UR10E_JOINT_NOISE_URAD,
    tau1: ArrayLike | None = None,
    tau2: ArrayLike | None = None,
    source: str = "simulated chain",
) -> tuple[ChainMeasurements, Array, Array]:
    """Rows of the closed ``truth`` chain as the arms report them, and the true joints.

    Returns
    -------
    data : ChainMeasurements
        Reported joints (true + ``N(0, joint_noise_urad²)``) and the torques given.
    q1_true, q2_true : (N, n1), (N, n2) arrays
    """
    if not (np.isfinite(joint_noise_urad) and joint_noise_urad >= 0):
        raise DataError(f"joint_noise_urad must be >= 0, got {joint_noise_urad!r}", source="simulate_chain")
    q1 = np.atleast_2d(np.asarray(q1, dtype=float))
    q2 = close_loop(truth, q1, q2_start, tau1=tau1, tau2=tau2)
    s = joint_noise_urad * 1e-6
    r1 = q1 + s * rng.standard_normal(q1.shape)
    r2 = q2 + s * rng.standard_normal(q2.shape)
    t1 = None if tau1 is None else np.asarray(tau1, dtype=float)
    t2 = None if tau2 is None else np.asarray(tau2, dtype=float)
    return ChainMeasurements(r1, r2, t1, t2, source=source), q1, q2


__all__ = [
    "UR10E_JOINT_NOISE_URAD",
    "UR_PAIR_START",
    "ChainTolerances",
    "as_built_chain",
    "close_loop",
    "closed_configurations",
    "simulate_chain_measurements",
    "ur_pair_configurations",
]
