"""Estimator quality on simulated sensors: slope_fit and lsq_fit beside the allan-variance package.

For each of --n sensors drawn by `_grades.draw_sensor` (consumer MEMS to tactical gyros; ranges
in benchmarks/_grades.py), one hour at 100 Hz (360,000 samples, deg/s) is simulated with
noisefit.simulate, its overlapping AVAR computed on octave taus, and the parameters estimated by

    slope_fit          IEEE Std 952 Annex C slope reading (noisefit), each line read after
                       subtracting the other identified lines (refine=True, the default)
    slope_fit[plain]   the same regions, each line read as it is (refine=False)
    lsq_fit[edf]       NNLS of eq. (14) weighted by the chi-square variance (noisefit default)
    lsq_fit[relative]  NNLS with relative residuals (noisefit, = the package on the same curve)
    allan-variance     the peer's own pipeline: compute_avar (100 log-spaced clusters up to
                       n/10) then estimate_parameters (relative NNLS); it reports no intervals

Per parameter, over the datasets where that term is at least half of the eq. (14) AVAR at some
observed tau (`_grades.dominates`): the median |log10(estimate/truth)|, the fraction off by more
than a factor 2, the coverage of the 90% interval, and the fraction not identified (slope_fit's
None; an estimate of 0 counts as off by more than 2x). Failures are counted, never dropped.
slope_fit gives a term without a region its tangent upper bound (0, b) (issue 16.4): "number or
bound" is the fraction with either, "bound covers" the fraction of those bounds at or above
the truth; a second table has the bounds over every dataset.

    python benchmarks/bench_estimators.py            # 200 sensors, a few minutes on 2 cores
    python benchmarks/bench_estimators.py --n 20     # quick look
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import allan_variance as peer
import numpy as np
import pandas as pd
from _grades import DT, N_SAMPLES, UNITS, dominates, draw_sensor

from noisefit.avar import allan_variance
from noisefit.classic import lsq_fit, slope_fit
from noisefit.params import NAMES
from noisefit.simulation import simulate

METHODS = ("slope_fit", "slope_fit[plain]", "lsq_fit[edf]", "lsq_fit[relative]", "allan-variance")
_PEER_NAMES = {"quantization": "Q", "white": "N", "flicker": "B", "walk": "K", "ramp": "R"}
LOG2 = math.log10(2.0)


def run_one(params, seed: int) -> dict:
    """Estimates {method: {name: (value or None, lo, hi)}} for one simulated sensor."""
    y = simulate(params, N_SAMPLES, DT, seed=seed)
    av = allan_variance(y, DT, taus="octave", units=UNITS)
    out = {"_dominates": dominates(params, av.tau)}
    for method, fit in (("slope_fit", lambda: slope_fit(av)),
                        ("slope_fit[plain]", lambda: slope_fit(av, refine=False)),
                        ("lsq_fit[edf]", lambda: lsq_fit(av, weights="edf")),
                        ("lsq_fit[relative]", lambda: lsq_fit(av, weights="relative"))):
        est = fit()
        out[method] = {n: (getattr(est.params, n),) + tuple(est.intervals[n] or (None, None))
                       + (bool(est.upper_limits.get(n, False)),) for n in NAMES}
    tau_p, avar_p = peer.compute_avar(y, DT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fitted, _ = peer.estimate_parameters(tau_p, avar_p)
    out["allan-variance"] = {_PEER_NAMES[k]: (float(v), None, None, False)
                             for k, v in fitted.items()}
    return out


def summarise(truths, results) -> pd.DataFrame:
    rows = []
    for name in NAMES:
        idx = [i for i, r in enumerate(results) if r["_dominates"][name] and getattr(truths[i], name) > 0]
        for method in METHODS:
            err, off, cov, na, nb, bcov = [], [], [], [], [], []
            for i in idx:
                t = getattr(truths[i], name)
                v, lo, hi, up = results[i][method][name]
                e = math.inf if v is None or v <= 0 else abs(math.log10(v / t))
                err.append(e)
                off.append(e > LOG2)
                na.append(v is None)
                nb.append(v is None and not up)
                if v is None and up:
                    bcov.append(t <= hi)
                if lo is not None:
                    cov.append(lo <= t <= hi)
                elif method != "allan-variance":
                    cov.append(False)
            rows.append({
                "param": name, "method": method, "datasets": len(idx),
                "median |log10 err|": float(np.median(err)) if err else math.nan,
                "off > 2x": float(np.mean(off)) if off else math.nan,
                "90% coverage": float(np.mean(cov)) if cov else math.nan,
                "not identified": float(np.mean(na)) if na else math.nan,
                "number or bound": 1.0 - float(np.mean(nb)) if nb else math.nan,
                "bounds": len(bcov),
                "bound covers": float(np.mean(bcov)) if bcov else math.nan,
            })
    df = pd.DataFrame(rows)
    peer_err = df[df.method == "allan-variance"].set_index("param")["median |log10 err|"]
    peer_col = df["param"].map(peer_err).where(lambda v: np.isfinite(v) & (v > 0))
    df["err / peer"] = df["median |log10 err|"] / peer_col  # NaN where the peer's median is inf
    return df


def bound_coverage(truths, results) -> pd.DataFrame:
    """slope_fit's tangent upper bounds over every dataset (the term dominating or not, present
    or not: an absent term has truth 0): how often the bound is at or above the truth."""
    rows = []
    for name in NAMES:
        for method in ("slope_fit", "slope_fit[plain]"):
            cov = [getattr(truths[i], name) <= r[method][name][2] for i, r in enumerate(results)
                   if r[method][name][0] is None and r[method][name][3]]
            present = [getattr(truths[i], name) <= r[method][name][2] for i, r in enumerate(results)
                       if r[method][name][0] is None and r[method][name][3]
                       and getattr(truths[i], name) > 0]
            rows.append({"param": name, "method": method, "bounds": len(cov),
                         "bound covers": float(np.mean(cov)) if cov else math.nan,
                         "bounds (term present)": len(present),
                         "covers (term present)": float(np.mean(present)) if present else math.nan})
    return pd.DataFrame(rows)


def false_regions(truths, results) -> pd.DataFrame:
    """How often the slope reading claims a term that is nowhere >= 50% of the AVAR."""
    rows = []
    for name in NAMES:
        idx = [i for i, r in enumerate(results) if not r["_dominates"][name]]
        for method in ("slope_fit", "slope_fit[plain]"):
            claimed = [results[i][method][name][0] is not None for i in idx]
            rows.append({"param": name, "method": method, "datasets": len(idx),
                         "claimed": float(np.mean(claimed)) if claimed else math.nan})
    return pd.DataFrame(rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=200, help="number of simulated sensors (default 200)")
    ap.add_argument("--seed", type=int, default=2024, help="seed of the sensor draws")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    truths = [draw_sensor(rng) for _ in range(args.n)]
    t0 = time.perf_counter()
    results = [run_one(p, seed=args.seed * 100003 + i) for i, p in enumerate(truths)]
    elapsed = time.perf_counter() - t0
    df = summarise(truths, results)
    print(f"{args.n} sensors, {N_SAMPLES} samples at {1 / DT:g} Hz each, octave taus; "
          f"{elapsed:.0f} s in all")
    print("datasets per parameter = those where the term is >= 50% of the AVAR at some tau\n")
    with pd.option_context("display.width", 140, "display.max_columns", 20):
        print(df.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        print("\nslope_fit's tangent upper bounds (terms without a region) on every dataset:")
        print(bound_coverage(truths, results).to_string(index=False,
                                                         float_format=lambda v: f"{v:.3f}"))
        print("\nslope reading on datasets where the term dominates nowhere (a claimed term is a "
              "false region there, unless it is a small but real contribution):")
        print(false_regions(truths, results).to_string(index=False,
                                                        float_format=lambda v: f"{v:.3f}"))


if __name__ == "__main__":
    main()
