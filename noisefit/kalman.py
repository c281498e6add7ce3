"""Posterior of the noise parameters from the raw series, through the Kalman likelihood.

The second Bayesian path (the first is :func:`noisefit.avar_posterior`): the exact Gaussian
likelihood of the samples themselves (:mod:`noisefit.statespace`), sampled with the same
emcee driver, priors, stopping rule, warnings and :class:`~noisefit.bayes.Posterior` as the
AVAR path (:func:`noisefit.bayes.sample_posterior`), started from the maximum-likelihood
point found with the JAX gradient (scipy L-BFGS-B on log10 parameters, inside the prior box).

Long records: block means
    The sampler calls the likelihood for the whole ensemble at every step (a few thousand
    steps), so the default works on block means when the record is longer than
    ``max_samples`` (32768): ``m = ceil(n / max_samples)`` consecutive samples are averaged
    (one hour at 100 Hz: m = 11, 32727 block means of 0.11 s).
    Block means are interval means again (over ``m dt``), so the same model applies exactly
    for Q, N, K and R (and for B with its Gauss-Markov basis refitted at ``m dt``). What
    changes is which taus inform the fit: only ``tau >= m dt``. Long-tau terms (B, K, R) lose
    almost nothing; N is then estimated from ``n/m`` block means instead of n samples (its
    relative sd grows from about ``1/sqrt(2n)`` to ``1/sqrt(2n/m)``), and Q, whose AVAR
    3 Q^2/tau^2 matters only at the shortest taus, usually becomes an upper limit. On the
    20-minute records of benchmarks/calibration_kalman.py (block of 4) the 90% intervals of
    N and Q are about 2x and 5x wider (in log width) than the AVAR path's, those of B and K
    about equal, R's slightly narrower. ``block=1`` filters every sample (exact
    full-resolution posterior; the cost per likelihood call is proportional to n: one hour
    at 100 Hz with block=1 takes several times the 3-minute budget; ``max_samples=65536``
    took 2 minutes on the development machine). The block size used is in
    ``Posterior.diagnostics["block"]``.
    A spectral (Whittle) fast path is not implemented.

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
import functools
import math
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from noisefit import bayes
from noisefit._rng import as_generator
from noisefit.params import NAMES, NoiseParams, parse_components
from noisefit.statespace import _check_dt, _check_series, _drift_scale, _gls, _reml, _sums_for, build_loglik

__all__ = ["MAX_SAMPLES", "kalman_posterior", "maximum_likelihood"]

MAX_SAMPLES = 32768
"""Above this many samples the default posterior works on block means (module docstring)."""


@dataclasses.dataclass(frozen=True)
class MaximumLikelihood:
    """Maximum of the Kalman likelihood over log10 parameters inside a box.

    ``x`` (d,) log10 parameters in the order ``names``; ``params`` NoiseParams (R from the
    GLS drift); ``loglik``; ``trend`` (statespace.TrendEstimate at the maximum); ``success``,
    ``message``, ``n_evaluations`` from scipy's L-BFGS-B."""

    x: np.ndarray
    names: tuple
    params: NoiseParams
    loglik: float
    trend: object
    success: bool
    message: str
    n_evaluations: int


def _sampled_names(comps) -> tuple[str, ...]:
    return tuple(n for n in comps if n != "R")


def _to_params(x, names):
    idx = {n: k for k, n in enumerate(names)}
    return NoiseParams(**{n: (10.0 ** x[idx[n]] if n in idx else 0.0) for n in NAMES})


@functools.lru_cache(maxsize=32)
def _compiled(structure, names: tuple):
    """jit-compiled (vmapped log-likelihood, value and gradient of -loglik) over log10
    parameters, for one record structure: every dataset of that shape reuses them."""
    def one(x, data):
        return _reml(_sums_for(structure, _to_params(x, names), data), structure)

    def drift(x, data):
        # GLS drift slope (u/s) and its sd at x, as in statespace.KalmanLikelihood.trend
        beta, cov = _gls(_sums_for(structure, _to_params(x, names), data))
        scale = _drift_scale(structure)
        return beta[1] * scale, jnp.sqrt(cov[1, 1]) * scale

    batched = jax.jit(jax.vmap(one, in_axes=(0, None)))
    value_grad = jax.jit(jax.value_and_grad(lambda x, data: -one(x, data)))
    drifts = jax.jit(jax.vmap(drift, in_axes=(0, None)))
    return batched, value_grad, drifts


def _vectorised(lik, names, batch: int):
    """(W, d) log10 array -> (W,) numpy log-likelihoods, evaluated in chunks of `batch` rows
    (one compiled shape; emcee calls with half of the ensemble)."""
    fn = _compiled(lik.structure, tuple(names))[0]

    def call(X):
        out = bayes._in_batches(lambda c: fn(jnp.asarray(c), lik.data), X, batch)[0]
        return np.where(np.isnan(out), -np.inf, out)

    return call


