"""The AVAR path: the posterior of the noise parameters from an Allan variance curve.

The thin outer layer of style.md's three: the gamma-copula likelihood of the curve
(:mod:`noisefit.avar_likelihood`, over log10 parameters), the data-derived prior
(:func:`noisefit.priors.default_prior`), the emcee driver (:mod:`noisefit.sampler`), and the
result (:class:`noisefit.posterior.Posterior`) with its predictive check and upper limits.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from noisefit.avar_term_average import average_fits, reduced_names, unresolved_terms
from noisefit.params import parse_components
from noisefit.posterior import Posterior, sample_posterior, upper_limits_from_avar
from noisefit.predictive import AvarPredictive
from noisefit.priors import LogUniformPrior, default_prior, unit_curves
from noisefit.validation import as_generator, check_one_channel, check_units

__all__ = ["avar_posterior", "default_tau_range", "filter_deficit", "AvarFit"]

FILTER_REF_M = 64     # the reference white line is fitted at m >= 64 (or the last 8 taus)
FILTER_MIN_DEFICIT = 0.03  # a filtered start: AVAR this far (and 4 sigma) below at m = 1
FILTER_RESIDUAL = 0.01     # tau_min: where the fitted deficit falls below 1%
FILTERS = ("LowPass", "MovingAverage")  # the filter families tried at a filtered start


class AvarFit(NamedTuple):
    """What the AVAR path did: ``tau_range`` (s) the likelihood used, ``n_tau_fit`` taus,
    ``likelihood_build_seconds`` (the covariance tensor), ``start`` how the start point was
    found, ``averaged`` the terms (of Q, B) whose fits with and without them the draws
    average (upper limits under the default prior: :mod:`noisefit.avar_term_average`)."""

    tau_range: tuple
    n_tau_fit: int
    likelihood_build_seconds: float
    start: str
    averaged: tuple = ()


def default_tau_range(av) -> tuple[float, float]:
    """(tau_min, tau_max) in s that skip a filtered start of the curve `av`.

    :func:`avar_posterior` models a filtered start rather than cutting it (issue 11: the
    first taus identify N) and uses this range only where that model does not apply (a
    non-overlapping curve); it is public for studies that cut instead.

    Real sensors are not eq. (14) at the shortest taus: an internal low-pass (anti-alias,
    decimation) filter removes white noise there, so the AVAR falls below the white-noise
    line (ADIS16405 x gyro: ADEV 0.78 of the line at m = 1, recovering by m = 64). With
    10^5 - 10^6 samples those points have the tightest intervals and an exact likelihood
    would let them drag N down.

    Detection: B, K and R are taken from a least-squares fit (lsq_fit, edf weights, N B K R)
    at ``m >= 64`` (or the last 8 taus if fewer) and subtracted at the shorter taus, where
    the rest is fitted (weighted by sqrt(2/edf)) as ``a/tau + b/tau^2``: the white line
    plus a quantization term ``b = 3 Q^2 >= 0``. A filter shows up as b < 0, a relative
    deficit ``-b/(a tau)`` that halves every octave. If the deficit at the shortest tau
    exceeds max(3%, 4 sigma) (sigma = sqrt(2/edf)), the start is filtered and ``tau_min`` is
    the first tau where the fitted deficit is below 1%; otherwise the shortest tau. A mere
    error of the extrapolated white level cannot trigger it (a is free).

    ``tau_max`` is the longest tau: the likelihood models the few degrees of freedom of the
    longest taus exactly (gamma marginals), so none is dropped. Skipped taus still appear
    in :meth:`Posterior.predictive_check`.
    """
    tau, _ = check_one_channel(av, "default_tau_range")
    deficit = filter_deficit(av)
    if deficit is None:
        return float(tau[0]), float(tau[-1])
    ok = np.flatnonzero(deficit <= FILTER_RESIDUAL)
    first = int(ok[0]) if ok.size else tau.size - 1
    first = min(first, tau.size - 3)
    return float(tau[first]), float(tau[-1])


def filter_deficit(av) -> np.ndarray | None:
    """The fitted relative deficit of the AVAR below the white-noise line per tau of `av`
    (``-b / (a tau)``, the detection of :func:`default_tau_range`), or None where the start
    of the curve is not filtered."""
    from noisefit import theory

    tau, avar = check_one_channel(av, "filter_deficit")
    m = np.asarray(av.m)
    n_tau = tau.size
    if n_tau < 10:
        return None
    ref = min(FILTER_REF_M, int(m[n_tau - 8]))
    short = np.flatnonzero(m < ref)
    if short.size < 3:
        return None
    from noisefit.classic import lsq_params

    est = lsq_params(av.select(tau_min=float(tau[short[-1] + 1])), "NBKR")
    slow = est.replace(Q=0.0, N=0.0)
    ts = tau[short]
    rest = avar[short] - np.asarray(theory.avar(slow, ts, dt=av.dt))
    sig = avar[short] * np.sqrt(2.0 / np.asarray(av.edf, dtype=float)[short])
    A = np.stack([1.0 / ts, 1.0 / ts**2], axis=1) / sig[:, None]
    (a, b), *_ = np.linalg.lstsq(A, rest / sig, rcond=None)
    if not (a > 0 and b < 0):
        return None
    deficit = -b / (a * tau)
    if deficit[0] < max(FILTER_MIN_DEFICIT, 4.0 * sig[0] / avar[short[0]]):
        return None
    return deficit


def _start_point(av, names, prior) -> tuple[np.ndarray, str]:
    """log10 start: lsq_fit (edf weights) on the fitted taus; a term it puts at zero starts
    where it would contribute 1% of the AVAR at its most constraining tau."""
    from noisefit.classic import lsq_params

    try:
        vals = lsq_params(av, "".join(names)).as_dict()
        how = "lsq_fit"
    except ValueError as err:  # too few taus for lsq_fit: start from the curve's scale
        vals, how = {n: 0.0 for n in names}, f"lsq_fit failed ({err}); 1% of the AVAR"
    tau, avar = np.asarray(av.tau, float), np.asarray(av.avar, float)
    units = unit_curves(tau, av.dt)
    x0 = []
    for n in names:
        v = float(vals.get(n) or 0.0)
        if not v > 0:
            v = 0.1 * float(np.min(np.sqrt(avar / units[n])))
        x0.append(math.log10(v))
    return prior.clip(np.array(x0), margin=0.01), how


def avar_posterior(av, *, components="QNBKR", prior: LogUniformPrior | None = None,
                   walkers: int = 32, steps: int | None = None, seed=0, progress: bool = False,
                   tau_min: float | None = None, tau_max: float | None = None,
                   max_steps: int = 20000, level: float = 0.9,
                   units: str | None = None, extra=()) -> Posterior:
    """Posterior of the noise parameters from an Allan variance curve.

    Parameters
    ----------
    av : AllanVariance
        One channel of an AVAR (``allan_variance(y, dt)``), AVAR in u^2: overlapping, or
        non-overlapping (``overlapping=False``, or a curve read with
        :func:`noisefit.io.read_curve` from allan_variance_ros or Stable32), each with its own
        exact covariance. For several channels call it per channel:
        ``avar_posterior(av.channel(i))``.
    components : str
        Terms to estimate (letters of "QNBKR"); the others are fixed at zero. ``"auto"``:
        eq. (14) first, then the extra terms the data need (:func:`noisefit.avar_model.
        choose_model`: BIC on the exact likelihood at its maximum plus the predictive check),
        fitted on every tau (the filter is modelled, no tau is cut); on clock data (units
        "1") FlickerPM is a candidate too.
    extra : tuple
        Terms beyond eq. (14) to fit with `components` (:mod:`noisefit.avar_model`):
        ``theory.GaussMarkov(...)``, ``theory.Sinusoid(...)``, ``theory.LowPass(...)``
        (their values are only starts) or their names, and ``theory.MovingAverage(L)`` (L
        fixed), clock flicker PM ``theory.FlickerPM(h1)`` (f_h the Nyquist frequency). Their
        parameters are sampled in log10 and named ``"GaussMarkov.sigma"``,
        ``"GaussMarkov.Tc"``, ``"Sinusoid.A"``, ``"Sinusoid.f0"``, ``"LowPass.a"``,
        ``"FlickerPM.h1"`` (h1 itself, u^2 s^2, not its square root). With
        extra terms (or "auto") every tau is fitted unless tau_min / tau_max say otherwise.
    prior : LogUniformPrior or None
        Bounds per component in rate units; None: :func:`default_prior` of the fitted taus
        (:func:`noisefit.avar_model.model_prior` for a model with extra terms), and where Q
        or B is then an upper limit the draws average the fits with and without it, equal
        weights, in every model (:mod:`noisefit.avar_term_average`, ``fit.averaged``). With
        "auto" the terms are chosen at the likelihood maximum and then sampled under this
        prior (its bounds where it names a parameter, the default's elsewhere).
    walkers, steps, seed, progress, max_steps
        emcee ensemble size; a fixed number of steps or None (run until 50 autocorrelation
        times, at most `max_steps`); seed of the start and the moves; progress bar.
    tau_min, tau_max : float or None, s
        The taus used by the likelihood. None: every tau. Where the start of the curve is
        filtered (:func:`filter_deficit`: the AVAR falls below the white-noise line at the
        first taus, as a sensor's anti-alias or decimation filter makes it), eq. (14) plus
        the filter term the data need (LowPass or MovingAverage, by BIC) is fitted instead,
        so that the first taus still decide N; ``fit.chosen`` and ``fit.criterion`` say so.
        Where that model does not apply (a non-overlapping curve) such a start is cut instead
        (:func:`default_tau_range`); the skipped taus remain in ``Posterior.av`` and are
        judged by :meth:`Posterior.predictive_check`. On a curve with gaps every model
        (eq. (14) alone, with a filter, "auto", `extra`) has the exact covariance of the gap
        mask (:mod:`noisefit.avar_gaps`).
    level : credible level of ``Posterior.intervals``.
    units : rate units of the data; None: ``av.units``.

    Returns
    -------
    Posterior (method "avar"). The likelihood is the gamma copula on the exact covariance of
    the AVAR estimates at each parameter value (:mod:`noisefit.avar_likelihood`), with
    parameters sampled as log10 values; ``fit`` is an :class:`AvarFit`.
    """
    kw = dict(prior=prior, walkers=walkers, steps=steps, seed=seed, progress=progress,
              tau_min=tau_min, tau_max=tau_max, max_steps=max_steps, level=level)
    auto = isinstance(components, str) and components.strip().lower() == "auto"
    if auto or (extra is not None and len(tuple(extra)) > 0):
        return _model_posterior(av, "QNBKR" if auto else components, extra=() if auto else extra,
                                candidates="auto" if auto else None, units=units, **kw)
    names = parse_components(components)
    check_one_channel(av, "avar_posterior")
    if tau_min is None and getattr(av, "overlapping", True):
        deficit = filter_deficit(av)
        if deficit is not None:
            return _model_posterior(av, components, extra=(), candidates=FILTERS, units=units,
                                    why=f"a filtered start (AVAR {deficit[0]:.0%} below the "
                                        "white-noise line at the first tau)", **kw)
        kw["tau_min"] = float(av.tau[0])  # not filtered: every tau (detected once)
    return _five_term_posterior(av, names, units=units, **kw)


def _five_term_posterior(av, names, *, prior, walkers, steps, seed, progress, tau_min, tau_max,
                         max_steps, level, units) -> Posterior:
    """avar_posterior of eq. (14) alone, on the gamma-copula likelihood of avar_likelihood."""
    from noisefit.avar_likelihood import AvarLikelihood

    units = av.units if units is None else check_units(units)
    t_lo = default_tau_range(av)[0] if tau_min is None else float(tau_min)
    t_hi = float(av.tau[-1]) if tau_max is None else float(tau_max)
    fit_av = av.select(tau_min=t_lo, tau_max=t_hi)
    if fit_av.tau.size < len(names) + 1:
        raise ValueError(f"tau_min/tau_max = {t_lo}, {t_hi} s leave {fit_av.tau.size} taus for "
                         f"{len(names)} components; widen the range (the curve spans "
                         f"{av.tau[0]:g} .. {av.tau[-1]:g} s)")
    default = prior is None
    if default:
        prior = default_prior(fit_av, names)
    elif not isinstance(prior, LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    else:
        prior = prior.subset(names)
    t0 = time.perf_counter()
    lik = AvarLikelihood.from_av(fit_av, names=names)
    t_build = time.perf_counter() - t0
    rng = as_generator(seed)  # the first run draws what seed alone gives
    run = dict(walkers=walkers, steps=steps, max_steps=max_steps, progress=progress,
               method="avar", units=units, level=level)
    x0, how = _start_point(fit_av, names, prior)
    raw = sample_posterior(lik.batch, names, prior, x0, seed=rng, **run)
    tau_range = (float(fit_av.tau[0]), float(fit_av.tau[-1]))
    fit = AvarFit(tau_range=tau_range, n_tau_fit=int(fit_av.tau.size),
                  likelihood_build_seconds=t_build, start=how)
    lik_all = lik if fit_av.tau.size == av.tau.size else None
    upper = upper_limits_from_avar(raw.samples, raw.names, av, tau_range, prior=raw.prior)
    drop = unresolved_terms(raw.names, upper) if default else ()
    if drop:  # unresolved under the default prior: average the fits without them (avar_term_average)
        runs = []
        for names0 in reduced_names(names, drop):
            prior0 = prior.subset(names0)
            x00, _ = _start_point(fit_av, names0, prior0)
            runs.append(sample_posterior(lik.subset(names0).batch, names0, prior0, x00, seed=rng,
                                         **run))
        raw, fit = average_fits(raw, runs), fit._replace(averaged=drop)
        upper = upper_limits_from_avar(raw.samples, raw.names, av, tau_range, prior=raw.prior)
    return _finish(raw, av, fit, upper, tau_range, lik_all)


def _model_posterior(av, components, *, extra, candidates, prior, walkers, steps, seed, progress,
                     tau_min, tau_max, max_steps, level, units, why=None) -> Posterior:
    """avar_posterior with terms beyond eq. (14): given (`extra`), or chosen by forward
    selection over `candidates` (``components="auto"``, or the filter terms where `why` says
    the start of the curve is filtered)."""
    from noisefit import avar_model as am

    check_one_channel(av, "avar_posterior")
    units = av.units if units is None else check_units(units)
    if not getattr(av, "overlapping", True):
        raise ValueError("avar_posterior needs the overlapping AVAR (allan_variance(..., "
                         "overlapping=True)): the exact covariance is derived for it")
    if prior is not None and not isinstance(prior, LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    t_lo = float(av.tau[0]) if tau_min is None else float(tau_min)
    t_hi = float(av.tau[-1]) if tau_max is None else float(tau_max)
    fit_av = av.select(tau_min=t_lo, tau_max=t_hi)
    if candidates is not None:
        candidates = _auto_candidates(fit_av) if candidates == "auto" else candidates
        mm, selection = am.choose_model(fit_av, components, candidates,
                                        max_terms=1 if why else am.AUTO_MAX_TERMS)
        if prior is not None:  # the terms are chosen at the likelihood maximum; sample the
            mm = _given_model(fit_av, components, mm.model.extra, prior)  # caller's prior
        criterion = (f"{why or 'auto'}: eq. (14), then forward selection of "
                     f"{', '.join(candidates)} by BIC (a fall >= {am.AUTO_DELTA_BIC:g} with "
                     f"per-tau misfit, or >= {2 * am.AUTO_DELTA_BIC:g}) on the exact likelihood "
                     "at its maximum" + ("; the filter is modelled, no tau is cut" if why else ""))
    else:
        mm, selection, criterion = _given_model(fit_av, components, tuple(extra), prior), (), "given"
    post = am.fit_posterior(fit_av, mm, walkers=walkers, steps=steps, max_steps=max_steps,
                            seed=seed, progress=progress, units=units, level=level,
                            selection=selection, criterion=criterion, average=prior is None)
    if fit_av.tau.size != av.tau.size:
        import dataclasses

        lik = am.ModelLikelihood.from_av(mm.model, av)
        pred = am.ModelPredictive(av=av, theta=post.predictive.theta, likelihood=lik,
                                  tau_range=post.fit.tau_range)
        post = dataclasses.replace(post, predictive=pred, av=av)
    if candidates is not None:   # B that a rejected GaussMarkov fits as well: an upper limit
        post = am.limit_stand_ins(fit_av, mm, post, candidates)
        post = am.limit_filter_shapes(fit_av, post)   # shape terms inside the filter's taus
    return post


def _auto_candidates(av) -> tuple:
    """The candidates of ``components="auto"``: :data:`noisefit.avar_model.AUTO_CANDIDATES`,
    and FlickerPM (clock flicker phase noise) for clock data, which `allan_variance` marks
    with ``units="1"`` (fractional frequency, from ``data_type="phase"`` or ``"freq"``, and
    Stable32 curves); an IMU curve's candidates are unchanged."""
    from noisefit import avar_model as am

    if getattr(av, "units", None) == "1":
        return tuple(am.AUTO_CANDIDATES) + ("FlickerPM",)
    return tuple(am.AUTO_CANDIDATES)


def _given_model(fit_av, components, extra, prior):
    """The likelihood maximum of eq. (14) plus the given `extra` terms (their values are starts;
    a MovingAverage length stays fixed), under `prior` where it names a parameter."""
    from noisefit import avar_model as am

    model = am.AvarModel.make(components, extra, fit_av.dt)
    if fit_av.tau.size < len(model.names) + 1:
        raise ValueError(f"tau_min/tau_max leave {fit_av.tau.size} taus for "
                         f"{len(model.names)} parameters; widen the range")
    mprior = None
    if prior is not None:
        base = am.model_prior(fit_av, model)
        mprior = prior.with_bounds({n: prior.bounds.get(n, base.bounds[n]) for n in model.names})
    return am.fit_max(fit_av, model, mprior, fixed_l=True)


def _finish(post: Posterior, av, fit, upper: dict, tau_range, likelihood=None) -> Posterior:
    """The path's additions to a sampled posterior: fit info, upper limits, predictive."""
    import dataclasses

    pred = AvarPredictive.from_samples(av, post.samples, tau_range, likelihood)
    return dataclasses.replace(post, fit=fit, upper_limits=upper, predictive=pred, av=av)
