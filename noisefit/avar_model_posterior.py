"""The posterior of an AVAR model with extra terms: its fit record and predictive.

:func:`fit_posterior` samples the model from its likelihood maximum
(:func:`noisefit.avar_model_fit.fit_max`) with :func:`noisefit.posterior.sample_posterior` and
wraps the result as a Posterior (method "avar") whose ``fit`` is an :class:`AvarModelFit` and
whose ``predictive`` is a :class:`ModelPredictive` (the interface of
:class:`noisefit.predictive.AvarPredictive`: replicated AVAR curves by the gamma copula of
:class:`noisefit.avar_model_likelihood.ModelLikelihood`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from noisefit.avar_model_fit import ModelMax, fit_max
from noisefit.avar_model_likelihood import ModelLikelihood
from noisefit.avar_model_terms import AvarModel, param_unit
from noisefit.params import NAMES

__all__ = ["AvarModelFit", "ModelPredictive", "fit_posterior", "extra_summary_rows",
           "is_model_fit"]


class AvarModelFit(NamedTuple):
    """What the AVAR path did with a model beyond eq. (14) (``Posterior.fit``): ``tau_range``
    (s), ``n_tau_fit``, ``likelihood_build_seconds``, ``start``, ``model`` (label, e.g.
    ``QNBKR + LowPass + Sinusoid``), ``terms`` (the extra terms at the posterior median, as
    ``as_dict()``), ``chosen`` (the extra terms' kinds), ``selection`` (the steps of
    :func:`choose_model`, empty when the model was given), ``criterion`` (how it was chosen),
    ``stand_ins`` ((parameter, reason) pairs, not assessable: B reported as an upper limit
    because a rejected candidate fits as well with it undetected,
    :func:`noisefit.avar_model_select.stand_in_limits`; Q or N where Sinusoid or GaussMarkov
    terms were chosen inside the filter's taus, :mod:`noisefit.avar_filter_shapes`),
    ``averaged`` (the terms, of Q and B, whose models with and without them the draws average:
    :mod:`noisefit.avar_term_average`)."""

    tau_range: tuple
    n_tau_fit: int
    likelihood_build_seconds: float
    start: str
    model: str
    terms: tuple
    chosen: tuple
    selection: tuple
    criterion: str
    stand_ins: tuple = ()
    averaged: tuple = ()


@dataclasses.dataclass(frozen=True, eq=False)
class ModelPredictive:
    """Posterior predictive of the empirical AVAR under a model with extra terms (the same
    interface as :class:`noisefit.predictive.AvarPredictive`): ``theta`` (S, d) linear draws
    in ``likelihood.names`` order."""

    av: object
    theta: np.ndarray
    likelihood: ModelLikelihood
    tau_range: tuple | None = None
    _cache: dict = dataclasses.field(default_factory=dict, repr=False)

    def _draw(self, n, rng):
        total = self.theta.shape[0]
        idx = rng.choice(total, size=min(n, total), replace=n > total)
        return self.theta[idx]

    def band(self, tau=None, levels=(0.05, 0.5, 0.95), *, draws: int = 400, seed=0):
        from noisefit.results import PredictiveAVAR
        from noisefit.validation import as_generator, check_level

        levels = tuple(check_level(q, "levels", closed=True) for q in np.atleast_1d(levels))
        rng = as_generator(seed)
        theta = self._draw(draws, rng)
        lik = self.likelihood
        if tau is not None and not (np.shape(tau) == lik.tau.shape and np.allclose(tau, lik.tau)):
            lik = lik.at_tau(tau)
        mu, _ = lik.moments(theta)
        rep = lik.replicate(theta, rng)
        return PredictiveAVAR(tau=np.asarray(lik.tau), levels=levels,
                              model=np.quantile(mu, levels, axis=0),
                              replicated=np.quantile(rep, levels, axis=0))

    def check(self, *, draws: int = 1000, seed=0):
        from noisefit.predictive import check_frame, in_tau_range
        from noisefit.validation import as_generator

        key = ("check", int(draws), int(seed))
        if key not in self._cache:
            rng = as_generator(seed)
            theta = self._draw(draws, rng)
            obs = np.asarray(self.av.avar, dtype=float)
            p_lower = self.likelihood.marginal_cdf(theta, obs).mean(axis=0)
            rep = self.likelihood.replicate(theta[: min(len(theta), 400)], rng)
            lo, hi = np.quantile(rep, [0.05, 0.95], axis=0)
            tau = np.asarray(self.av.tau, dtype=float)
            self._cache[key] = check_frame(tau, obs, lo, hi, p_lower, in_tau_range(tau, self.tau_range))
        return self._cache[key].copy()

    def components(self) -> dict:
        """Each term's AVAR (u^2) at the posterior median, name -> (n_tau,) (plots)."""
        return self.likelihood.components(np.median(self.theta, axis=0))


def fit_posterior(av, mm: ModelMax, *, walkers, steps, max_steps, seed, progress, units, level,
                  selection=(), criterion="given", average: bool = False):
    """Sample the model of `mm` from its maximum and wrap a Posterior (method "avar").

    `average`: the prior is the default one (:func:`noisefit.avar_model_fit.model_prior`),
    so where Q or B comes out an upper limit the draws are the equal-weight average of the
    model with and without each such term (:mod:`noisefit.avar_term_average`, the rule of
    the eq. (14) path; each reduced model keeps the extra terms and starts from its own
    maximum): the curve does not decide whether the sensor has the term, and that choice
    moves N."""
    from noisefit.avar_term_average import average_fits, reduced_names, unresolved_terms
    from noisefit.posterior import sample_posterior
    from noisefit.validation import as_generator

    rng = as_generator(seed)  # the first run draws what seed alone gives
    run = dict(walkers=walkers, steps=steps, max_steps=max_steps, progress=progress,
               method="avar", units=units, level=level)
    lik = mm.likelihood
    post = _wrap(av, mm, sample_posterior(lik.batch, lik.names, mm.prior, mm.x, seed=rng, **run),
                 selection, criterion)
    drop = unresolved_terms(lik.names, post.upper_limits) if average else ()
    if not drop:
        return post
    runs = []
    for names0 in reduced_names(mm.model.components, drop):
        model0 = AvarModel(names0, mm.model.extra)
        prior0 = mm.prior.subset(model0.names)
        keep = [lik.names.index(n) for n in model0.names]
        mm0 = fit_max(av, model0, prior0, x0=mm.x[keep], fixed_l=True)
        runs.append(sample_posterior(mm0.likelihood.batch, model0.names, prior0, mm0.x, seed=rng,
                                     **run))
    return _wrap(av, mm, average_fits(post, runs), selection, criterion, averaged=drop)


def _wrap(av, mm: ModelMax, post, selection, criterion, averaged: tuple = ()):
    """`post` (draws of ``mm.model``) with its fit record, upper limits and predictive."""
    from noisefit.posterior import upper_limits_from_avar

    lik = mm.likelihood
    theta = np.stack([np.asarray(post.samples[n], dtype=float) for n in lik.names], axis=1)
    med = dict(zip(lik.names, np.median(theta, axis=0)))
    terms = mm.model.terms_at(med)
    fit = AvarModelFit(tau_range=(float(av.tau[0]), float(av.tau[-1])), n_tau_fit=int(av.tau.size),
                       likelihood_build_seconds=mm.seconds, start="maximum of the exact likelihood",
                       model=mm.model.label(), terms=tuple(t.as_dict() for t in terms),
                       chosen=tuple(t.KIND for t in terms), selection=tuple(selection),
                       criterion=criterion, averaged=averaged)
    five = [n for n in lik.names if n in NAMES]
    comp = lik.components(np.array([med[n] for n in lik.names]), tau=av.tau)
    other = sum((v for k, v in comp.items() if k not in NAMES), np.zeros(av.tau.size))
    upper = upper_limits_from_avar(post.samples, five, av, fit.tau_range, extra_avar=other)
    upper.update({n: False for n in lik.names if n not in NAMES})
    if "FlickerPM" in comp:   # h1 by the five's precision rule (avar_flicker_pm)
        from noisefit.avar_flicker_pm import flicker_pm_upper_limit

        h1 = np.asarray(post.samples["FlickerPM.h1"], dtype=float)
        upper["FlickerPM.h1"] = flicker_pm_upper_limit(
            h1, comp["FlickerPM"] / med["FlickerPM.h1"], sum(comp.values()), av.edf)
    pred = ModelPredictive(av=av, theta=theta, likelihood=lik, tau_range=fit.tau_range)
    return dataclasses.replace(post, fit=fit, upper_limits=upper, predictive=pred, av=av)


def extra_summary_rows(post, level) -> list[dict]:
    """summary() rows for the dotted extra parameters (with their units)."""
    rows = []
    iv = post.interval(level)
    for n in post.names:
        if n in NAMES:
            continue
        rows.append({"parameter": n, "unit": param_unit(n, post.units),
                     "median": float(np.median(post.samples[n])), "lo": iv[n][0], "hi": iv[n][1],
                     "upper_limit": bool(post.upper_limits.get(n, False))})
    return rows


def is_model_fit(fit) -> bool:
    return isinstance(fit, AvarModelFit)
