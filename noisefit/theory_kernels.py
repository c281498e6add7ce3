"""Cancellation-free kernels of the theoretical AVAR curves, and the checks of ``tau`` they share.

Shared by the five-term curves (:mod:`noisefit.theory`), the terms beyond eq. (14)
(:mod:`noisefit.theory_extra`) and the state-space terms (:mod:`noisefit.statespace_extra`):

* :func:`gm_continuous_unit`: AVAR per sigma^2 of a continuous first-order Gauss-Markov rate
  averaged over tau (IEEE Std 952-1997 Annex C, exponentially correlated noise),
  ``g(r)/r^2`` with ``r = tau/T`` and ``g(x) = 2x - 3 + 4 e^-x - e^-2x``;
* :func:`ar1_unit`: AVAR per sigma^2 of m-sample means of the AR(1) sequence
  ``x[k+1] = e^-a x[k] + w`` (design.md, "Numerical notes"),
  ``[e^-a g(m a) + 2 m e^-a (sinh a - a)] / (m^2 (1 - e^-a)^2)``;

both with Taylor series below 1 where the closed forms cancel (relative error ~1e-15), and
evaluated by :func:`horner`. :func:`check_tau` validates averaging times in Python before any
tracing (positive, finite, and with ``dt`` positive integer multiples of it).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from noisefit.validation import check_dt, is_tracer

__all__ = ["REL_TOL_MULTIPLE", "ar1_unit", "check_tau", "gm_continuous_unit", "horner"]

REL_TOL_MULTIPLE = 1e-8
"""How close tau/dt must be to an integer (relative) to count as ``tau = m dt``."""

# g(x)/x^3 = sum_{k>=3} (-1)^k (4 - 2^k) x^(k-3) / k!   (from 4 e^-x - e^-2x), for x < 1
_G_SERIES = tuple((-1) ** k * (4 - 2**k) / math.factorial(k) for k in range(3, 34))
# (sinh a - a)/a^2 = sum_{k>=1} a^(2k-1) / (2k+1)!, for a < 1
_SH_SERIES = tuple(1.0 / math.factorial(2 * k + 1) for k in range(1, 12))


def horner(coefs, x):
    """The polynomial ``sum_k coefs[k] x^k`` by Horner's rule (JAX; `x` any shape, the
    coefficients Python floats, lowest order first)."""
    acc = jnp.zeros_like(x) + coefs[-1]
    for c in coefs[-2::-1]:
        acc = acc * x + c
    return acc


def _g_over_x3(x):
    """(2x - 3 + 4 e^-x - e^-2x) / x^3 for x > 0, accurate for every x (series below 1)."""
    small = x < 1.0
    xs = jnp.where(small, x, 0.5)
    xl = jnp.where(small, 2.0, x)
    series = horner(_G_SERIES, xs)
    direct = (2.0 * xl - 3.0 + 4.0 * jnp.exp(-xl) - jnp.exp(-2.0 * xl)) / xl**3
    return jnp.where(small, series, direct)


def gm_continuous_unit(r):
    """AVAR / sigma^2 (dimensionless) of a continuous first-order GM averaged over tau,
    ``r = tau/T``: ``g(r)/r^2 = r * (g(r)/r^3)`` (IEEE Std 952-1997 Annex C)."""
    return r * _g_over_x3(r)


def ar1_unit(a, m):
    """AVAR / sigma^2 (dimensionless) of m-sample means of a stationary AR(1) with
    ``phi = exp(-a)``: ``[e^-a g(m a) + 2 m e^-a (sinh a - a)] / (m^2 (1 - e^-a)^2)``, both
    terms >= 0 (design.md), without cancellation for any ``a > 0``."""
    ea = jnp.exp(-a)
    u = -jnp.expm1(-a)                       # 1 - phi, exact for small a
    x = m * a
    # term 1: e^-a g(x) / (m^2 u^2) = e^-a m a (a/u)^2 g(x)/x^3  (no underflow for tiny a)
    a_over_u = a / u
    term1 = ea * m * a * a_over_u**2 * _g_over_x3(x)
    # term 2: 2 m e^-a (sinh a - a) / (m^2 u^2)
    small = a < 1.0
    a_s = jnp.where(small, a, 0.5)
    a_l = jnp.where(small, 2.0, a)
    sh_small = ea * a_over_u**2 * horner(_SH_SERIES, a_s * a_s) * a_s  # e^-a (sinh a - a)/u^2
    u_l = -jnp.expm1(-a_l)
    e_l = -0.5 * jnp.expm1(-2.0 * a_l) - a_l * jnp.exp(-a_l)           # e^-a (sinh a - a)
    sh_large = e_l / u_l**2
    term2 = 2.0 * jnp.where(small, sh_small, sh_large) / m
    return term1 + term2


def check_tau(tau, dt):
    """Validate averaging times `tau` (s) against the sample interval `dt` (s, or None).

    Returns (tau as a float64 array, m) where m is the int64 array tau/dt, or None without
    `dt` (then a traced `tau` is allowed). Raises TypeError or ValueError with the fix."""
    if dt is not None:
        dt_f = check_dt(dt)
    if is_tracer(tau):
        if dt is not None:
            raise TypeError("tau must be concrete (a NumPy array or list, not traced through "
                            "jit/vmap/grad) when dt is given: the discrete flicker term needs "
                            "the integers m = tau/dt; close over tau instead of tracing it")
        return jnp.asarray(tau, dtype=jnp.float64), None
    try:
        t = np.asarray(tau, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"tau must be an array of seconds, not {type(tau).__name__}") from None
    bad = ~(np.isfinite(t) & (t > 0))
    if np.any(bad):
        i = int(np.flatnonzero(bad.ravel())[0])
        raise ValueError(f"tau must be positive and finite (seconds): {int(bad.sum())} value(s) "
                         f"are not, the first tau[{i}] = {t.ravel()[i]!r}")
    if dt is None:
        return jnp.asarray(t), None
    ratio = t / dt_f
    m = np.rint(ratio)
    off = (m < 1) | (np.abs(ratio - m) > REL_TOL_MULTIPLE * np.maximum(ratio, 1.0))
    if np.any(off):
        i = int(np.flatnonzero(off.ravel())[0])
        raise ValueError(f"tau must be positive integer multiples of dt = {dt_f!r} s: "
                         f"tau[{i}] = {t.ravel()[i]!r} s is {ratio.ravel()[i]:.6g} dt; "
                         "use tau = m * dt with integers m >= 1")
    return jnp.asarray(t), m.astype(np.int64)
