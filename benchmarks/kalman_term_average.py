"""The Kalman path's average over an unresolved Q and B, on white noise (issues 11, 16).

Datasets: white rate noise alone, N = 0.01 (deg/s/sqrt(Hz)), 60,000 samples at 100 Hz (ten
minutes), dataset i from ``default_rng(100 + i)``. Each is analysed by the defaults of both
paths, ``kalman_posterior(y, dt)`` and ``avar_posterior(allan_variance(y, dt))`` (every
component, the default prior; Q and B come out upper limits, so both paths average the fits
with and without them, :mod:`noisefit.avar_term_average`), and by the Kalman fit with every
term alone, the first block of the same run (:func:`calibration_kalman.full_fit`: what
kalman_posterior returned before it averaged).

Printed per dataset and on average: the midpoint of N's 90% interval minus the white noise's
own level ``sqrt(dt var(y))`` (its maximum-likelihood estimate), in its sd ``N / sqrt(2 n)``;
whether the interval holds the truth; the oracle (the white level within 1.645 sd of the
truth). Rows are appended to a JSON-lines file as they come (resumable; ``--shard k/K``).

    python benchmarks/kalman_term_average.py --n 20 --shard 0/2 --out a.jsonl   # and 1/2
    python benchmarks/kalman_term_average.py --report --out a.jsonl --out b.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from calibration_kalman import full_fit  # noqa: E402

import noisefit as nf  # noqa: E402

DT, N_SAMPLES, N_TRUE = 0.01, 60_000, 0.01


def _interval_n(post) -> list[float]:
    return [float(v) for v in post.interval(0.9)["N"]]


def analyse(i: int) -> dict:
    y = np.random.default_rng(100 + i).standard_normal(N_SAMPLES) * N_TRUE / np.sqrt(DT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        kal = nf.kalman_posterior(y, DT, seed=0, units="deg/s")
        sec = time.perf_counter() - t0
        av = nf.avar_posterior(nf.allan_variance(y, DT, units="deg/s"), seed=0)
    return {"dataset": i, "white": float(np.sqrt(DT * np.var(y))), "seconds": sec,
            "averaged": list(kal.fit.averaged), "avar_averaged": list(av.fit.averaged),
            "kalman": _interval_n(kal), "kalman_full": _interval_n(full_fit(kal)),
            "avar": _interval_n(av), "converged": bool(kal.converged and av.converged)}


def run(n: int, shard: tuple[int, int], out: Path) -> None:
    done = {json.loads(line)["dataset"] for line in out.read_text().splitlines()} if out.exists() else set()
    for i in range(n):
        if i % shard[1] != shard[0] or i in done:
            continue
        row = analyse(i)
        with out.open("a") as f:
            f.write(json.dumps(row) + "\n")
        print(f"dataset {i}: {row['seconds']:.1f} s, averaged {row['averaged']}", flush=True)


def report(outs: list[Path]) -> None:
    rows = sorted((json.loads(line) for o in outs for line in o.read_text().splitlines()),
                  key=lambda r: r["dataset"])
    sd = N_TRUE / np.sqrt(2 * N_SAMPLES)
    runs = ("kalman_full", "kalman", "avar")
    off = {r: [] for r in runs}
    cover = {r: 0 for r in runs}
    print(f"{len(rows)} white-noise records, N = {N_TRUE}, {N_SAMPLES} samples at {1 / DT:g} Hz; "
          f"midpoint of N's 90% interval minus the white level, in sd N / sqrt(2 n)")
    print(f"{'dataset':>7s} {'white':>7s} " + " ".join(f"{r:>11s}" for r in runs) + "  averaged")
    for row in rows:
        for r in runs:
            lo, hi = row[r]
            off[r].append((0.5 * (lo + hi) - row["white"]) / sd)
            cover[r] += lo <= N_TRUE <= hi
        print(f"{row['dataset']:7d} {(row['white'] - N_TRUE) / sd:+7.2f} "
              + " ".join(f"{off[r][-1]:+11.2f}" for r in runs) + f"  {''.join(row['averaged'])}")
    oracle = sum(abs(r["white"] - N_TRUE) / sd < 1.645 for r in rows)
    print(f"{'mean':>15s} " + " ".join(f"{np.mean(off[r]):+11.2f}" for r in runs))
    print(f"{'sd':>15s} " + " ".join(f"{np.std(off[r], ddof=1):11.2f}" for r in runs))
    print(f"{'holds truth':>15s} " + " ".join(f"{cover[r]:>8d}/{len(rows)}" for r in runs)
          + f"   (the white level within 1.645 sd of the truth: {oracle}/{len(rows)})")
    d = np.subtract(off["kalman"], off["avar"])
    print(f"Kalman minus AVAR path: mean {np.mean(d):+.3f} sd, largest |.| {np.max(np.abs(d)):.2f}; "
          f"the full fit alone minus AVAR: {np.mean(np.subtract(off['kalman_full'], off['avar'])):+.3f}")
    print(f"kalman_posterior: median {np.median([r['seconds'] for r in rows]):.0f} s; "
          f"all converged: {all(r['converged'] for r in rows)}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=20, help="datasets")
    ap.add_argument("--shard", default="0/1", help="k/K: run datasets i with i %% K == k")
    ap.add_argument("--out", type=Path, action="append", required=True,
                    help="JSON-lines file to append to (several with --report)")
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args(argv)
    if args.report:
        report(args.out)
        return
    k, K = (int(v) for v in args.shard.split("/"))
    run(args.n, (k, K), args.out[0])


if __name__ == "__main__":
    main()
