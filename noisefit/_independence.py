"""The independence Metropolis-Hastings move, for emcee, with a mixture-of-t proposal.

Each walker proposes ``x' ~ q``, independently of where it is, and accepts it with
probability ``min(1, pi(x') q(x) / (pi(x) q(x')))`` (Tierney 1994, "Markov chains for
exploring posterior distributions", Ann. Statist. 22, 1701, sec. 2.3.3). The chain keeps its
target for any proposal whose support covers it (a t has full support). How fast it mixes
depends only on how well q matches pi: with acceptance rate a the integrated
autocorrelation time is about ``(2 - a) / a`` steps, against 20-60 for differential
evolution on the same posteriors. That is what makes a likelihood of 10^5-10^6 samples
affordable (:mod:`noisefit.kalman`).

q is a mixture of multivariate t's (nu = 5: heavy tails keep the importance ratio pi / q
bounded where the posterior's tails are wider than a Gaussian's). :func:`fit_mixture` fits
its components to draws by EM for a Gaussian mixture (Dempster, Laird & Rubin 1977), each
covariance floored at a small share of the draws' own, so that a skewed or one-sided
posterior (a term pressed against its prior's knee) is covered by several components. The
driver (:func:`noisefit.sampler.sample`, ``proposal="independence"``) refits q to pilot
runs and mixes this move with DE moves.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from emcee.moves import MHMove

__all__ = ["IndependenceMove", "Mixture", "fit_mixture", "log_q", "with_defensive",
           "with_components", "floor_components"]

DF = 5.0
_FLOOR = 0.02       # each component's covariance >= this share of the draws' covariance
_EM_STEPS = 50


class Mixture(NamedTuple):
    """``weights`` (k,), ``means`` (k, d), ``chols`` (k, d, d) lower Cholesky factors of the
    components' scale matrices (log10 parameter space)."""

    weights: np.ndarray
    means: np.ndarray
    chols: np.ndarray

    @classmethod
    def single(cls, mean, cov) -> Mixture:
        mean = np.asarray(mean, dtype=np.float64).reshape(1, -1)
        return cls(np.ones(1), mean, np.linalg.cholesky(np.asarray(cov, dtype=np.float64))[None])


def _log_t(x, mean, chol, df) -> np.ndarray:
    """Log density of the multivariate t_df(mean, chol chol') at rows `x` (n, d), normalised."""
    from scipy.linalg import solve_triangular
    from scipy.special import gammaln

    d = mean.size
    r = solve_triangular(chol, (x - mean).T, lower=True)
    logdet = np.sum(np.log(np.diag(chol)))
    return (gammaln(0.5 * (df + d)) - gammaln(0.5 * df) - 0.5 * d * np.log(df * np.pi) - logdet
            - 0.5 * (df + d) * np.log1p(np.sum(r * r, axis=0) / df))


