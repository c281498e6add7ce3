"""Joint ADEV + MDEV posterior against ADEV alone on simulated clocks (issue 15.3).

A clock of white PM (h2) + flicker PM (h1, f_h = 1/(2 tau0)) + white FM (h0), tau0 = 1 s,
2^17 phase intervals, octave taus (ADEV m = 1 .. 2^15, MDEV m = 2 .. 2^15). For each clock
both posteriors are sampled under the same prior: ``avar_posterior(av, components="QN",
extra=("FlickerPM",))`` (ADEV alone) and :func:`noisefit.joint_posterior.adev_mdev_posterior`
(ADEV and MDEV with their cross-covariance). The joint tensor is built once for the design
and reused (``likelihood=``).

``--demo``: one clock at fixed h (the numbers of benchmarks/README.md), printing each
coefficient's 90% interval from both posteriors.
``--hdev --clocks K``: the same for ADEV alone against ADEV + HDEV on clocks of white FM +
RW FM + drift (h0, h-2, D drawn from HDEV_BOUNDS, the matched prior).
``--fisher``: the Gaussian Fisher bounds of both (mean part, at the truth) for three clocks.
``--clocks K``: K clocks with h drawn from the prior, which is the matched prior of both
posteriors (log-uniform, one decade per coefficient, no knee), one CSV row per clock with the
truth, each posterior's 90% interval per coefficient and whether it covers the truth.

Usage: python benchmarks/joint_adev_mdev.py --demo
       python benchmarks/joint_adev_mdev.py --clocks 30 --seed 0 --out /work/runs/joint.csv
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time

import numpy as np

from noisefit import allan_variance, avar_posterior, clock, simulate
from noisefit.deviations import deviation
from noisefit.joint_likelihood import JointLikelihood
from noisefit.joint_posterior import adev_mdev_posterior
from noisefit.priors import LogUniformPrior

TAU0 = 1.0
N_RATE = 2**17
F_H = 0.5 / TAU0
DEMO_H = {"h2": 1e-22, "h1": 3e-23, "h0": 1e-24}
H_BOUNDS = {"h2": (3e-23, 3e-22), "h1": (1e-23, 1e-22), "h0": (3e-25, 3e-24)}
COEFS = ("h2", "h1", "h0")


def _param_bounds() -> LogUniformPrior:
    """The matched prior in the model's parameters (each map from h is monotone)."""
    q = tuple(clock.h_to_params({"h2": h}, f_h=F_H).Q for h in H_BOUNDS["h2"])
    n = tuple(clock.h_to_params({"h0": h}, f_h=F_H).N for h in H_BOUNDS["h0"])
    return LogUniformPrior({"Q": q, "N": n, "FlickerPM.h1": H_BOUNDS["h1"]})


def _curves(h, seed):
    params, extra = clock.h_to_model(h, f_h=F_H)
    y = simulate(params, N_RATE, TAU0, seed=seed, extra=extra)
    x = np.concatenate([[0.0], np.cumsum(y) * TAU0])          # phase, s
    av = allan_variance(x, TAU0, data_type="phase")
    md = deviation(x, TAU0, kind="mdev", data_type="phase", alpha=0)
    return av, md


def _intervals(post):
    fr = clock.h_frame(post, f_h=F_H)
    return {k: (float(fr.loc[k, "lo"]), float(fr.loc[k, "hi"])) for k in COEFS}


def _h2_h1_correlation(post):
    """Posterior correlation of log h2 and log h1 (= of log Q and log h1)."""
    return float(np.corrcoef(np.log(post.samples["Q"]), np.log(post.samples["FlickerPM.h1"]))[0, 1])


def _one(h, seed, prior, lik):
    av, md = _curves(h, seed)
    t0 = time.perf_counter()
    pa = avar_posterior(av, components="QN", extra=("FlickerPM",), prior=prior, seed=seed,
                        max_steps=4000)
    t1 = time.perf_counter()
    x0 = np.log10([float(np.median(pa.samples[n])) for n in pa.names])   # ADEV's median
    pj = adev_mdev_posterior(av, md, prior=prior, seed=seed, likelihood=lik, max_steps=4000,
                             x0=x0)
    t2 = time.perf_counter()
    corr = (_h2_h1_correlation(pa), _h2_h1_correlation(pj))
    return _intervals(pa), _intervals(pj), (t1 - t0, t2 - t1, *corr)


