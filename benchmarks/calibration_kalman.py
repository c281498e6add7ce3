"""Calibration of the Kalman posterior (issue 5): 90% coverage per parameter, intervals
against the AVAR path's on the same data.

Datasets: 20 minutes at 100 Hz (120,000 samples), parameters from the sensor grades of
benchmarks/_grades.py (draw_sensor: log-uniform boxes, Q and R present in half of them).
Each dataset is analysed by

* ``kalman_matched``: kalman_posterior with the prior equal to the distribution the truths
  are drawn from, conditional on which terms are present (components = the present terms,
  bounds = _grades.BOUNDS; R is drawn given each posterior draw from the GLS drift's
  likelihood and R's prior, see noisefit.kalman). Coverage should be nominal: 0.80 - 0.97
  is the target.
* ``kalman_default``: kalman_posterior(y, dt) with every component and the default prior;
  upper-limit terms report (0, q), which covers when the truth is below q. Where Q or B
  is unresolved its draws average the fits with and without the term (noisefit.kalman);
  the rows ``kalman_default_full`` are the fit with every term alone from the same run
  (:func:`full_fit`: what the path returned before it averaged), the same as
  ``kalman_default`` where nothing is averaged.
* ``avar_matched`` / ``avar_default``: avar_posterior on the AVAR of the same series, for the
  interval widths (``--runs`` picks a subset of the four).

kalman_posterior uses its defaults: every sample (120,000 <= MAX_SAMPLES); --block m
analyses block means of m samples instead. Rows are appended to a CSV as they come
(resumable; --shard k/K splits the datasets across processes); --report prints the tables.

    python benchmarks/calibration_kalman.py --n 50            # run (about an hour on 2 cores)
    python benchmarks/calibration_kalman.py --report

``--q-dominant`` keeps only the datasets where Q is at least half of AVAR(dt) (the datasets
where the first default-prior run missed Q on both paths): with ``--runs avar_default`` a
check of Q's coverage there on many datasets.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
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
from noisefit import priors, theory  # noqa: E402
from noisefit.params import NAMES  # noqa: E402
from noisefit.posterior import samples_from_chains, upper_limits_from_avar  # noqa: E402
from noisefit.sampler import ConvergenceWarning  # noqa: E402

DEFAULT_OUT = HERE / "results" / "calibration_kalman.csv"
DURATION = 1200.0
N_SAMPLES = int(round(DURATION / _grades.DT))
FIELDS = ["dataset", "seed", "run", "param", "truth", "present", "median", "q05", "q95", "lo90",
          "hi90", "upper_limit", "converged", "n_steps", "seconds", "block"]
RUNS = ("kalman_matched", "kalman_default", "avar_matched", "avar_default")


def q_share(truth) -> float:
    """Q's share of the exact AVAR at tau = dt."""
    comp = theory.component_avar(truth, np.array([_grades.DT]), dt=_grades.DT)
    return float(comp["Q"][0] / sum(float(v[0]) for v in comp.values()))


def analyse(dataset: int, seed: int, runs: tuple[str, ...], kalman_kw: dict | None = None,
            q_dominant: bool = False) -> list[dict]:
    rng = np.random.default_rng([seed, dataset])
    truth = _grades.draw_sensor(rng)
    if q_dominant and q_share(truth) < 0.5:
        return []
    y = nf.simulate(truth, N_SAMPLES, _grades.DT, seed=rng)
    present = [n for n in NAMES if getattr(truth, n) > 0]
    base = {"dataset": dataset, "seed": seed}
    rows = []
    jobs = [("kalman_matched", "kalman", {"components": "".join(present),
                                          "prior": priors.LogUniformPrior({n: _grades.BOUNDS[n] for n in present})}),
            ("kalman_default", "kalman", {}),
            ("avar_matched", "avar", {"components": "".join(present),
                                      "prior": priors.LogUniformPrior({n: _grades.BOUNDS[n] for n in present})}),
            ("avar_default", "avar", {})]
    av = nf.allan_variance(y, _grades.DT, units=_grades.UNITS)
    for run, kind, kw in jobs:
        # every run draws its seed, so a dataset's seeds do not depend on which runs are done
        s = int(rng.integers(2**31))
        if run not in runs:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            t0 = time.perf_counter()
            try:
                if kind == "kalman":
                    post = nf.kalman_posterior(y, _grades.DT, seed=s, units=_grades.UNITS,
                                               **kw, **(kalman_kw or {}))
                else:
                    post = nf.avar_posterior(av, seed=s, **kw)
            except Exception as exc:  # noqa: BLE001 - a failed run is recorded, not fatal
                print(f"dataset {dataset} {run}: {type(exc).__name__}: {exc}", flush=True)
                continue
            sec = time.perf_counter() - t0
        posts = [(run, post)]
        if run == "kalman_default":
            posts.append(("kalman_default_full", full_fit(post)))
        for name, p in posts:
            rows += _rows(p, {**base, "run": name, "seconds": sec,
                              "block": getattr(post.fit, "block", "")}, truth, present)
    return rows


