"""metrology._minpack.lm is least_squares(method="lm") without its wrapping: same MINPACK run, same result."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from aimmcal.metrology._minpack import lm


def _problem(rng, m=12):
    A = rng.normal(size=(m, 6))
    b = rng.normal(size=m)

    def fun(x):
        return A @ x - b + 0.3 * np.sin(x).sum() + 0.05 * (x**2).sum()

    def jac(x):
        return A + 0.3 * np.cos(x)[None, :] + 0.1 * x[None, :]

    return fun, jac


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("max_nfev", [3, 50, None])
def test_lm_equals_least_squares_to_the_bit(seed, max_nfev):
    fun, jac = _problem(np.random.default_rng(seed))
    x0 = np.random.default_rng(seed + 100).normal(size=6)
    ref = least_squares(fun, x0, jac=jac, method="lm", xtol=1e-14, ftol=1e-14, max_nfev=max_nfev)
    got = lm(fun, x0, jac, xtol=1e-14, ftol=1e-14, max_nfev=max_nfev)
    assert np.array_equal(got.x, ref.x)
    assert (got.solver_status, got.nfev, got.message) == (ref.status, ref.nfev, ref.message)


def test_lm_refuses_what_least_squares_refuses():
    fun, jac = _problem(np.random.default_rng(0))
    with pytest.raises(ValueError, match="not finite in the initial point"):
        lm(lambda x: fun(x) * np.nan, np.zeros(6), jac, xtol=1e-14, ftol=1e-14, max_nfev=10)
    with pytest.raises(ValueError, match="max_nfev"):
        lm(fun, np.zeros(6), jac, xtol=1e-14, ftol=1e-14, max_nfev=0)
    with pytest.raises(ValueError, match="less than the number of variables"):
        lm(lambda x: fun(x)[:4], np.zeros(6), lambda x: jac(x)[:4], xtol=1e-14, ftol=1e-14, max_nfev=10)
