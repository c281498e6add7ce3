"""noisefit._lbfgsb: scipy's L-BFGS-B under one BLAS thread gives scipy's own optimum, bit
for bit, and gives the BLAS thread pools back as they were."""

import numpy as np
import scipy.optimize
from threadpoolctl import threadpool_info

from noisefit._lbfgsb import minimize_bounded


def _rosenbrock(x):
    """Value and gradient of the 6-d Rosenbrock function (scipy.optimize.rosen, rosen_der)."""
    return scipy.optimize.rosen(x), scipy.optimize.rosen_der(x)


def test_the_optimum_is_scipys_bit_for_bit():
    x0 = np.array([-1.2, 1.0, -0.5, 0.3, 0.8, 1.5])
    bounds = [(-2.0, 2.0)] * 6
    ref = scipy.optimize.minimize(_rosenbrock, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                                  options={"maxiter": 500, "ftol": 1e-13})
    got = minimize_bounded(_rosenbrock, x0, bounds, maxiter=500, ftol=1e-13)
    assert np.array_equal(got.x, ref.x) and got.fun == ref.fun and got.nit == ref.nit
    np.testing.assert_allclose(got.x, np.ones(6), atol=1e-5)   # the function's known minimum


def test_the_thread_pools_are_restored():
    before = [(d["filepath"], d["num_threads"]) for d in threadpool_info()]
    minimize_bounded(_rosenbrock, np.zeros(6), [(-2.0, 2.0)] * 6)
    assert [(d["filepath"], d["num_threads"]) for d in threadpool_info()] == before
