"""Calibration of the Kalman posterior (issue 5): 90% coverage per parameter, intervals
against the AVAR path's on the same data.

Datasets: 20 minutes at 100 Hz (120,000 samples), parameters from the sensor grades of
benchmarks/_grades.py (draw_sensor: log-uniform boxes, Q and R present in half of them).
Each dataset is analysed by

* ``kalman_matched``: kalman_posterior with the prior equal to the distribution the truths
  are drawn from, conditional on which terms are present (components = the present terms,
  bounds = _grades.BOUNDS; R is not sampled: its interval is the GLS drift's, see
  noisefit.kalman). Coverage should be nominal: 0.80 - 0.97 is the target.
* ``kalman_default``: kalman_posterior(y, dt) with every component and the default prior;
  upper-limit terms report (0, q), which covers when the truth is below q.
* ``avar_matched`` / ``avar_default``: avar_posterior on the AVAR of the same series, for the
  interval widths (with --no-avar, skipped).

kalman_posterior uses its defaults: 120,000 samples > MAX_SAMPLES, so it works on block
means of 4 samples (0.04 s); --block 1 filters every sample (the full-resolution intervals,
about 3x slower). Rows are appended to a CSV as they come (resumable; --shard
k/K splits the datasets across processes); --report prints the tables.

    python benchmarks/calibration_kalman.py --n 50            # run (hours on 2 cores)
    python benchmarks/calibration_kalman.py --report
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _grades  # noqa: E402
from _resumable import run_datasets  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit import bayes  # noqa: E402
from noisefit.params import NAMES  # noqa: E402

DEFAULT_OUT = HERE / "results" / "calibration_kalman.csv"
DURATION = 1200.0
N_SAMPLES = int(round(DURATION / _grades.DT))
FIELDS = ["dataset", "seed", "run", "param", "truth", "present", "median", "lo90", "hi90",
          "upper_limit", "converged", "n_steps", "seconds", "block"]
RUNS = ("kalman_matched", "kalman_default", "avar_matched", "avar_default")


def analyse(dataset: int, seed: int, with_avar: bool, kalman_kw: dict | None = None) -> list[dict]:
    rng = np.random.default_rng([seed, dataset])
    truth = _grades.draw_sensor(rng)
    y = nf.simulate(truth, N_SAMPLES, _grades.DT, seed=rng)
    present = [n for n in NAMES if getattr(truth, n) > 0]
    sampled = [n for n in present if n != "R"]
    base = {"dataset": dataset, "seed": seed}
    rows = []
    jobs = [("kalman_matched", "kalman", {"components": "".join(present),
                                          "prior": bayes.LogUniformPrior({n: _grades.BOUNDS[n] for n in sampled})}),
            ("kalman_default", "kalman", {})]
    if with_avar:
        av = nf.allan_variance(y, _grades.DT, units=_grades.UNITS)
        jobs += [("avar_matched", "avar", {"components": "".join(present),
                                           "prior": bayes.LogUniformPrior({n: _grades.BOUNDS[n] for n in present})}),
                 ("avar_default", "avar", {})]
    for run, kind, kw in jobs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", bayes.ConvergenceWarning)
            t0 = time.perf_counter()
            s = int(rng.integers(2**31))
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
        iv = post.interval(0.9)
        for n in post.names:
            if n not in NAMES:
                continue
            rows.append({**base, "run": run, "param": n, "truth": getattr(truth, n),
                         "present": n in present, "median": float(np.median(post.samples[n])),
                         "lo90": iv[n][0], "hi90": iv[n][1],
                         "upper_limit": bool(post.upper_limits.get(n, False)),
                         "converged": post.diagnostics["converged"],
                         "n_steps": post.diagnostics["n_steps"], "seconds": sec,
                         "block": post.diagnostics.get("block", "")})
    return rows


def run(n: int, seed: int, out: Path, shard: tuple[int, int], with_avar: bool,
        kalman_kw: dict | None = None) -> None:
    run_datasets(lambda i, s: analyse(i, s, with_avar, kalman_kw), FIELDS, n, seed, out, shard)


def report(out: Path) -> None:
    import pandas as pd

    df = pd.read_csv(out)
    for c in ("present", "upper_limit", "converged"):
        df[c] = df[c].astype(str) == "True"
    print(f"{out.name}: {df['dataset'].nunique()} datasets ({DURATION / 60:.0f} min at 100 Hz, "
          "sensor grades of _grades.py)\n")
    print("Coverage of the 90% intervals over datasets where the term is present (an upper "
          "limit (0, q) covers when truth < q); target 0.80 - 0.97 for the matched prior")
    print(f"{'run':15s} {'param':5s} {'n':>4s} {'cov90':>6s} {'upper':>6s} {'converged':>9s} "
          f"{'median s':>8s}")
    for r in RUNS:
        sub = df[(df["run"] == r) & df["present"]]
        for n in NAMES:
            s = sub[sub["param"] == n]
            if s.empty:
                continue
            t = s["truth"].to_numpy()
            cov = np.mean((s["lo90"] <= t) & (t <= s["hi90"]))
            print(f"{r:15s} {n:5s} {len(s):4d} {cov:6.3f} {np.mean(s['upper_limit']):6.3f} "
                  f"{np.mean(s['converged']):9.3f} {np.median(s['seconds']):8.1f}")
    print("\nInterval width, Kalman over AVAR path on the same data: median of "
          "log10(hi/lo)_kalman / log10(hi/lo)_avar over datasets where neither is an upper limit "
          "(< 1: the Kalman interval is narrower)")
    for prior in ("matched", "default"):
        a = df[df["run"] == f"kalman_{prior}"].set_index(["dataset", "param"])
        b = df[df["run"] == f"avar_{prior}"].set_index(["dataset", "param"])
        j = a.add_suffix("_k").join(b.add_suffix("_a"), how="inner")
        j = j[j["present_k"] & ~j["upper_limit_k"] & ~j["upper_limit_a"]]
        for n in NAMES:
            s = j[j.index.get_level_values("param") == n]
            if s.empty:
                continue
            wk = np.log10(s["hi90_k"] / s["lo90_k"])
            wa = np.log10(s["hi90_a"] / s["lo90_a"])
            ratio = wk / wa
            print(f"  {prior:8s} {n}: {len(s):3d} datasets, median width ratio {np.median(ratio):.3f}, "
                  f"Kalman narrower in {np.mean(ratio < 1):.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=50, help="datasets")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--shard", default="0/1", help="k/K: run datasets i with i %% K == k")
    ap.add_argument("--no-avar", action="store_true", help="skip the AVAR-path posteriors")
    ap.add_argument("--block", default="auto", help="kalman_posterior block ('auto' or an int; "
                    "1 = every sample, slow)")
    ap.add_argument("--max-samples", type=int, default=None, help="kalman_posterior max_samples")
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args(argv)
    if args.report:
        report(args.out)
        return
    k, K = (int(v) for v in args.shard.split("/"))
    kw = {"block": args.block if args.block == "auto" else int(args.block)}
    if args.max_samples is not None:
        kw["max_samples"] = args.max_samples
    run(args.n, args.seed, args.out, (k, K), not args.no_avar, kw)


if __name__ == "__main__":
    main()
