"""Kalman log-likelihood speed: noisefit against statsmodels and filterpy on the same model.

The full five-component model (Q, N, B with its Gauss-Markov basis, K, bias and drift) for
10^6 samples at 100 Hz. noisefit: the restricted (diffuse) likelihood by the fast exact
path, and its JAX gradient. statsmodels: the same state-space matrices with the bias and
drift as exactly diffuse states (Durbin-Koopman), the rest known-initialised, on the same
series; its value plus the constant (p/2) log 2 pi + (1/2) log|X'X| must equal ours (checked
and printed). statsmodels has no gradient: a central-difference gradient costs 2 d = 8
log-likelihoods (reported as such). filterpy: the same matrices, timed on 10^4 steps and
scaled by n / 10^4 (pure Python per step). noisefit's own exact time-varying filter
(lax.scan) on 10^5 steps, scaled, shows what the fast path saves. Then a whole kalman_posterior on one hour at
100 Hz (360,000 samples, default settings).

    python benchmarks/bench_kalman.py                 # everything (a few minutes)
    python benchmarks/bench_kalman.py --n 100000 --no-posterior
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

import noisefit as nf  # noqa: E402
from noisefit import statespace as ss  # noqa: E402
from noisefit.params import NoiseParams  # noqa: E402

DT = 0.01
TRUTH = NoiseParams(Q=2e-5, N=2e-3, B=5e-4, K=5e-5, R=2e-6)   # deg/s: a tactical-grade MEMS gyro


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def statsmodels_model(y, model, mats):
    from statsmodels.tsa.statespace.initialization import Initialization
    from statsmodels.tsa.statespace.mlemodel import MLEModel

    A, H, Qs, r, P0 = (np.asarray(v) for v in mats)
    s = A.shape[0]
    s0 = model.n_states
    mod = MLEModel(y, k_states=s)
    mod.ssm["design"] = H[None, :]
    mod.ssm["transition"] = A
    mod.ssm["selection"] = np.eye(s)
    mod.ssm["state_cov"] = Qs
    mod.ssm["obs_cov"] = np.array([[float(r)]])
    init = Initialization(s)
    init.set((0, s0), "known", constant=np.zeros(s0), stationary_cov=P0[:s0, :s0])
    init.set((s0, s), "diffuse")
    mod.ssm.initialization = init
    return mod


def filterpy_time(y, mats, steps):
    from filterpy.kalman import KalmanFilter

    A, H, Qs, r, P0 = (np.asarray(v) for v in mats)
    s = A.shape[0]
    kf = KalmanFilter(dim_x=s, dim_z=1)
    kf.F, kf.H, kf.Q, kf.R = A, H[None, :], Qs, np.array([[float(r)]])
    kf.x, kf.P = np.zeros((s, 1)), P0.copy()
    t0 = time.perf_counter()
    total = 0.0
    for yk in y[:steps]:
        kf.update(np.array([[yk]]))
        total += kf.log_likelihood
        kf.predict()
    return time.perf_counter() - t0, total


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000, help="samples for the likelihood timing")
    ap.add_argument("--filterpy-steps", type=int, default=10_000)
    ap.add_argument("--exact-n", type=int, default=100_000, help="steps of the exact scan (scaled)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-statsmodels", action="store_true")
    ap.add_argument("--no-posterior", action="store_true")
    ap.add_argument("--posterior-n", type=int, default=360_000)
    args = ap.parse_args(argv)

    n = args.n
    y = nf.simulate(TRUTH, n, DT, seed=1)
    t0 = time.perf_counter()
    lik = ss.build_loglik(y, DT, components="QNBKR")
    t_build = time.perf_counter() - t0
    model = lik.model
    print(f"model: QNBKR, {model.n_states} states ({len(model.flicker.T)} Gauss-Markov terms for B, "
          f"AVAR error {model.flicker.max_error:.2%}), bias + drift diffuse; n = {n}, dt = {DT} s; "
          f"method {lik.method}, build {t_build:.2f} s")

    names = ("Q", "N", "B", "K")
    x0 = jnp.log10(jnp.array([getattr(TRUTH, k) for k in names]))

    def f(x):
        return lik(NoiseParams(**{k: 10.0 ** x[i] for i, k in enumerate(names)}))

    ll = jax.jit(f)
    vg = jax.jit(jax.value_and_grad(f))
    t0 = time.perf_counter()
    value = float(ll(x0))
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(vg(x0))
    t_compile_g = time.perf_counter() - t0
    t_ll = best_of(lambda: ll(x0).block_until_ready(), args.repeat)
    t_vg = best_of(lambda: jax.block_until_ready(vg(x0)), args.repeat)
    print(f"noisefit compile: loglik {t_compile:.1f} s, value_and_grad {t_compile_g:.1f} s (once per "
          "record structure)")

    rows = [("loglik", t_ll, None, None), ("loglik + gradient", t_vg, None, None)]
    mats = model.matrices(TRUTH, trend_variance=1.0)
    if not args.no_statsmodels:
        mod = statsmodels_model(y, model, mats)
        X = np.stack([np.ones(n), np.arange(n) * DT], axis=1)
        const = math.log(2 * math.pi) + 0.5 * np.linalg.slogdet(X.T @ X)[1]
        t0 = time.perf_counter()
        sm_default = mod.ssm.loglike() + const
        t_sm_default = time.perf_counter() - t0
        # statsmodels switches to a steady-state gain once P stops changing by 1e-19; the
        # diffuse bias and drift never converge (their variance falls like 1/k), so that
        # switch is an approximation: tolerance = 0 keeps its filter exact
        mod.ssm.tolerance = 0
        t0 = time.perf_counter()
        sm_reml = mod.ssm.loglike() + const
        t_sm = time.perf_counter() - t0
        print(f"agreement: noisefit {value:.10f}, statsmodels exact diffuse (tolerance=0) + constant "
              f"{sm_reml:.10f}, relative difference {(value - sm_reml) / abs(sm_reml):.1e}")
        print(f"  statsmodels with its default steady-state switch (tolerance=1e-19): {sm_default:.4f}, "
              f"off by {sm_default - sm_reml:+.4f} ({t_sm_default:.2f} s)")
        rows[0] = ("loglik", t_ll, "statsmodels", t_sm)
        rows[1] = ("loglik + gradient", t_vg, "statsmodels (central diff., 8 logliks)", 8 * t_sm)
    n_ex = min(n, args.exact_n)
    lik_ex = ss.build_loglik(y[:n_ex], DT, components="QNBKR", method="exact", n_span=n)
    lik_ex(TRUTH).block_until_ready()
    t_ex = best_of(lambda: lik_ex(TRUTH).block_until_ready(), 2) * n / n_ex
    rows.append(("loglik", t_ll, f"noisefit exact scan ({n_ex} steps, scaled)", t_ex))
    t_fp, _ = filterpy_time(y, mats, args.filterpy_steps)
    t_fp_scaled = t_fp * n / args.filterpy_steps
    rows.append(("loglik", t_ll, f"filterpy ({args.filterpy_steps} steps, scaled)", t_fp_scaled))

    print()
    print(f"{'task':<20} {'noisefit s':>11} {'peer':<40} {'peer s':>9} {'peer / noisefit':>16}")
    for task, ours, peer, theirs in rows:
        if peer is None:
            print(f"{task:<20} {ours:>11.4f}")
        else:
            print(f"{task:<20} {ours:>11.4f} {peer:<40} {theirs:>9.2f} {theirs / ours:>16.1f}")
    print(f"targets: loglik < 0.2 s ({'met' if t_ll < 0.2 else 'NOT met'}); >= 10x faster than "
          f"statsmodels ({'met' if args.no_statsmodels or rows[0][3] / t_ll >= 10 else 'NOT met'})")

    if not args.no_posterior:
        m = args.posterior_n
        yp = nf.simulate(TRUTH, m, DT, seed=2)
        print(f"\nkalman_posterior, {m} samples ({m * DT / 3600:.2f} h at {1 / DT:.0f} Hz), defaults:")
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            post = nf.kalman_posterior(yp, DT, units="deg/s")
        total = time.perf_counter() - t0
        d, f = post.diagnostics, post.fit  # SamplerInfo and KalmanFit
        print(f"  total {total:.1f} s (target < 60 s: {'met' if total < 60 else 'NOT met'}); ML start "
              f"{f.ml_seconds:.1f} s, emcee {d.seconds:.1f} s for {d.n_steps} steps + "
              f"{d.start.pilot_steps} pilot ({1e3 * d.seconds / d.n_steps:.0f} ms/step, "
              f"{d.walkers} walkers), tau " + ", ".join(f"{k} {v:.1f}" for k, v in
                                                       d.autocorr_time.items())
              + f", converged {d.converged}, block {f.block} ({f.n_used} samples of "
              f"{f.dt_used:.2f} s)\n  proposal: {d.start.proposal}")
        for w in caught:
            print(f"  warning: {w.category.__name__}: {w.message}")
        iv = post.interval(0.9)
        for k in ("Q", "N", "B", "K", "R"):
            print(f"  {k}: truth {getattr(TRUTH, k):.3e}  median {np.median(post.samples[k]):.3e}  "
                  f"90% ({iv[k][0]:.3e}, {iv[k][1]:.3e}){'  upper limit' if post.upper_limits[k] else ''}")


if __name__ == "__main__":
    main()
