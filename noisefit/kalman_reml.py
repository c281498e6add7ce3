"""The restricted (diffuse) Kalman log-likelihood from the filter's sums, compiled per record.

**bias** (unknown constant) and **R** (drift ``R t``): deterministic, so they are a
regression ``X beta`` with a diffuse (flat) prior on beta, never states of a Riccati
equation (design.md's trap). The likelihood is the restricted (REML, de Jong 1991 "The
likelihood for a state space model", Biometrika 75:165) density of the series with the
regression removed::

    l = -1/2 [ (n - p) log 2 pi + log|Sigma| + log|X' Sigma^-1 X| - log|X' X|
               + y' (Sigma^-1 - Sigma^-1 X (X' Sigma^-1 X)^-1 X' Sigma^-1) y ]

(the density of ``A' y`` for any orthonormal basis A of the contrasts, ``A' X = 0``); it
equals ``lim_{kappa -> inf} [l_kappa + (p/2) log(2 pi kappa)] + (1/2) log|X'X|`` for a
``N(0, kappa I)`` prior on beta, and Durbin & Koopman's exact diffuse log-likelihood plus
the same constant. It does not depend on R (nor on the bias): R's estimate is the GLS
(smoothed diffuse state) slope, :meth:`noisefit.statespace.KalmanLikelihood.trend`
(:func:`gls` here).

In the filter's terms (:class:`noisefit.kalman_exact.FilterSums` of the data and the
regression columns: ``S_yy``, ``S_Xy``, ``S_XX``), ``log|Sigma| = sum log F_k``,
``X' Sigma^-1 X = S_XX`` and the quadratic form is ``S_yy - S_Xy' S_XX^-1 S_Xy``
(:func:`reml`); the GLS coefficients are ``S_XX^-1 S_Xy`` (:func:`gls`). The sums come
from the exact filter (:mod:`noisefit.kalman_exact`) or the fast path
(:mod:`noisefit.kalman_fast`), as the record's :class:`RecordStructure` says;
:func:`compiled_likelihood` is the one jit cache of the Kalman path.

Everything is JAX in float64 (``import noisefit`` enables it), jit-, grad- and vmap-able in
the parameters; inputs are validated in Python before tracing; a value that cannot be
evaluated is ``-inf``, never NaN.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from noisefit.kalman_exact import FilterSums, exact_sums
from noisefit.kalman_fast import fast_sums
from noisefit.params import NoiseParams
from noisefit.statespace_extra import terms_from_log10
from noisefit.statespace_model import StateSpaceModel

__all__ = ["RecordStructure", "TrendEstimate", "compiled_likelihood", "drift_scale", "gls",
           "reml"]

_LOG2PI = math.log(2.0 * math.pi)


class RecordStructure(NamedTuple):
    """Static (hashable) description of the data: what the compiled function depends on
    (the model, "exact" or "fast", n samples, n_obs observed, p regression columns,
    log|X'X| of the observed rows, and for the fast path the runs and the block length)."""

    model: StateSpaceModel
    method: str
    n: int
    n_obs: int
    p: int
    logdet_xtx: float
    gaps: tuple       # fast: missing samples before each run
    lengths: tuple    # fast: run lengths
    columns: tuple    # fast: per run, (c0, c1) of the regression columns c0 + c1 j
    block: int


class TrendEstimate(NamedTuple):
    """GLS (= smoothed diffuse state) estimate of the bias and the drift slope.

    ``bias`` (u) at the middle of the record and its standard deviation; ``drift`` (u/s) the
    slope of ``R t`` (signed) and its standard deviation (None without R in the model)."""

    bias: float
    bias_sd: float
    drift: float | None
    drift_sd: float | None


def reml(sums: FilterSums, st: RecordStructure):
    """The restricted log-likelihood (module docstring) from the filter's sums; ``-inf``
    where it is not finite (a JAX scalar)."""
    S = sums.S
    p = st.p
    Syy = S[0, 0]
    SXy = S[1:, 0]
    SXX = S[1:, 1:]
    Lc = jnp.linalg.cholesky(SXX)
    logdet_sxx = 2.0 * jnp.sum(jnp.log(jnp.diag(Lc)))
    z = jax.scipy.linalg.solve_triangular(Lc, SXy, lower=True)
    ll = -0.5 * ((st.n_obs - p) * _LOG2PI + sums.logdet + logdet_sxx - st.logdet_xtx
                 + Syy - z @ z)
    return jnp.where(jnp.isfinite(ll), ll, -jnp.inf)


def _sums_for(st: RecordStructure, params: NoiseParams, data, extra=()) -> FilterSums:
    """The filter's sums of the record `data` at `params` (and the extra terms' values)."""
    mats = st.model.matrices(params, extra=extra) if st.model.extra else st.model.matrices(params)
    if st.method == "exact":
        Y, ok = data
        return exact_sums(mats, Y, ok)
    return fast_sums(mats, data, st)


@functools.lru_cache(maxsize=64)
def compiled_likelihood(st: RecordStructure, names: tuple | None = None) -> dict:
    """The one jit cache of the Kalman path, per record structure (every dataset of that
    shape reuses it): ``loglik`` and ``trend`` of NoiseParams; with `names` (sampled log10
    parameters, :func:`noisefit.priors.to_params`) also ``batch`` (vmapped loglik),
    ``value_grad`` (of minus loglik), and with a drift column ``batch_drift`` (vmapped
    loglik, GLS drift slope and its sd in u/s, from the same filter pass).

    With extra terms every function of `names` takes a third argument, ``base``: the
    likelihood's build-time terms, whose fields not in `names` keep their values (an
    argument, so that values never recompile); the sampled fields come from x (log10)."""
    from noisefit.priors import to_params

    def loglik(params, data, extra=()):
        return reml(_sums_for(st, params, data, extra), st)

    def trend(params, data, extra=()):
        return gls(_sums_for(st, params, data, extra))

    fns = {"loglik": jax.jit(loglik), "trend": jax.jit(trend)}
    if names is None:
        return fns

    def at(x, base):
        """NoiseParams and the extra terms' values at the log10 point x."""
        terms = terms_from_log10(x, names, base[0]) if base else ()
        return to_params(x, names), terms

    def one(x, data, *base):
        params, terms = at(x, base)
        return loglik(params, data, terms)

    def slope(beta, cov):
        scale = drift_scale(st)
        return beta[1] * scale, jnp.sqrt(cov[1, 1]) * scale

    def with_drift(x, data, *base):
        params, terms = at(x, base)
        sums = _sums_for(st, params, data, terms)
        return (reml(sums, st), *slope(*gls(sums)))

    axes = (0, None, None) if st.model.extra else (0, None)
    fns["batch"] = jax.jit(jax.vmap(one, in_axes=axes))
    if st.p == 2:
        fns["batch_drift"] = jax.jit(jax.vmap(with_drift, in_axes=axes))
    fns["value_grad"] = jax.jit(jax.value_and_grad(lambda x, data, *base: -one(x, data, *base)))
    return fns


def gls(sums: FilterSums):
    """GLS regression coefficients (bias in u, drift column) and their covariance
    ``(X' Sigma^-1 X)^-1`` from the filter's sums; the drift column is ``t / (n dt) - 1/2``,
    so its coefficient times :func:`drift_scale` is the slope in u/s."""
    S = sums.S
    cov = jnp.linalg.inv(S[1:, 1:])
    return cov @ S[1:, 0], cov


def drift_scale(st: RecordStructure) -> float:
    """Factor from the drift column's coefficient to the slope in u/s (1 / record length)."""
    return 1.0 / (st.n * st.model.dt)
