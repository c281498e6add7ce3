"""Benchmark: empirical overlapping Allan variance on octave taus, 10^6 and 10^7 samples.

Compared in the same run: noisefit (warm: compiled and cached; with the noise identification
and edf of the default call, and with alpha given, which is the AVAR alone), noisefit's first
call in a fresh process (with an empty numba cache: compilation; and with the on-disk cache that
``cache=True`` keeps: what later processes pay), allantools.oadev (data_type="freq"), the
allan-variance package's compute_avar on the same taus, and a memory-bandwidth floor: one
numpy.dot of the cumulative sum with itself per tau (the cumulative sum itself not counted).

Timings are the minimum over interleaved rounds (the machine is shared: minima are what the
code can do; ratios come from the same rounds). Run: python benchmarks/bench_avar.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

SIZES = (10**6, 10**7)

_FIRST_CALL = """
import time, numpy as np
y = np.random.default_rng(0).standard_normal({n})
t = time.perf_counter()
import noisefit.avar as A
t_import = time.perf_counter() - t
t = time.perf_counter()
A.allan_variance(y, 1.0)
print(t_import, time.perf_counter() - t)
"""


def first_call(n: int, cache_dir: str | None) -> tuple[float, float]:
    """(import time, first allan_variance call) in a fresh interpreter."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL.format(n=n)], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def octave_taus(n: int) -> np.ndarray:
    from noisefit.avar import averaging_factors

    return averaging_factors("octave", n, 1.0).astype(float)


def bench(n: int, rounds: int, slow_rounds: int) -> dict[str, float]:
    import allan_variance
    import allantools

    from noisefit.avar import allan_variance as nf_avar

    y = np.random.default_rng(1).standard_normal(n)
    taus = octave_taus(n)
    x = np.cumsum(y)

    def floor():
        for _ in taus:
            np.dot(x, x)

    fast = {
        "noisefit warm (default: + noise id, edf)": lambda: nf_avar(y, 1.0),
        "noisefit warm, alpha given (AVAR only)": lambda: nf_avar(y, 1.0, alpha=0),
        "floor: numpy.dot(cumsum, cumsum) per tau": floor,
    }
    slow = {
        "allantools.oadev": lambda: allantools.oadev(y, rate=1.0, data_type="freq", taus=taus),
        "allan_variance.compute_avar": lambda: allan_variance.compute_avar(
            y, 1.0, tau_min=1.0, tau_max=taus[-1], n_clusters=taus.size),
    }
    # same taus everywhere (compute_avar makes its own log grid: check it is ours)
    assert np.array_equal(allan_variance.compute_avar(y[:10], 1.0, tau_min=1.0, tau_max=4.0,
                                                      n_clusters=3)[0], [1.0, 2.0, 4.0])
    nf_avar(y, 1.0)  # compile / load from cache
    best = {k: np.inf for k in (*fast, *slow)}
    for r in range(max(rounds, slow_rounds)):
        for name, fn in fast.items():
            if r < rounds:
                t = time.perf_counter()
                fn()
                best[name] = min(best[name], time.perf_counter() - t)
        for name, fn in slow.items():
            if r < slow_rounds:
                t = time.perf_counter()
                fn()
                best[name] = min(best[name], time.perf_counter() - t)
    return best


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10^6 only, fewer rounds")
    args = parser.parse_args(argv)
    sizes = SIZES[:1] if args.quick else SIZES
    import numba

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numba {numba.__version__} threads {numba.get_num_threads()}, numpy {np.__version__}")
    for n in sizes:
        taus = octave_taus(n)
        with tempfile.TemporaryDirectory() as empty:
            imp_cold, cold = first_call(n, empty)
        imp_cached, cached = first_call(n, None)
        rounds = 5 if args.quick else 25
        best = bench(n, rounds=rounds, slow_rounds=3 if n >= 10**7 else rounds)
        warm = best["noisefit warm (default: + noise id, edf)"]
        kernel = best["noisefit warm, alpha given (AVAR only)"]
        fl = best["floor: numpy.dot(cumsum, cumsum) per tau"]
        print(f"\nn = {n:.0e} samples, {taus.size} octave taus (m = 1 .. {int(taus[-1])})")
        print(f"{'method':46s} {'time [s]':>10s} {'/ noisefit':>11s} {'/ floor':>8s}")
        rows = [
            ("noisefit first call, cold compile", cold),
            ("noisefit first call, numba cache on disk", cached),
            *best.items(),
        ]
        for name, t in rows:
            print(f"{name:46s} {t:10.4f} {t / warm:11.2f} {t / fl:8.2f}")
        print(f"  (imports in the fresh process: {imp_cold:.2f} s cold, {imp_cached:.2f} s cached; "
              "not in the first-call times)")
        print(f"  allantools / noisefit warm: {best['allantools.oadev'] / warm:.1f}x (default), "
              f"{best['allantools.oadev'] / kernel:.1f}x (alpha given); "
              f"noisefit / floor: {warm / fl:.2f} (default), {kernel / fl:.2f} (alpha given)")


if __name__ == "__main__":
    main()
