"""The closed-chain experiment: two simulated as-built UR10e bolted flange to flange (optionally arm 1
on a vertical rail), calibrated from their joint readings alone and scored against the twin's truth.

Per seed: the truth is drawn from the nominal chain within :class:`ChainTolerances` (every
parameter, the dependent ones too); ``rows`` closed configurations are measured through the joint
readings (σ = 13 µrad, the UR10e data sheet's repeatability) and fitted from the nominal chain;
``held_out`` further configurations score the result.

What is compared with the truth has to be something a loop can determine (a loop fixes neither
arm's base nor its flange frame nor the common scale, docs/chains.md), so the scores are

* the loop error of the held-out configurations, noisy (what a user sees) and noise-free (the model's
  own error), against the fit's prediction;
* the **angles between consecutive joint axes** of each arm (and, with a rail, between the rail
  and both arms' first revolute axes): independent of every base, flange and scale choice. Their
  error against truth is divided by the σ the fit's covariance predicts for them (a central
  difference of the angles through the covariance).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError
from aimmcal.identification.chain import ChainMeasurements, identify_chain, loop_errors
from aimmcal.kinematics.loop import ClosedChain, ur_dual_fixture
from aimmcal.kinematics.model import JointSpec, KinematicModel
from aimmcal.kinematics.presets import universal_robot
from aimmcal.result import Result
from aimmcal.simulation.arm import joint_axes_and_points
from aimmcal.simulation.closed_chain import (
    UR10E_JOINT_NOISE_URAD,
    ChainTolerances,
    as_built_chain,
    close_loop,
    closed_configurations,
    simulate_chain_measurements,
)
from aimmcal.transforms import Array

#: Stroke of the simulated rail: uniform ±this (mm) around its zero.
RAIL_STROKE_MM = 100.0


def ur_pair_chain(*, rail: bool = False) -> ClosedChain:
    """Nominal UR10e pair on UR's dual fixture; with ``rail`` arm 1 stands on a prismatic joint along
    its base z (a vertical rail or a gantry's z axis)."""
    ur = universal_robot("ur10e")
    arm1 = ur
    if rail:
        spec = JointSpec(
            convention="hayati",
            type="prismatic",
            values={"theta": 0.0, "d": 0.0, "a": 0.0, "alpha": 0.0, "beta": 0.0},
            limits=(-2000.0, 2000.0),
        )
        arm1 = KinematicModel.from_joints("rail+ur10e", [spec] + [ur.joint_spec(j) for j in range(6)], tool=(0.0,) * 6)
    X, Y = ur_dual_fixture()
    return ClosedChain.from_arms(arm1, ur, T_flange1_flange2=X, T_base1_base2=Y)


def axis_angles(chain: ClosedChain, parameters: Array | None = None) -> tuple[Array, tuple[str, ...]]:
    """Angles (rad) between consecutive joint axes of each arm, and between both arms' first axes."""
    c = chain if parameters is None else chain.with_parameters(parameters)
    a1, a2 = c.calibrated_arms()
    A1 = joint_axes_and_points(a1, np.zeros((1, a1.n_joints)))[0][0]
    A2 = joint_axes_and_points(a2, np.zeros((1, a2.n_joints)))[0][0]
    out, names = [], []
    for k, A in (("arm1", A1), ("arm2", A2)):
        for j in range(A.shape[0] - 1):
            out.append(np.arccos(np.clip(A[j] @ A[j + 1], -1.0, 1.0)))
            names.append(f"{k}: axis {j + 1} to {j + 2}")
    out.append(np.arccos(np.clip(A1[0] @ A2[0], -1.0, 1.0)))
    names.append("arm1 axis 1 to arm2 axis 1")
    return np.array(out), tuple(names)


def predicted_angle_std(result, h: float = 1e-6) -> Array:
    """σ of :func:`axis_angles` from the fit's covariance (central differences over the free parameters)."""
    chain = result.chain
    idx = chain.index(list(result.free))
    G = np.empty((len(axis_angles(chain)[0]), len(idx)))
    for k, i in enumerate(idx):
        step = h if chain.is_angular(chain.parameter_names[i]) else 1e3 * h
        p = chain.parameters.copy()
        p[i] += step
        up = axis_angles(chain, p)[0]
        p[i] -= 2 * step
        G[:, k] = (up - axis_angles(chain, p)[0]) / (2 * step)
    return np.sqrt(np.einsum("ak,kl,al->a", G, result.covariance, G))


@dataclass(frozen=True)
class SeedOutcome(Result):
    """One seed's figures (mm, µrad); the experiment raises on a failed step, so ``success`` is True."""

    seed: int
    n_free: int
    before_mm: float
    after_mm: float
    after_mrad: float
    predicted_mm: float
    model_error_mm: float
    predicted_model_error_mm: float
    angle_error_urad: Array
    angle_nominal_error_urad: Array
    angle_z: Array

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "ok"

    @property
    def message(self) -> str:
        return f"seed {self.seed}: {self.before_mm:.4f} mm before, {self.after_mm:.4f} mm after"

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        for k in ("angle_error_urad", "angle_nominal_error_urad", "angle_z"):
            d[k] = [float(v) for v in d[k]]
        return d


def run_seed(
    seed: int,
    *,
    rows: int = 120,
    held_out: int = 60,
    rail: bool = False,
    tolerances: ChainTolerances | None = None,
    joint_noise_urad: float = UR10E_JOINT_NOISE_URAD,
) -> SeedOutcome:
    """One seed of the experiment (see module docs)."""
    if rows < 10 or held_out < 1:
        raise DataError(f"need rows >= 10 and held_out >= 1, got {rows}, {held_out}", source="closed-chain experiment")
    nominal = ur_pair_chain(rail=rail)
    rng = np.random.default_rng(seed)
    truth = as_built_chain(nominal, tolerances or ChainTolerances(), rng)
    q1, q2s = closed_configurations(truth, rows + held_out, rng, rail_stroke_mm=RAIL_STROKE_MM if rail else None)
    data, _, _ = simulate_chain_measurements(truth, q1[:rows], q2s[:rows], rng, joint_noise_urad=joint_noise_urad)
    held, _, _ = simulate_chain_measurements(truth, q1[rows:], q2s[rows:], rng, joint_noise_urad=joint_noise_urad)
    exact = ChainMeasurements(q1[rows:], close_loop(truth, q1[rows:], q2s[rows:]))
    res = identify_chain(nominal, data)
    t, _ = axis_angles(truth)
    e, _ = axis_angles(res.chain)
    s = predicted_angle_std(res)
    return SeedOutcome(
        seed=seed,
        n_free=len(res.free),
        before_mm=loop_errors(nominal, held).position_mean_mm,
        after_mm=loop_errors(res.chain, held).position_mean_mm,
        after_mrad=loop_errors(res.chain, held).orientation_mean_mrad,
        predicted_mm=float(res.predicted_loop_error_mm(held).mean()),
        model_error_mm=loop_errors(res.chain, exact).position_mean_mm,
        predicted_model_error_mm=float(res.predicted_loop_error_mm(exact, include_noise=False).mean()),
        angle_error_urad=1e6 * (e - t),
        angle_nominal_error_urad=1e6 * (axis_angles(nominal)[0] - t),
        angle_z=(e - t) / s,
    )


def run_closed_chain_experiment(seeds: Sequence[int] = tuple(range(10)), **kw) -> dict:
    """All seeds and a summary: means of the loop errors, RMS of the angle z-scores."""
    outs = [run_seed(int(s), **kw) for s in seeds]
    z = np.concatenate([o.angle_z for o in outs])
    return {
        "seeds": [o.to_dict() for o in outs],
        "angle_names": list(axis_angles(ur_pair_chain(rail=kw.get("rail", False)))[1]),
        "summary": {
            "n_free": outs[0].n_free,
            "before_mm": float(np.mean([o.before_mm for o in outs])),
            "after_mm": float(np.mean([o.after_mm for o in outs])),
            "after_mrad": float(np.mean([o.after_mrad for o in outs])),
            "predicted_mm": float(np.mean([o.predicted_mm for o in outs])),
            "model_error_mm": float(np.mean([o.model_error_mm for o in outs])),
            "predicted_model_error_mm": float(np.mean([o.predicted_model_error_mm for o in outs])),
            "angle_error_rms_urad": float(np.sqrt(np.mean(np.concatenate([o.angle_error_urad for o in outs]) ** 2))),
            "angle_nominal_error_rms_urad": float(
                np.sqrt(np.mean(np.concatenate([o.angle_nominal_error_urad for o in outs]) ** 2))
            ),
            "angle_z_rms": float(np.sqrt(np.mean(z**2))),
        },
    }


__all__ = [
    "RAIL_STROKE_MM",
    "SeedOutcome",
    "axis_angles",
    "predicted_angle_std",
    "run_closed_chain_experiment",
    "run_seed",
    "ur_pair_chain",
]
