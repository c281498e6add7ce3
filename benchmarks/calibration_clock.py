"""Calibration of the AVAR posterior on simulated clocks, in h-coefficients (issue 15).

Datasets: 20,000 s of fractional frequency at tau0 = 1 s (the OCXO's length), all five power
laws and the drift present, the truth drawn log-uniform in each coefficient over two decades
around the OCXO's values (f_h = 1/(2 tau0) = 0.5 Hz):

    h2 (white PM)   1e-21 .. 1e-19 s^3       h-1 (flicker FM)  1e-25 .. 1e-23
    h1 (flicker PM) 1e-22 .. 1e-20 s^2       h-2 (RW FM)       1e-29 .. 1e-27 s^-1
    h0 (white FM)   1e-24 .. 1e-22 s         D (drift)         1e-17 .. 1e-15 s^-1

mapped by noisefit.clock.h_to_model to Q N B K R and the extra term FlickerPM(h1, f_h)
(monotone maps, so log-uniform in h is log-uniform in the parameter and the 90% interval of
each h is the mapped interval of its parameter), simulated by noisefit.simulate (flicker PM
exactly, by circulant embedding). avar_posterior(components="QNBKR", extra=("FlickerPM",))
runs with the matched prior (the same boxes) on the overlapping AVAR at octave taus, every
tau fitted; the equal-tailed 90% interval must cover the truth 86-94% of the time per
coefficient (binomial sd 0.021 at 200 datasets). ``--prior default`` runs the same datasets
with the default prior instead (what a user gets: no prior given), its reported 90% intervals
read as ``Posterior.interval`` gives them (an upper limit (0, q90) where the term is not
resolved; ``upper_limit`` column), into results/calibration_clock_default.csv. Rows are
appended to a CSV as they come
(resumable; --shard k/K splits the datasets across processes, --workers / --scheduler run
them on the fleet's executor layer).

    python benchmarks/calibration_clock.py --n 200 --seed 1     # run
    python benchmarks/calibration_clock.py --report             # table
    python benchmarks/calibration_clock.py --n 200 --seed 1 --prior default
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from _resumable import add_executor_args, run_datasets  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit import clock, priors  # noqa: E402

DEFAULT_OUT = {"matched": HERE / "results" / "calibration_clock.csv",
               "default": HERE / "results" / "calibration_clock_default.csv"}
N_SAMPLES, TAU0 = 20000, 1.0
F_H = clock.nyquist_fh(TAU0)
H_BOX = {"h2": (1e-21, 1e-19), "h1": (1e-22, 1e-20), "h0": (1e-24, 1e-22),
         "h-1": (1e-25, 1e-23), "h-2": (1e-29, 1e-27), "D": (1e-17, 1e-15)}
FIELDS = ["dataset", "seed", "coef", "truth", "median", "lo90", "hi90", "covered", "converged",
          "seconds"]
FIELDS_DEFAULT = FIELDS + ["upper_limit"]


def _param_box():
    """The matched prior's box in the model's parameters (h1 is FlickerPM.h1 itself)."""
    out = {}
    for h, (lo, hi) in H_BOX.items():
        name = clock.H_TABLE[h][0]
        if h == "h1":
            out[name] = (lo, hi)
            continue
        out[name] = (getattr(clock.h_to_params({h: lo}, f_h=F_H), name),
                     getattr(clock.h_to_params({h: hi}, f_h=F_H), name))
    return out


def analyse(dataset: int, seed: int, prior: str = "matched") -> list[dict]:
    """The rows of one simulated clock: per coefficient its truth, posterior median and 90%
    interval, under the matched prior or the default one (`prior`)."""
    rng = np.random.default_rng([seed, dataset])
    truth_h = {h: float(10 ** rng.uniform(math.log10(lo), math.log10(hi)))
               for h, (lo, hi) in H_BOX.items()}
    truth, extra = clock.h_to_model(truth_h, f_h=F_H)
    y = nf.simulate(truth, N_SAMPLES, TAU0, seed=rng, extra=extra)
    av = nf.allan_variance(y, TAU0, data_type="freq")
    given = {"prior": priors.LogUniformPrior(_param_box())} if prior == "matched" else {}
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        post = nf.avar_posterior(av, components="QNBKR", extra=("FlickerPM",), seed=dataset,
                                 tau_min=float(av.tau[0]), max_steps=8000, **given)
    seconds = time.perf_counter() - t0
    reported = post.interval(0.9) if prior == "default" else None
    rows = []
    for h, v in truth_h.items():
        name = clock.H_TABLE[h][0]
        lo, med, hi = np.quantile(_to_h(post.samples[name], h), [0.05, 0.5, 0.95])
        row = {"dataset": dataset, "seed": seed, "coef": h, "truth": v, "median": med,
               "converged": int(bool(post.converged)), "seconds": round(seconds, 2)}
        if reported is not None:  # the reported interval: (0, q90) where it is an upper limit
            lo, hi = (float(_to_h(b, h)) for b in reported[name])
            row["upper_limit"] = int(bool(post.upper_limits.get(name, False)))
        rows.append({**row, "lo90": lo, "hi90": hi, "covered": int(lo <= v <= hi)})
    return rows


def _to_h(x, h: str) -> np.ndarray:
    """Values of the model parameter behind coefficient `h` mapped to `h` (h1 is FlickerPM.h1
    itself)."""
    x = np.asarray(x, dtype=float)
    if h == "h1":
        return x
    return np.asarray(clock.params_to_h({clock.H_TABLE[h][0]: x}, f_h=F_H)[h], dtype=float)


def run(n: int, seed: int, out: Path, shard: tuple[int, int], prior: str = "matched", **executor) -> None:
    fields = FIELDS if prior == "matched" else FIELDS_DEFAULT
    run_datasets(functools.partial(analyse, prior=prior), fields, n, seed, out, shard, **executor)


def report(out: Path) -> None:
    import pandas as pd

    df = pd.read_csv(out)
    n = df["dataset"].nunique()
    how = ("default prior, the reported 90% intervals (upper limits (0, q90))"
           if "upper_limit" in df else "matched prior, equal-tailed 90%")
    print(f"{n} datasets ({N_SAMPLES} s at tau0 = {TAU0:g} s), {how}")
    g = df.groupby("coef", sort=False)
    table = pd.DataFrame({
        "coverage90": g["covered"].mean(),
        "binomial_sd": np.sqrt(0.9 * 0.1 / g["covered"].count()),
        "median_ratio": g.apply(lambda x: float(np.exp(np.median(np.log(x["median"] / x["truth"]))))),
        "width_decades": g.apply(lambda x: float(np.nanmedian(np.log10(x["hi90"] / x["lo90"].where(x["lo90"] > 0))))
                                 if (x["lo90"] > 0).any() else np.nan),  # two-sided intervals only
    })
    if "upper_limit" in df:
        table["upper_limits"] = g["upper_limit"].sum()
    print(table.to_string(float_format=lambda v: f"{v:.3f}"))
    print(f"converged: {df.drop_duplicates('dataset')['converged'].mean():.2f}; "
          f"median seconds per posterior: {df.drop_duplicates('dataset')['seconds'].median():.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--prior", choices=("matched", "default"), default="matched")
    ap.add_argument("--out", type=Path, default=None, help="CSV (default results/calibration_clock[_default].csv)")
    ap.add_argument("--shard", default="0/1", help="k/K: run datasets i with i %% K == k")
    ap.add_argument("--report", action="store_true")
    add_executor_args(ap)
    args = ap.parse_args(argv)
    out = args.out or DEFAULT_OUT[args.prior]
    if not args.report:
        k, K = (int(v) for v in args.shard.split("/"))
        run(args.n, args.seed, out, (k, K), prior=args.prior, scheduler=args.scheduler,
            workers=args.workers)
    report(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
