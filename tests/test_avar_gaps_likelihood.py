"""The AVAR covariance on gapped records (noisefit.avar_gaps) and avar_posterior on them.

Oracles: the literal double sum over every pair of valid windows (covariance_bruteforce_gapped),
the gap-free tensor of avar_likelihood when nothing is missing, the every-lag evaluation for
the bin rule, and Monte Carlo of gapped AVAR estimates."""

import dataclasses

import numpy as np
import pytest

import noisefit as nf
from noisefit import avar_gaps as ag
from noisefit import avar_likelihood as al
from noisefit import priors
from noisefit.params import NAMES


def _err(T, Tb):
    """Largest error relative to the diagonal scale (as tests/test_avar_likelihood.py)."""
    out = 0.0
    for c in range(5):
        for d in range(5):
            scale = np.sqrt(np.abs(np.outer(np.diag(Tb[:, :, c, c]), np.diag(Tb[:, :, d, d]))))
            if c == 4 or d == 4:
                scale = np.full_like(scale, np.abs(Tb[:, :, c, d]).max() + 1e-300)
            e = np.abs(T[:, :, c, d] - Tb[:, :, c, d]) / np.where(scale > 0, scale, 1.0)
            out = max(out, float(e.max()))
    return out


def _theta(p):
    return np.array([[getattr(p.filled(), n) for n in NAMES]])


@pytest.mark.parametrize("overlapping", [True, False])
def test_gapped_tensor_matches_bruteforce(overlapping):
    n, dt = 300, 0.01
    m = np.array([1, 2, 3, 5, 8, 16, 30])
    p = np.ones(n, dtype=bool)
    p[80:110] = False
    p[[7, 200, 201, 250]] = False
    T = ag.covariance_tensor_gapped(m, p, dt, overlapping=overlapping)
    Tb = ag.covariance_bruteforce_gapped(m, p, dt, overlapping=overlapping)
    assert _err(T, Tb) < 1e-9


def test_no_gaps_equals_gapfree_tensor():
    n, dt = 3000, 0.01
    m = np.array([1, 2, 3, 8, 16, 64, 100, 256, 1024, 1499])
    p = np.ones(n, dtype=bool)
    T = ag.covariance_tensor_gapped(m, p, dt)
    Tb = al.covariance_bruteforce(m, n, dt)
    assert _err(T, Tb) < 1e-8
    assert _err(T, al.covariance_tensor(m, n, dt)) < 1e-7   # the gap-free tensor is ~1e-8
    mn = m[m <= 256]
    Tn = ag.covariance_tensor_gapped(mn, p, dt, overlapping=False)
    assert _err(Tn, al.covariance_bruteforce(mn, n, dt, overlapping=False)) < 1e-9
    # avar_likelihood's own non-overlapping flicker quadrature is ~2e-6 off the brute force here
    assert _err(Tn, al.covariance_tensor_nonoverlapping(mn, n, dt)) < 1e-5


def test_bin_rule_matches_every_lag():
    # the Chebyshev bin rule (exact for degree 7 per bin) against C at every lag with the
    # exact FFT pair counts: one long gap and many short ones
    rng = np.random.default_rng(3)
    n, dt = 8000, 0.1
    p = np.ones(n, dtype=bool)
    p[2000:2600] = False
    p[rng.choice(n, 6, replace=False)] = False
    m = np.array([1, 3, 8, 32, 128, 400])
    T = ag.covariance_tensor_gapped(m, p, dt)
    Te = ag.covariance_tensor_gapped(m, p, dt, quadrature=False)
    assert _err(T, Te) < 1e-9


def test_pair_counts_and_runs():
    rng = np.random.default_rng(0)
    y = rng.standard_normal(2000)
    y[300:420] = np.nan
    y[[5, 999, 1500, 1501]] = np.nan
    for overlapping in (True, False):
        av = nf.allan_variance(y, 0.5, overlapping=overlapping)
        p = ag.present_mask(av.runs, av.n_samples)
        np.testing.assert_array_equal(p, ~np.isnan(y))
        counts = [ag.window_mask(p, int(k), overlapping=overlapping).sum() for k in av.m]
        np.testing.assert_array_equal(counts, av.n_terms)
    assert av.select(tau_min=1.0).runs is av.runs
    av2 = nf.allan_variance(np.stack([y, rng.standard_normal(2000)], axis=1), 0.5)
    assert av2.channel(1).runs is None
    np.testing.assert_array_equal(av2.channel(0).runs, av.runs)
    assert nf.allan_variance(y[6:290], 0.5).runs is None
    vi, vj = rng.uniform(size=50) < 0.7, rng.uniform(size=40) < 0.6
    lags, w = ag.pair_counts(vi, vj)
    ref = [sum(vi[k] and vj[k + L] for k in range(50) if 0 <= k + L < 40) for L in lags]
    np.testing.assert_array_equal(w, ref)


