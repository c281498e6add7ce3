"""The grid start of an extra-term AVAR model: the bound-ordered search against the
exhaustive scan of the grid product (the same start; the oracle of
``tests/test_avar_model.py::test_grid_start_is_the_exhaustive_scan``).

``avar_model_fit._grid_start`` takes each extra term's shape (Tc, f0, LowPass a) from a grid
and the amplitudes from a weighted NNLS of the mean curve; with four extra terms the product
has tens of thousands of combinations. The exhaustive scan solves one NNLS per combination;
the search solves them in the order of a lower bound (the unconstrained least-squares
residual, batched QR) and stops where the bound passes the best residual found. Rows: the
models ``choose_model`` builds on the ADIS16405 accelerometer (``../shared/data/imu/``, the
first 250,000 samples of accel_y, as notebook 05; a simulated curve with the same features
where the recording is absent), seconds of each and their ratio, and whether the two
starts are identical (x0, shapes, residual).

Run: ``python benchmarks/bench_grid_start.py``. Timings on a shared machine are noisy:
compare the rows of one run.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from pathlib import Path

import numpy as np

import noisefit as nf
from noisefit import avar_model as am
from noisefit import avar_model_fit as fit
from noisefit import theory
from noisefit.lsq import weighted_nnls


def accel_y_curve():
    """(name, AllanVariance): the first 250,000 samples of the ADIS16405 accel_y, as notebook
    05, or a simulated curve with the same features where the recording is absent (also the
    curve of bench_lbfgsb.py)."""
    env = os.environ.get("NOISEFIT_SHARED_DATA")
    base = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    path = base / "imu" / "adis16405_imu1.csv.gz"
    if path.is_file():
        rec = nf.load(path)
        i = rec.columns.index("accel_y_g")
        return ("ADIS16405 accel_y, 250,000 samples",
                nf.allan_variance(rec.channel("accel_y_g").y[:250_000], rec.dt,
                                  units=rec.column_units[i]))
    dt = 0.01
    extra = (theory.LowPass(0.6), theory.Sinusoid(6e-4, 0.57), theory.Sinusoid(3e-4, 20.0),
             theory.GaussMarkov(4e-4, 100.0))
    y = nf.simulate(nf.NoiseParams(Q=6e-6, N=3.7e-4, B=1e-4, K=1e-5), 250_000, dt, seed=0,
                    extra=extra)
    return "simulated (filter, two sinusoids, GM), 250,000 samples", nf.allan_variance(y, dt, units="g")


def _exhaustive(av, model, prior):
    """The full scan: (residual, shapes) of the best combination, the first on a tie."""
    sig = fit.start_sd(av)
    best = (math.inf, None)
    for shapes in itertools.product(*fit._shape_grids(av, model, prior, False)):
        X = fit._design(av, model, shapes)
        res = float(np.sum(((X @ weighted_nnls(X, av.avar, sig) - av.avar) / sig) ** 2))
        if res < best[0]:
            best = (res, list(shapes))
    return best


def main():
    name, av = accel_y_curve()
    LP, S, GM = theory.LowPass(0.5), theory.Sinusoid(1.0, 1.0), theory.GaussMarkov(1.0, 1.0)
    models = [(LP,), (LP, S), (LP, S, S), (LP, S, S, GM)]
    print(f"curve: {name}, {len(av.tau)} taus\n")
    print("| model | combinations | exhaustive scan (s) | bound-ordered search (s) | ratio | same start |")
    print("|---|---|---|---|---|---|")
    for extra in models:
        model = am.AvarModel.make("QNBKR", extra, av.dt)
        prior = am.model_prior(av, model)
        n = math.prod(len(g) for g in fit._shape_grids(av, model, prior, False))
        t0 = time.perf_counter()
        res_full, shapes_full = _exhaustive(av, model, prior)
        t1 = time.perf_counter()
        _, terms, res = fit._grid_start(av, model, prior)
        t2 = time.perf_counter()
        keys = {"LowPass": "a", "Sinusoid": "f0", "GaussMarkov": "Tc"}
        same = res == res_full and all(getattr(a, keys[type(a).__name__])
                                       == getattr(b, keys[type(b).__name__])
                                       for a, b in zip(terms, shapes_full))
        label = "QNBKR + " + " + ".join(type(t).__name__ for t in extra)
        print(f"| {label} | {n} | {t1 - t0:.2f} | {t2 - t1:.2f} | "
              f"{(t1 - t0) / max(t2 - t1, 1e-9):.0f}x | {'yes' if same else 'NO'} |", flush=True)


if __name__ == "__main__":
    main()
