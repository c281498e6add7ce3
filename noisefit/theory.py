"""Theoretical Allan variance curves (JAX, float64, differentiable, vmap-able in the parameters).

Eq. (14) of Siraya 2020 (IEEE Std 952-1997 Annex C, table C.1), for rate data in units ``u``
and averaging time ``tau`` in seconds, gives the AVAR in ``u^2``:

    AVAR(tau) = 3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2

With ``dt`` the curves are instead the exact expectation of the (overlapping or not) AVAR
estimator for the samples that :func:`noisefit.simulate` produces, ``y[k]`` = mean rate over
``[k dt, (k+1) dt]``, at ``tau = m dt``:

* Q, N, R and the interval-mean Wiener term K are eq. (14) exactly, for every m >= 1
  (quantization: (e[k+2m] - 2 e[k+m] + e[k])/tau has variance 6 Q^2/tau^2; white: N^2/tau;
  ramp: the mean difference is R tau; Wiener rate averaged over intervals: K^2 tau/3).
* Flicker (B) is the discrete Kasdin-Walter generator, fractional integration of order
  d = 1/2 of white noise of variance q = B^2 (N. J. Kasdin, "Discrete simulation of colored noise and
  stochastic processes and 1/f^alpha power law noise generation", Proc. IEEE 83 (1995) 802).
  Its increments ``y[k] - y[k-1]`` (fractional differencing of order -1/2) are stationary
  with autocovariance ``s_k = -4 q / (pi (4 k^2 - 1))`` (the ARFIMA(0, -1/2, 0)
  autocovariance, Hosking 1981), so

      AVAR(m) = sum_{i,j=-(m-1)..m-1} (m - |i|)(m - |j|) s_|i-j| / (2 m^2) = B^2 F(m).

  With the variogram of the rate ``V(h) = E(y[k+h] - y[k])^2 = (4 q / pi) O_h``,
  ``O_h = sum_{i=1..h} 1/(2i - 1)``, the double sum collapses to the closed form

      F(m) = 2/(pi m^2) [(2 m^2 - 1/8) D_m + (3/8) O_m + m/2 + 1/8],
      D_m = O_{2m-1} - O_m,

  which tends to 2 ln2/pi (so q = B^2 gives the asymptote of eq. (14)); the ratio to it is
  1/ln2 = 1.4427 at m = 1, 1.1542 (m = 2), 1.0500 (m = 4), 1.0154 (m = 8), 1.0046 (m = 16).
  F is parameter-free: it is computed in NumPy (exact sums for m <= 32, the digamma
  asymptotic series above, relative error < 1e-15 for every m) and multiplied by B^2 in JAX.

The first-order Gauss-Markov AVAR (:func:`gauss_markov_avar`) is also here; the Kalman
path approximates flicker by sums of such terms (design.md, "Numerical notes"). The
cancellation-free kernels (Gauss-Markov and AR(1) unit curves) are in
:mod:`noisefit.theory_kernels`.

Terms beyond eq. (14) (design.md, "Real sensors are not eq. (14)") live in
:mod:`noisefit.theory_extra` and are importable from here: :class:`GaussMarkov`
``(sigma [u], Tc [s])`` (IEEE 952 C.1.7), :class:`Sinusoid` ``(A [u], f0 [Hz])``
(IEEE 952 C.1.6, random phase), the filters :class:`MovingAverage` ``(L)`` and
:class:`LowPass` ``(a)`` on the white (N) part, clock flicker PM :class:`FlickerPM`
``(h1 [u^2 s^2], f_h [Hz])``, with :func:`extra_avar`,
:func:`extra_autocovariance`, :func:`extra_names`, :func:`check_extra` and
:func:`term_from_dict`. They are passed as ``extra=(...)`` to :func:`avar`,
:func:`component_avar` and :func:`noisefit.simulate`: the additive terms add their AVAR, a
filter replaces the ``"N"`` curve.

Validation happens in Python before any tracing: negative or non-finite concrete parameters,
non-positive ``tau`` and ``tau`` that are not positive multiples of ``dt`` raise ValueError.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from noisefit.params import NAMES, NoiseParams
from noisefit.theory_extra import (  # noqa: F401  (public names kept at their old path)
    EXTRA_TERMS,
    FlickerPM,
    GaussMarkov,
    LowPass,
    MovingAverage,
    Sinusoid,
    check_extra,
    extra_autocovariance,
    extra_avar,
    extra_names,
    low_pass_unit,
    moving_average_unit,
    term_from_dict,
)
from noisefit.theory_kernels import ar1_unit, check_tau, gm_continuous_unit
from noisefit.validation import is_tracer

__all__ = ["EXTRA_TERMS", "FLICKER_COEF", "FlickerPM", "GaussMarkov", "LowPass", "MovingAverage", "Sinusoid",
           "avar", "check_extra", "component_avar", "extra_autocovariance", "extra_avar",
           "extra_names", "flicker_unit", "gauss_markov_avar", "term_from_dict"]

FLICKER_COEF = 2.0 * math.log(2.0) / math.pi
"""AVAR of flicker rate noise per B^2 (eq. (14)): 2 ln2 / pi = 0.4413."""

_EULER_GAMMA = 0.57721566490153286060651209
_LN2 = math.log(2.0)
_M_DIRECT = 32  # F(m) from exact sums up to here, from the digamma asymptotic series above
_O_SMALL = np.array([0.0] + [math.fsum(1.0 / (2 * i - 1) for i in range(1, h + 1))
                             for h in range(1, _M_DIRECT + 1)])
_D_SMALL = np.array([0.0] + [math.fsum(1.0 / (2 * i - 1) for i in range(h + 1, 2 * h))
                             for h in range(1, _M_DIRECT + 1)])


# ----------------------------------------------------------------------------- public


def avar(params: NoiseParams, tau, *, dt: float | None = None, extra=()) -> jax.Array:
    """Theoretical AVAR of the five-term model, in ``u^2``.

    Parameters
    ----------
    params : NoiseParams
        Q [u s], N [u s^1/2], B [u], K [u s^-1/2], R [u s^-1]; ``None`` fields count as 0.
        Fields may be floats, arrays (a batch of shape P) or JAX tracers (grad, vmap, jit).
    tau : array_like, seconds
        Averaging times, all > 0. With `dt` they must be concrete (not traced) positive
        integer multiples of `dt`.
    dt : float, optional, seconds
        Sampling interval. ``None``: eq. (14) of Siraya 2020 exactly as printed. Given: the
        exact expected AVAR of interval-mean samples from :func:`noisefit.simulate` (only the
        flicker term differs: ``B^2 F(tau/dt)``, see the module docstring).
    extra : tuple of terms, optional
        Terms beyond eq. (14) (:class:`GaussMarkov`, :class:`Sinusoid`, :class:`FlickerPM`
        (clock flicker PM; concrete tau, f_h or dt needed), and at most one
        filter, :class:`MovingAverage` or :class:`LowPass`); see :func:`extra_avar`. The
        additive terms add their AVAR; a filter changes the white (N) term. ``()`` (the
        default): exactly the five-term curve.

    Returns
    -------
    jax.Array of shape ``P + tau.shape`` (``tau.shape`` for scalar fields), ``u^2``
    (broadcast with the extra terms' batch shapes, if any).
    """
    terms = component_avar(params, tau, dt=dt, extra=extra)
    total = terms["Q"]
    for name in list(terms)[1:]:
        total = total + terms[name]
    return total


def component_avar(params: NoiseParams, tau, *, dt: float | None = None, extra=()
                   ) -> dict[str, jax.Array]:
    """Each term of :func:`avar` separately: ``{"Q": 3Q^2/tau^2, "N": N^2/tau, "B": ...,
    "K": K^2 tau/3, "R": R^2 tau^2/2}``, every array of shape ``P + tau.shape`` in ``u^2``
    (a ``None`` or zero parameter gives zeros). Same arguments as :func:`avar`.

    With `extra`, the additive terms follow under the keys of :func:`extra_names`
    (``"GaussMarkov"``, ``"Sinusoid"``, ``"GaussMarkov_2"``, ...), and a filter (with `dt`)
    turns ``"N"`` into ``N^2 * extra_avar(filter, tau, dt=dt)``, the filtered white noise.

    AVAR is linear in the squared parameters, so the unit curves are
    ``component_avar(NoiseParams(1, 1, 1, 1, 1), tau, dt=dt)``.
    """
    values = _check_params(params)
    terms = check_extra(extra)
    tau_arr, m = check_tau(tau, dt)
    if m is None:
        tau_j = tau_arr
        flicker = jnp.full(jnp.shape(tau_j), FLICKER_COEF, dtype=jnp.float64)
    else:
        tau_j = jnp.asarray(m * float(dt), dtype=jnp.float64)
        flicker = jnp.asarray(flicker_unit(m), dtype=jnp.float64)
    units = {
        "Q": 3.0 / tau_j**2,
        "N": 1.0 / tau_j,
        "B": flicker,
        "K": tau_j / 3.0,
        "R": tau_j**2 / 2.0,
    }
    batch = jnp.broadcast_shapes(*(jnp.shape(v) for v in values.values()))
    tail = (1,) * jnp.ndim(tau_j)
    out = {}
    for name in NAMES:
        p2 = jnp.broadcast_to(jnp.asarray(values[name], dtype=jnp.float64) ** 2, batch)
        out[name] = jnp.reshape(p2, batch + tail) * units[name]
    if not terms:
        return out
    filt = [t for t in terms if t.IS_FILTER]
    if filt and dt is not None:
        n2 = jnp.broadcast_to(jnp.asarray(values["N"], dtype=jnp.float64) ** 2, batch)
        out["N"] = jnp.reshape(n2, batch + tail) * extra_avar(filt[0], tau, dt=dt)
    for key, t in zip(extra_names(terms), [t for t in terms if not t.IS_FILTER]):
        out[key] = extra_avar(t, tau, dt=dt)
    return out


def flicker_unit(m) -> np.ndarray:
    """Exact AVAR per B^2 of the discrete Kasdin d = 1/2 flicker generator at ``tau = m dt``.

    ``F(m) = 2/(pi m^2) [(2 m^2 - 1/8) D_m + (3/8) O_m + m/2 + 1/8]`` with
    ``O_m = sum_{i<=m} 1/(2i-1)`` and ``D_m = O_{2m-1} - O_m`` (module docstring); it equals
    the double sum over the increments' autocovariance ``-4/(pi (4k^2 - 1))`` and tends to
    ``FLICKER_COEF``. `m`: positive integers (any shape). Returns float64 NumPy values,
    relative error below 1e-15 (exact sums for m <= 32, for larger m the asymptotic series
    of digamma, ``psi(x) - ln x = -1/(2x) - sum B_2k / (2k x^2k)``, truncated after x^-10).
    """
    m = np.asarray(m)
    if not np.issubdtype(m.dtype, np.integer):
        if not np.all(np.isfinite(m)) or not np.all(m == np.round(m)):
            raise ValueError("m must be positive integers (tau / dt)")
        m = m.astype(np.int64)
    if np.any(m < 1):
        raise ValueError("m must be positive integers (tau / dt)")
    mf = m.astype(np.float64)
    small = m <= _M_DIRECT
    idx = np.where(small, m, 1)
    x = np.where(small, 1e3, mf)  # keeps the asymptotic branch finite and unused for small m
    o_big = 0.5 * (np.log(x + 0.5) + _psi_minus_log(x + 0.5) + _EULER_GAMMA) + _LN2
    d_big = 0.5 * (_LN2 + np.log1p(-0.75 / (x + 0.5)) + _psi_minus_log(2.0 * x - 0.5)
                   - _psi_minus_log(x + 0.5))
    o_m = np.where(small, _O_SMALL[idx], o_big)
    d_m = np.where(small, _D_SMALL[idx], d_big)
    return 2.0 / (math.pi * mf**2) * ((2.0 * mf**2 - 0.125) * d_m + 0.375 * o_m + 0.5 * mf + 0.125)


def gauss_markov_avar(sigma, T, tau, *, dt: float | None = None) -> jax.Array:
    """AVAR of a first-order Gauss-Markov (exponentially correlated) rate, in ``u^2``.

    Parameters
    ----------
    sigma : float or array, u
        Stationary standard deviation (>= 0). Array or traced values allowed.
    T : float or array, s
        Correlation time (> 0); autocovariance ``sigma^2 exp(-|t|/T)``.
    tau : array_like, s
        Averaging times (> 0); with `dt`, concrete positive multiples of `dt`.
    dt : float, optional, s
        ``None``: continuous-time process averaged over tau (IEEE Std 952-1997 Annex C,
        exponentially correlated noise), with ``r = tau/T``::

            AVAR = sigma^2 (2 r - 3 + 4 e^-r - e^-2r) / r^2
                 = (2 sigma^2 T/tau) [1 - (T/(2 tau)) (3 - 4 e^-r + e^-2r)]

        Given: the AR(1) sequence ``x[k+1] = phi x[k] + w``, ``phi = exp(-dt/T)``,
        ``Var x = sigma^2`` (innovation variance ``sigma^2 (1 - phi^2)``), AVAR of its
        m-sample means, ``m = tau/dt`` (design.md)::

            AVAR = sigma^2 [m(1 - phi^2) - 3 phi + 4 phi^(m+1) - phi^(2m+1)] / (m^2 (1 - phi)^2)

        evaluated without cancellation as (``a = dt/T``, ``g(x) = 2x - 3 + 4e^-x - e^-2x``)
        ``sigma^2 [e^-a g(m a) + 2 m e^-a (sinh a - a)] / (m^2 (1 - e^-a)^2)``, with Taylor
        series for g(x)/x^3 (x < 1) and (sinh a - a)/a^2 (a < 1): relative error ~1e-15
        for T from 1e-3 dt to 1e8 dt and beyond.

    Returns
    -------
    jax.Array of shape ``broadcast(sigma, T).shape + tau.shape``.
    """
    sigma_v = _check_scalar_param(sigma, "sigma", allow_zero=True)
    T_v = _check_scalar_param(T, "T", allow_zero=False)
    tau_arr, m = check_tau(tau, dt)
    sigma_j = jnp.asarray(sigma_v, dtype=jnp.float64)
    T_j = jnp.asarray(T_v, dtype=jnp.float64)
    batch = jnp.broadcast_shapes(jnp.shape(sigma_j), jnp.shape(T_j))
    tail = (1,) * len(np.shape(tau_arr) if m is None else np.shape(m))
    s2 = jnp.reshape(jnp.broadcast_to(sigma_j**2, batch), batch + tail)
    T_b = jnp.reshape(jnp.broadcast_to(T_j, batch), batch + tail)
    if m is None:
        r = tau_arr / T_b
        return s2 * gm_continuous_unit(r)
    a = float(dt) / T_b
    return s2 * ar1_unit(a, jnp.asarray(m, dtype=jnp.float64))


# ----------------------------------------------------------------------------- numerics


def _psi_minus_log(x):
    """psi(x) - ln(x) by its asymptotic series (Abramowitz & Stegun 6.3.18); |error| < 1e-17
    for x >= 20."""
    x2 = 1.0 / (x * x)
    return -0.5 / x - x2 * (1.0 / 12 - x2 * (1.0 / 120 - x2 * (1.0 / 252 - x2 * (
        1.0 / 240 - x2 * (1.0 / 132)))))


# ----------------------------------------------------------------------------- validation


def _check_params(params) -> dict:
    if not isinstance(params, NoiseParams):
        raise TypeError(f"params must be a noisefit.NoiseParams, not {type(params).__name__}; "
                        "build one with NoiseParams(Q=..., N=..., B=..., K=..., R=...)")
    values = params.filled().as_dict()
    for name, v in values.items():
        if is_tracer(v):
            continue
        arr = np.asarray(v)
        if not np.issubdtype(arr.dtype, np.number):
            raise TypeError(f"params.{name} must be a number, not {type(v).__name__}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"params.{name} = {v!r} is not finite")
        if np.any(arr < 0):
            raise ValueError(f"params.{name} = {v!r} is negative: parameters are amplitudes >= 0")
    return values


def _check_scalar_param(v, name: str, *, allow_zero: bool):
    if is_tracer(v):
        return v
    arr = np.asarray(v)
    if not np.issubdtype(arr.dtype, np.number):
        raise TypeError(f"{name} must be a number or an array of numbers, not {type(v).__name__}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {v!r} must be finite")
    if allow_zero and np.any(arr < 0):
        raise ValueError(f"{name} = {v!r} must be >= 0")
    if not allow_zero and np.any(arr <= 0):
        raise ValueError(f"{name} = {v!r} must be > 0 (seconds)")
    return v