def full_fit(post):
    """The fit with every term of a posterior whose draws average fits with and without
    unresolved terms (``fit.averaged``; the first ``1 / 2^k`` of the walkers, k terms
    averaged): what kalman_posterior returned before it averaged. `post` itself otherwise."""
    k = len(getattr(post.fit, "averaged", ()))
    if not k:
        return post
    w = post.chains.shape[0] // 2**k
    chains = post.chains[:w]
    samples = samples_from_chains(chains, post.names)
    upper = upper_limits_from_avar(samples, post.names, post.av, prior=post.prior)
    return dataclasses.replace(post, chains=chains, samples=samples, upper_limits=upper,
                               lp=None, fit=post.fit._replace(averaged=()))


def _rows(post, base, truth, present) -> list[dict]:
    iv = post.interval(0.9)
    rows = []
    for n in post.names:
        if n not in NAMES:
            continue
        q05, med, q95 = np.quantile(post.samples[n], [0.05, 0.5, 0.95])
        rows.append({**base, "param": n, "truth": getattr(truth, n),
                     "present": n in present, "median": med, "q05": q05, "q95": q95,
                     "lo90": iv[n][0], "hi90": iv[n][1],
                     "upper_limit": bool(post.upper_limits.get(n, False)),
                     "converged": post.diagnostics.converged,
                     "n_steps": post.diagnostics.n_steps})
    return rows


def run(n: int, seed: int, out: Path, shard: tuple[int, int], runs: tuple[str, ...],
        kalman_kw: dict | None = None, q_dominant: bool = False, **executor) -> None:
    run_datasets(functools.partial(analyse, runs=runs, kalman_kw=kalman_kw, q_dominant=q_dominant),
                 FIELDS, n, seed, out, shard, **executor)


