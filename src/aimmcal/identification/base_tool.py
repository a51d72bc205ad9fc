"""World–base and tool-point initialisation from positions only.

With positions only, ``p_world = R (R_bf(q) x + p_bf(q)) + t`` (``R, t`` of
``T_world_base``, ``x`` the tool point in the flange, ``R_bf, p_bf`` of the nominal
``T_base_flange``) is bilinear in ``R`` and ``x``. Lifting the products ``W_ajk = R_aj x_k``
to 27 unknowns makes it linear: for each world axis ``a``

``p_a = Σ_jk W_ajk (R_bf)_jk + Σ_j R_aj (p_bf)_j + t_a``,

three least-squares problems sharing one ``(N, 13)`` design matrix (N ≥ 13 poses). ``R`` is
then projected onto SO(3), ``x_k = Σ_aj R_aj W_ajk / 3``, and the 9 parameters are refined
by nonlinear least squares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from aimmcal._threads import single_blas_thread
from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.kinematics.fk import chain_transform
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, homogeneous, orthonormalize


@dataclass(frozen=True, eq=False)
class BaseToolFit(Result):
    """Result of :func:`fit_base_tool_positions`.

    Attributes
    ----------
    model : KinematicModel
        Input model with base and tool point replaced.
    T_world_base : (4, 4) array
    tool_point : (3,) array
        TCP in the flange frame (mm).
    residuals : (N, 3) array
        ``p_measured − p_model`` (mm).
    linear_rms_mm, rms_mm : float
        RMS residual distance after the linear step and after refinement.
    success, status, message : bool, str, str
        Properties: always True, ``"ok"``, the RMS in words.
    """

    model: KinematicModel
    T_world_base: Array
    tool_point: Array
    residuals: Array
    linear_rms_mm: float
    rms_mm: float

    @property
    def success(self) -> bool:
        """A closed-form fit always gives a base and a tool point."""
        return True

    @property
    def status(self) -> str:
        return "ok"

    @property
    def message(self) -> str:
        return f"base and tool point fitted, RMS {self.rms_mm:.3f} mm"


def _rms(r: Array) -> float:
    return float(np.sqrt((r**2).sum(axis=1).mean()))


def fit_base_tool_positions(model: KinematicModel, data: Measurements, *, refine: bool = True) -> BaseToolFit:
    """Estimate ``T_world_base`` and the tool point from measured TCP positions.

    The arm's linkage parameters are taken from ``model`` as they are.

    Parameters
    ----------
    model : KinematicModel
    data : Measurements
        At least 13 poses with enough rotation spread of the flange.
    refine : bool
        Follow the linear solution by nonlinear least squares (9 parameters).

    Raises
    ------
    IdentificationError
        Fewer than 13 poses, or configurations that leave the linear system singular.
    """
    data.check_for(model.n_joints)
    n = len(data)
    if n < 13:
        raise IdentificationError(f"{data.source}: the linear base/tool initialiser needs >= 13 poses, got {n}")
    T_bf = chain_transform(model, "base", "flange", data.q)
    Phi = np.concatenate([T_bf[:, :3, :3].reshape(n, 9), T_bf[:, :3, 3], np.ones((n, 1))], axis=1)
    s = np.linalg.svd(Phi, compute_uv=False)
    if s[-1] <= 1e-9 * s[0]:
        raise IdentificationError(f"{data.source}: flange orientations do not vary enough to separate base rotation and tool point")
    with single_blas_thread():
        theta, *_ = np.linalg.lstsq(Phi, data.p_world, rcond=None)  # (13, 3)
    W = theta[:9].T.reshape(3, 3, 3)  # W[a, j, k]
    R = orthonormalize(theta[9:12].T)
    x = np.einsum("aj,ajk->k", R, W) / 3.0
    t = theta[12]

    def predict(R_: Array, t_: Array, x_: Array) -> Array:
        return apply(homogeneous(R_, t_), apply(T_bf, x_))

    lin_res = data.p_world - predict(R, t, x)
    if refine:

        def fun(v: Array) -> Array:
            return (data.p_world - predict(Rotation.from_rotvec(v[3:6]).as_matrix(), v[:3], v[6:])).ravel()

        v0 = np.concatenate([t, Rotation.from_matrix(R).as_rotvec(), x])
        with single_blas_thread():
            sol = least_squares(fun, v0, method="lm", xtol=1e-14, ftol=1e-14)
        t, R, x = sol.x[:3], Rotation.from_rotvec(sol.x[3:6]).as_matrix(), sol.x[6:]
    T_wb = homogeneous(R, t)
    new = model.with_base(T_wb).with_tool(x)
    res = data.p_world - predict(R, t, x)
    return BaseToolFit(new, T_wb, x.copy(), res, _rms(lin_res), _rms(res))