def maximum_likelihood(lik, names, bounds, starts, *, evaluate=None) -> MaximumLikelihood:
    """L-BFGS-B on log10 parameters, with the JAX gradient, from the best of `starts`.

    `lik`: statespace.KalmanLikelihood; `names` the free parameters (not R); `bounds` (d, 2)
    log10 box; `starts` (k, d) candidate log10 points (the three best by likelihood are
    refined). `evaluate`: vectorised log-likelihood for ranking the starts (default: one by
    one). The compiled gradient is shared by every record of the same structure.
    """
    from scipy.optimize import minimize

    names = tuple(names)
    bounds = np.asarray(bounds, dtype=np.float64)
    value_grad = _compiled(lik.structure, names)[1]
    n_eval = 0

    def fun(x):
        nonlocal n_eval
        n_eval += 1
        v, g = value_grad(jnp.asarray(x, dtype=jnp.float64), lik.data)
        v = float(v)
        g = np.asarray(g, dtype=np.float64)
        if not math.isfinite(v) or not np.all(np.isfinite(g)):
            return 1e300, np.zeros_like(g)
        return v, g

    starts = np.atleast_2d(np.asarray(starts, dtype=np.float64))
    starts = np.clip(starts, bounds[:, 0], bounds[:, 1])
    if evaluate is not None:
        ll0 = evaluate(starts)
    else:
        ll0 = np.array([-fun(s)[0] for s in starts])
    order = np.argsort(-np.where(np.isfinite(ll0), ll0, -np.inf))[:3]
    best = None
    for k in order:
        res = minimize(fun, starts[k], jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": 500, "ftol": 1e-13, "gtol": 1e-7})
        if best is None or res.fun < best.fun:
            best = res
    x = np.asarray(best.x, dtype=np.float64)
    theta = _to_params(x, names)
    trend = lik.trend(theta)
    R = abs(trend.drift) if trend.drift is not None else 0.0
    return MaximumLikelihood(x=x, names=names, params=theta.replace(R=R), loglik=-float(best.fun),
                             trend=trend, success=bool(best.success), message=str(best.message),
                             n_evaluations=n_eval)


def kalman_posterior(y, dt: float, *, components="QNBKR", prior=None, walkers: int = 32,
                     steps: int | None = None, seed=0, progress: bool = False,
                     block="auto", max_samples: int = MAX_SAMPLES, max_steps: int = 20000,
                     units: str | None = None, flicker_per_decade: float = 2.0):
    """Posterior of the noise parameters from the raw series (Kalman likelihood + emcee).

    Parameters
    ----------
    y : array (n,), u
        Rate samples, ``y[k]`` = mean rate over ``[k dt, (k+1) dt]``; NaN = missing sample.
    dt : float, s
    components : str
        Letters of "QNBKR"; the others are fixed at zero. The bias is always estimated.
    prior : LogUniformPrior, optional
        Bounds (and knees) for every component. Default: ``bayes.default_prior`` of the
        AllanVariance of `y` (octave taus; with gaps, of the longest gap-free run), the
        same rule as the AVAR path. R is not sampled by emcee: its prior enters its draws
        given the others (module docstring).
    walkers, steps, seed, progress, max_steps :
        As :func:`noisefit.bayes.sample_posterior` (``steps=None``: run until 50
        autocorrelation times, ConvergenceWarning otherwise).
    block : "auto" or int
        Block-mean length m (module docstring). "auto": 1 up to `max_samples` samples,
        ``ceil(n / max_samples)`` above.
    units : str, optional
        Rate units of `y` (for reports).
    flicker_per_decade : corners per decade of the flicker basis.

    Returns
    -------
    Posterior (method "kalman"); ``diagnostics`` adds "block", "dt_used", "n_used",
    "ml" (the maximum-likelihood point, NoiseParams), "ml_loglik", "trend" (bias and drift
    with standard deviations at the ML point), "likelihood_method", "ml_seconds".
    """
    from noisefit.avar import allan_variance

    t0 = time.perf_counter()
    comps = parse_components(components)
    names = _sampled_names(comps)
    if not names:
        raise ValueError(f"components={components!r}: R alone is a regression, not noise; add "
                         "N, Q, B or K")
    dt = _check_dt(dt)
    y = _check_series(y, "y")
    n = y.shape[0]
    m = _block_size(block, n, max_samples)
    yb = _block_means_gaps(y, m)
    dt_b = m * dt
    if np.sum(~np.isnan(yb)) < 16:
        raise ValueError(f"y gives {int(np.sum(~np.isnan(yb)))} usable block means of {m} samples; "
                         "the posterior needs at least 16: use a smaller block or a longer record")
    av = allan_variance(_longest_run(y), dt, units=units)
    if prior is None:
        prior = bayes.default_prior(av, comps)
    elif not isinstance(prior, bayes.LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    else:
        prior = prior.subset(comps)  # every component needs bounds (R's are used for its draws)
    prior_r = prior.subset(["R"]) if "R" in comps else None
    prior = prior.subset(names)
    lik = build_loglik(yb, dt_b, components=comps, flicker_per_decade=flicker_per_decade)
    walkers = int(walkers)
    # emcee's stretch move evaluates half of the ensemble at a time: compile for that size
    evaluate = _vectorised(lik, names, max(1, walkers // 2))
    bounds = prior.log10_bounds
    rng = as_generator(seed)
    starts = np.vstack([_avar_start(av, comps, names, bounds), prior.sample(2 * walkers - 1, rng)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ml = maximum_likelihood(lik, names, bounds, starts, evaluate=evaluate)
    t_ml = time.perf_counter() - t0
    trend = ml.trend
    extra = {"diagnostics": {
        "block": m, "dt_used": dt_b, "n_used": int(np.sum(~np.isnan(yb))),
        "likelihood_method": lik.method, "ml": ml.params, "ml_loglik": ml.loglik,
        "ml_success": ml.success, "trend": trend._asdict(), "ml_seconds": t_ml,
        "informative_tau_min": dt_b,
    }, "kalman_likelihood": lik}
    post = bayes.sample_posterior(evaluate, names, prior, prior.clip(ml.x), walkers=walkers,
                                  steps=steps, max_steps=max_steps, seed=rng, progress=progress,
                                  method="kalman", av=av, extra=extra, units=units)
    if "R" in comps:
        post = _add_drift(post, lik, names, trend, rng, av, max(1, walkers // 2), prior_r)
    post.diagnostics["seconds_total"] = time.perf_counter() - t0
    return post


def _add_drift(post, lik, names, trend, rng, av, batch, prior_r=None):
    """R draws appended to samples, chains and names (module docstring): for each posterior
    draw theta_j of the sampled parameters, one draw of R given theta_j (:func:`_draw_r`)."""
    w, d_, _ = post.chains.shape
    drifts = _compiled(lik.structure, tuple(names))[2]
    drift, sd = bayes._in_batches(lambda c: drifts(jnp.asarray(c), lik.data),
                                  post.chains.reshape(w * d_, -1), batch)
    ok = np.isfinite(drift) & np.isfinite(sd)
    drift = np.where(ok, drift, trend.drift)  # a draw whose GLS fails: the ML point's
    sd = np.where(ok, sd, trend.drift_sd)
    r = _draw_r(drift, sd, prior_r, rng).reshape(w, d_)
    r = np.maximum(r, np.finfo(float).tiny)
    samples = dict(post.samples)
    samples["R"] = r.reshape(-1)
    chains = np.concatenate([post.chains, np.log10(r)[:, :, None]], axis=2)
    names = (*post.names, "R")
    upper = dict(post.upper_limits)
    upper["R"] = bayes._upper_limits(samples, names, av)["R"] if av is not None else False
    diag = dict(post.diagnostics)
    diag["R_method"] = ("GLS drift slope (diffuse drift state, smoothed) and its sd at each "
                        "posterior draw, then R from that likelihood x R's prior; not sampled "
                        "by emcee")
    return dataclasses.replace(post, samples=samples, chains=chains, names=names,
                               upper_limits=upper, diagnostics=diag)


# log10 grid of R for the conditional posterior (0.0015 decades, 0.35%, across 3 decades)
_R_GRID = 2048


def _draw_r(drift, sd, prior_r, rng) -> np.ndarray:
    """One draw of R = |slope| per row given the GLS slope estimate `drift` (u/s) and its sd.

    The drift likelihood is N(drift; g, sd^2) in the signed slope g; R = |g| has likelihood
    phi((drift - R)/sd) + phi((drift + R)/sd). Without a prior for R (``prior_r`` None) the
    slope has a flat prior: R = |drift + sd z|. With one (a LogUniformPrior of R, the
    AVAR path's prior), R is drawn from likelihood x prior on a fine log10 grid inside its
    bounds (inverse CDF, uniform within the grid cell)."""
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


def _block_size(block, n: int, max_samples: int) -> int:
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


def _block_means_gaps(y: np.ndarray, m: int) -> np.ndarray:
    if m == 1:
        return y
    nb = y.shape[0] // m
    return y[: nb * m].reshape(nb, m).mean(axis=1)   # a block with a NaN is NaN (a gap)


def _longest_run(y: np.ndarray) -> np.ndarray:
    ok = ~np.isnan(y)
    if ok.all():
        return y
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    k = int(np.argmax(ends - starts))
    return y[starts[k]:ends[k]]


def _avar_start(av, comps, names, bounds) -> np.ndarray:
    """A start from the weighted least-squares fit of the AVAR (classic.lsq_fit), with terms it
    sets to zero placed one decade above the prior floor."""
    x = bounds[:, 0] + 1.0
    try:
        from noisefit.classic import lsq_fit

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = lsq_fit(av, components="".join(comps))
        for k, n in enumerate(names):
            v = getattr(est.params, n)
            if v is not None and v > 0 and math.isfinite(v):
                x[k] = math.log10(v)
    except Exception:  # noqa: BLE001 - the start is only a hint; the random starts remain
        pass
    return np.clip(x, bounds[:, 0], bounds[:, 1])[None, :]
