"""Calibration of the AVAR posterior (issue 4): coverage, SBC ranks, point errors.

Datasets: one hour at 100 Hz each, parameters drawn from the sensor grades of the
estimator benchmark (benchmarks/_grades.py, draw_sensor: log-uniform boxes; Q and R present
in half of the sensors). Each dataset is analysed

* ``matched``: avar_posterior with the prior equal to the distribution the truths are drawn
  from, conditional on which terms are present (components = the present terms, bounds =
  _grades.BOUNDS). Simulation-based calibration is valid conditionally on the discrete
  indicator, so this isolates the likelihood: coverage must be nominal.
* ``default``: avar_posterior(av) with components="QNBKR" and the default prior (what users
  get); upper-limit terms report (0, q) intervals, which cover when the truth is below q.
* slope_fit and lsq_fit (edf weights) on the same AVAR, for the point errors.

Rows (one per dataset, run and parameter) are appended to a CSV as they are computed, so
the run is resumable (datasets already in the file are skipped) and can be split across
processes with --shard k/K. ``--report`` prints the tables from the CSV.

    python benchmarks/calibration_avar.py --n 200 --seed 0          # run (hours)
    python benchmarks/calibration_avar.py --report                  # tables
    python benchmarks/calibration_avar.py --report --out a.csv --out b.csv   # pooled
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _grades  # noqa: E402
from _resumable import add_executor_args, run_datasets  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit import priors  # noqa: E402
from noisefit.params import NAMES, NoiseParams  # noqa: E402
from noisefit.sampler import ConvergenceWarning  # noqa: E402

DEFAULT_OUT = HERE / "results" / "calibration_avar.csv"
FIELDS = ["dataset", "seed", "run", "param", "truth", "present", "median", "q05", "q25", "q75",
          "q95", "lo90", "hi90", "lo50", "hi50", "upper_limit", "rank", "n_rank", "converged",
          "n_steps", "seconds", "tau_min", "best2x", "p2x"]
N_RANK = 99  # SBC: rank of the truth among 99 posterior draws -> 100 possible ranks


def analyse(dataset: int, seed: int) -> list[dict]:
    rng = np.random.default_rng([seed, dataset])
    truth = _grades.draw_sensor(rng)
    y = nf.simulate(truth, _grades.N_SAMPLES, _grades.DT, seed=rng)
    av = nf.allan_variance(y, _grades.DT, units=_grades.UNITS)
    rows = []
    present = [n for n in NAMES if getattr(truth, n) > 0]
    base = {"dataset": dataset, "seed": seed}
    # classic estimators
    for run, fn in (("slope_fit", nf.slope_fit), ("lsq_fit", nf.lsq_fit)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            est = fn(av)
            sec = time.perf_counter() - t0
        for n in NAMES:
            v = getattr(est.params, n)
            iv = est.intervals.get(n)
            rows.append({**base, "run": run, "param": n, "truth": getattr(truth, n),
                         "present": n in present, "median": np.nan if v is None else v,
                         "lo90": iv[0] if iv else np.nan, "hi90": iv[1] if iv else np.nan,
                         "seconds": sec})
    # posteriors
    matched_prior = priors.LogUniformPrior({n: _grades.BOUNDS[n] for n in present})
    for run, kw in (("matched", {"components": "".join(present), "prior": matched_prior}),
                    ("default", {})):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            t0 = time.perf_counter()
            post = nf.avar_posterior(av, seed=int(rng.integers(2**31)), **kw)
            sec = time.perf_counter() - t0
        iv90, iv50 = post.interval(0.9), post.interval(0.5)
        pick = rng.choice(post.n_draws, size=N_RANK, replace=post.n_draws < N_RANK)
        for n in post.names:
            s = post.samples[n]
            q = np.quantile(s, [0.05, 0.25, 0.5, 0.75, 0.95])
            t = getattr(truth, n)
            rows.append({**base, "run": run, "param": n, "truth": t, "present": n in present,
                         "median": q[2], "q05": q[0], "q25": q[1], "q75": q[3], "q95": q[4],
                         "lo90": iv90[n][0], "hi90": iv90[n][1], "lo50": iv50[n][0],
                         "hi50": iv50[n][1], "upper_limit": post.upper_limits[n],
                         "rank": int(np.sum(s[pick] < t)), "n_rank": N_RANK,
                         "converged": post.diagnostics.converged,
                         "n_steps": post.diagnostics.n_steps, "seconds": sec,
                         "tau_min": post.fit.tau_range[0],
                         **dict(zip(("best2x", "p2x"), _best_within(s, 2.0)))})
    return rows


def _best_within(draws: np.ndarray, factor: float) -> tuple[float, float]:
    """The estimate that maximises the posterior probability of being within `factor` of the
    truth (the centre of the log10 window of width 2 log10(factor) holding the most draws),
    and that probability. Under the matched prior the estimate is the Bayes decision for the
    loss 'off by more than `factor`', so no estimator from the same data has a smaller such
    fraction on average, and 1 - the probability, averaged over datasets, is that least
    fraction (a Rao-Blackwellised estimate of it, with less spread than the count)."""
    x = np.sort(np.log10(draws[draws > 0]))
    if x.size == 0:
        return 0.0, 0.0
    w = 2 * math.log10(factor)
    counts = np.searchsorted(x, x + w, side="right") - np.arange(x.size)
    best = int(np.argmax(counts))
    return float(10 ** (x[best] + w / 2)), float(counts[best] / draws.size)


def _log_error(est, truth) -> np.ndarray:
    """|log10(est / truth)|, with an estimate of 0, None or NaN counted as a miss (1 decade)."""
    import pandas as pd

    est = pd.to_numeric(est, errors="coerce").to_numpy(float)
    ok = np.isfinite(est) & (est > 0)
    return np.where(ok, np.abs(np.log10(np.where(ok, est, 1.0) / np.asarray(truth, float))), 1.0)


def _off2x(est, truth) -> float:
    """Fraction of estimates off by more than a factor of 2 (a missing estimate counts)."""
    return float(np.mean(_log_error(est, truth) > math.log10(2)))


def _print_bound(rows, label: str) -> None:
    """The Bayes 2x bound as the mean of 1 - P(within 2x) over the matched posteriors."""
    import pandas as pd

    miss = 1.0 - pd.to_numeric(rows["p2x"], errors="coerce").dropna().to_numpy(float)
    if miss.size > 1:
        print(f"K>2x Bayes bound{label} from the matched posteriors, mean of 1 - P(within 2x): "
              f"{miss.mean():.3f} +- {miss.std(ddof=1) / math.sqrt(miss.size):.3f} "
              f"({miss.size} datasets)")


def run(n: int, seed: int, out: Path, shard: tuple[int, int], **executor) -> None:
    run_datasets(analyse, FIELDS, n, seed, out, shard, **executor)


def _chi2_uniform(ranks: np.ndarray, n_rank: int, bins: int = 10) -> tuple[float, float]:
    """Chi-square test of uniform SBC ranks (0..n_rank) in `bins` equal bins: (stat, p)."""
    import scipy.stats

    counts = np.histogram(ranks, bins=bins, range=(-0.5, n_rank + 0.5))[0]
    exp = len(ranks) / bins
    stat = float(np.sum((counts - exp) ** 2 / exp))
    return stat, float(scipy.stats.chi2.sf(stat, bins - 1))


def report(outs: list[Path]) -> None:
    """Print the tables from one or more CSVs (several: the runs are pooled)."""
    import pandas as pd

    df = pd.concat([pd.read_csv(o) for o in outs], ignore_index=True)
    df = df.drop_duplicates(["dataset", "seed", "run", "param"])
    df["present"] = df["present"].astype(str) == "True"
    n_sets = len(df[["seed", "dataset"]].drop_duplicates())
    print(f"{', '.join(o.name for o in outs)}: {n_sets} datasets (one hour at 100 Hz, sensor "
          "grades of _grades.py)\n")
    print("Coverage of the 90% / 50% intervals: matched = equal-tailed posterior intervals "
          "(present terms); default = the reported intervals, an upper limit (0, q) covering "
          "when truth < q (all datasets, absent terms have truth 0)")
    print(f"{'run':9s} {'param':5s} {'n':>4s} {'cov90':>6s} {'cov50':>6s} {'upper':>6s} "
          f"{'SBC chi2 p':>10s}  rank histogram (10 bins)")
    for runname in ("matched", "default"):
        sub = df[df["run"] == runname]
        for n in NAMES:
            s = sub[sub["param"] == n]
            if runname == "default":
                s_cov = s
            else:
                s_cov = s[s["present"]]
            if s_cov.empty:
                continue
            t = s_cov["truth"].to_numpy()
            if runname == "matched":  # SBC: the equal-tailed intervals of the posterior
                c90 = np.mean((s_cov["q05"] <= t) & (t <= s_cov["q95"]))
                c50 = np.mean((s_cov["q25"] <= t) & (t <= s_cov["q75"]))
            else:                     # what users get: upper limits as (0, q)
                c90 = np.mean((s_cov["lo90"] <= t) & (t <= s_cov["hi90"]))
                c50 = np.mean((s_cov["lo50"] <= t) & (t <= s_cov["hi50"]))
            up = np.mean(s_cov["upper_limit"].astype(str) == "True")
            p_txt, hist = "", ""
            if runname == "matched":
                ranks = s_cov["rank"].to_numpy(int)
                _, p = _chi2_uniform(ranks, N_RANK)
                hist = " ".join(str(c) for c in np.histogram(ranks, 10, (-0.5, N_RANK + 0.5))[0])
                p_txt = f"{p:10.3f}"
            print(f"{runname:9s} {n:5s} {len(s_cov):4d} {c90:6.3f} {c50:6.3f} {up:6.3f} "
                  f"{p_txt:>10s}  {hist}")
    print("\nPoint error: median |log10(estimate / truth)| over datasets where the term is "
          "present (estimate 0 or None counts as a miss: error 1 decade); and for K the "
          "fraction off by more than 2x")
    runs = ("slope_fit", "lsq_fit", "matched", "default")
    print(f"{'param':5s} " + " ".join(f"{r:>10s}" for r in runs))
    means = {}
    for n in NAMES:
        vals = []
        for r in runs:
            s = df[(df["run"] == r) & (df["param"] == n) & df["present"]]
            if s.empty:
                vals.append("-")
                continue
            err = _log_error(s["median"], s["truth"])
            vals.append(f"{np.median(err):10.3f}")
            means.setdefault(n, []).append(f"{np.mean(err):10.3f}")
        print(f"{n:5s} " + " ".join(f"{v:>10s}" for v in vals))
    k_rows = {r: df[(df["run"] == r) & (df["param"] == "K") & df["present"]] for r in runs}
    print(f"{'K>2x':5s} " + " ".join(f"{_off2x(s['median'], s['truth']):10.3f}"
                                     for s in k_rows.values()))
    print("\nMean |log10(estimate / truth)| (same datasets; the matched posterior median is the "
          "Bayes estimator of this loss, so no estimator from the same AVAR has a smaller mean "
          "over this population, up to sampling error)")
    for n, v in means.items():
        if len(v) == len(runs):
            print(f"{n:5s} " + " ".join(v))
    if "best2x" in df:  # the Bayes decision for the 2x loss: the least achievable fraction
        row = [f"{_off2x(s['best2x'], s['truth']):10.3f}" if s["best2x"].notna().any()
               else f"{'-':>10s}" for s in k_rows.values()]
        print(f"{'K>2x*':5s} " + " ".join(row) + "   (* posterior estimate that maximises "
              "P(within 2x); matched: the Bayes bound)")
    if "p2x" in df:  # the same bound from the posteriors' own probabilities
        _print_bound(k_rows["matched"], "")
    # the estimator benchmark's subset: K at least half of the AVAR at some observed tau
    truths = df[df["run"] == "default"].pivot_table(index=["seed", "dataset"], columns="param",
                                                    values="truth")
    tau = _grades.DT * 2.0 ** np.arange(int(math.log2((_grades.N_SAMPLES - 1) / 2)) + 1)  # octaves
    dom = {key for key, t in truths.iterrows()
           if _grades.dominates(NoiseParams(**{n: float(t[n]) for n in NAMES}), tau)["K"]}
    sub = {r: s[[key in dom for key in zip(s["seed"], s["dataset"])]] for r, s in k_rows.items()}
    print(f"\nK>2x over the {len(dom)} datasets where K is at least half of the AVAR at some "
          "octave tau (_grades.dominates, the estimator benchmark's subset):")
    print(f"{'K>2x':5s} " + " ".join(f"{_off2x(s['median'], s['truth']):10.3f}"
                                     for s in sub.values()))
    if "best2x" in df:
        m = sub["matched"]
        print(f"{'K>2x*':5s} {'':>10s} {'':>10s} {_off2x(m['best2x'], m['truth']):10.3f}")
    if "p2x" in df:
        _print_bound(sub["matched"], " (this subset)")
    post = df[df["run"].isin(["matched", "default"])]
    per = post.groupby(["run", "seed", "dataset"]).first()
    for r in ("matched", "default"):
        p = per.loc[r]
        print(f"\n{r}: converged {np.mean(p['converged'].astype(str) == 'True'):.3f}, "
              f"median {np.median(p['n_steps']):.0f} steps, median {np.median(p['seconds']):.1f} s"
              f" per posterior, tau_min > dt in {np.mean(p['tau_min'] > _grades.DT * 1.5):.3f}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=200, help="number of datasets (default 200)")
    ap.add_argument("--seed", type=int, default=0, help="base seed")
    ap.add_argument("--out", type=Path, action="append", default=None,
                    help=f"CSV file (appended; default {DEFAULT_OUT.relative_to(HERE.parent)}); "
                    "with --report it may be given several times (the runs are pooled)")
    ap.add_argument("--shard", default="0/1", help="k/K: process datasets i with i %% K == k")
    ap.add_argument("--report", action="store_true", help="print the tables from --out")
    add_executor_args(ap)
    a = ap.parse_args(argv)
    outs = a.out or [DEFAULT_OUT]
    if a.report:
        report(outs)
        return
    if len(outs) > 1:
        ap.error("--out: give one CSV to run into (several only with --report)")
    k, K = (int(v) for v in a.shard.split("/"))
    run(a.n, a.seed, outs[0], (k, K), scheduler=a.scheduler, workers=a.workers)
    report(outs)


if __name__ == "__main__":
    main()
