"""Benchmark: empirical overlapping Allan variance on octave taus, 10^6 and 10^7 samples.

Also: 10^8 samples (time and peak memory, each in a fresh process, against allantools.oadev),
6 channels x 10^6 samples (one call against six allantools calls), and taus="all" on 10^5
samples (the every-tau grid: O(n^2 / 4) terms).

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
BIG = 10**8

_MEMORY = """
import resource, time, numpy as np
def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) * 1024
y = np.random.default_rng(0).standard_normal({n})
{setup}
before = rss()
open("/proc/self/clear_refs", "w").write("5")  # reset the peak RSS to the current RSS
t = time.perf_counter()
{call}
t = time.perf_counter() - t
peak = 0
for line in open("/proc/self/status"):
    if line.startswith("VmHWM"):
        peak = int(line.split()[1]) * 1024
print(t, before, peak, y.nbytes)
"""
_CALLS = {
    "noisefit (default call)": ("import noisefit.avar as A; A.allan_variance(y[:10000], 1.0)",
                                "A.allan_variance(y, 1.0)"),
    "allantools.oadev": ("import allantools; from noisefit.avar import averaging_factors; "
                         "taus = averaging_factors('octave', y.size, 1.0).astype(float)",
                         "allantools.oadev(y, rate=1.0, data_type='freq', taus=taus)"),
}


def memory(n: int, name: str) -> tuple[float, float, float]:
    """(time, peak RSS during the call / input bytes, (peak - RSS before) / input bytes)."""
    setup, call = _CALLS[name]
    out = subprocess.run([sys.executable, "-c", _MEMORY.format(n=n, setup=setup, call=call)],
                         check=True, capture_output=True, text=True).stdout.split()
    t, before, peak, nbytes = float(out[0]), int(out[1]), int(out[2]), int(out[3])
    return t, peak / nbytes, (peak - before) / nbytes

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


def multichannel(n: int, c: int, rounds: int) -> dict[str, float]:
    import allantools

    from noisefit.avar import allan_variance as nf_avar

    y = np.random.default_rng(2).standard_normal((n, c))
    taus = octave_taus(n)
    x = np.cumsum(y[:, 0])
    nf_avar(y[:1000], 1.0)

    def floor():
        for _ in range(c):
            for _ in taus:
                np.dot(x, x)

    fns = {
        f"noisefit warm, one call on ({n}, {c})": lambda: nf_avar(y, 1.0),
        f"allantools.oadev, {c} calls": lambda: [
            allantools.oadev(y[:, j], rate=1.0, data_type="freq", taus=taus) for j in range(c)],
        f"floor: numpy.dot per tau, x {c}": floor,
    }
    best = {k: np.inf for k in fns}
    for r in range(rounds):
        for name, fn in fns.items():
            if r < 3 or not name.startswith("allantools"):
                t = time.perf_counter()
                fn()
                best[name] = min(best[name], time.perf_counter() - t)
    return best


def all_taus(n: int, rounds: int) -> dict[str, float]:
    from noisefit.avar import allan_variance as nf_avar

    y = np.random.default_rng(3).standard_normal(n)
    nf_avar(y[:2000], 1.0, taus="all")
    fns = {"noisefit warm, taus='all' (default: + noise id, edf)": lambda: nf_avar(y, 1.0, taus="all"),
           "noisefit warm, taus='all', alpha given": lambda: nf_avar(y, 1.0, taus="all", alpha=0)}
    best = {k: np.inf for k in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            t = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t)
    return best


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10^6 only, fewer rounds")
    parser.add_argument("--no-big", action="store_true", help="skip the 10^8-sample runs")
    args = parser.parse_args(argv)
    sizes = SIZES[:1] if args.quick else SIZES
    import numba

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numba {numba.__version__} threads {numba.get_num_threads()}, numpy {np.__version__}, "
          f"load average {os.getloadavg()[0]:.1f}")
    for n in sizes:
        taus = octave_taus(n)
        cold = None
        if n == sizes[0]:  # compilation does not depend on n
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
        rows = [("noisefit first call, cold compile", cold)] if cold is not None else []
        rows += [("noisefit first call, numba cache on disk", cached), *best.items()]
        for name, t in rows:
            print(f"{name:46s} {t:10.4f} {t / warm:11.2f} {t / fl:8.2f}")
        if cold is not None:
            print(f"  (imports in the fresh process: {imp_cold:.2f} s cold, {imp_cached:.2f} s "
                  "cached; not in the first-call times)")
        print(f"  allantools / noisefit warm: {best['allantools.oadev'] / warm:.1f}x (default), "
              f"{best['allantools.oadev'] / kernel:.1f}x (alpha given); "
              f"noisefit / floor: {warm / fl:.2f} (default), {kernel / fl:.2f} (alpha given)")
    if not args.quick and not args.no_big:
        print(f"\nn = {BIG:.0e} samples, {octave_taus(BIG).size} octave taus, each in a fresh "
              "process (warm numba cache), one call; memory as multiples of the input array "
              f"({BIG * 8 / 2**30:.2f} GiB)")
        print(f"{'method':46s} {'time [s]':>10s} {'peak RSS':>9s} {'added':>7s}")
        res = {name: memory(BIG, name) for name in _CALLS}
        for name, (t, peak, added) in res.items():
            print(f"{name:46s} {t:10.2f} {peak:8.2f}x {added:6.2f}x")
        print(f"  allantools / noisefit: {res['allantools.oadev'][0] / res['noisefit (default call)'][0]:.1f}x "
              "(time); peak RSS includes the input array (1.00x)")
    n, c = (10**5, 6) if args.quick else (10**6, 6)
    best = multichannel(n, c, rounds=5 if args.quick else 15)
    names = list(best)
    print(f"\n{c} channels x {n:.0e} samples, octave taus")
    print(f"{'method':46s} {'time [s]':>10s} {'/ noisefit':>11s} {'/ floor':>8s}")
    for name, t in best.items():
        print(f"{name:46s} {t:10.4f} {t / best[names[0]]:11.2f} {t / best[names[2]]:8.2f}")
    n = 10**4 if args.quick else 10**5
    best = all_taus(n, rounds=2 if args.quick else 3)
    print(f"\ntaus='all' on {n:.0e} samples ({(n - 1) // 2} taus)")
    for name, t in best.items():
        print(f"{name:56s} {t:8.3f} s")


if __name__ == "__main__":
    main()
