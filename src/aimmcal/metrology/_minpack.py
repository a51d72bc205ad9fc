"""``least_squares(method="lm")`` for the small fits called hundreds of times per run.

``scipy.optimize.least_squares(method="lm")`` runs MINPACK's ``lmder`` (through ``call_minpack``) on
the user's residuals and Jacobian, wrapped in a ``VectorFunction`` that copies and compares ``x`` at
every call; for a 12-residual, 6-parameter fit that wrapping costs more than the fit.
``scipy.optimize.leastsq`` with ``Dfun`` runs the same ``lmder`` with the same arguments (``factor``
100, ``diag`` None i.e. ``x_scale="jac"``, ``gtol`` 1e-8, row-wise Jacobian): the iterates, the solution
and the evaluation count are the same to the bit. :func:`lm` calls it and reports what
``least_squares`` would (``x``, its integer ``status`` as ``solver_status``, ``nfev``, ``message``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import leastsq

from aimmcal.result import Solved
from aimmcal.transforms import Array

#: MINPACK's ``info`` to ``least_squares``' ``status`` (scipy's FROM_MINPACK_TO_COMMON; like it, no entry
#: for the "tolerance too small" codes 6–8).
_STATUS = {0: -1, 1: 2, 2: 3, 3: 4, 4: 1, 5: 0}

#: ``least_squares``' messages by status (scipy's TERMINATION_MESSAGES).
_MESSAGES = {
    -1: "Improper input parameters status returned from `leastsq`",
    0: "The maximum number of function evaluations is exceeded.",
    1: "`gtol` termination condition is satisfied.",
    2: "`ftol` termination condition is satisfied.",
    3: "`xtol` termination condition is satisfied.",
    4: "Both `ftol` and `xtol` termination conditions are satisfied.",
}


@dataclass(frozen=True)
class LMResult(Solved):
    """What the callers read of ``least_squares``' result.

    ``solver_status`` is ``least_squares``' integer status (> 0 converged, 0 evaluation budget
    spent, -1 improper input); ``success`` and ``status`` (``"converged"`` / ``"not_converged"``)
    say the same in the package's words.
    """

    x: Array
    solver_status: int
    nfev: int
    message: str


def lm(
    fun: Callable[[Array], Array],
    x0: Array,
    jac: Callable[[Array], Array],
    *,
    xtol: float,
    ftol: float,
    max_nfev: int | None,
    gtol: float = 1e-8,
) -> LMResult:
    """``least_squares(fun, x0, jac=jac, method="lm", xtol=xtol, ftol=ftol, gtol=gtol, max_nfev=max_nfev)``
    (tolerances above machine epsilon, as least_squares requires for "lm")."""
    if max_nfev is not None and max_nfev <= 0:
        raise ValueError("`max_nfev` must be None or positive integer.")
    x0 = np.atleast_1d(np.asarray(x0, dtype=float))
    if max_nfev is None:
        max_nfev = 100 * x0.size  # least_squares' default for "lm"
    f0 = np.atleast_1d(fun(x0))  # least_squares' checks of the start
    if not np.all(np.isfinite(f0)):
        raise ValueError("Residuals are not finite in the initial point.")
    if f0.size < x0.size:
        raise ValueError("Method 'lm' doesn't work when the number of residuals is less than the number of variables.")
    x, _, info, _, ier = leastsq(
        fun,
        x0,
        Dfun=jac,
        full_output=True,
        col_deriv=False,
        ftol=ftol,
        xtol=xtol,
        gtol=gtol,
        maxfev=max_nfev,
        factor=100.0,
        diag=None,
    )
    status = _STATUS[int(ier)]
    return LMResult(np.atleast_1d(x), status, int(info["nfev"]), _MESSAGES[status])
