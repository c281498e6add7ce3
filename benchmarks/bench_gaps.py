"""The covariance tensor of a gapped AVAR curve: its cost, and what the per-pattern cache saves.

One hour of 100 Hz data (360,000 samples, the design's posterior benchmark size) from the
study's MEMS-like gyro with 300 outliers of 10-50 sigma, masked by the detector (as
``noisefit analyze --outliers mask``): many short gaps. Rows, seconds on this machine:

* the gap-free tensor of the same taus (what the extra-term path used before issue 11's fix);
* the gapped tensor from an empty cache (pair counts by FFT, bin moments, columns), and again
  with the pair weights cached (columns only), for eq. (14) and for a model with a
  MovingAverage and a GaussMarkov term;
* ``choose_model`` (auto's forward selection, two tensor builds per candidate model) with the
  cache off (every build from scratch, as before the cache) and on;
* one likelihood call for 32 walkers (a sampler step), ms, gap-free and gapped, eq. (14) and
  with a Sinusoid (whose phase scatter sums over the runs of valid windows, about one per
  gap and tau).

Run: ``python benchmarks/bench_gaps.py [--n 360000] [--taus 16]``. Timings on a shared
2-core machine are noisy: compare the rows of one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import noisefit as nf
from noisefit import avar_gaps as ag
from noisefit import avar_model as am
from noisefit import theory
from noisefit.outliers import detect_outliers, mask_outliers

DT = 0.01


def _timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def _step_rows(av, eq14):
    """(label, ms) of one 32-walker likelihood call on `av`, with and without its gap mask."""
    out = []
    sin = am.AvarModel.make("QNBKR", (theory.Sinusoid(1e-3, 2.0),), DT)
    for label, mdl, x in (("eq. (14)", eq14, [2e-4, 0.01, 2e-3, 2e-4, 1e-7]),
                          ("+ Sinusoid", sin, [2e-4, 0.01, 2e-3, 2e-4, 1e-7, 1e-3, 2.0])):
        for gaps in ("gap-free", "gapped"):
            lik = (am.ModelLikelihood.from_av(mdl, av) if gaps == "gapped" else
                   am.ModelLikelihood.build(mdl, av.tau, av.n_samples, DT, av.avar))
            xs = np.tile(np.log10(x), (32, 1))
            lik.batch(xs)
            sec, _ = _timed(lambda lik=lik, xs=xs: [lik.batch(xs + 1e-4 * k) for k in range(50)])
            out.append((f"likelihood, 32 walkers, {label}, {gaps} (ms)", 1e3 * sec / 50))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=360_000)
    ap.add_argument("--taus", type=int, default=16, help="log-spaced taus up to the grid's last")
    ap.add_argument("--no-select", action="store_true", help="skip the choose_model rows")
    args = ap.parse_args()
    y = nf.simulate(nf.NoiseParams(Q=2e-4, N=0.01, B=2e-3, K=2e-4), args.n, DT, seed=5,
                    outliers=(300, (10.0, 50.0)))
    y = mask_outliers(y, detect_outliers(y, DT))
    av = nf.allan_variance(y, DT, units="deg/s")
    m = np.unique(np.rint(np.geomspace(1, av.m[-1], args.taus)).astype(np.int64))
    present = ag.gap_mask(av)
    print(f"n = {args.n}, {av.missing} samples missing in {len(av.runs) - 1} gaps, "
          f"{m.size} taus (m = 1 .. {m[-1]})\n")
    eq14 = am.AvarModel.make("QNBKR", (), DT)
    model = am.AvarModel.make("QNBKR", (theory.MovingAverage(4), theory.GaussMarkov(1e-3, 2.0)),
                              DT)
    rows = []
    rows.append(("gap-free tensor, eq. (14)", _timed(lambda: am.model_tensor(m, args.n, DT,
                                                                              eq14))[0]))
    for label, mdl in (("eq. (14)", eq14), ("+ MovingAverage + GaussMarkov", model)):
        ag._CACHE.clear()
        cold, _ = _timed(lambda mdl=mdl: am.model_tensor(m, args.n, DT, mdl, present=present))
        warm, _ = _timed(lambda mdl=mdl: am.model_tensor(m, args.n, DT, mdl, present=present))
        rows += [(f"gapped tensor {label}, empty cache", cold),
                 (f"gapped tensor {label}, cached weights", warm)]
    if not args.no_select:
        kept = ag._CACHE_PATTERNS
        for label, size in (("off", 0), ("on", kept)):
            ag._CACHE.clear()
            ag._CACHE_PATTERNS = size
            try:
                sec, (mm, steps) = _timed(lambda: am.choose_model(av, "QNBKR"))
            finally:
                ag._CACHE_PATTERNS = kept
            rows.append((f"choose_model ({len(steps)} steps, chose {mm.model.label()}), "
                         f"cache {label}", sec))
    rows += _step_rows(av, eq14)
    width = max(len(r[0]) for r in rows)
    print(f"| {'what':<{width}} | seconds |\n|{'-' * (width + 2)}|---------|")
    for what, sec in rows:
        print(f"| {what:<{width}} | {sec:7.2f} |")


if __name__ == "__main__":
    main()
