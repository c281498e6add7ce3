"""The exact AVAR covariance tensor and the gamma-copula likelihood (noisefit.avar_likelihood).

Oracles: the brute-force double sum over every lag (the definition), Monte Carlo covariances
of simulated AVAR estimates (tolerance from the Monte Carlo standard error), scipy's
incomplete gamma and normal quantile, and theory.avar for the mean.
"""

import numpy as np
import pytest
import scipy.special
import scipy.stats

import noisefit as nf
from noisefit import avar_lagcov, gamma_copula
from noisefit import avar_likelihood as al
from noisefit.params import NAMES


def _theta(p):
    return np.array([[getattr(p, n) for n in NAMES]], dtype=float)


def test_tensor_matches_bruteforce_sum():
    # The fast tensor (exact sums near the breakpoints, Gauss-Legendre + Euler-Maclaurin
    # elsewhere, multipole tail for flicker) against the literal sum over all lags. Both are
    # exact in exact arithmetic; 1e-6 of the diagonal scale leaves room for rounding in the
    # brute force's cancellation (measured agreement ~1e-8).
    n, dt = 3000, 0.01
    m = np.array([1, 2, 3, 8, 16, 64, 100, 256, 1024, 1499])
    T = al.covariance_tensor(m, n, dt)
    Tb = al.covariance_bruteforce(m, n, dt)
    for c in range(5):
        for d in range(5):
            scale = np.sqrt(np.abs(np.outer(np.diag(Tb[:, :, c, c]), np.diag(Tb[:, :, d, d]))))
            if c == 4 or d == 4:  # the ramp cross terms have no diagonal of their own
                scale = np.full_like(scale, np.abs(Tb[:, :, c, d]).max() + 1e-300)
            err = np.abs(T[:, :, c, d] - Tb[:, :, c, d]) / np.where(scale > 0, scale, 1.0)
            assert err.max() < 1e-6, (NAMES[c], NAMES[d], err.max())


def test_tensor_diagonal_mean_matches_theory():
    # C_ii(0) / (2 m^2) is the expected AVAR: the flicker generalised covariance must give
    # theory's exact discrete curve (closed form, 1e-15) and not only the asymptote.
    dt = 0.5
    m = 2 ** np.arange(0, 14)
    for c in ("N", "B", "K"):
        lag = np.zeros(1)
        vals = np.array([avar_lagcov._c_smooth(lag, int(k), int(k), dt)[al.C_IDX[c], 0] / (2.0 * k * k)
                         for k in m])
        unit = al.unit_curves(m * dt, dt)[:, NAMES.index(c)]
        np.testing.assert_allclose(vals, unit, rtol=1e-9)


@pytest.mark.parametrize("params, n, reps, seed", [
    (nf.NoiseParams(N=1.0), 2048, 2000, 11),
    (nf.NoiseParams(Q=0.05, N=1.0, B=0.5, K=0.05, R=0.002), 1024, 2000, 12),
])
def test_covariance_matches_monte_carlo(params, n, reps, seed):
    # `reps` independent records; the sample covariance of their AVAR at octave taus against
    # the exact covariance. Standard error of a sample covariance of (near-)Gaussian pairs:
    # sqrt((V_ii V_jj + V_ij^2) / reps); the AVAR is skewed (heavier tails), so allow 5 SE
    # for the largest of the ~60 entries (|z| max measured 1.8-2.7 with these seeds).
    dt = 0.1
    y = nf.simulate(params, n, dt, seed=seed, channels=reps)
    av = nf.allan_variance(y, dt, alpha=0)
    A = np.asarray(av.avar)
    lik = al.AvarLikelihood.build(av.tau, n, dt)
    mu, V = (a[0] for a in lik.moments(_theta(params)))
    se_mean = np.sqrt(np.diag(V) / reps)
    assert np.all(np.abs(A.mean(axis=1) - mu) < 5 * se_mean)
    np.testing.assert_allclose(mu, np.asarray(nf.theory.avar(params, av.tau, dt=dt)), rtol=1e-12)
    C = np.cov(A)
    se = np.sqrt((np.outer(np.diag(V), np.diag(V)) + V**2) / reps)
    z = (C - V) / se
    assert np.abs(z).max() < 5.0, np.abs(z).max()