def report(outs: list[Path]) -> None:
    import pandas as pd

    df = pd.concat([pd.read_csv(o) for o in outs], ignore_index=True)
    df = df.drop_duplicates(["dataset", "seed", "run", "param"])
    for c in ("present", "upper_limit", "converged"):
        df[c] = df[c].astype(str) == "True"
    print(f"{', '.join(o.name for o in outs)}: {df['dataset'].nunique()} datasets "
          f"({DURATION / 60:.0f} min at 100 Hz, sensor grades of _grades.py)\n")
    print("Coverage of the 90% intervals over datasets where the term is present, +- the binomial "
          "standard error.\nmatched: equal-tailed (q05, q95) posterior intervals (the SBC-valid "
          "ones); target 0.80 - 0.97.\ndefault: the reported intervals (an upper limit (0, q) "
          "covers when truth < q); 'absent' = datasets without the term (truth 0).")
    print(f"{'run':15s} {'param':5s} {'n':>4s} {'cov90':>6s} {'+-':>6s} {'absent':>7s} "
          f"{'upper':>6s} {'converged':>9s} {'median s':>8s}")
    for r in (*RUNS, "kalman_default_full"):
        sub = df[df["run"] == r]
        for n in NAMES:
            s = sub[(sub["param"] == n) & sub["present"]]
            if s.empty:
                continue
            t = s["truth"].to_numpy()
            lo, hi = (("q05", "q95") if r.endswith("matched") else ("lo90", "hi90"))
            cov = np.mean((s[lo] <= t) & (t <= s[hi]))
            se = np.sqrt(cov * (1 - cov) / len(s))
            a = sub[(sub["param"] == n) & ~sub["present"]]
            absent = f"{np.mean(a['lo90'] <= 0):.3f}" if len(a) else "-"
            print(f"{r:15s} {n:5s} {len(s):4d} {cov:6.3f} {se:6.3f} {absent:>7s} "
                  f"{np.mean(s['upper_limit']):6.3f} {np.mean(s['converged']):9.3f} "
                  f"{np.median(s['seconds']):8.1f}")
    print("\nInterval width, Kalman over AVAR path on the same data: median of "
          "log10(q95/q05)_kalman / log10(q95/q05)_avar over datasets where the term is present "
          "(< 1: the Kalman interval is narrower)")
    for prior in ("matched", "default"):
        a = df[df["run"] == f"kalman_{prior}"].set_index(["dataset", "param"])
        b = df[df["run"] == f"avar_{prior}"].set_index(["dataset", "param"])
        j = a.add_suffix("_k").join(b.add_suffix("_a"), how="inner")
        j = j[j["present_k"]]
        for n in NAMES:
            s = j[j.index.get_level_values("param") == n]
            if s.empty:
                continue
            ratio = np.log10(s["q95_k"] / s["q05_k"]) / np.log10(s["q95_a"] / s["q05_a"])
            print(f"  {prior:8s} {n}: {len(s):3d} datasets, median width ratio "
                  f"{np.median(ratio):.3f}, Kalman narrower in {np.mean(ratio < 1):.2f}")
    print("\nPoint error: median |log10(median / truth)| over datasets where the term is present")
    print("param " + " ".join(f"{r:>15s}" for r in RUNS))
    for n in NAMES:
        cells = []
        for r in RUNS:
            s = df[(df["run"] == r) & (df["param"] == n) & df["present"]]
            err = np.abs(np.log10(s["median"] / s["truth"])) if len(s) else []
            cells.append(f"{np.median(err):15.3f}" if len(s) else f"{'-':>15s}")
        print(f"{n:5s} " + " ".join(cells))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=50, help="datasets")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, action="append", default=None,
                    help=f"CSV to append to (default {DEFAULT_OUT.relative_to(HERE.parent)}); "
                    "with --report it may be given several times (runs split across files)")
    ap.add_argument("--shard", default="0/1", help="k/K: run datasets i with i %% K == k")
    ap.add_argument("--runs", default=",".join(RUNS),
                    help=f"comma-separated subset of {', '.join(RUNS)} (a CSV holds one subset: "
                    "datasets already in --out are skipped)")
    ap.add_argument("--block", default="auto", help="kalman_posterior block ('auto' or an int; "
                    "1 = every sample, slow)")
    ap.add_argument("--max-samples", type=int, default=None, help="kalman_posterior max_samples")
    ap.add_argument("--q-dominant", action="store_true",
                    help="only the datasets where Q is at least half of the AVAR at tau = dt (the "
                    "others are drawn and skipped, so dataset numbers match a full run)")
    ap.add_argument("--report", action="store_true")
    add_executor_args(ap)
    args = ap.parse_args(argv)
    outs = args.out or [DEFAULT_OUT]
    if args.report:
        report(outs)
        return
    if len(outs) > 1:
        ap.error("--out: give one CSV to run into (several only with --report)")
    k, K = (int(v) for v in args.shard.split("/"))
    kw = {"block": args.block if args.block == "auto" else int(args.block)}
    if args.max_samples is not None:
        kw["max_samples"] = args.max_samples
    runs = tuple(r.strip() for r in args.runs.split(",") if r.strip())
    unknown = sorted(set(runs) - set(RUNS))
    if unknown:
        ap.error(f"--runs: unknown {unknown}; choose among {', '.join(RUNS)}")
    run(args.n, args.seed, outs[0], (k, K), runs, kw, args.q_dominant, scheduler=args.scheduler,
        workers=args.workers)


if __name__ == "__main__":
    main()
