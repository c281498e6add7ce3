"""Predictive checks of a fitted model against the empirical AVAR (the ``predictive`` of a result).

* :class:`AvarPredictive`, for posteriors (both paths): posterior draws of the model, and the
  exact distribution of the AVAR estimator given each draw (the gamma copula of
  :mod:`noisefit.avar_likelihood`: gamma marginals with the exact variance, a Gaussian copula
  on the exact correlation between taus).
* :class:`EdfPredictive`, for a point estimate (lsq_fit): the chi-square law of each AVAR
  estimate at the fitted model, ``avar_hat ~ AVAR chi2_edf / edf`` with Greenhall and Riley's
  edf (NIST SP 1065 sec. 5.3), one tau at a time.

``check()`` gives per observed tau the two-sided p-value of the observed AVAR and flags
``misfit`` where it is below ``MISFIT_P = 0.01``: the model does not explain the curve there
(a sensor filter at the shortest taus, a sinusoid, a term missing).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.special
import scipy.stats

from noisefit.params import NAMES, NoiseParams
from noisefit.results import MISFIT_P, PredictiveAVAR
from noisefit.validation import as_generator, check_level

__all__ = ["AvarPredictive", "EdfPredictive"]


def in_tau_range(tau, tau_range):
    """Mask of the taus (s) inside ``tau_range`` = (tau_min, tau_max) (all if None), to 1e-9."""
    if tau_range is None:
        return np.ones(tau.shape, bool)
    return (tau >= tau_range[0] * (1 - 1e-9)) & (tau <= tau_range[1] * (1 + 1e-9))


def check_frame(tau, obs, lo, hi, p_lower, used):
    """The table of a predictive ``check()``: per tau the observed AVAR, the 5-95% band, the
    lower-tail probability, its two-sided p-value, ``misfit`` (p < MISFIT_P), the direction
    and whether the fit used the tau."""
    import pandas as pd

    p = 2 * np.minimum(p_lower, 1 - p_lower)
    return pd.DataFrame({"tau": tau, "avar": obs, "lo": lo, "hi": hi, "p_lower": p_lower,
                         "p_value": p, "misfit": p < MISFIT_P,
                         "direction": np.where(p_lower < 0.5, "low", "high"),
                         "used_in_fit": used})


@dataclasses.dataclass(frozen=True, eq=False)
class AvarPredictive:
    """Posterior predictive of the empirical AVAR ``av`` (one channel, overlapping).

    ``theta`` (S, 5) linear posterior draws (NAMES order); ``tau_range`` the taus the fit used
    (the others are still checked, marked ``used_in_fit=False``); ``likelihood`` an
    :class:`~noisefit.avar_likelihood.AvarLikelihood` on av's taus, if the path already has
    one (the AVAR path), else built once on first use and kept.
    """

    av: object
    theta: np.ndarray
    tau_range: tuple | None = None
    likelihood: object = None
    _cache: dict = dataclasses.field(default_factory=dict, repr=False)

    @classmethod
    def from_samples(cls, av, samples: dict, tau_range=None, likelihood=None) -> AvarPredictive:
        theta = np.stack([np.asarray(samples[n], dtype=float) for n in NAMES], axis=1)
        return cls(av=av, theta=theta, tau_range=tau_range, likelihood=likelihood)

    def _likelihood_for(self, tau: np.ndarray):
        from noisefit.avar_gaps import gap_mask
        from noisefit.avar_likelihood import AvarLikelihood

        lik = self.likelihood
        if lik is not None and lik.tau.shape == tau.shape and np.allclose(lik.tau, tau):
            return lik
        key = ("likelihood", tau.tobytes())
        if key not in self._cache:
            self._cache[key] = AvarLikelihood.build(tau, self.av.n_samples, self.av.dt,
                                                    overlapping=getattr(self.av, "overlapping", True),
                                                    mask=gap_mask(self.av))
        return self._cache[key]

    def _draw(self, n: int, rng) -> np.ndarray:
        total = self.theta.shape[0]
        idx = rng.choice(total, size=min(n, total), replace=n > total)
        return self.theta[idx]

    def band(self, tau=None, levels=(0.05, 0.5, 0.95), *, draws: int = 400, seed=0) -> PredictiveAVAR:
        """Posterior predictive bands at `tau` (s; default: the observed taus).

        ``model``: quantiles over `draws` posterior draws of the exact discrete model AVAR;
        ``replicated``: quantiles of a replicated empirical AVAR of a record like the observed
        one (same n_samples, dt), one gamma-copula draw per posterior draw. u^2.
        """
        from noisefit import theory

        tau = np.asarray(self.av.tau if tau is None else tau, dtype=float)
        levels = tuple(check_level(q, "levels", closed=True) for q in np.atleast_1d(levels))
        rng = as_generator(seed)
        theta = self._draw(draws, rng)
        model = np.stack([np.asarray(theory.avar(NoiseParams(*row), tau, dt=self.av.dt))
                          for row in theta])
        rep = self._likelihood_for(tau).replicate(theta, rng)
        return PredictiveAVAR(tau=tau, levels=levels, model=np.quantile(model, levels, axis=0),
                              replicated=np.quantile(rep, levels, axis=0))

    def check(self, *, draws: int = 1000, seed=0):
        """Per observed tau: tau (s), avar (u^2), lo / hi (5% / 95% of the replicated AVAR),
        p_lower = P(replicated <= observed) averaged over posterior draws (exact gamma
        marginal cdf per draw), p_value = 2 min(p_lower, 1 - p_lower), misfit = p_value <
        MISFIT_P, direction ("low"/"high"), used_in_fit. Computed once per (draws, seed)."""
        key = ("check", int(draws), int(seed)) if isinstance(seed, (int, np.integer)) else None
        if key is None or key not in self._cache:
            tau = np.asarray(self.av.tau, dtype=float)
            obs = np.asarray(self.av.avar, dtype=float)
            rng = as_generator(seed)
            theta = self._draw(draws, rng)
            lik = self._likelihood_for(tau)
            p_lower = lik.marginal_cdf(theta, obs).mean(axis=0)
            rep = lik.replicate(theta[: min(len(theta), 400)], rng)
            lo, hi = np.quantile(rep, [0.05, 0.95], axis=0)
            frame = check_frame(tau, obs, lo, hi, p_lower, in_tau_range(tau, self.tau_range))
            if key is None:
                return frame
            self._cache[key] = frame
        return self._cache[key].copy()


@dataclasses.dataclass(frozen=True, eq=False)
class EdfPredictive:
    """The chi-square law of each AVAR estimate at a fitted model curve (point estimates).

    ``av`` the observed one-channel AllanVariance, ``model`` (n_tau,) the fitted AVAR at its
    taus (u^2). Each estimate is gamma with shape edf/2 and mean ``model`` (NIST SP 1065
    sec. 5.3); the taus are treated one at a time (neighbouring taus are correlated, so the
    count of flagged taus is not a test of the whole curve).
    """

    av: object
    model: np.ndarray
    tau_range: tuple | None = None

    def _shape(self):
        edf = np.asarray(self.av.edf, dtype=float)
        return 0.5 * np.where(np.isfinite(edf) & (edf > 0), edf, 1.0)

    def band(self, tau=None, levels=(0.05, 0.5, 0.95)) -> PredictiveAVAR:
        levels = tuple(check_level(q, "levels", closed=True) for q in np.atleast_1d(levels))
        if tau is not None and not np.allclose(np.asarray(tau, float), self.av.tau):
            raise ValueError("EdfPredictive.band: the chi-square law is known at the observed "
                             "taus only; call band() without tau")
        k = self._shape()
        mu = np.asarray(self.model, dtype=float)
        rep = np.stack([scipy.stats.gamma.ppf(q, k, scale=mu / k) for q in levels])
        return PredictiveAVAR(tau=np.asarray(self.av.tau, float), levels=levels,
                              model=np.repeat(mu[None], len(levels), axis=0), replicated=rep)

    def check(self):
        tau = np.asarray(self.av.tau, dtype=float)
        obs = np.asarray(self.av.avar, dtype=float)
        k = self._shape()
        mu = np.asarray(self.model, dtype=float)
        p_lower = scipy.special.gammainc(k, obs * k / mu)
        lo = scipy.stats.gamma.ppf(0.05, k, scale=mu / k)
        hi = scipy.stats.gamma.ppf(0.95, k, scale=mu / k)
        return check_frame(tau, obs, lo, hi, p_lower, in_tau_range(tau, self.tau_range))
