"""Benchmark: noisefit.deviations against allantools, every kind, octave taus, phase data.

For each kind (adev = allantools.oadev, mdev, tdev, hdev = allantools.ohdev, totdev) on the
same random phase (white FM plus white PM) of n points: noisefit warm (compiled, cached) with
the default noise identification and edf, noisefit with alpha given (the deviation alone), and
allantools (which computes neither). Timings are the minimum over rounds, interleaved; the
ratio is allantools / noisefit (default call). A kind whose allantools call takes longer than
--slow seconds at 10^7 is rerun at 10^6, and the table says so.

Run: python benchmarks/bench_deviations.py [--n 10000000] [--rounds 2] [--slow 60]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

AT = {"adev": "oadev", "mdev": "mdev", "tdev": "tdev", "hdev": "ohdev", "totdev": "totdev"}


def _time(fn, rounds: int) -> float:
    best = np.inf
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10**7)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--slow", type=float, default=60.0)
    args = ap.parse_args()

    import allantools
    import numba

    import noisefit.deviations as D

    rng = np.random.default_rng(1)

    def data(n):
        return np.cumsum(rng.standard_normal(n)) * 1e-9 + 1e-10 * rng.standard_normal(n)

    x_big = data(args.n)
    x_small = data(10**6)
    for kind in AT:  # compile (and fill the numba cache) outside the timings
        D.deviation(x_small[:5000], 1.0, kind=kind)

    print(f"# {platform.processor() or platform.machine()}, numba threads "
          f"{numba.get_num_threads()}, allantools {allantools.__version__}, load average "
          f"{os.getloadavg()[0]:.1f}")
    print(f"{'kind':7s} {'n':>9s} {'taus':>4s} {'noisefit s':>11s} {'alpha given s':>14s} "
          f"{'allantools s':>13s} {'ratio':>7s} {'max rel diff':>13s}")
    for kind in AT:
        x = x_big
        at_fn = getattr(allantools, AT[kind])
        t = time.perf_counter()
        taus = D.deviation(x, 1.0, kind=kind, alpha=0).tau
        ref = at_fn(x, rate=1.0, data_type="phase", taus=taus)
        t_at = time.perf_counter() - t
        note = ""
        if t_at > args.slow:
            x = x_small
            note = f"  (allantools took {t_at:.0f} s at n = {args.n:.0e}: rerun at 10^6)"
            taus = D.deviation(x, 1.0, kind=kind, alpha=0).tau
            ref = at_fn(x, rate=1.0, data_type="phase", taus=taus)
        t_nf = _time(lambda x=x, kind=kind: D.deviation(x, 1.0, kind=kind), args.rounds)
        t_nf0 = _time(lambda x=x, kind=kind: D.deviation(x, 1.0, kind=kind, alpha=0, bias_correction=False),
                      args.rounds)
        t_at = min(t_at if not note else np.inf,
                   _time(lambda at_fn=at_fn, x=x, taus=taus: at_fn(x, rate=1.0, data_type="phase", taus=taus),
                         max(1, args.rounds - 1)))
        ours = D.deviation(x, 1.0, kind=kind, alpha=0, bias_correction=False).dev
        diff = np.max(np.abs(ours / ref[1] - 1))
        print(f"{kind:7s} {x.size:9.0e} {taus.size:4d} {t_nf:11.3f} {t_nf0:14.3f} {t_at:13.2f} "
              f"{t_at / t_nf:7.1f} {diff:13.1e}{note}", flush=True)
    print(f"# load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