def test_gamma_scores_match_scipy():
    # exact branch (shape <= 50): fixed-iteration series / continued fraction against
    # scipy.special.gammainc (relative 1e-12); r* branch (shape > 50) against
    # ndtri(gammainc) to the documented 3e-5 in z.
    import jax.numpy as jnp

    k = np.repeat([0.5, 1.0, 3.0, 12.0, 49.0], 7)
    q = np.tile([1e-8, 1e-3, 0.1, 0.5, 0.9, 1 - 1e-3, 1 - 1e-8], 5)
    x = scipy.stats.gamma.ppf(q, k)
    p, qq = (np.asarray(v) for v in gamma_copula._gamma_pq(jnp.asarray(k), jnp.asarray(x)))
    np.testing.assert_allclose(p, scipy.special.gammainc(k, x), rtol=1e-12)
    np.testing.assert_allclose(qq, scipy.special.gammaincc(k, x), rtol=1e-12)
    for shape in (51.0, 300.0, 1e4, 1e6):
        xs = scipy.stats.gamma.ppf([1e-6, 0.01, 0.3, 0.5, 0.8, 0.999], shape)
        ref = scipy.stats.norm.ppf(scipy.stats.gamma.cdf(xs, shape))
        z = np.asarray(gamma_copula._zscore_rstar(jnp.full(xs.shape, shape), jnp.asarray(xs)))
        np.testing.assert_allclose(z, ref, atol=3e-5)



def test_gamma_scores_in_the_far_tail_are_finite():
    # beyond ~37 sd the smaller incomplete gamma underflows and ndtri(0) is infinite; the
    # score takes r* there. Oracle: mpmath at 60 digits, z solving erfc(z/sqrt 2)/2 = tail.
    # r*'s relative error in z there is largest at the smallest shape (5e-5 at k = 0.5,
    # x = 3000 k; it falls like 1/k), so 1e-4 bounds it at every shape of an AVAR curve
    # (edf >= 1). The gradient must stay finite too (the maximiser differentiates it).
    import jax
    import jax.numpy as jnp
    import mpmath as mp

    mp.mp.dps = 60

    def z_ref(k, x):
        tail = mp.gammainc(k, x, mp.inf, regularized=True)
        return float(mp.findroot(lambda z: mp.log(mp.erfc(z / mp.sqrt(2)) / 2) - mp.log(tail),
                                 10))

    k = np.array([0.5, 1.0, 2.0, 5.0, 20.0, 50.0])
    x = 3000.0 * k
    assert np.all(scipy.special.gammaincc(k, x) == 0.0)   # the exact branch underflows here
    idx = jnp.arange(k.size)
    z = np.asarray(gamma_copula._zscore(jnp.asarray(k), jnp.asarray(x), idx))
    np.testing.assert_allclose(z, [z_ref(a, b) for a, b in zip(k, x)], rtol=1e-4)
    g = jax.grad(lambda xx: jnp.sum(gamma_copula._zscore(jnp.asarray(k), xx, idx)))(
        jnp.asarray(x))
    assert np.all(np.isfinite(np.asarray(g)))

def _sim_lik(params, n=2**14, dt=0.01, seed=3, names=NAMES):
    y = nf.simulate(params, n, dt, seed=seed)
    av = nf.allan_variance(y, dt)
    return av, al.AvarLikelihood.from_av(av, names=names)


def test_likelihood_matches_numpy_debug_and_peaks_near_truth():
    truth = nf.NoiseParams(N=0.01, K=1e-4)
    av, lik = _sim_lik(truth, n=2**16, names="NK")
    x0 = np.log10([truth.N, truth.K])
    dbg = lik.debug(x0)
    assert dbg["reason"] == "finite"
    # JAX (r* above shape 50) against SciPy's exact incomplete gamma: z errors < 3e-5 times
    # |(R^-1 - I) z| ~ O(10) -> 1e-3 in log L
    assert abs(dbg["log_likelihood"] - dbg["jax_log_likelihood"]) < 1e-3
    # N is pinned to ~0.3% by 65536 samples: moving it 3% must cost many log-units
    assert lik.log_likelihood(x0) > lik.log_likelihood(x0 + [np.log10(1.03), 0]) + 10


def test_no_nan_on_a_grid_of_extreme_parameters():
    av, lik = _sim_lik(nf.NoiseParams(Q=1e-4, N=0.01, B=1e-3, K=1e-4, R=1e-6))
    axes = [np.array([-40.0, -12.0, -6.0, -2.0, 3.0, 30.0])] * 5
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 5)
    out = lik.log_likelihood(grid)
    assert out.shape == (grid.shape[0],)
    assert not np.any(np.isnan(out))
    assert np.all(np.isfinite(out) | (out == -np.inf))
    bad = grid[np.flatnonzero(out == -np.inf)[0]] if np.any(out == -np.inf) else grid[0]
    assert isinstance(lik.debug(bad)["reason"], str)