def test_likelihood_from_gapped_av_uses_mask():
    rng = np.random.default_rng(1)
    y = nf.simulate(nf.NoiseParams(N=1.0, B=0.3), 4000, 0.1, seed=rng)
    y[1000:1300] = np.nan
    av = nf.allan_variance(y, 0.1)
    lik = al.AvarLikelihood.from_av(av, names="NB")
    T = ag.covariance_tensor_gapped(av.m, ~np.isnan(y), 0.1)
    np.testing.assert_array_equal(lik.T, T)
    gapfree = al.AvarLikelihood.from_av(dataclasses.replace(av, runs=None))
    assert not np.allclose(gapfree.T, T)
    assert np.isfinite(lik.log_likelihood_params(nf.NoiseParams(N=1.0, B=0.3)))


@pytest.mark.parametrize("gaps, seed", [("long", 21), ("short", 22)])
def test_gapped_covariance_matches_monte_carlo(gaps, seed):
    # reps records with the same gap mask; sample covariance of their AVAR at octave taus
    # against the gapped tensor, 5 SE for the largest entry (as the gap-free test)
    params = nf.NoiseParams(Q=0.05, N=1.0, B=0.5, K=0.05, R=0.002)
    n, reps, dt = 1024, 2000, 0.1
    rng = np.random.default_rng(seed)
    p = np.ones(n, dtype=bool)
    if gaps == "long":
        p[400:560] = False
    else:
        for s in rng.choice(n - 3, 12, replace=False):
            p[s:s + 3] = False
    y = nf.simulate(params, n, dt, seed=seed, channels=reps)
    y[~p] = np.nan
    av = nf.allan_variance(y, dt, alpha=0)
    A = np.asarray(av.avar)
    lik = al.AvarLikelihood.build(av.tau, n, dt, mask=p)
    mu, V = (a[0] for a in lik.moments(_theta(params)))
    se_mean = np.sqrt(np.diag(V) / reps)
    assert np.all(np.abs(A.mean(axis=1) - mu) < 5 * se_mean)
    C = np.cov(A)
    se = np.sqrt((np.outer(np.diag(V), np.diag(V)) + V**2) / reps)
    z = (C - V) / se
    assert np.abs(z).max() < 5.0, np.abs(z).max()
    # the gap-free formula for the same span is measurably wrong here
    V0 = al.AvarLikelihood.build(av.tau, n, dt).moments(_theta(params))[1][0]
    assert np.abs((np.diag(C) - np.diag(V0)) / np.diag(se)).max() > 5.0


@pytest.mark.slow
def test_posterior_coverage_with_gaps():
    # a small fixed-seed calibration: truths drawn from the prior (matched, as in
    # benchmarks/calibration_avar.py), one long gap or many short ones, 1-20% missing;
    # the 90% intervals must cover about 90% (benchmarks/calibration_gaps.py has the study)
    dt, n = 0.01, 20000
    bounds = {"N": (1e-3, 1e-2), "B": (3e-4, 3e-3), "K": (1e-5, 1e-4)}
    prior = priors.LogUniformPrior(bounds)
    covered, total = 0, 0
    for d in range(12):
        rng = np.random.default_rng([7, d])
        truth = nf.NoiseParams(**{k: 10 ** rng.uniform(*np.log10(b)) for k, b in bounds.items()})
        y = nf.simulate(truth, n, dt, seed=rng)
        frac = rng.uniform(0.01, 0.2)
        if d % 2 == 0:
            L = int(frac * n)
            s = int(rng.integers(0, n - L))
            y[s:s + L] = np.nan
        else:
            for s in rng.integers(0, n, int(frac * n / 10)):
                y[s:s + rng.geometric(0.1)] = np.nan
        av = nf.allan_variance(y, dt)
        assert av.missing > 0
        post = nf.avar_posterior(av, components="NBK", prior=prior, seed=d)
        for k, (lo, hi) in ((k, v) for k, v in post.interval(0.9).items() if v is not None):
            covered += lo <= getattr(truth, k) <= hi
            total += 1
    assert total == 36
    assert 0.75 <= covered / total <= 1.0, covered / total
