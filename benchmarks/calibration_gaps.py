"""Calibration of avar_posterior on gapped records (issue 12, "avar_posterior on gapped data").

Datasets: `--n-samples` rate samples at 100 Hz (default 60000, ten minutes), sensors drawn by
`_grades.draw_sensor` (N, B, K always, Q and R in half of them), with NaN gaps of one of two
patterns and a missing fraction drawn uniform in 1-20%:

* ``long``: one gap of that length at a uniform position;
* ``short``: gaps of geometric length (mean 10 samples) at uniform positions, as many as give
  that fraction (overlaps merge, so the realised fraction is a little lower).

Each dataset is analysed with the matched prior (components = the terms present, bounds =
`_grades.BOUNDS`, the distribution the truths are drawn from, which keeps the coverage check
valid and isolates the likelihood) twice:

* ``gapped``: ``avar_posterior(av)``: the covariance from the actual gap mask
  (:mod:`noisefit.avar_gaps`, reached through ``AllanVariance.runs``);
* ``gapfree-formula``: the same curve with ``runs=None``, so the likelihood uses the
  gap-free tensor for ``n_samples`` (what the code did before): the comparison.

Rows are appended to a CSV per dataset (resumable: datasets already there are skipped).

    python benchmarks/calibration_gaps.py --n 20 --seed 0         # run
    python benchmarks/calibration_gaps.py --report                 # table
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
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

import noisefit as nf  # noqa: E402
from noisefit import priors  # noqa: E402
from noisefit.params import NAMES  # noqa: E402

DEFAULT_OUT = HERE / "results" / "calibration_gaps.csv"
FIELDS = ["dataset", "seed", "pattern", "missing_frac", "n_tau", "run", "param", "truth",
          "lo90", "hi90", "median", "seconds", "build_seconds"]
PATTERNS = ("long", "short")


def make_gaps(rng: np.random.Generator, n: int, pattern: str, frac: float) -> np.ndarray:
    """Boolean (n,) mask, True where a sample is missing."""
    miss = np.zeros(n, dtype=bool)
    if pattern == "long":
        length = max(1, int(round(frac * n)))
        start = int(rng.integers(0, n - length + 1))
        miss[start:start + length] = True
    elif pattern == "short":
        count = max(1, int(round(frac * n / 10.0)))
        starts = rng.integers(0, n, count)
        lengths = rng.geometric(0.1, count)
        for s, ln in zip(starts, lengths):
            miss[s:s + ln] = True
    else:
        raise ValueError(pattern)
    return miss


def analyse(dataset: int, seed: int, n: int, pattern: str) -> list[dict]:
    rng = np.random.default_rng([seed, dataset, PATTERNS.index(pattern)])
    truth = _grades.draw_sensor(rng)
    y = nf.simulate(truth, n, _grades.DT, seed=rng)
    frac = rng.uniform(0.01, 0.20)
    miss = make_gaps(rng, n, pattern, frac)
    y[miss] = np.nan
    av = nf.allan_variance(y, _grades.DT, units=_grades.UNITS)
    present = [p for p in NAMES if getattr(truth, p) > 0]
    prior = priors.LogUniformPrior({p: _grades.BOUNDS[p] for p in present})
    rows = []
    base = {"dataset": dataset, "seed": seed, "pattern": pattern,
            "missing_frac": float(miss.mean()), "n_tau": int(av.tau.size)}
    for run, curve in (("gapped", av), ("gapfree-formula", dataclasses.replace(av, runs=None))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            post = nf.avar_posterior(curve, components="".join(present), prior=prior,
                                     seed=int(rng.integers(2**31)))
            sec = time.perf_counter() - t0
        iv = post.interval(0.9)
        med = post.median()
        for p in present:
            lo, hi = iv[p]
            rows.append({**base, "run": run, "param": p, "truth": getattr(truth, p),
                         "lo90": lo, "hi90": hi, "median": getattr(med, p), "seconds": sec,
                         "build_seconds": post.fit.likelihood_build_seconds})
    return rows


def _done(path: Path) -> set:
    if not path.exists():
        return set()
    with path.open() as f:
        return {(int(r["dataset"]), int(r["seed"]), r["pattern"]) for r in csv.DictReader(f)}


def run(n_datasets: int, seed: int, n: int, out: Path, max_seconds: float) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    done = _done(out)
    new = not out.exists()
    t_start = time.perf_counter()
    with out.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            w.writeheader()
        for d in range(n_datasets):
            for pattern in PATTERNS:
                if (d, seed, pattern) in done:
                    continue
                if time.perf_counter() - t_start > max_seconds:
                    print(f"time limit reached after dataset {d}", flush=True)
                    return
                rows = analyse(d, seed, n, pattern)
                w.writerows(rows)
                f.flush()
                print(f"dataset {d} {pattern}: missing {rows[0]['missing_frac']:.3f}, "
                      f"{rows[0]['seconds']:.1f} s", flush=True)


def report(paths: list[Path]) -> str:
    import pandas as pd

    df = pd.concat([pd.read_csv(p) for p in paths], ignore_index=True)
    df["covered"] = (df["truth"] >= df["lo90"]) & (df["truth"] <= df["hi90"])
    lines = ["| pattern | run | datasets | " + " | ".join(NAMES) + " | all |",
             "|---|---|---|" + "---|" * (len(NAMES) + 1)]
    for pattern in list(PATTERNS) + ["both"]:
        sub_p = df if pattern == "both" else df[df["pattern"] == pattern]
        for run_name in ("gapped", "gapfree-formula"):
            sub = sub_p[sub_p["run"] == run_name]
            if sub.empty:
                continue
            nd = sub.groupby(["dataset", "seed", "pattern"]).ngroups
            cells = []
            for p in NAMES:
                s = sub[sub["param"] == p]["covered"]
                if s.empty:
                    cells.append("-")
                    continue
                c = s.mean()
                cells.append(f"{c:.3f} +- {math.sqrt(max(c * (1 - c), 1e-12) / s.size):.3f} "
                             f"(n {s.size})")
            c = sub["covered"].mean()
            cells.append(f"**{c:.3f}** +- {math.sqrt(c * (1 - c) / len(sub)):.3f}")
            lines.append(f"| {pattern} | {run_name} | {nd} | " + " | ".join(cells) + " |")
    g = df[df["run"] == "gapped"].drop_duplicates(["dataset", "seed", "pattern"])
    lines.append("")
    lines.append(f"Missing fraction {g['missing_frac'].min():.3f} - {g['missing_frac'].max():.3f}; "
                 f"median seconds per posterior {g['seconds'].median():.1f} (tensor "
                 f"{g['build_seconds'].median():.1f}).")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="datasets per pattern")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-samples", type=int, default=60000)
    ap.add_argument("--out", type=Path, action="append")
    ap.add_argument("--max-seconds", type=float, default=math.inf)
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args(argv)
    outs = a.out or [DEFAULT_OUT]
    if a.report:
        print(report(outs))
        return
    run(a.n, a.seed, a.n_samples, outs[0], a.max_seconds)


if __name__ == "__main__":
    main()