def test_jit_compiles_once_per_shape(count_compiles):
    # emcee calls the likelihood ~10^4 times: a retrace per call would be a silent 100x
    # slowdown (blackjax's test_compilation). Two datasets of the same shape share one trace.
    p = nf.NoiseParams(N=0.01, K=1e-4)
    av1, lik1 = _sim_lik(p, seed=1, names="NK")
    av2, lik2 = _sim_lik(p, seed=2, names="NK")
    x = np.log10([[0.01, 1e-4]] * 8) + 0.01
    lik1.log_likelihood(x)
    with count_compiles() as compiled:
        for _ in range(5):
            lik1.log_likelihood(x)
            lik2.log_likelihood(x + 0.001)
    assert [r.getMessage() for r in compiled if "_loglik_batch" in r.getMessage()] == []


def test_replicate_has_the_model_moments():
    # replicated AVAR draws (gamma-copula) against the exact mean and variance: 4000 draws,
    # mean within 5 SE, variance within 15% (SE of a variance of skewed draws ~ 5%).
    p = nf.NoiseParams(N=0.01, B=1e-3, K=1e-4)
    _, lik = _sim_lik(p, n=4096)
    th = np.repeat(_theta(p), 4000, axis=0)
    rep = lik.replicate(th, seed=5)
    mu, V = (a[0] for a in lik.moments(_theta(p)))
    assert np.all(np.abs(rep.mean(0) - mu) < 5 * np.sqrt(np.diag(V) / 4000))
    np.testing.assert_allclose(rep.var(0), np.diag(V), rtol=0.15)
    # correlation of adjacent octaves reproduced (design.md: 0.4-0.85)
    r_model = V[3, 4] / np.sqrt(V[3, 3] * V[4, 4])
    r_rep = np.corrcoef(rep[:, 3], rep[:, 4])[0, 1]
    assert abs(r_model - r_rep) < 0.06  # SE of a correlation ~ (1 - r^2)/sqrt(4000) = 0.01


def test_bad_input_raises_before_tracing():
    with pytest.raises(ValueError, match="multiples of dt"):
        al.AvarLikelihood.build([0.015], 1000, 0.01)
    with pytest.raises(ValueError, match="not noise parameters"):
        al.AvarLikelihood.build([0.01], 1000, 0.01, names=("N", "X"))
    with pytest.raises(ValueError, match="1 <= m"):
        al.covariance_tensor([600], 1000, 0.01)
    y = nf.simulate(nf.NoiseParams(N=0.01), 4096, 0.01, seed=0, channels=2)
    with pytest.raises(ValueError, match="channel"):
        al.AvarLikelihood.from_av(nf.allan_variance(y, 0.01))


@pytest.mark.parametrize("params, seed", [
    (nf.NoiseParams(N=1.0, B=0.5, K=0.05), 21),   # B and K share the long taus
    (nf.NoiseParams(N=1.0, B=1.0), 22),           # flicker-dominated long end (tail sums)
])
def test_efficient_estimator_spread_matches_fisher(params, seed):
    # What sets the posterior width is V in the directions J = d mu / d log10(theta), not
    # entry by entry: the generalised least-squares step from the truth,
    # e = (J' V^-1 J)^-1 J' V^-1 (avar - mu), has covariance exactly (J' V^-1 J)^-1 when
    # Cov(avar) = V. Monte Carlo over `reps` records of n = 4096 (octave taus up to
    # m = 1024, i.e. a record only 4 tau long at the end, where flicker's tail and the
    # few degrees of freedom matter): the variance ratio per parameter has standard error
    # ~sqrt(2/reps) = 0.035 for Gaussian e (heavier tails at the long taus: up to ~0.05);
    # 0.2 is 4-6 of those. Measured ratios: 0.93-1.10 with these seeds (and seeds 5, 6).
    n, dt, reps = 4096, 0.05, 1600
    y = nf.simulate(params, n, dt, seed=seed, channels=reps)
    av = nf.allan_variance(y, dt, alpha=0)
    names = [c for c in NAMES if getattr(params, c) > 0]
    lik = al.AvarLikelihood.build(av.tau, n, dt)
    th = _theta(params)
    mu, V = (a[0] for a in lik.moments(th))
    J = np.stack([lik.U[:, NAMES.index(c)] * 2 * th[0, NAMES.index(c)] ** 2 * np.log(10)
                  for c in names], axis=1)
    Vi = np.linalg.inv(V)
    crb = np.linalg.inv(J.T @ Vi @ J)
    e = (np.asarray(av.avar).T - mu) @ Vi @ J @ crb
    ratio = e.var(axis=0) / np.diag(crb)
    assert np.all(np.abs(ratio - 1.0) < 0.2), dict(zip(names, ratio))
