"""The exact (time-varying) Kalman filter of the state-space noise model: ``method="exact"``.

The textbook Kalman filter (``lax.scan`` over the samples) of the model of
:mod:`noisefit.statespace_model`, the regression columns filtered alongside the data with
the same gains (de Jong 1991, "The likelihood for a state space model", Biometrika 75:165:
the augmented filter); NaN samples are gaps (prediction without update). O(n s^3).

Predicted form ``x[k+1] = A x[k] + w``, ``y[k] = H x[k] + v``: innovation ``v_k = y_k - H x``,
variance ``F_k = H P H' + r``. With correlated noises (``Cov(w[k], v[k]) = S``, the terms
beyond eq. (14)) the one-step predictor has gain ``G = (A P H' + S) / F`` and
``P' = A P A' + Qs - F G G'`` (Anderson & Moore, "Optimal Filtering", 1979); without S the
filter is the update-then-predict form, bit for bit what it always was.

What the likelihoods need are two sums over the observed samples (:class:`FilterSums`):
``sum log F_k`` and ``sum v_k v_k' / F_k`` for the data and regression columns together.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from noisefit.statespace_model import StateSpaceMatrices, noise_cross

__all__ = ["FilterSums", "exact_sums", "filter_loglik"]

_LOG2PI = math.log(2.0 * math.pi)


class FilterSums(NamedTuple):
    """The Kalman filter's sums over the observed samples: ``logdet`` = sum of log F_k
    (F_k in u^2), ``S`` (c, c) = sum of v_k v_k' / F_k over the c = 1 + p filtered columns
    (the data, then the p regression columns)."""

    logdet: Any
    S: Any


def exact_sums(mats: StateSpaceMatrices, Y, ok) -> FilterSums:
    """Time-varying Kalman filter over all samples (gaps: predict only), columns of Y filtered
    with the same gains (de Jong's augmented filter). Y (n, c) with zeros at gaps, ok (n,)
    bool; `mats` from :meth:`noisefit.statespace_model.StateSpaceModel.matrices` (with an S:
    the correlated-noise predictor, module docstring)."""
    A, H, Qs, r, P0 = mats[:5]
    Sx = noise_cross(mats)
    if Sx is not None:
        return _exact_sums_correlated(A, H, Qs, r, P0, Sx, Y, ok)

    def advance(x, P, v, PH, F, okk):
        Kg = PH / F
        x_u = x + Kg[:, None] * v[None, :]
        P_u = P - jnp.outer(Kg, PH)
        x = jnp.where(okk, x_u, x)
        P = jnp.where(okk, P_u, P)
        return A @ x, A @ P @ A.T + Qs

    return _scan_sums(advance, H, r, P0, Y, ok)


def _exact_sums_correlated(A, H, Qs, r, P0, Sx, Y, ok) -> FilterSums:
    """:func:`exact_sums` with correlated process and measurement noise, Cov(w[k], v[k]) =
    Sx: the one-step predictor with gain G = (A P H' + Sx)/F (gaps: predict only)."""

    def advance(x, P, v, PH, F, okk):
        G = (A @ PH + Sx) / F
        Ax = A @ x
        APA = A @ P @ A.T + Qs
        x = jnp.where(okk, Ax + G[:, None] * v[None, :], Ax)
        return x, jnp.where(okk, APA - F * jnp.outer(G, G), APA)

    return _scan_sums(advance, H, r, P0, Y, ok)


def _scan_sums(advance, H, r, P0, Y, ok) -> FilterSums:
    """The scan both filters share: innovation ``v = y - H x`` and its variance F, the sums
    over observed samples, and ``advance(x, P, v, PH, F, ok) -> (x, P)``, the filter's step
    to the next predicted state (covariance symmetrised)."""
    s = P0.shape[0]
    c = Y.shape[1]

    def step(carry, inp):
        x, P, logdet, S = carry
        yk, okk = inp
        v = yk - H @ x
        PH = P @ H
        F = H @ PH + r
        x, P = advance(x, P, v, PH, F, okk)
        logdet = logdet + jnp.where(okk, jnp.log(F), 0.0)
        S = S + jnp.where(okk, jnp.outer(v, v) / F, 0.0)
        return (x, 0.5 * (P + P.T), logdet, S), None

    init = (jnp.zeros((s, c)), P0, jnp.zeros(()), jnp.zeros((c, c)))
    (_, _, logdet, S), _ = jax.lax.scan(step, init, (Y, ok))
    return FilterSums(logdet, S)


def filter_loglik(mats: StateSpaceMatrices, y) -> jax.Array:
    """Plain Kalman log-likelihood (known start ``x[0] ~ N(0, P0)``, no regression) of a 1-D
    series `y` (u, NaN = gap), summed over the observed samples:
    ``-1/2 sum (log 2 pi + log F_k + v_k^2 / F_k)``. The reference that filterpy and
    statsmodels are checked against (tests); `mats` from
    :meth:`noisefit.statespace_model.StateSpaceModel.matrices`."""
    y = np.asarray(y, dtype=np.float64)
    ok = ~np.isnan(y)
    sums = exact_sums(mats, jnp.asarray(np.where(ok, y, 0.0))[:, None], jnp.asarray(ok))
    return -0.5 * (ok.sum() * _LOG2PI + sums.logdet + sums.S[0, 0])
