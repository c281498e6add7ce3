"""Posterior of the noise parameters from the raw series, through the Kalman likelihood.

The second Bayesian path (the first is :func:`noisefit.avar_posterior`): the exact Gaussian
likelihood of the samples themselves (:mod:`noisefit.statespace`), sampled with the same
emcee driver (:func:`noisefit.sampler.sample`, with its independence proposal), priors,
stopping rule, warnings and :class:`~noisefit.posterior.Posterior` as the AVAR path,
started from the maximum-likelihood
point found with the JAX gradient (scipy L-BFGS-B on log10 parameters, inside the prior box).
The likelihood is :class:`noisefit.statespace.Log10Kalman` (batch, value and gradient, drift).

Every sample, by default
    The likelihood of the whole record is the fast exact filter (:mod:`noisefit.kalman_fast`):
    about 5 ms per parameter point for one hour at 100 Hz (360,000 samples). The sampler
    keeps the number of points small (:func:`noisefit.sampler.sample` with
    ``proposal="independence"``): a mixture-of-t independence proposal fitted to a pilot
    (population of the posterior), mixed with DE moves, gives autocorrelation times of 3-4
    steps on near-Gaussian posteriors instead of 20-60, and 16 walkers suffice; the drift's
    GLS slope comes out of the same filter pass (sampler blobs). One hour at 100 Hz then takes
    about a minute on 2 cores (benchmarks/bench_kalman.py), and every tau from dt up informs
    the fit, so Q and N are as well resolved as the data allow.
    Above ``max_samples`` (2^21, 5.8 hours at 100 Hz) the default works on block means:
    ``m = ceil(n / max_samples)`` consecutive samples are averaged. Block means are interval
    means again (over ``m dt``), so the same model applies exactly for Q, N, K and R, and for
    B with its Gauss-Markov basis fitted to the block means' own flicker AVAR
    (``flicker_unit(k m)`` at k blocks, ``statespace.flicker_basis(averaged=m)``); only
    taus ``>= m dt`` then inform the fit (N from ``n/m`` block means, Q usually an upper
    limit). ``block=m`` forces a block length; the one used is in ``Posterior.fit.block``.

Unresolved Q or B
    At the first taus Q and N trade off, and B and N above them; where the default prior's
    posterior calls Q or B an upper limit (:func:`noisefit.posterior.upper_limits_from_avar`)
    the data do not say whether the sensor has the term, and the fit with it holds it near
    its detection level and lowers N. So the draws are the equal-weight average of the fits
    with and without each such term (:func:`noisefit.avar_term_average.average_fits`, the AVAR
    path's rule; the reduced fits are built, started and sampled as the full one, from the
    same generator after it), and the term's upper limit reads the draws where it is present.
    On 20 white-noise records (60,000 samples at 100 Hz, components QNBKR, Q and B both
    unresolved in all) the fit with every term put the midpoint of N's 90% interval 1.45 sd
    (of the white-noise estimate, N / sqrt(2 n)) below the white noise's own level on
    average, 0.61 sd under the AVAR path's; the average puts it 0.87 sd below, 0.03 sd from
    the AVAR path's (at most 0.15), and N's interval holds the truth in 16 of 20 (12 before;
    the white level itself is within 1.645 sd of the truth in 16) (benchmarks/README.md,
    kalman_term_average.py). It costs one to three more fits where it applies (median 114 s
    against 25-40 s for one fit there, two such jobs on 2 cores), none where Q and B are
    resolved. Not averaged where the fit without the terms would be white noise alone
    (``components="QN"``), which this likelihood does not build.

The rate ramp R
    The drift is a diffuse regression (so is the bias): the restricted likelihood does not
    depend on it, and R is not sampled by emcee. Given the other parameters theta, the slope
    g has the Gaussian likelihood of its GLS estimate (= the smoothed estimate of the diffuse
    drift state) ``drift(theta)`` with sd ``drift_sd(theta)``, and R = |g| the likelihood
    ``phi((drift - R)/sd) + phi((drift + R)/sd)``. Each posterior draw theta_j gets one draw
    of R from that likelihood times R's prior (the same LogUniformPrior, bounds and knee, as
    the AVAR path; on a log10 grid of 2048 cells across its bounds), so R's marginal
    posterior carries the uncertainty of K and B, which set drift_sd. (R is an amplitude;
    the sign is in ``diagnostics["trend"]``, the GLS at the maximum-likelihood point.)
    ``Posterior.names`` and ``chains`` carry R as their last column (log10 of the draws).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import numpy as np

from noisefit.avar_term_average import average_fits, describe, reduced_names, unresolved_terms
from noisefit.params import NoiseParams, parse_components
from noisefit.posterior import Posterior, posterior_from_draws, upper_limits_from_avar
from noisefit.predictive import AvarPredictive
from noisefit.priors import LogUniformPrior, default_prior, to_params
from noisefit.sampler import sample
from noisefit.statespace import (
    Log10Kalman,
    TrendEstimate,
    block_means,
    build_loglik,
    extra_param_names,
    longest_run,
)
from noisefit.validation import as_generator, check_dt, check_level, check_series, check_units

__all__ = ["MAX_SAMPLES", "kalman_posterior", "maximum_likelihood", "MaximumLikelihood",
           "KalmanFit", "block_length", "draw_rate_ramp", "default_extra_bounds"]

MAX_SAMPLES = 2**21
"""Above this many samples the default posterior works on block means (module docstring)."""


class MaximumLikelihood(NamedTuple):
    """Maximum of the Kalman likelihood over log10 parameters inside a box.

    ``x`` (d,) log10 parameters in the order ``names``; ``params`` NoiseParams (R from the
    GLS drift); ``loglik``; ``trend`` (statespace.TrendEstimate at the maximum); ``success``,
    ``message``, ``n_evaluations`` from scipy's L-BFGS-B; ``extra`` the extra terms
    (noisefit.theory) at the maximum, ``()`` without them."""

    x: np.ndarray
    names: tuple
    params: NoiseParams
    loglik: float
    trend: TrendEstimate
    success: bool
    message: str
    n_evaluations: int
    extra: tuple = ()


class KalmanFit(NamedTuple):
    """What the Kalman path did: block length ``block`` and the ``dt_used`` (s) and
    ``n_used`` block means it filtered, ``likelihood_method`` ("exact"/"fast"), the maximum
    likelihood ``ml``, ``ml_seconds``, ``informative_tau_min`` (s), how R was drawn
    (``R_method``), ``start`` (how the ML search was started), ``seconds_total``;
    ``averaged`` the terms (of Q, B) whose fits with and without them the draws average
    (:mod:`noisefit.avar_term_average`; ``ml`` and ``start`` are the full model's)."""

    block: int
    dt_used: float
    n_used: int
    likelihood_method: str
    ml: MaximumLikelihood
    ml_seconds: float
    informative_tau_min: float
    R_method: str
    start: str
    seconds_total: float
    averaged: tuple = ()


_R_METHOD = ("GLS drift slope (diffuse drift state, smoothed) and its sd at each posterior "
             "draw, then R from that likelihood x R's prior; not sampled by emcee")


def maximum_likelihood(lik: Log10Kalman, bounds, starts) -> MaximumLikelihood:
    """L-BFGS-B on log10 parameters, with the JAX gradient, from the best of `starts`.

    `lik`: :class:`~noisefit.statespace.Log10Kalman` over the free parameters (not R);
    `bounds` (d, 2) log10 box; `starts` (k, d) candidate log10 points (ranked by one batched
    evaluation; the three best are refined). The compiled gradient is shared by every record
    of the same structure.
    """
    from noisefit._lbfgsb import minimize_bounded

    bounds = np.asarray(bounds, dtype=np.float64)
    n_eval = 0

    def fun(x):
        nonlocal n_eval
        n_eval += 1
        v, g = lik.value_and_grad(x)
        if not math.isfinite(v) or not np.all(np.isfinite(g)):
            return 1e300, np.zeros_like(g)
        return -v, -g

    starts = np.clip(np.atleast_2d(np.asarray(starts, dtype=np.float64)), bounds[:, 0], bounds[:, 1])
    ll0 = lik.batch(starts)
    best = None
    for k in np.argsort(-np.where(np.isfinite(ll0), ll0, -np.inf))[:3]:
        res = minimize_bounded(fun, starts[k], bounds, maxiter=500, ftol=1e-13, gtol=1e-7)
        if best is None or res.fun < best.fun:
            best = res
    x = np.asarray(best.x, dtype=np.float64)
    theta = to_params(x, lik.names)
    terms = lik.extra_terms(x)
    trend = lik.likelihood.trend(theta, extra=terms or None)
    R = abs(trend.drift) if trend.drift is not None else 0.0
    return MaximumLikelihood(x=x, names=lik.names, params=theta.replace(R=R),
                             loglik=-float(best.fun), trend=trend, success=bool(best.success),
                             message=str(best.message), n_evaluations=n_eval, extra=terms)


def kalman_posterior(y, dt: float, *, components="QNBKR", prior=None, walkers: int | None = None,
                     steps: int | None = None, seed=0, progress: bool = False,
                     block="auto", max_samples: int = MAX_SAMPLES, max_steps: int = 20000,
                     units: str | None = None, flicker_per_decade: float = 2.0,
                     level: float = 0.9, extra=()) -> Posterior:
    """Posterior of the noise parameters from the raw series (Kalman likelihood + emcee).

    Parameters
    ----------
    y : array (n,), u
        Rate samples, ``y[k]`` = mean rate over ``[k dt, (k+1) dt]``; NaN = missing sample.
    dt : float, s
    components : str
        Letters of "QNBKR"; the others are fixed at zero. The bias is always estimated.
    prior : LogUniformPrior, optional
        Bounds (and knees) for every component. Default: :func:`noisefit.priors.default_prior`
        of the AllanVariance of `y` (octave taus; with gaps, of the longest gap-free run),
        the same rule as the AVAR path. R is not sampled by emcee: its prior enters its
        draws given the others (module docstring). Under the default prior, where Q or B
        comes out an upper limit the draws average the fits with and without each such term,
        equal weights, as in the AVAR path (:mod:`noisefit.avar_term_average`,
        ``fit.averaged``; module docstring); a prior of the caller's is not averaged.
    walkers : int, optional
        Ensemble size; default ``max(16, 2 d + 2)`` for d sampled parameters (the
        independence proposal, module docstring, needs no large ensemble).
    steps, seed, progress, max_steps, level :
        As :func:`noisefit.avar_posterior` (``steps=None``: run until 50 autocorrelation
        times, ConvergenceWarning otherwise).
    block : "auto" or int
        Block-mean length m (module docstring). "auto": 1 up to `max_samples` samples,
        ``ceil(n / max_samples)`` above. (This path has no tau_min/tau_max: the raw series
        has no tau grid; the block sets the shortest tau that informs the fit.)
    units : str, optional
        Rate units of `y` (for reports).
    flicker_per_decade : corners per decade of the flicker basis.
    extra : tuple of noisefit.theory terms, optional
        Terms beyond eq. (14) in the model (statespace module docstring). Their float
        parameters are sampled in log10 beside the components, under the names of
        :func:`noisefit.statespace.extra_param_names` (``"GaussMarkov.sigma"``,
        ``"GaussMarkov.Tc"``, ``"Sinusoid.A"``, ``"Sinusoid.f0"``, ``"LowPass.a"``; units
        ``u``, ``s``, ``u``, ``Hz``, 1), in ``post.names``, ``post.samples`` and the chains;
        a MovingAverage's L is fixed. The values given are the start of the maximum
        likelihood search. Bounds: `prior`'s, where it has these names, else
        :func:`default_extra_bounds` (log-uniform, no knee). A filter needs ``block=1``
        (it acts on samples, block means are not filtered samples); GaussMarkov and
        Sinusoid hold for block means as for samples. The posterior predictive AVAR
        (``post.predictive``) and the upper limits describe the five terms only.

    Returns
    -------
    Posterior (method "kalman"); ``fit`` is a :class:`KalmanFit`.
    """
    from noisefit.avar import allan_variance

    t0 = time.perf_counter()
    comps, names = _sampled_components(components)
    level = check_level(level)
    dt = check_dt(dt)
    y = check_series(y, "y")
    units = check_units(units)
    m = block_length(block, y.shape[0], max_samples)
    yb, n_used = _usable_blocks(y, m)
    terms = _check_extra_for_block(extra, m)
    av = allan_variance(longest_run(y), dt, units=units)
    prior, prior_r, user_prior = (*_priors(prior, av, comps, names), prior)
    prior, names, x_extra = _with_extra_terms(prior, user_prior, av, terms, names, n_used, m * dt)
    walkers = _walkers(walkers, len(names))
    rng = as_generator(seed)
    fit_kw = dict(yb=yb, m=m, dt=dt, terms=terms, x_extra=x_extra, av=av, walkers=walkers,
                  rng=rng, flicker_per_decade=flicker_per_decade, progress=progress,
                  steps=steps, max_steps=max_steps, units=units, level=level)
    first = _fit(comps, names, prior, prior_r, **fit_kw)
    post, upper, drop = _average_unresolved(first.post, comps, names, prior, prior_r,
                                            average=user_prior is None, **fit_kw)
    fit = KalmanFit(block=m, dt_used=m * dt, n_used=n_used, likelihood_method=first.method,
                    ml=first.ml, ml_seconds=first.ml_seconds, informative_tau_min=m * dt,
                    R_method=_R_METHOD if "R" in comps else "", start=first.start,
                    seconds_total=time.perf_counter() - t0, averaged=drop)
    return dataclasses.replace(post, fit=fit, upper_limits=upper, av=av,
                               predictive=AvarPredictive.from_samples(av, post.samples))


def _average_unresolved(post, comps, names, prior, prior_r, *, average: bool, **fit_kw):
    """`post` (the fit with every term), its upper limits and the averaged terms (none); where
    `average` (the default prior) and Q or B is unresolved (:func:`_averaged_terms`), the
    equal-weight average of it and the fits without each such term, as the AVAR path
    (:func:`noisefit.avar_term_average.average_fits`), with the upper limits of the mixture."""
    av = fit_kw["av"]
    upper = upper_limits_from_avar(post.samples, post.names, av, prior=post.prior)
    drop = _averaged_terms(names, upper, comps, fit_kw["terms"]) if average else ()
    if not drop:
        return post, upper, ()
    _say_averaging(drop, fit_kw["progress"])
    runs = [_fit(tuple(c for c in comps if c in names0 or c == "R"), names0,
                 prior.subset(names0), prior_r, **fit_kw).post
            for names0 in reduced_names(names, drop)]
    post = average_fits(post, runs)
    return post, upper_limits_from_avar(post.samples, post.names, av, prior=post.prior), drop


def _averaged_terms(names, upper, comps, terms) -> tuple:
    """The unresolved terms (:func:`noisefit.avar_term_average.unresolved_terms`) whose fits
    with and without them the draws average under the default prior; none where the fit
    without them all would have no state (no Q, B, K or extra term left: the Kalman
    likelihood is not built for white noise alone, so ``components="QN"`` with Q unresolved
    keeps the fit with Q)."""
    drop = unresolved_terms(names, upper)
    if drop and not terms and not (set(comps) & {"Q", "B", "K"}) - set(drop):
        return ()
    return drop


class _Run(NamedTuple):
    """One Kalman fit of :func:`_fit`: its posterior (R appended where in the model), the
    maximum likelihood and the seconds to it, the likelihood's method, how the search began."""

    post: Posterior
    ml: MaximumLikelihood
    ml_seconds: float
    method: str
    start: str


def _fit(comps, names, prior, prior_r, *, yb, m, dt, terms, x_extra, av, walkers, rng,
         flicker_per_decade, progress, **kw) -> _Run:
    """The Kalman posterior of `comps` (sampled `names`, `prior`; R from `prior_r`) on the block
    means `yb` of `m` samples of `dt` s: the likelihood, its maximum from the AVAR start and
    prior draws, then the sampler, drawing from `rng` in that order."""
    t0 = time.perf_counter()
    lik = build_loglik(yb, m * dt, components=comps, flicker_per_decade=flicker_per_decade,
                       extra=terms, averaged=m).log10(names, max(2, walkers // 4))
    starts, how = _ml_starts(av, comps, names, prior, x_extra, int(walkers), rng)
    _say_compiling(yb.shape[0], progress)
    ml = maximum_likelihood(lik, prior.log10_bounds, starts)
    t_ml = time.perf_counter() - t0
    post = _sample(lik, prior, prior_r, ml, rng, walkers=walkers, progress=progress, **kw)
    return _Run(post, ml, t_ml, lik.likelihood.method, how)


def _sample(lik: Log10Kalman, prior, prior_r, ml: MaximumLikelihood, rng, **kw) -> Posterior:
    """The sampler's posterior of the emcee names (independence proposal, started at the
    maximum likelihood), with R drawn at each kept draw from the GLS slope and sd that the
    same likelihood calls returned (blobs) when prior_r is given (R in the model)."""
    units, level = kw.pop("units"), kw.pop("level")
    draws = sample(lik.batch if prior_r is None else lik.batch_with_drift, prior,
                   prior.clip(ml.x), seed=rng, desc="kalman posterior",
                   proposal="independence", pad=False, **kw)
    post = posterior_from_draws(draws, prior, method="kalman", units=units, level=level)
    if prior_r is None:
        return post
    return _add_drift(post, draws.blobs, ml.trend, rng, prior_r)


def _walkers(walkers, d: int) -> int:
    """The ensemble size: `walkers`, or ``max(16, 2 d + 2)`` (even) when None."""
    if walkers is None:
        return max(16, 2 * d + 2)
    if isinstance(walkers, bool) or not isinstance(walkers, (int, np.integer)):
        raise TypeError(f"walkers={walkers!r}: give an even integer >= {2 * d} or None")
    return int(walkers)


def _sampled_components(components) -> tuple[tuple, tuple]:
    """The components and the names emcee samples (all but R, a regression)."""
    comps = parse_components(components)
    names = tuple(n for n in comps if n != "R")
    if not names:
        raise ValueError(f"components={components!r}: R alone is a regression, not noise; add "
                         "N, Q, B or K")
    return comps, names


def _usable_blocks(y: np.ndarray, m: int) -> tuple[np.ndarray, int]:
    """The block means of `m` samples of `y` (y itself for m = 1) and how many are not NaN
    (at least 16, else ValueError)."""
    yb = y if m == 1 else block_means(y, m)
    n_used = int(np.sum(~np.isnan(yb)))
    if n_used < 16:
        raise ValueError(f"y gives {n_used} usable block means of {m} samples; the posterior "
                         "needs at least 16: use a smaller block or a longer record")
    return yb, n_used


def _check_extra_for_block(extra, m: int) -> tuple:
    """The extra terms (noisefit.theory), refusing a filter on block means (m > 1): a filter
    acts on samples."""
    from noisefit import theory
    from noisefit.statespace_extra import extra_spec

    terms = theory.check_extra(extra)
    extra_spec(terms)   # refuses a term with no state-space form (FlickerPM), naming extra
    if m > 1 and any(t.IS_FILTER for t in terms):
        raise ValueError(f"extra holds a filter ({[t.KIND for t in terms if t.IS_FILTER]}), which "
                         f"acts on samples, but block={m}: use block=1 (or a shorter record)")
    return terms


def _with_extra_terms(prior, user_prior, av, terms, names, n_used: int, dt_used: float):
    """The prior, the sampled names and the log10 start values with the extra terms'
    parameters added: bounds from `user_prior` where it names them, else
    :func:`default_extra_bounds` for `n_used` samples of `dt_used` s. Without extra terms:
    `prior`, `names` and no start values."""
    if not terms:
        return prior, names, np.zeros(0)
    bounds = default_extra_bounds(av, terms, n_used, dt_used)
    if isinstance(user_prior, LogUniformPrior):
        bounds.update({k: v for k, v in user_prior.bounds.items() if k in bounds})
    user = user_prior.with_bounds(bounds) if isinstance(user_prior, LogUniformPrior) else None
    prior = LogUniformPrior({**prior.bounds, **bounds}, {**prior.knee, **(user.knee if user else {})},
                            {**prior.knee_power, **(user.knee_power if user else {})})
    names = (*names, *extra_param_names(terms))
    x_extra = np.array([math.log10(max(float(getattr(t, f.name)), 1e-300))
                        for t in terms for f in dataclasses.fields(t) if f.name != "L"])
    return prior, names, x_extra


def _say_averaging(terms, progress: bool) -> None:
    """With `progress`, the line before the fits without the unresolved `terms`."""
    if progress:
        from tqdm.auto import tqdm

        tqdm.write(f"kalman posterior: {describe(terms)}")


def _say_compiling(n: int, progress: bool) -> None:
    """With `progress`, the line before the maximum-likelihood search (which compiles the
    filter for `n` samples)."""
    if not progress:
        return
    from tqdm.auto import tqdm

    tqdm.write(f"kalman posterior: maximum likelihood (compiling the filter for {n} samples)")


def _ml_starts(av, comps, names, prior, x_extra, walkers: int, rng) -> tuple[np.ndarray, str]:
    """Candidate starts of the maximum-likelihood search (log10, order `names`): the AVAR
    least-squares start (:func:`_avar_start`, the extra terms at their given values) and
    ``2 walkers - 1`` draws from the prior; with how the first was found."""
    lb = prior.log10_bounds
    k5 = len(names) - len(x_extra)
    x_lsq, how = _avar_start(av, comps, names[:k5], lb[:k5])
    if len(x_extra):
        x_lsq = np.concatenate([x_lsq, np.clip(x_extra, lb[k5:, 0], lb[k5:, 1])[None, :]], axis=1)
        how += " (extra terms: the values given)"
    return np.vstack([x_lsq, prior.sample(2 * walkers - 1, rng)]), how


_GM_ADEV_PEAK = 0.6174   # max ADEV / sigma of a Gauss-Markov rate (at tau = 1.89 Tc)
_SIN_ADEV_PEAK = 0.7246  # max ADEV / A of a sinusoid (at tau = 0.371 / f0)


def default_extra_bounds(av, extra, n: int, dt: float) -> dict:
    """Default log-uniform bounds of the extra terms' parameters (names of
    :func:`noisefit.statespace.extra_param_names`) for a record of `n` samples of `dt` s
    whose AVAR is `av`: with ``s = max ADEV`` and ``T = n dt``,

    * GaussMarkov: sigma in ``(1e-2, 10) s / 0.617`` (0.617 sigma is the GM ADEV peak),
      Tc in ``(dt, T)``;
    * Sinusoid: A in ``(1e-2, 10) s / 0.725`` (its ADEV peak), f0 in ``(1/T, 1/(2 dt))``
      (record length to Nyquist);
    * LowPass: a in ``(1e-3, 0.999)``.

    The same decade of margin as :func:`noisefit.priors.default_prior` above the level that
    alone would explain the largest ADEV, and three decades below."""
    from noisefit import theory

    terms = theory.check_extra(extra)
    s = float(np.sqrt(np.nanmax(np.asarray(av.avar, dtype=float))))
    T = n * dt
    names = iter(extra_param_names(terms))
    out = {}
    for t in terms:
        for f in dataclasses.fields(t):
            if f.name == "L":
                continue
            key = next(names)
            if f.name == "sigma":
                out[key] = (1e-2 * s / _GM_ADEV_PEAK, 10.0 * s / _GM_ADEV_PEAK)
            elif f.name == "Tc":
                out[key] = (dt, T)
            elif f.name == "A":
                out[key] = (1e-2 * s / _SIN_ADEV_PEAK, 10.0 * s / _SIN_ADEV_PEAK)
            elif f.name == "f0":
                out[key] = (1.0 / T, 0.5 / dt)
            else:
                out[key] = (1e-3, 0.999)
    return out


def _priors(prior, av, comps, names):
    """The prior of the sampled names and R's own (None without R)."""
    if prior is None:
        prior = default_prior(av, comps)
    elif not isinstance(prior, LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    else:
        prior = prior.subset(comps)  # every component needs bounds (R's are used for its draws)
    prior_r = prior.subset(["R"]) if "R" in comps else None
    return prior.subset(names), prior_r


def _add_drift(post: Posterior, blobs, trend, rng, prior_r) -> Posterior:
    """R draws appended to samples, chains and names (module docstring): for each posterior
    draw theta_j of the sampled parameters, one draw of R given theta_j (:func:`draw_rate_ramp`)
    from the GLS drift slope and sd at theta_j, `blobs` (walkers, draws, 2) of the sampler."""
    w, d_, _ = post.chains.shape
    drift, sd = blobs[..., 0].reshape(-1), blobs[..., 1].reshape(-1)
    ok = np.isfinite(drift) & np.isfinite(sd)
    drift = np.where(ok, drift, trend.drift)  # a draw whose GLS fails: the ML point's
    sd = np.where(ok, sd, trend.drift_sd)
    r = np.maximum(draw_rate_ramp(drift, sd, prior_r, rng).reshape(w, d_), np.finfo(float).tiny)
    samples = dict(post.samples)
    samples["R"] = r.reshape(-1)
    chains = np.concatenate([post.chains, np.log10(r)[:, :, None]], axis=2)
    return dataclasses.replace(post, samples=samples, chains=chains, names=(*post.names, "R"))


# log10 grid of R for the conditional posterior (0.0015 decades, 0.35%, across 3 decades)
_R_GRID = 2048


def draw_rate_ramp(drift, sd, prior_r: LogUniformPrior | None, rng) -> np.ndarray:
    """One draw of R = |slope| per row given the GLS slope estimate `drift` (u/s) and its sd.

    The drift likelihood is N(drift; g, sd^2) in the signed slope g; R = |g| has likelihood
    phi((drift - R)/sd) + phi((drift + R)/sd). Without a prior for R (``prior_r`` None) the
    slope has a flat prior: R = |drift + sd z|. With one (a LogUniformPrior of R, the
    AVAR path's prior), R is drawn from likelihood x prior on a fine log10 grid inside its
    bounds (inverse CDF, uniform within the grid cell)."""
    rng = as_generator(rng)
    drift = np.asarray(drift, dtype=float)
    sd = np.asarray(sd, dtype=float)
    if prior_r is None:
        return np.abs(drift + sd * rng.standard_normal(drift.shape))
    lo, hi = prior_r.log10_bounds[0]
    edges = np.linspace(lo, hi, _R_GRID + 1)
    x = 0.5 * (edges[1:] + edges[:-1])
    R = 10.0 ** x
    a, b = (drift[:, None] - R) / sd[:, None], (drift[:, None] + R) / sd[:, None]
    logw = np.logaddexp(-0.5 * a * a, -0.5 * b * b) + prior_r.logpdf(x[:, None])[None, :]
    w = np.exp(logw - logw.max(axis=1, keepdims=True))
    cdf = np.cumsum(w, axis=1)
    u = rng.uniform(size=drift.shape) * cdf[:, -1]
    k = np.minimum((cdf < u[:, None]).sum(axis=1), _R_GRID - 1)
    return 10.0 ** (edges[k] + rng.uniform(size=drift.shape) * (edges[1] - edges[0]))


def block_length(block, n: int, max_samples: int = MAX_SAMPLES) -> int:
    """The block-mean length for `n` samples: `block` if an int, else ("auto") 1 up to
    `max_samples` samples and ``ceil(n / max_samples)`` above."""
    if isinstance(block, str):
        if block != "auto":
            raise ValueError(f"block={block!r}: use 'auto' or a positive integer block length")
        max_samples = int(max_samples)
        if max_samples < 64:
            raise ValueError(f"max_samples={max_samples}: use at least 64")
        return 1 if n <= max_samples else int(math.ceil(n / max_samples))
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise ValueError(f"block={block!r}: use 'auto' or a positive integer block length")
    return int(block)


def _avar_start(av, comps, names, bounds) -> tuple[np.ndarray, str]:
    """A start from the weighted least-squares fit of the AVAR (classic.lsq_fit), with terms it
    sets to zero placed one decade above the prior floor."""
    from noisefit.classic import lsq_params

    x = bounds[:, 0] + 1.0
    try:
        est = lsq_params(av, "".join(comps))
    except ValueError as err:  # too few taus: the random starts from the prior remain
        return np.clip(x, bounds[:, 0], bounds[:, 1])[None, :], f"lsq_fit failed ({err})"
    for k, n in enumerate(names):
        v = getattr(est, n)
        if v is not None and v > 0 and math.isfinite(v):
            x[k] = math.log10(v)
    return np.clip(x, bounds[:, 0], bounds[:, 1])[None, :], "lsq_fit and prior draws"