def _design_likelihood():
    av, md = _curves(DEMO_H, 0)
    t0 = time.perf_counter()
    lik = JointLikelihood.from_curves(av, md, names=("Q", "N", "FlickerPM.h1"))
    print(f"joint tensor: {len(lik.tau_a)} ADEV + {len(lik.tau_m)} MDEV taus, "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    return lik


def demo(lik=None):
    lik = _design_likelihood() if lik is None else lik
    ia, ij, secs = _one(DEMO_H, 1, _param_bounds(), lik)
    print(f"clock: {DEMO_H}, tau0 = {TAU0} s, n = {N_RATE}; sampling {secs[0]:.0f} s (ADEV), "
          f"{secs[1]:.0f} s (joint)")
    print("coef   truth      ADEV alone 90%              joint ADEV+MDEV 90%        width ratio")
    for k in COEFS:
        wa = math.log10(ia[k][1] / ia[k][0])
        wj = math.log10(ij[k][1] / ij[k][0])
        print(f"{k:4s} {DEMO_H[k]:.2e}  [{ia[k][0]:.3e}, {ia[k][1]:.3e}]  "
              f"[{ij[k][0]:.3e}, {ij[k][1]:.3e}]  {wj / wa:.2f} (log widths)")
    print(f"posterior correlation of log h2 and log h1: ADEV {secs[2]:+.2f}, joint {secs[3]:+.2f}")
    return lik


def calibrate(clocks, seed, out, lik=None):
    prior = _param_bounds()
    lik = _design_likelihood() if lik is None else lik
    rng = np.random.default_rng(seed)
    fields = ["clock", "seed"] + [f"{k}_{w}" for k in COEFS for w in
                                  ("true", "a_lo", "a_hi", "j_lo", "j_hi")]
    with open(out, "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(fields)
        for c in range(clocks):
            h = {k: 10 ** rng.uniform(*np.log10(H_BOUNDS[k])) for k in COEFS}
            s = int(seed * 1000 + c)
            ia, ij, secs = _one(h, s, prior, lik)
            row = [c, s] + [v for k in COEFS for v in (h[k], *ia[k], *ij[k])]
            wr.writerow(row)
            f.flush()
            print(f"clock {c}: {secs[0]:.0f} s + {secs[1]:.0f} s", flush=True)
    summarise(out)


def summarise(path, coefs=None):
    rows = list(csv.DictReader(open(path)))
    if coefs is None:      # the coefficients of the file: its "<h>_true" columns
        coefs = tuple(c[:-5] for c in rows[0] if c.endswith("_true"))
    print(f"{len(rows)} clocks, 90% intervals")
    for k in coefs:
        t = np.array([float(r[f"{k}_true"]) for r in rows])
        cov = {}
        width = {}
        for w in ("a", "j"):
            lo = np.array([float(r[f"{k}_{w}_lo"]) for r in rows])
            hi = np.array([float(r[f"{k}_{w}_hi"]) for r in rows])
            cov[w] = np.mean((lo <= t) & (t <= hi))
            width[w] = np.log10(hi / np.where(lo > 0, lo, np.nan))   # (0, q): an upper limit
        se = math.sqrt(0.9 * 0.1 / len(rows))
        both = np.isfinite(width["j"] / width["a"])
        ratio = np.median((width["j"] / width["a"])[both]) if both.any() else math.nan
        print(f"{k}: coverage ADEV {cov['a']:.2f}, joint {cov['j']:.2f} (binomial sd {se:.2f}); "
              f"median log-width ratio joint/ADEV {ratio:.2f} over {both.sum()} clocks "
              f"(ADEV upper limits {np.sum(~np.isfinite(width['a']))}, joint "
              f"{np.sum(~np.isfinite(width['j']))})")


HDEV_BOUNDS = {"h0": (3e-25, 3e-24), "h-2": (1e-30, 1e-29), "D": (1e-16, 1e-15)}


def calibrate_hdev(clocks, seed, out):
    """ADEV alone against ADEV + HDEV on clocks of white FM + RW FM + drift (N, K, R), h
    drawn from the matched prior HDEV_BOUNDS; one CSV row per clock as `calibrate`."""
    prior = LogUniformPrior({c: tuple(getattr(clock.h_to_params({h: v}, f_h=F_H), c)
                                      for v in HDEV_BOUNDS[h])
                             for c, h in (("N", "h0"), ("K", "h-2"), ("R", "D"))})
    rng = np.random.default_rng(seed)
    lik, rows = None, []
    for c in range(clocks):
        h = {k: 10 ** rng.uniform(*np.log10(b)) for k, b in HDEV_BOUNDS.items()}
        params = clock.h_to_params(h, f_h=F_H)
        x = np.concatenate([[0.0], np.cumsum(simulate(params, N_RATE, TAU0, seed=seed * 1000 + c))])
        av = allan_variance(x, TAU0, data_type="phase")
        hd = deviation(x, TAU0, kind="hdev", data_type="phase", alpha=0,
                       taus=av.tau[av.m <= N_RATE // 3])
        if lik is None:
            lik = JointLikelihood.from_curves(av, hd=hd, names=("N", "K", "R"))
        pa = avar_posterior(av, components="NKR", prior=prior, seed=c, max_steps=4000)
        x0 = np.log10([float(np.median(pa.samples[n])) for n in pa.names])
        pj = adev_mdev_posterior(av, hd=hd, components="NKR", flicker_pm=False, prior=prior,
                                 likelihood=lik, seed=c, max_steps=4000, x0=x0)
        ia, ij = (clock.h_frame(p, f_h=F_H) for p in (pa, pj))
        rows.append([c] + [v for k in HDEV_BOUNDS for v in (h[k], ia.loc[k, "lo"],
                     ia.loc[k, "hi"], ij.loc[k, "lo"], ij.loc[k, "hi"])])
        print(f"clock {c} done", flush=True)
    with open(out, "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["clock"] + [f"{k}_{w}" for k in HDEV_BOUNDS for w in
                                 ("true", "a_lo", "a_hi", "j_lo", "j_hi")])
        wr.writerows(rows)
    summarise(out, tuple(HDEV_BOUNDS))


def fisher(n):
    """Gaussian (mean-part) Fisher bounds on sd(log Q), sd(log N), sd(log h1) and corr(log Q,
    log h1) from the ADEV curve alone and from ADEV + MDEV, at the truth, for three clocks
    (white FM weak to strong against the PM terms), octave taus of n rate samples."""
    ma = 2 ** np.arange(int(math.log2((n - 1) // 2)) + 1)
    mm = ma[(ma >= 2) & (ma <= (n + 1) // 3)]
    lik = JointLikelihood.build(ma * TAU0, mm * TAU0, n, TAU0, names=("Q", "N", "FlickerPM.h1"))
    print(f"n = {n}: {ma.size} ADEV + {mm.size} MDEV taus")
    for h0 in (1e-24, 1e-23, 1e-22):
        h = dict(DEMO_H, h0=h0)
        p = clock.h_to_params({"h2": h["h2"], "h0": h0}, f_h=F_H)
        th = np.array([p.Q, p.N, h["h1"]])
        mu, V = (a[0] for a in lik.moments(th[None]))
        J = np.stack([(lik.moments((th * np.exp(1e-5 * e))[None])[0][0]
                       - lik.moments((th * np.exp(-1e-5 * e))[None])[0][0]) / 2e-5
                      for e in np.eye(3)], axis=1)
        for name, k in (("ADEV", ma.size), ("joint", mu.size)):
            C = np.linalg.inv(J[:k].T @ np.linalg.solve(V[:k, :k], J[:k]))
            sd = np.sqrt(np.diag(C))
            print(f"h0 = {h0:.0e}  {name:5s} sd(log Q, log N, log h1) = "
                  f"{sd[0]:.4f} {sd[1]:.4f} {sd[2]:.4f}, corr(log Q, log h1) = "
                  f"{C[0, 2] / sd[0] / sd[2]:+.3f}")


def main(argv=None):
    global N_RATE
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demo", action="store_true")
    ap.add_argument("--clocks", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="joint_adev_mdev.csv")
    ap.add_argument("--summary", help="summarise an existing CSV and exit")
    ap.add_argument("--fisher", action="store_true", help="Fisher bounds, ADEV vs joint")
    ap.add_argument("--hdev", action="store_true",
                    help="with --clocks: ADEV vs ADEV + HDEV on white FM + RW FM + drift")
    ap.add_argument("--n", type=int, default=N_RATE, help="rate samples per clock (2^17)")
    a = ap.parse_args(argv)
    N_RATE = a.n
    if a.summary:
        summarise(a.summary)
    elif a.fisher:
        fisher(N_RATE)
    elif a.hdev and a.clocks:
        calibrate_hdev(a.clocks, a.seed, a.out)
    elif a.demo or a.clocks:
        lik = demo() if a.demo else None
        if a.clocks:
            calibrate(a.clocks, a.seed, a.out, lik)
    else:
        ap.print_help()
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
