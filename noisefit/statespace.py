"""The noise components as one linear Gaussian state-space model; the exact Kalman likelihood.

Data convention (design.md): ``y[k]``, k = 0..n-1, is the mean rate over ``[k dt, (k+1) dt]``
in rate units ``u``. Every component of eq. (14) (Siraya 2020; IEEE Std 952-1997 Annex C) is
written as a state-space term of these interval means (:mod:`noisefit.statespace_model`): N
the measurement noise, Q an MA(1) in two states, K the exact interval mean of a Wiener rate in
two states, B a sum of first-order Gauss-Markov states (:mod:`noisefit.statespace_flicker`);
so are the terms beyond eq. (14), ``extra=`` (:mod:`noisefit.statespace_extra`). The unknown
bias and the drift ``R t`` are a regression with a diffuse prior, and the likelihood is the
restricted (REML, de Jong 1991, Biometrika 75:165) density of the series with the regression
removed (:mod:`noisefit.kalman_reml`): it does not depend on R (nor on the bias), whose
estimate is the GLS (smoothed diffuse state) slope, :meth:`KalmanLikelihood.trend`.

Two evaluations of the same number:

* ``method="exact"``: the textbook time-varying Kalman filter (``lax.scan`` over the samples,
  :mod:`noisefit.kalman_exact`), the regression columns filtered alongside the data (de
  Jong's augmented filter); NaN samples are gaps (prediction without update). O(n s^3).
* ``method="fast"`` (what ``"auto"`` picks when N is in the model and the record has at most
  :data:`MAX_SEGMENTS` runs of samples between gaps, :mod:`noisefit.kalman_fast`): exact to
  rounding, not to a tolerance (tests: 1e-13 relative). The steady-state filter (gain from
  the DARE by doubling) runs in blocks of :data:`BLOCK` samples by matrix products, and the
  transient after the start and after each gap is added exactly (Woodbury and the
  determinant lemma); for 10^6 samples of the 17-state QNBKR model 0.03 s against about 5 s
  for the scan (benchmarks/bench_kalman.py).

Here: :func:`build_loglik` (validate a series once, get a :class:`KalmanLikelihood`, a pure
function of the parameters), :func:`kalman_loglik` (one call), and
:meth:`KalmanLikelihood.log10`, the samplers' view (:class:`Log10Kalman`,
:mod:`noisefit.kalman_log10`); records are prepared by :mod:`noisefit.statespace_data`.
The names of those modules that used to live here are importable from here as before.
All of it is JAX in float64, jit-, grad- and vmap-able in the parameters; a value that
cannot be evaluated is ``-inf``, never NaN.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from noisefit import theory
from noisefit.kalman_exact import filter_loglik  # noqa: F401  (public name kept at its old path)
from noisefit.kalman_fast import BLOCK, MAX_SEGMENTS
from noisefit.kalman_log10 import Log10Kalman
from noisefit.kalman_reml import RecordStructure, TrendEstimate, compiled_likelihood, drift_scale
from noisefit.params import NoiseParams, parse_components
from noisefit.statespace_data import (  # noqa: F401  (public names kept at their old path)
    block_means,
    check_params,
    check_scale,
    longest_run,
    regression_columns,
    runs,
)
from noisefit.statespace_extra import (  # noqa: F401  (public names kept at their old path)
    EXTRA_STATES,
    check_extra_values,
    extra_param_names,
    extra_spec,
)
from noisefit.statespace_flicker import (  # noqa: F401  (public names kept at their old path)
    FLICKER_TOLERANCE,
    FlickerBasis,
    flicker_basis,
    flicker_span,
)
from noisefit.statespace_model import (  # noqa: F401  (public names kept at their old path)
    CorrelatedStateSpaceMatrices,
    StateSpaceMatrices,
    StateSpaceModel,
    build_model,
)
from noisefit.theory import FLICKER_COEF  # noqa: F401  (public name kept at its old path)
from noisefit.validation import check_dt, check_series

__all__ = [
    "BLOCK", "EXTRA_STATES", "FLICKER_TOLERANCE", "MAX_SEGMENTS", "CorrelatedStateSpaceMatrices",
    "FlickerBasis", "KalmanLikelihood", "StateSpaceMatrices", "StateSpaceModel", "TrendEstimate",
    "block_means", "build_loglik", "build_model", "extra_param_names", "extra_spec",
    "filter_loglik", "flicker_basis", "kalman_loglik",
]


@dataclasses.dataclass(frozen=True, eq=False)
class KalmanLikelihood:
    """The restricted Kalman log-likelihood of one series, as a pure function of the params.

    Build with :func:`build_loglik`. Calling it with a NoiseParams (float or traced fields:
    jit, grad, vmap) returns the log-likelihood (a JAX scalar); :meth:`trend` gives the GLS
    bias and drift. ``model`` and ``structure`` are static; ``data`` the arrays.
    """

    structure: RecordStructure
    data: Any
    extra: tuple = ()

    @property
    def model(self) -> StateSpaceModel:
        return self.structure.model

    @property
    def method(self) -> str:
        return self.structure.method

    def _extra(self, extra):
        if not self.model.extra:
            if extra:
                raise ValueError("extra terms given, but this likelihood was built without "
                                 "them: build_loglik(..., extra=terms)")
            return None
        return check_extra_values(self.extra if extra is None else extra, self.model.extra)

    def __call__(self, params: NoiseParams, extra=None) -> jax.Array:
        """Log-likelihood at `params` and, for a model with extra terms, at their values
        `extra` (a tuple of noisefit.theory terms of the kinds, order and MovingAverage L
        the likelihood was built with; floats or tracers). ``None``: the build-time terms."""
        theta = check_params(params, self.model.components)
        terms = self._extra(extra)
        if terms is None:
            return compiled_likelihood(self.structure)["loglik"](theta, self.data)
        return compiled_likelihood(self.structure)["loglik"](theta, self.data, terms)

    def trend(self, params: NoiseParams, extra=None) -> TrendEstimate:
        """GLS estimate of the bias (u, at mid-record) and drift slope (u/s) at `params`:
        the smoothed estimate of the diffuse regression states, with its standard deviation
        (``(X' Sigma^-1 X)^-1``). `extra` as in :meth:`__call__`."""
        theta = check_params(params, self.model.components)
        terms = self._extra(extra)
        fn = compiled_likelihood(self.structure)["trend"]
        beta, cov = fn(theta, self.data) if terms is None else fn(theta, self.data, terms)
        beta = np.asarray(beta)
        sd = np.sqrt(np.diag(np.asarray(cov)))
        if self.structure.p == 1:
            return TrendEstimate(float(beta[0]), float(sd[0]), None, None)
        scale = drift_scale(self.structure)
        return TrendEstimate(float(beta[0]), float(sd[0]), float(beta[1] * scale),
                             float(sd[1] * scale))

    def log10(self, names, batch: int = 16) -> Log10Kalman:
        """This likelihood over log10 parameters `names` (the sampled ones; R is a
        regression, never among them): :class:`Log10Kalman`."""
        names = tuple(names)
        allowed = extra_param_names(self.extra) if self.model.extra else ()
        bad = [n for n in names if (n not in self.model.components or n == "R")
               and n not in allowed]
        if bad:
            more = f"; extra parameters: {list(allowed)}" if allowed else ""
            raise ValueError(f"names {bad} are not sampled noise components of this model "
                             f"({''.join(self.model.components)}; R is a regression{more})")
        return Log10Kalman(self, names, int(batch))


def build_loglik(y, dt: float, *, components="QNBKR", method: str = "auto",
                 flicker_per_decade: float = 2.0, n_span: int | None = None,
                 block: int = BLOCK, extra=(), averaged: int = 1) -> KalmanLikelihood:
    """Validate a series and build its Kalman likelihood (:class:`KalmanLikelihood`).

    `y` (n,) rate samples in ``u`` (interval means, design.md), NaN = missing sample (gap);
    `dt` (s); `components` as in :func:`kalman_loglik`; `method` "auto" | "exact" | "fast";
    `n_span`: record length the flicker basis is designed for (default: len(y)); `block`:
    block length of the fast path; `extra`: terms beyond eq. (14) (as in
    :func:`kalman_loglik`): their kinds, order and MovingAverage L fix the model, their
    values are the likelihood's defaults (``lik(params)``; ``lik(params, extra=terms)`` for
    other values, traced); `averaged`: samples of the process per sample of `y` when `y`
    holds block means (the flicker basis then fits their AVAR, :func:`flicker_basis`).
    """
    terms = theory.check_extra(extra)
    comps = parse_components(components)
    dt = check_dt(dt)
    y = check_series(y, "y")
    check_scale(y)
    n = y.shape[0]
    if method not in ("auto", "exact", "fast"):
        raise ValueError(f"method={method!r}: use 'auto', 'exact' or 'fast'")
    block = int(block)
    if block < 2:
        raise ValueError(f"block={block}: use a block length >= 2 (64 is the default)")
    model = build_model(comps, dt, n if n_span is None else int(n_span),
                        flicker_per_decade=float(flicker_per_decade), extra=terms,
                        averaged=averaged)
    if model.n_states == 0:
        raise ValueError(f"components={''.join(comps)!r}: the Kalman model needs at least one "
                         "stochastic term (N, Q, B or K)")
    ok = ~np.isnan(y)
    X = model.regressors(n)
    p = X.shape[1]
    n_obs = int(ok.sum())
    if n_obs < p + 2:
        raise ValueError(f"y has {n_obs} finite samples; the Kalman likelihood needs at least "
                         f"{p + 2} (bias{' and drift' if p == 2 else ''} are estimated)")
    Xo = X[ok]
    sign, logdet_xtx = np.linalg.slogdet(Xo.T @ Xo)
    if sign <= 0:  # pragma: no cover - only for p = 2 with all samples at one time
        raise ValueError("y: the observed samples cannot separate bias and drift")
    Yfull = np.concatenate([np.where(ok, y, 0.0)[:, None], X], axis=1)
    starts, lengths, gaps = runs(ok)
    if method == "auto":
        method = "fast" if (model.has_white and len(lengths) <= MAX_SEGMENTS) else "exact"
    if method == "fast" and not model.has_white:
        raise ValueError("method='fast' needs N (white rate noise) in components: the steady-state "
                         "solver divides by its variance; use method='exact'")
    if method == "fast":
        data = tuple(jnp.asarray(Yfull[s0:s0 + ln, 0]) for s0, ln in zip(starts, lengths))
        columns = tuple(regression_columns(model, n, s0) for s0 in starts)
        st = RecordStructure(model, "fast", n, n_obs, p, float(logdet_xtx), tuple(gaps),
                             tuple(lengths), columns, block)
    else:
        data = (jnp.asarray(Yfull), jnp.asarray(ok))
        st = RecordStructure(model, "exact", n, n_obs, p, float(logdet_xtx), (), (), (), block)
    return KalmanLikelihood(structure=st, data=data, extra=terms)


def kalman_loglik(params: NoiseParams, y, dt: float, *, components="QNBKR", method: str = "auto",
                  flicker_per_decade: float = 2.0, n_span: int | None = None,
                  extra=()) -> jax.Array:
    """Exact log-likelihood of interval-mean rate samples under the five-term noise model.

    Parameters
    ----------
    params : NoiseParams
        Q [u s], N [u s^1/2], B [u], K [u s^-1/2] (floats, or JAX tracers under jit/grad/vmap).
        Components not in `components` are ignored (fixed at zero); R does not enter (the
        drift is a diffuse regression, see the module docstring).
    y : array (n,), u
        ``y[k]`` = mean rate over ``[k dt, (k+1) dt]``; NaN marks a missing sample (a gap:
        prediction without update). inf is an error.
    dt : float, s
    components : str
        Letters of "QNBKR". The unknown bias is always estimated (diffuse); with R a drift
        slope too.
    method : "auto" | "exact" | "fast"
        See the module docstring; both give the same value (to ~1e-10 relative).
    flicker_per_decade, n_span : the flicker basis (:func:`flicker_basis`).
    extra : tuple of noisefit.theory terms, optional
        Terms beyond eq. (14), with their values (floats or tracers: jit/grad-able; the
        MovingAverage L is static): ``GaussMarkov(sigma, Tc)``, ``Sinusoid(A, f0)`` (random
        phase), and at most one filter on the white part, ``MovingAverage(L)`` or
        ``LowPass(a)`` (needs N in `components`). The model's AVAR is then
        ``theory.avar(params, tau, dt=dt, extra=extra)`` (module docstring).

    Returns
    -------
    JAX float64 scalar: the restricted (diffuse, de Jong 1991) log-likelihood, ``-inf`` where it
    cannot be evaluated. Differences between parameter values equal those of the dense
    multivariate normal density of the regression-free contrasts of `y`.

    For repeated calls on one series (optimisers, samplers) use :func:`build_loglik` once.
    """
    return build_loglik(y, dt, components=components, method=method,
                        flicker_per_decade=flicker_per_decade, n_span=n_span,
                        extra=extra)(params)