def log_q(mix: Mixture, x, df: float = DF) -> np.ndarray:
    """Log density of the mixture of t's at rows `x` (n, d)."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    parts = [np.log(w) + _log_t(x, m, c, df) for w, m, c in zip(*mix)]
    return np.logaddexp.reduce(np.stack(parts), axis=0)


def _gauss_logpdf(x, mean, cov) -> np.ndarray:
    from scipy.stats import multivariate_normal

    return multivariate_normal(mean, cov, allow_singular=True).logpdf(x).reshape(-1)


def _weighted_cov(x, w) -> np.ndarray:
    mean = w @ x
    dx = x - mean
    return (w[:, None] * dx).T @ dx


def fit_mixture(x, k: int, rng, weights=None) -> Mixture:
    """A k-component mixture fitted to draws `x` (n, d) with importance `weights` (n,)
    (default equal) by Gaussian EM, started from k draws picked by weight; covariances
    floored at ``_FLOOR`` times the draws' covariance; k is cut to the effective sample size
    ``1 / sum w^2`` over ``4 d + 4``."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    n, d = x.shape
    w = np.full(n, 1.0 / n) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    full = np.atleast_2d(_weighted_cov(x, w))
    k = max(1, min(int(k), int(1.0 / np.sum(w * w)) // (4 * d + 4)))
    if k == 1:
        return Mixture(np.ones(1), (w @ x)[None], np.linalg.cholesky(full)[None])
    means = x[rng.choice(n, size=k, replace=False, p=w)]
    covs = np.repeat(full[None] / k, k, axis=0)
    pk = np.full(k, 1.0 / k)
    for _ in range(_EM_STEPS):
        logr = np.stack([np.log(p) + _gauss_logpdf(x, m, c) for p, m, c in zip(pk, means, covs)],
                        axis=1)
        r = w[:, None] * np.exp(logr - np.logaddexp.reduce(logr, axis=1, keepdims=True))
        nk = r.sum(axis=0) + 1e-300
        pk = nk / nk.sum()
        means = (r.T @ x) / nk[:, None]
        for j in range(k):
            dx = x - means[j]
            covs[j] = (r[:, j, None] * dx).T @ dx / nk[j] + _FLOOR * full
    return Mixture(pk, means, np.linalg.cholesky(covs))


def with_defensive(mix: Mixture, x, share: float, inflate: float) -> Mixture:
    """`mix` with one more component of weight `share`: the mean and `inflate` times the
    covariance of draws `x`, so that q is never much lighter than the posterior in its
    tails (defensive mixtures, Hesterberg 1995, Technometrics 37, 185)."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    cov = inflate * np.atleast_2d(np.cov(x, rowvar=False))
    return with_components(mix, x.mean(axis=0)[None], cov[None], share)


def with_components(mix: Mixture, means, covs, share: float) -> Mixture:
    """`mix` (weight ``1 - share``) with the components `means` (k, d), `covs` (k, d, d)
    added, sharing `share` equally."""
    means = np.atleast_2d(np.asarray(means, dtype=np.float64))
    k = means.shape[0]
    if k == 0:
        return mix
    return Mixture(np.concatenate([(1.0 - share) * mix.weights, np.full(k, share / k)]),
                   np.vstack([mix.means, means]),
                   np.concatenate([mix.chols, np.linalg.cholesky(np.asarray(covs))]))


def floor_components(values, x_map, cov, prior, drop: float):
    """Proposal components toward the floor of each term whose posterior may reach it (a
    term the data may not need): for parameter j with floor f_j (the log10 knee of its
    prior, else its lower bound), if the log posterior (`values`: rows -> log posterior) at
    the mode with x_j = f_j is less than `drop` below the mode's, a t centred half-way from
    the mode to f_j in x_j, with sd half that distance in x_j and the Laplace covariance
    `cov` in the others (log10 parameters). Such posteriors
    are a peak and a low plateau down to the floor (where the term is absent); the pilot
    draws rarely visit the plateau, and an independence proposal must cover it."""
    lb = prior.log10_bounds
    floor = np.array([np.log10(prior.knee[n]) if n in prior.knee else lo
                      for n, (lo, _) in zip(prior.names, lb)])
    floor = np.clip(floor, lb[:, 0] + 1e-3, lb[:, 1])
    d = x_map.size
    pts = np.repeat(x_map[None], d + 1, axis=0)
    pts[1 + np.arange(d), np.arange(d)] = floor
    lp = values(pts)
    means, covs = [], []
    for j in range(d):
        gap = x_map[j] - floor[j]
        if gap > 0 and np.isfinite(lp[0]) and lp[0] - lp[1 + j] < drop:
            m, c = x_map.copy(), cov.copy()
            m[j] = floor[j] + 0.5 * gap
            c[j, :] = c[:, j] = 0.0
            c[j, j] = (0.5 * gap) ** 2
            means.append(m)
            covs.append(c)
    return np.array(means).reshape(-1, d), np.array(covs).reshape(-1, d, d)


class IndependenceMove(MHMove):
    """Independence MH with proposal a mixture of t_df's (:class:`Mixture`)."""

    def __init__(self, mixture: Mixture, df: float = DF):
        self.mixture = mixture
        self.df = float(df)
        super().__init__(self._propose, ndim=mixture.means.shape[1])

    def _propose(self, coords, random):
        w, d = coords.shape
        mix = self.mixture
        comp = np.minimum(np.searchsorted(np.cumsum(mix.weights), random.rand(w)),
                          mix.weights.size - 1)
        z = np.einsum("wij,wj->wi", mix.chols[comp], random.randn(w, d))
        q = mix.means[comp] + z / np.sqrt(random.chisquare(self.df, w) / self.df)[:, None]
        return q, log_q(mix, coords, self.df) - log_q(mix, q, self.df)
