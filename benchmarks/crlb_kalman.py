"""Efficiency of the Kalman maximum-likelihood estimates against the Cramer-Rao bound.

White noise plus rate random walk (design.md): relative sd of K about 1.075 sqrt(tau_c/T),
tau_c = sqrt(3) N / K, T the record length; of N about 1/sqrt(2n). Over `--n` replicates
(independent seeds) the spread of the Kalman ML estimates (restricted likelihood, bias
diffuse, components "NK", L-BFGS-B with the JAX gradient from a random start 0.3 decades
off) is compared with the bound, with a 95% interval for the ratio (chi-square with n-1
degrees of freedom). Also printed: the finite-sample bound from the information matrix,
the mean over replicates of the inverse of minus the Hessian of the log-likelihood at the
truth (jax.hessian, log parameters), which needs no asymptotics; and beside it the spread of
the AVAR path on the same records: lsq_fit (edf weights) and, when available, the median of
avar_posterior (the first --avar-n replicates; it is slower), and the posterior median of
kalman_posterior on every sample (its default; the first --kalman-n replicates).

    python benchmarks/crlb_kalman.py --n 100          # a few minutes
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from scipy.stats import chi2  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit import kalman  # noqa: E402
from noisefit import statespace as ss  # noqa: E402
from noisefit.params import NoiseParams  # noqa: E402


def spread_row(label, rel_err, bound):
    r = len(rel_err)
    sd = float(np.std(rel_err, ddof=1))
    lo = sd * math.sqrt((r - 1) / chi2.ppf(0.975, r - 1))
    hi = sd * math.sqrt((r - 1) / chi2.ppf(0.025, r - 1))
    return (f"{label:<34} {r:>5} {np.mean(rel_err):>+9.4f} {sd:>9.5f} {bound:>9.5f} "
            f"{sd / bound:>7.3f}  ({lo / bound:.3f}, {hi / bound:.3f})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=100, help="replicates")
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--N", type=float, default=3e-3)
    ap.add_argument("--tau-c", type=float, default=10.0, help="corner time sqrt(3) N / K, s")
    ap.add_argument("--avar-n", type=int, default=30, help="replicates also run through avar_posterior")
    ap.add_argument("--kalman-n", type=int, default=30,
                    help="replicates also run through kalman_posterior (every sample)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    n, dt = args.samples, args.dt
    N = args.N
    K = math.sqrt(3) * N / args.tau_c
    truth = NoiseParams(N=N, K=K)
    T = n * dt
    bound_k = 1.075 * math.sqrt(args.tau_c / T)
    bound_n = 1 / math.sqrt(2 * n)
    print(f"white + RRW: N = {N:g}, K = {K:.4g} (tau_c = {args.tau_c:g} s), n = {n}, dt = {dt} s, "
          f"T = {T:g} s; {args.n} replicates")
    from noisefit.avar_path import avar_posterior
    names = ("N", "K")
    x_true = np.log10([N, K])
    bounds = np.stack([x_true - 2, x_true + 2], axis=1)
    rng = np.random.default_rng(args.seed)
    est = {"kalman": [], "kalman_posterior": [], "lsq_fit": [], "avar_posterior": []}
    hess_cov = []
    t0 = time.perf_counter()
    for r in range(args.n):
        y = nf.simulate(truth, n, dt, seed=np.random.default_rng([args.seed, r]))
        lik = ss.build_loglik(y, dt, components="NK")
        start = x_true + rng.uniform(-0.3, 0.3, size=2)
        ml = kalman.maximum_likelihood(lik.log10(names), bounds, start[None, :])
        est["kalman"].append([ml.params.N, ml.params.K])

        def f(x, lik=lik):
            return lik(NoiseParams(N=10 ** x[0], K=10 ** x[1]))

        Hm = np.asarray(jax.hessian(f)(jnp.asarray(x_true)))
        hess_cov.append(np.linalg.inv(-Hm) * math.log(10) ** 2)   # of ln(theta): relative
        av = nf.allan_variance(y, dt)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            e = nf.lsq_fit(av, components="NK")
            est["lsq_fit"].append([e.params.N, e.params.K])
            if r < args.avar_n:
                post = avar_posterior(av, components="NK", seed=r)
                est["avar_posterior"].append([np.median(post.samples["N"]), np.median(post.samples["K"])])
            if r < args.kalman_n:
                post = nf.kalman_posterior(y, dt, components="NK", seed=r)
                est["kalman_posterior"].append([np.median(post.samples["N"]),
                                                np.median(post.samples["K"])])
        if (r + 1) % 10 == 0:
            print(f"  {r + 1} replicates, {time.perf_counter() - t0:.0f} s", flush=True)
    info_sd = np.sqrt(np.mean(np.stack(hess_cov), axis=0).diagonal())

    print(f"\n{'estimator':<34} {'reps':>5} {'mean err':>9} {'sd':>9} {'bound':>9} {'ratio':>7}  95% CI of ratio")
    for k, (label, bound) in enumerate((("N", bound_n), ("K", bound_k))):
        print(f"-- {label}: design.md bound {bound:.5f}, information-matrix bound {info_sd[k]:.5f}")
        for method, rows in est.items():
            if not rows:
                continue
            vals = np.array(rows)[:, k]
            rel = vals / (N if label == "N" else K) - 1
            print(spread_row(f"{method} (vs design.md)", rel, bound))
            if method == "kalman":
                print(spread_row(f"{method} (vs information)", rel, info_sd[k]))
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
