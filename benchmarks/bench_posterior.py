"""Speed of the whole AVAR posterior on one hour of 100 Hz data (360,000 samples).

Issue 4's target: ``allan_variance`` + ``avar_posterior`` in under 15 s on a 2-core machine.
There is no peer package for an AVAR posterior, so the table puts it beside what a user
runs instead, ``allan_variance`` + ``lsq_fit`` on the same data (ratio posterior / lsq), and
breaks the posterior down: likelihood build (covariance tensor), sampling (steps, largest
autocorrelation time, cost per step). The first dataset in a process pays the one-off JIT
compilation of the likelihood (and numba's of the AVAR kernel); the others reuse it.

    python benchmarks/bench_posterior.py [--datasets 4] [--seed 1]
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

import noisefit as nf  # noqa: E402


def one(params, seed):
    y = nf.simulate(params, _grades.N_SAMPLES, _grades.DT, seed=seed)
    t0 = time.perf_counter()
    av = nf.allan_variance(y, _grades.DT, units=_grades.UNITS)
    t_av = time.perf_counter() - t0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nf.lsq_fit(av)
    t_lsq = time.perf_counter() - t0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        post = nf.avar_posterior(av, seed=seed)
    t_post = time.perf_counter() - t0
    d = post.diagnostics  # a SamplerInfo; the path's own record (tensor build) is post.fit
    return {"avar": t_av, "lsq": t_lsq, "posterior": t_post,
            "build": post.fit.likelihood_build_seconds, "sampling": d.seconds,
            "steps": d.n_steps, "tau_max": max(d.autocorr_time.values()),
            "converged": d.converged}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    rows = [one(_grades.draw_sensor(rng), a.seed + i) for i in range(a.datasets)]
    print(f"avar_posterior on {_grades.N_SAMPLES} samples (1 h at 100 Hz), components QNBKR, "
          "32 walkers, default prior and tau range")
    print(f"{'dataset':>7s} {'AVAR s':>7s} {'lsq s':>6s} {'post s':>7s} {'build':>6s} "
          f"{'sample':>7s} {'steps':>6s} {'tau':>5s} {'ms/step':>7s} {'AVAR+post':>9s} "
          f"{'AVAR+lsq':>8s} {'ratio':>6s}")
    for i, r in enumerate(rows):
        tot_p = r["avar"] + r["posterior"]
        tot_l = r["avar"] + r["lsq"]
        tag = " (cold: JIT)" if i == 0 else ""
        print(f"{i:7d} {r['avar']:7.2f} {r['lsq']:6.3f} {r['posterior']:7.2f} {r['build']:6.2f} "
              f"{r['sampling']:7.2f} {r['steps']:6d} {r['tau_max']:5.0f} "
              f"{1e3 * r['sampling'] / r['steps']:7.2f} {tot_p:9.2f} {tot_l:8.3f} "
              f"{tot_p / tot_l:6.0f}{tag}")
    warm = rows[1:] or rows
    med = np.median([r["avar"] + r["posterior"] for r in warm])
    print(f"\nmedian AVAR + posterior (warm): {med:.2f} s  (target < 15 s); "
          f"cold first call: {rows[0]['avar'] + rows[0]['posterior']:.2f} s")


if __name__ == "__main__":
    main()
