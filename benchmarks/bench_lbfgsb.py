"""scipy's L-BFGS-B with OpenBLAS's thread pool against one BLAS thread
(:mod:`noisefit._lbfgsb`): the same optimisations, their seconds and whether they agree.

scipy >= 1.15 runs L-BFGS-B in C on BLAS; on the tiny matrices of its limited-memory update
OpenBLAS's threads cost more than the work. Rows:

* a 12-parameter bounded quadratic (the optimiser alone; 20 runs);
* ``avar_model.fit_max`` of QNBKR + LowPass + Sinusoid + GaussMarkov on the ADIS16405
  accelerometer (``../shared/data/imu/``, the first 250,000 samples of accel_y, as notebook 05;
  a simulated curve with the same features where the recording is absent): two L-BFGS-B runs
  on the exact likelihood and its JAX gradient, the grid start and the tensor builds around
  them;
* ``kalman.maximum_likelihood`` of QNBK on a simulated 20-minute record at 100 Hz (block
  means of 4 samples, the fast steady-state likelihood).

"threads" is scipy as the process gets it (OpenBLAS's default pool, one thread per core),
"one" is :func:`noisefit._lbfgsb.minimize_bounded`; each row is timed after one untimed run (JAX
compiles there), alternating the two, best of `--repeat`. "same" compares the optima (x and
the objective) bit for bit.

Run: ``python benchmarks/bench_lbfgsb.py [--repeat 3]``. The ratio depends on what else the
cores run: state the machine's load with the figures.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grid_start import accel_y_curve  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit import _lbfgsb, theory  # noqa: E402
from noisefit import avar_model as am  # noqa: E402


class _NoLimit:
    def limit(self, **kw):
        return contextlib.nullcontext()


@contextlib.contextmanager
def _pool(one: bool):
    """One BLAS thread inside minimize_bounded (the library's way), or OpenBLAS's pool (the
    limit replaced by a no-op for the 'threads' column)."""
    if one:
        yield
        return
    saved = _lbfgsb._controller
    _lbfgsb._controller = lambda: _NoLimit()
    try:
        yield
    finally:
        _lbfgsb._controller = saved


def _time(fn, one: bool):
    with _pool(one):
        t0 = time.perf_counter()
        out = fn()
        return time.perf_counter() - t0, out


def _row(name, fn, repeat):
    fn()   # compile / warm caches
    best = {False: np.inf, True: np.inf}
    outs = {}
    for _ in range(repeat):
        for one in (False, True):
            t, outs[one] = _time(fn, one)
            best[one] = min(best[one], t)
    same = all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(outs[False], outs[True]))
    print(f"| {name} | {best[False]:.3f} | {best[True]:.3f} | {best[False] / best[True]:.1f}x | "
          f"{'yes' if same else 'NO'} |")


def _quadratic():
    w = np.arange(1.0, 13.0)

    def f(x):
        return float(np.sum(w * (x - 1) ** 2)), 2 * w * (x - 1)

    def run():
        for _ in range(20):
            r = _lbfgsb.minimize_bounded(f, np.full(12, 0.3), [(-5.0, 5.0)] * 12)
        return r.x, r.fun
    return run


def _fit_max(av):
    model = am.AvarModel.make("QNBKR", (theory.LowPass(0.5), theory.Sinusoid(1.0, 1.0),
                                        theory.GaussMarkov(1.0, 1.0)), av.dt)

    def run():
        mm = am.fit_max(av, model)
        return mm.x, mm.loglik
    return run


def _kalman():
    from noisefit import kalman
    from noisefit.statespace import build_loglik

    truth = nf.NoiseParams(Q=2e-4, N=0.01, B=2e-3, K=2e-4)
    y = nf.simulate(truth, 120_000, 0.01, seed=3)
    yb, _ = kalman._usable_blocks(y, 4)   # block means of 4 samples, as kalman_posterior
    names = ("Q", "N", "B", "K")
    lik = build_loglik(yb, 0.04, components="QNBK", averaged=4).log10(names, 8)
    x = np.log10([truth.Q, truth.N, truth.B, truth.K])
    bounds = np.stack([x - 1.5, x + 1.5], axis=1)

    def run():
        ml = kalman.maximum_likelihood(lik, bounds, (x + 0.3)[None])
        return ml.x, ml.loglik
    return run


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    name, av = accel_y_curve()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; curve: {name}\n")
    print("| optimisation | OpenBLAS threads (s) | one BLAS thread (s) | ratio | same optimum |")
    print("|---|---|---|---|---|")
    _row("bounded quadratic, 12 parameters, 20 runs", _quadratic(), args.repeat)
    _row("fit_max QNBKR + LowPass + Sinusoid + GaussMarkov", _fit_max(av), args.repeat)
    _row("kalman maximum_likelihood QNBK, 120,000 samples (block means of 4)", _kalman(),
         args.repeat)


if __name__ == "__main__":
    main()
