"""scipy's L-BFGS-B with one BLAS thread: the bounded optimiser of the likelihood maxima.

scipy >= 1.15 runs L-BFGS-B in C on BLAS and LAPACK, which it calls on the tiny matrices of
the limited-memory update (a few times the number of parameters, 5-20 here). OpenBLAS then
wakes its thread pool for each call, which costs nothing on idle cores and more than the
work where other jobs hold them: on the 2-core machine of ``benchmarks/bench_lbfgsb.py``,
with a study and a profile running (load 2.8), a 12-parameter bounded quadratic took 0.0295
s a ``minimize`` with OpenBLAS's two threads and 0.0040 s with one, ``fit_max`` of an
extra-term model 2.6x and the Kalman ML 2.2x as long; quiet, 1.0x, 1.0x and 1.2x. The same
iterates bit for bit; NNLS, QR, Cholesky and pinv of the same sizes do not move (the threads
do not start for them). The limit (threadpoolctl, for every BLAS loaded) holds only while
the optimiser runs; the objective's own numerics (JAX, XLA's threads) are not BLAS calls and
keep their threads.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.optimize
from threadpoolctl import ThreadpoolController

__all__ = ["minimize_bounded"]


@functools.lru_cache(maxsize=1)
def _controller() -> ThreadpoolController:
    """The BLAS libraries loaded with numpy and scipy (listed once: the scan takes 1.3 ms,
    a limit on the listed ones 0.02 ms)."""
    return ThreadpoolController()


def minimize_bounded(fun, x0, bounds, **options) -> scipy.optimize.OptimizeResult:
    """``scipy.optimize.minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=bounds,
    options=options)`` under one BLAS thread (module docstring). `fun` returns (value,
    gradient); `bounds` a sequence of (lo, hi)."""
    with _controller().limit(limits=1, user_api="blas"):
        return scipy.optimize.minimize(fun, np.asarray(x0, dtype=float), jac=True,
                                       method="L-BFGS-B", bounds=bounds, options=options)
