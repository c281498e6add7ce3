"""Calibration of the population answers: coverage of the 90% intervals of the population
median and 95th percentile over simulated lots, and pooled vs unpooled per-unit error.

    python benchmarks/calibration_fleet.py --mode gaussian --sizes 10,30,100 --lots 100
    python benchmarks/calibration_fleet.py --mode exact --sizes 100 --lots 500 --first-lot 200
    python benchmarks/calibration_fleet.py --mode avar --sizes 10 --lots 20 [--scheduler tcp://...] [--out rows.csv]

--mode gaussian: each unit's log10 parameter is observed through a Gaussian likelihood
  (sd 0.1-0.4 decade, as the AVAR posteriors of one-hour recordings give for N, B, K) with
  exact posterior draws under a non-flat unit prior: it checks the population layer alone,
  fast enough for hundreds of lots. Beside it, the exact hierarchical posterior of the same
  lot (y_i ~ Normal(mu, sqrt(sigma^2 + s_i^2)) on a fine grid, same hyperpriors): its coverage
  (`*_exact`) is what a perfect population layer would get on these lots, and `dmed` is the
  reweighted median of mu minus the exact one, in half-widths of the exact 90% interval.
--mode exact: the same lots, the exact posterior alone (no population fit): the frequentist
  coverage of the hierarchical model's intervals under these hyperpriors, for many lots.
--mode avar: simulated --minutes long (default 60) 100 Hz gyros whose N, B, K are log-normal
  across units (median arw 0.25 deg/sqrt(h), BI 5 deg/h, RRW --rrw deg/h/sqrt(h); sd 0.15, 0.2,
  0.25 decade), each analysed by avar_posterior through analyze_many (local cluster or
  --scheduler), then pooled: end to end. With the defaults (--rrw 40) the K slope crosses the
  bias floor at ~170 s and K dominates the last octaves of an hour. With --minutes 15 it
  has one octave, and with --rrw 8 (crossing at ~4,200 s) none: K is then an upper limit in most
  units (the `ul_frac` column: the share of the lot's units whose posterior of the parameter is
  an upper limit), and its unpooled median sits where the unit prior's knee puts it.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import stats

MU = {"N": math.log10(0.25 / 60), "B": math.log10(5 / 3600 / 0.6643), "K": math.log10(40 / 216000)}
SD = {"N": 0.15, "B": 0.2, "K": 0.25}


def _cover(draws, truth, level=0.9):
    lo, hi = np.quantile(draws, [(1 - level) / 2, (1 + level) / 2])
    return lo <= truth <= hi


def gaussian_lot(J, rng):
    from noisefit import population as pop

    x = MU["N"] + SD["N"] * rng.standard_normal(J)
    s = rng.uniform(0.1, 0.4, J)
    y = x + s * rng.standard_normal(J)
    units = []
    for i in range(J):
        v = 1 / (1 / s[i] ** 2 + 1 / 2.0 ** 2)
        m = v * (y[i] / s[i] ** 2 + MU["N"] / 2.0 ** 2)
        d = m + math.sqrt(v) * rng.standard_normal(400)
        units.append(pop.UnitDraws(f"u{i}", "g", ("N",), d[:, None],
                                   stats.norm.logpdf(d, MU["N"], 2.0)[:, None], np.array([[-8.0, 2.0]]), "deg/s"))
    return units, {"N": x}, (y, s)


def exact_draws(y, s, rng, n=4000):
    """Draws of (mu, sigma) of the exact hyperposterior of a Gaussian lot: unit i's log10 value
    is observed as y_i with sd s_i, so y_i ~ Normal(mu, sqrt(sigma^2 + s_i^2)); mu flat, sigma
    half-Cauchy(SIGMA_SCALE) (the population layer's hyperpriors), on a 1201 x 301 grid."""
    from scipy import special

    from noisefit import population as pop

    mu = np.linspace(y.mean() - 1.0, y.mean() + 1.0, 1201)
    ls = np.linspace(*pop.LOG_SIGMA_RANGE, 301)
    v = (10.0 ** ls)[:, None] ** 2 + s[None, :] ** 2  # (sigma, unit)
    r = y[None, None, :] - mu[:, None, None]
    lp = -0.5 * np.sum(r ** 2 / v[None] + np.log(v)[None], axis=2) + pop._log_hyperprior_sigma(ls, pop.SIGMA_SCALE)
    w = np.exp(lp - special.logsumexp(lp)).ravel()
    i, j = np.unravel_index(rng.choice(w.size, size=n, p=w / w.sum()), lp.shape)
    hm, hs = (mu[1] - mu[0]) / 2, (ls[1] - ls[0]) / 2
    return mu[i] + rng.uniform(-hm, hm, n), 10.0 ** (ls[j] + rng.uniform(-hs, hs, n))


def lot_rows(mode, J, lot, seed, ex, mu=MU, n_samples=360000):
    """The rows of one simulated lot of `J` units: coverage of the population median and 95th
    percentile, mean squared log10 error of the unpooled and pooled per-unit medians. `mu`: the
    population medians (log10, rate units) and `n_samples` the samples of a record, of --mode avar."""
    from noisefit import fleet, population

    rng = np.random.default_rng([seed, J, lot])
    exact, ul = None, {}
    if mode in ("gaussian", "exact"):
        units, truth, (y, s) = gaussian_lot(J, rng)
        names = ["N"]
        exact = exact_draws(y, s, rng)
        if mode == "exact":
            mu_e, sig_e = exact
            return [dict(J=J, lot=lot, param="N", cover_median_exact=_cover(mu_e, mu["N"]),
                         cover_q95_exact=_cover(mu_e + 1.6449 * sig_e, mu["N"] + 1.6449 * SD["N"]))]
    else:
        from noisefit.params import NoiseParams
        names = ["N", "B", "K"]
        truth = {n: mu[n] + SD[n] * rng.standard_normal(J) for n in names}
        src = {f"u{i:03d}": fleet.Simulated(NoiseParams(**{n: 10 ** truth[n][i] for n in names}),
                                            n_samples, 0.01, seed=int(rng.integers(2**31)))
               for i in range(J)}
        res = fleet.analyze_many(src, components="NBK", executor=ex, seed=lot)
        ok = res.table[res.table["status"] == "ok"]
        ul = {c: dict(zip(ok["unit"], ok[f"{c}_upper_limit"].astype(bool))) for c in names}
        units = population.from_fleet(res)
    f = population.fit(units, seed=lot)
    sh = f.shrunken()
    rows = []
    for n in names:
        pf = f.params[n]
        s = sh[sh["param"] == n]
        t = truth[n][s["unit"].str[1:].astype(int).to_numpy()]  # units are u<i>: the i-th truth
        e_raw = (np.log10(s["median"].to_numpy()) - t) ** 2
        e_pooled = (np.log10(s["pooled_median"].to_numpy()) - t) ** 2
        row = dict(J=J, lot=lot, param=n,
                   cover_median=_cover(pf.quantile_draws(0.5), mu[n]),
                   cover_q95=_cover(pf.quantile_draws(0.95), mu[n] + 1.6449 * SD[n]),
                   mse_raw=float(np.mean(e_raw)), mse_pooled=float(np.mean(e_pooled)))
        if n in ul:  # the squared errors summed over the units where the term is / is not an upper limit
            is_ul = s["unit"].map(ul[n]).to_numpy(dtype=bool)
            row.update(ul_frac=float(is_ul.mean()), n_units=len(is_ul), n_ul=int(is_ul.sum()),
                       sse_raw_ul=float(e_raw[is_ul].sum()), sse_pooled_ul=float(e_pooled[is_ul].sum()),
                       sse_raw_resolved=float(e_raw[~is_ul].sum()),
                       sse_pooled_resolved=float(e_pooled[~is_ul].sum()))
        if exact is not None:
            mu_e, sig_e = exact
            lo, med, hi = np.quantile(mu_e, [0.05, 0.5, 0.95])
            row.update(cover_median_exact=_cover(mu_e, mu[n]),
                       cover_q95_exact=_cover(mu_e + 1.6449 * sig_e, mu[n] + 1.6449 * SD[n]),
                       dmed=float((np.median(pf.mu_draws) - med) / ((hi - lo) / 2)))
        rows.append(row)
    return rows


def summarise(df):
    """Per (lot size, parameter): lots, the two coverages, both MSEs, the share of lots where
    pooling lowered the MSE, coverage's binomial SE (and the exact and upper-limit columns)."""
    import pandas as pd

    g = df.groupby(["J", "param"])
    out = pd.DataFrame({"lots": g.size()})
    if "cover_median" in df:
        out["cover_median_90"] = g["cover_median"].mean()
        out["cover_q95_90"] = g["cover_q95"].mean()
        out["mse_log_raw"] = g["mse_raw"].mean()
        out["mse_log_pooled"] = g["mse_pooled"].mean()
        out["pooled_better"] = (df["mse_pooled"] < df["mse_raw"]).groupby([df["J"], df["param"]]).mean()
    if "ul_frac" in df:  # per unit: MSE where the term is resolved / an upper limit
        out["ul_frac"] = g["ul_frac"].mean()
        n_res = g["n_units"].sum() - g["n_ul"].sum()
        out["mse_resolved_raw"] = g["sse_raw_resolved"].sum() / n_res
        out["mse_resolved_pooled"] = g["sse_pooled_resolved"].sum() / n_res
        out["mse_ul_raw"] = g["sse_raw_ul"].sum() / g["n_ul"].sum()
        out["mse_ul_pooled"] = g["sse_pooled_ul"].sum() / g["n_ul"].sum()
    if "cover_median_exact" in df:
        out["cover_median_exact"] = g["cover_median_exact"].mean()
        out["cover_q95_exact"] = g["cover_q95_exact"].mean()
    if "dmed" in df:
        out["dmed_mean"] = g["dmed"].mean()
        out["dmed_sd"] = g["dmed"].std()
    out["cover_se"] = np.sqrt(0.9 * 0.1 / out["lots"])
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=("gaussian", "exact", "avar"), default="gaussian")
    ap.add_argument("--sizes", default="10,30,100")
    ap.add_argument("--lots", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first-lot", type=int, default=0, dest="first_lot",
                    help="number of the first lot (lots are seeded by (seed, size, number))")
    ap.add_argument("--scheduler", help="dask scheduler address (--mode avar); default a local cluster")
    ap.add_argument("--workers", type=int, help="local cluster workers (--mode avar; default one per core)")
    ap.add_argument("--out", help="CSV of every lot's rows, appended as each lot finishes")
    ap.add_argument("--minutes", type=float, default=60.0, help="record length (--mode avar)")
    ap.add_argument("--rrw", type=float, default=40.0,
                    help="population median RRW, deg/h/sqrt(h) (--mode avar; see the module docs)")
    args = ap.parse_args()
    mu = {**MU, "K": math.log10(args.rrw / 216000)}
    warnings.simplefilter("ignore")
    import contextlib

    import pandas as pd

    from noisefit import fleet

    t0 = time.perf_counter()
    rows = []
    with contextlib.ExitStack() as stack:
        ex = None
        if args.mode == "avar":
            ex, how = stack.enter_context(fleet.executor_for(scheduler=args.scheduler, n_workers=args.workers))
            print(f"executor: {how}", flush=True)
        for J in [int(v) for v in args.sizes.split(",")]:
            for lot in range(args.first_lot, args.first_lot + args.lots):
                new = lot_rows(args.mode, J, lot, args.seed, ex, mu, int(args.minutes * 6000))
                rows += new
                if args.out:
                    pd.DataFrame(new).to_csv(args.out, mode="a", index=False,
                                             header=not Path(args.out).exists())
            print(f"J = {J} done, {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"mode {args.mode}, {time.perf_counter() - t0:.0f} s")
    print(summarise(pd.DataFrame(rows)).round(4).to_string())


if __name__ == "__main__":
    main()
