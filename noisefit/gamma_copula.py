"""The gamma-copula density of an AVAR curve, given its exact mean and covariance.

The likelihood of an empirical AVAR curve (issue 4) is a Gaussian copula of gamma marginals:
marginal i is gamma with the exact mean ``mu_i`` and variance ``V_ii``, and the normal scores
``z_i = Phi^-1(F_i(avar_i))`` are jointly N(0, R) with R the exact correlation matrix of V:

    log L = log N(z; 0, R) + sum_i z_i^2 / 2 + sum_i log gamma_pdf(avar_i; mu_i, V_ii).

``z_i`` uses ``ndtri(gammainc)`` in the lower tail and ``-ndtri(gammaincc)`` in the upper one
(the incomplete gammas with fixed iteration counts, Numerical Recipes 6.2); for shape > 50 the
Barndorff-Nielsen r* normal score of the gamma (a saddlepoint approximation, |z error| < 3e-5
there) replaces the incomplete gamma, which is slow for large shapes in JAX. :func:`copula_loglik`
is JAX (float64, traceable; a non-finite value becomes -inf); :func:`marginal_cdf` and
:func:`replicate` are the NumPy/SciPy side (predictive checks and draws). The mean and
covariance come from :mod:`noisefit.avar_likelihood` (the five terms) or
:mod:`noisefit.avar_model` (extra terms).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import scipy.special
import scipy.stats

__all__ = ["SHAPE_EXACT", "copula_loglik", "marginal_cdf", "replicate"]

SHAPE_EXACT = 50.0    # gamma shapes up to this use the incomplete gamma, above it r*
_SERIES_TERMS = 80   # enough for a <= 50, x < a + 1 (terms fall like exp(-n^2 / 2a))
_CF_TERMS = 40      # modified Lentz continued fraction, x >= a + 1, a <= 50
_TAIL_MIN = 1e-290  # the smaller tail below this (|z| > 36) takes r* (:func:`_zscore`)


def _zscore_rstar(k, x):
    """Normal score Phi^-1(P(k, x)) of a unit-scale gamma(k) variate x by Barndorff-Nielsen's
    r* = w + log(u/w)/w (saddlepoint: w the signed root deviance, u = (x - k)/sqrt(k)), with
    a Taylor series for |x/k - 1| < 1e-2 where w and u vanish."""
    eps = x / k - 1.0
    small = jnp.abs(eps) < 1e-2
    e_l = jnp.where(small, 0.1, eps)
    w = jnp.sign(e_l) * jnp.sqrt(2.0 * k * (e_l - jnp.log1p(e_l)))
    r_large = w + jnp.log(jnp.sqrt(k) * e_l / w) / w
    e = jnp.where(small, eps, 0.0)
    g2 = 1 - 2 * e / 3 + e**2 / 2 - 2 * e**3 / 5 + e**4 / 3 - 2 * e**5 / 7 + e**6 / 4
    g = jnp.sqrt(g2)
    lng_over_e = -1 / 3 + 5 * e / 36 - 23 * e**2 / 270 + 11 * e**3 / 180
    r_small = jnp.sqrt(k) * e * g - lng_over_e / (jnp.sqrt(k) * g)
    return jnp.where(small, r_small, r_large)


def _gamma_pq(a, x):
    """Regularised incomplete gammas (P, Q) for a <= SHAPE_EXACT with fixed iteration counts
    (Numerical Recipes 6.2: the series for x < a + 1, the continued fraction otherwise; the
    other one as 1 minus it, so the smaller tail is always the accurate one). JAX's own
    gammainc runs a data-dependent loop that costs ~1 ms per ensemble here."""
    lead = -x + a * jnp.log(x) - jax.scipy.special.gammaln(a)
    use_series = x < a + 1.0

    def series_body(i, carry):
        term, total = carry
        term = term * x / (a + i)
        return term, total + term

    t0 = 1.0 / a
    _, ssum = jax.lax.fori_loop(1, _SERIES_TERMS, series_body, (t0, t0), unroll=4)
    p_series = jnp.exp(lead) * ssum
    tiny = 1e-300
    b0 = x + 1.0 - a
    d0 = 1.0 / jnp.where(jnp.abs(b0) < tiny, tiny, b0)

    def cf_body(i, carry):
        b, c, d, h = carry
        an = -i * (i - a)
        b = b + 2.0
        d = an * d + b
        d = jnp.where(jnp.abs(d) < tiny, tiny, d)
        c = b + an / c
        c = jnp.where(jnp.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        return b, c, d, h * d * c

    _, _, _, h = jax.lax.fori_loop(1, _CF_TERMS, cf_body, (b0, jnp.full_like(x, 1.0 / tiny), d0, d0),
                                  unroll=4)
    q_cf = jnp.exp(lead) * h
    p = jnp.where(use_series, p_series, 1.0 - q_cf)
    q = jnp.where(use_series, 1.0 - p_series, q_cf)
    return p, q


def _zscore(k, x, ex_idx):
    """Phi^-1 of the gamma(k, 1) cdf at x: r* everywhere, replaced by the exact incomplete
    gamma (ndtri(P) in the lower tail, -ndtri(Q) in the upper) where k <= SHAPE_EXACT among
    the columns `ex_idx` (the taus whose shape can be that small; chosen once per dataset)."""
    exact_all = k <= SHAPE_EXACT
    kr = jnp.where(exact_all, 1e3, k)
    xr = jnp.where(exact_all, 1e3, x)
    z = _zscore_rstar(kr, xr)
    if ex_idx.shape[0] == 0:
        return z
    ks, xs = k[ex_idx], x[ex_idx]
    exact = ks <= SHAPE_EXACT
    ka, xa = jnp.where(exact, ks, 1.0), jnp.where(exact, xs, 1.0)
    p, q = _gamma_pq(ka, xa)
    # beyond ~37 sd the smaller tail underflows (ndtri(0) is infinite): r* there, which is
    # finite at every x > 0 (a model far below the data gets a very low, finite log L, so the
    # sampler's start can climb out; without it the start failed on a strongly misspecified
    # clock). Both tails are kept away from 0 inside ndtri so that its gradient stays finite.
    ok = jnp.minimum(p, q) > _TAIL_MIN
    p, q = jnp.where(ok, p, 0.5), jnp.where(ok, q, 0.5)
    z_exact = jnp.where(p < 0.5, jax.scipy.special.ndtri(p), -jax.scipy.special.ndtri(q))
    z_exact = jnp.where(ok, z_exact, _zscore_rstar(ka, xa))
    return z.at[ex_idx].set(jnp.where(exact, z_exact, z[ex_idx]))


def copula_loglik(mu, V, avar, ex_idx):
    """log L of the observed AVAR `avar` (n,) (u^2) under gamma marginals of mean `mu` (n,)
    (u^2) and variance ``diag(V)``, joined by the Gaussian copula of the correlation of the
    covariance `V` (n, n) (u^4; module docstring). `ex_idx` (int array): the taus where the
    exact incomplete gamma may be needed (shape <= SHAPE_EXACT). JAX, traceable; -inf where
    the value is not finite."""
    var = jnp.diagonal(V)
    sd = jnp.sqrt(var)
    R = V / (sd[:, None] * sd[None, :])
    k = mu * mu / var
    scale = var / mu
    xs = avar / scale
    log_pdf = ((k - 1.0) * jnp.log(avar) - xs - jax.scipy.special.gammaln(k)
               - k * jnp.log(scale))
    z = _zscore(k, xs, ex_idx)
    L = jnp.linalg.cholesky(R)
    y = jax.scipy.linalg.solve_triangular(L, z, lower=True)
    log_copula = -0.5 * jnp.dot(y, y) - jnp.sum(jnp.log(jnp.diagonal(L))) + 0.5 * jnp.dot(z, z)
    total = log_copula + jnp.sum(log_pdf)
    return jnp.where(jnp.isfinite(total), total, -jnp.inf)


def marginal_cdf(mu, V, obs) -> np.ndarray:
    """(S, n) gamma-marginal cdf ``P(avar_i <= obs_i)`` for means `mu` (S, n) (u^2) and
    covariances `V` (S, n, n) (u^4) of S parameter values; `obs` (n,) u^2. NumPy."""
    var = np.diagonal(V, axis1=1, axis2=2)
    k = mu * mu / var
    return scipy.special.gammainc(k, np.asarray(obs)[None, :] * mu / var)


def replicate(mu, V, rng) -> np.ndarray:
    """(S, n) replicated AVAR curves (u^2): one draw of the gamma copula (module docstring)
    per row of the means `mu` (S, n) and covariances `V` (S, n, n), from the NumPy Generator
    `rng` (a 1e-12 ridge keeps the correlation's Cholesky factor defined)."""
    var = np.diagonal(V, axis1=1, axis2=2)
    sd = np.sqrt(var)
    R = V / (sd[:, :, None] * sd[:, None, :])
    R = R + 1e-12 * np.eye(R.shape[1])[None]
    L = np.linalg.cholesky(R)
    z = np.einsum("sij,sj->si", L, rng.standard_normal(mu.shape))
    k = mu * mu / var
    scale = var / mu
    lower = scipy.stats.gamma.ppf(scipy.special.ndtr(z), k)
    upper = scipy.stats.gamma.isf(scipy.special.ndtr(-z), k)
    return np.where(z < 0, lower, upper) * scale
