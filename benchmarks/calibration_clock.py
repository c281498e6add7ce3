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
coefficient (binomial sd 0.021 at 200 datasets). Rows are appended to a CSV as they come
(resumable; --shard k/K splits the datasets across processes, --workers / --scheduler run
them on the fleet's executor layer).

    python benchmarks/calibration_clock.py --n 200 --seed 1     # run
    python benchmarks/calibration_clock.py --report             # table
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

from _resumable import add_executor_args, run_datasets  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit import clock, priors  # noqa: E402

DEFAULT_OUT = HERE / "results" / "calibration_clock.csv"
N_SAMPLES, TAU0 = 20000, 1.0
F_H = clock.nyquist_fh(TAU0)
H_BOX = {"h2": (1e-21, 1e-19), "h1": (1e-22, 1e-20), "h0": (1e-24, 1e-22),
         "h-1": (1e-25, 1e-23), "h-2": (1e-29, 1e-27), "D": (1e-17, 1e-15)}
FIELDS = ["dataset", "seed", "coef", "truth", "median", "lo90", "hi90", "covered", "converged",
          "seconds"]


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


def analyse(dataset: int, seed: int) -> list[dict]:
    rng = np.random.default_rng([seed, dataset])
    truth_h = {h: float(10 ** rng.uniform(math.log10(lo), math.log10(hi)))
               for h, (lo, hi) in H_BOX.items()}
    truth, extra = clock.h_to_model(truth_h, f_h=F_H)
    y = nf.simulate(truth, N_SAMPLES, TAU0, seed=rng, extra=extra)
    av = nf.allan_variance(y, TAU0, data_type="freq")
    prior = priors.LogUniformPrior(_param_box())
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        post = nf.avar_posterior(av, components="QNBKR", extra=("FlickerPM",), prior=prior,
                                 seed=dataset, tau_min=float(av.tau[0]), max_steps=8000)
    seconds = time.perf_counter() - t0
    rows = []
    for h, v in truth_h.items():
        name = clock.H_TABLE[h][0]
        draws = np.asarray(post.samples[name], dtype=float)
        hd = draws if h == "h1" else np.asarray(
            clock.params_to_h({name: draws}, f_h=F_H)[h], dtype=float)
        lo, med, hi = np.quantile(hd, [0.05, 0.5, 0.95])
        rows.append({"dataset": dataset, "seed": seed, "coef": h, "truth": v, "median": med,
                     "lo90": lo, "hi90": hi, "covered": int(lo <= v <= hi),
                     "converged": int(bool(post.converged)), "seconds": round(seconds, 2)})
    return rows


def run(n: int, seed: int, out: Path, shard: tuple[int, int], **executor) -> None:
    run_datasets(analyse, FIELDS, n, seed, out, shard, **executor)


def report(out: Path) -> None:
    import pandas as pd

    df = pd.read_csv(out)
    n = df["dataset"].nunique()
    print(f"{n} datasets ({N_SAMPLES} s at tau0 = {TAU0:g} s), matched prior, equal-tailed 90%")
    g = df.groupby("coef", sort=False)
    table = pd.DataFrame({
        "coverage90": g["covered"].mean(),
        "binomial_sd": np.sqrt(0.9 * 0.1 / g["covered"].count()),
        "median_ratio": g.apply(lambda x: float(np.exp(np.median(np.log(x["median"] / x["truth"]))))),
        "width_decades": g.apply(lambda x: float(np.median(np.log10(x["hi90"] / x["lo90"])))),
    })
    print(table.to_string(float_format=lambda v: f"{v:.3f}"))
    print(f"converged: {df.drop_duplicates('dataset')['converged'].mean():.2f}; "
          f"median seconds per posterior: {df.drop_duplicates('dataset')['seconds'].median():.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--shard", default="0/1", help="k/K: run datasets i with i %% K == k")
    ap.add_argument("--report", action="store_true")
    add_executor_args(ap)
    args = ap.parse_args(argv)
    if not args.report:
        k, K = (int(v) for v in args.shard.split("/"))
        run(args.n, args.seed, args.out, (k, K), scheduler=args.scheduler, workers=args.workers)
    report(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
