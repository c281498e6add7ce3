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
path approximates flicker by sums of such terms (design.md, "Numerical notes").

Terms beyond eq. (14) (design.md, "Real sensors are not eq. (14)"), each a frozen dataclass
and a JAX pytree, passed as ``extra=(...)`` to :func:`avar`, :func:`component_avar` and
:func:`noisefit.simulate`, named in results by :func:`extra_names` and serialised by
``term.as_dict()`` / :func:`term_from_dict`:

* :class:`GaussMarkov` ``(sigma [u], Tc [s])``, IEEE 952 C.1.7 exponentially correlated noise;
* :class:`Sinusoid` ``(A [u], f0 [Hz])``, IEEE 952 C.1.6 sinusoidal noise, random phase;
* :class:`MovingAverage` ``(L)`` and :class:`LowPass` ``(a)``, the sensor's filter on the
  white (N) part: they replace the ``"N"`` curve rather than add one.

Under the data convention the samples of GaussMarkov and Sinusoid are exact interval means
of the continuous processes, so their continuous IEEE 952 curves are also their exact
discrete AVAR at every ``tau = m dt`` (unlike :func:`gauss_markov_avar` with ``dt``, the
point-sampled AR(1)). The filters act on samples; their exact AVAR comes from the structure
function (:func:`extra_avar`), and :func:`extra_autocovariance` gives every term's sample
autocovariance (what a covariance of the AVAR estimates needs).

Validation happens in Python before any tracing: negative or non-finite concrete parameters,
non-positive ``tau`` and ``tau`` that are not positive multiples of ``dt`` raise ValueError.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from noisefit.params import NAMES, NoiseParams
from noisefit.validation import check_dt

__all__ = ["EXTRA_TERMS", "FLICKER_COEF", "GaussMarkov", "LowPass", "MovingAverage", "Sinusoid",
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
_REL_TOL_MULTIPLE = 1e-8  # how close tau/dt must be to an integer (relative)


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
        Terms beyond eq. (14) (:class:`GaussMarkov`, :class:`Sinusoid`, and at most one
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
    tau_arr, m = _check_tau(tau, dt)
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
    tau_arr, m = _check_tau(tau, dt)
    sigma_j = jnp.asarray(sigma_v, dtype=jnp.float64)
    T_j = jnp.asarray(T_v, dtype=jnp.float64)
    batch = jnp.broadcast_shapes(jnp.shape(sigma_j), jnp.shape(T_j))
    tail = (1,) * len(np.shape(tau_arr) if m is None else np.shape(m))
    s2 = jnp.reshape(jnp.broadcast_to(sigma_j**2, batch), batch + tail)
    T_b = jnp.reshape(jnp.broadcast_to(T_j, batch), batch + tail)
    if m is None:
        r = tau_arr / T_b
        return s2 * _gm_continuous_unit(r)
    a = float(dt) / T_b
    return s2 * _ar1_unit(a, jnp.asarray(m, dtype=jnp.float64))


# ----------------------------------------------------------------------------- extra terms
#
# Terms beyond eq. (14) (IEEE Std 952-1997 Annex C.1.6 and C.1.7, and the sensor's own
# filter). Each is a frozen dataclass and a JAX pytree (its float fields are leaves, so it
# can be traced, differentiated and vmapped; MovingAverage.L is static). ``as_dict`` and
# :func:`term_from_dict` give a self-describing, JSON-ready form; ``UNITS`` names the unit of
# every field (``u`` the data's rate unit).


class _Term:
    """Shared behaviour of the extra terms (not public)."""

    KIND: ClassVar[str]
    LONG_NAME: ClassVar[str]
    UNITS: ClassVar[dict[str, str]]
    IS_FILTER: ClassVar[bool] = False

    def __post_init__(self):
        for f in dataclasses.fields(self):
            _check_term_field(self.KIND, f.name, getattr(self, f.name), self._RULES[f.name])

    def as_dict(self) -> dict[str, Any]:
        """``{"term": KIND, field: value, ...}`` (plain floats/ints where concrete): JSON-ready,
        read back by :func:`term_from_dict`."""
        out: dict[str, Any] = {"term": self.KIND}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            concrete = isinstance(v, (numbers.Number, np.generic, np.ndarray, jax.Array))
            if concrete and not _is_tracer(v) and np.ndim(v) == 0:
                v = int(v) if f.name == "L" else float(v)
            out[f.name] = v
        return out


@dataclasses.dataclass(frozen=True)
class GaussMarkov(_Term):
    """First-order Gauss-Markov (exponentially correlated) rate noise, IEEE Std 952-1997
    Annex C.1.7: a stationary rate of standard deviation ``sigma`` [u] and autocovariance
    ``sigma^2 exp(-|t|/Tc)``, correlation time ``Tc`` [s].

    Samples follow the data convention: each is the exact mean of the continuous process over
    its interval (what :func:`noisefit.simulate` draws), so the continuous AVAR below is exact
    at every ``tau = m dt`` (:func:`extra_avar`). This differs from :func:`gauss_markov_avar`
    with ``dt``, which is the point-sampled AR(1) of design.md.
    """

    sigma: Any
    Tc: Any
    KIND: ClassVar[str] = "GaussMarkov"
    LONG_NAME: ClassVar[str] = "exponentially correlated (Gauss-Markov) noise"
    UNITS: ClassVar[dict[str, str]] = {"sigma": "u", "Tc": "s"}
    _RULES: ClassVar[dict[str, str]] = {"sigma": ">=0", "Tc": ">0"}


@dataclasses.dataclass(frozen=True)
class Sinusoid(_Term):
    """Sinusoidal rate ``A sin(2 pi f0 t + phase)`` with a uniformly random phase, IEEE Std
    952-1997 Annex C.1.6: amplitude ``A`` [u] (zero to peak), frequency ``f0`` [Hz].

    ADEV = A sin^2(pi f0 tau) / (pi f0 tau); exact for interval-mean samples at every
    ``tau = m dt`` (the samples are ``A sinc(f0 dt) sin(2 pi f0 (k + 1/2) dt + phase)``).
    """

    A: Any
    f0: Any
    KIND: ClassVar[str] = "Sinusoid"
    LONG_NAME: ClassVar[str] = "sinusoidal noise"
    UNITS: ClassVar[dict[str, str]] = {"A": "u", "f0": "Hz"}
    _RULES: ClassVar[dict[str, str]] = {"A": ">=0", "f0": ">0"}


@dataclasses.dataclass(frozen=True)
class MovingAverage(_Term):
    """The sensor's filter as a moving average of ``L`` samples (L >= 1, an integer, static):
    ``x[k] = (w[k] + ... + w[k-L+1]) / L``, applied to the white rate noise (the N term) only.

    A filter is not an added noise: in :func:`avar` / :func:`component_avar` it replaces the
    ``"N"`` curve by the AVAR of the filtered white noise (exact for m >= 1:
    ``N^2/tau - N^2 dt (L^2 - 1) / (2 L tau^2)`` for m >= L), and it needs ``dt`` (without
    ``dt`` the asymptote ``N^2/tau`` is returned).
    """

    L: int
    KIND: ClassVar[str] = "MovingAverage"
    LONG_NAME: ClassVar[str] = "moving-average filter on the white noise"
    UNITS: ClassVar[dict[str, str]] = {"L": "samples"}
    IS_FILTER: ClassVar[bool] = True
    _RULES: ClassVar[dict[str, str]] = {"L": "int>=1"}


@dataclasses.dataclass(frozen=True)
class LowPass(_Term):
    """The sensor's filter as a first-order low-pass (one pole, unit DC gain) on the white rate
    noise: ``x[k] = a x[k-1] + (1 - a) w[k]``, ``0 <= a < 1`` (a = 0: no filter; for a
    continuous RC filter of time constant T sampled at dt, ``a = exp(-dt/T)``).

    Like :class:`MovingAverage`, it replaces the ``"N"`` curve (an AR(1) with phi = a and
    variance ``(N^2/dt) (1 - a)/(1 + a)``) and needs ``dt``.
    """

    a: Any
    KIND: ClassVar[str] = "LowPass"
    LONG_NAME: ClassVar[str] = "first-order low-pass filter on the white noise"
    UNITS: ClassVar[dict[str, str]] = {"a": "1"}
    IS_FILTER: ClassVar[bool] = True
    _RULES: ClassVar[dict[str, str]] = {"a": "[0,1)"}


EXTRA_TERMS = (GaussMarkov, Sinusoid, MovingAverage, LowPass)
"""The term classes that ``extra=`` accepts."""



def _register(cls, data: tuple[str, ...], meta: tuple[str, ...]) -> None:
    """A pytree whose unflatten skips the validation: JAX rebuilds terms from cotangents
    (a gradient of Tc may be negative) and from placeholder leaves."""

    def flatten(t):
        return tuple(getattr(t, n) for n in data), tuple(getattr(t, n) for n in meta)

    def unflatten(aux, leaves):
        t = object.__new__(cls)
        for n, v in zip(data, leaves):
            object.__setattr__(t, n, v)
        for n, v in zip(meta, aux):
            object.__setattr__(t, n, v)
        return t

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)


_register(GaussMarkov, ("sigma", "Tc"), ())
_register(Sinusoid, ("A", "f0"), ())
_register(MovingAverage, (), ("L",))
_register(LowPass, ("a",), ())


def term_from_dict(d: Mapping[str, Any]):
    """Rebuild a term from its :meth:`as_dict` form (``{"term": "GaussMarkov", "sigma": ..,
    "Tc": ..}``)."""
    if not isinstance(d, Mapping) or "term" not in d:
        raise TypeError(f"a term dict needs a 'term' key naming one of "
                        f"{[c.KIND for c in EXTRA_TERMS]}, got {d!r}")
    kinds = {c.KIND: c for c in EXTRA_TERMS}
    if d["term"] not in kinds:
        raise ValueError(f"unknown term {d['term']!r}; use one of {sorted(kinds)}")
    cls = kinds[d["term"]]
    names = [f.name for f in dataclasses.fields(cls)]
    extra_keys = set(d) - {"term", *names}
    if extra_keys or set(names) - set(d):
        raise ValueError(f"{cls.KIND} takes exactly the fields {names}, got {sorted(set(d) - {'term'})}")
    return cls(**{n: d[n] for n in names})


def extra_names(extra) -> tuple[str, ...]:
    """The keys that :func:`component_avar` gives the additive terms of `extra` (filters have
    none: they change ``"N"``): the term's KIND, with ``_2``, ``_3``, ... for repeats, e.g.
    ``("GaussMarkov", "Sinusoid", "GaussMarkov_2")``."""
    terms = check_extra(extra)
    seen: dict[str, int] = {}
    out = []
    for t in terms:
        if t.IS_FILTER:
            continue
        seen[t.KIND] = seen.get(t.KIND, 0) + 1
        out.append(t.KIND if seen[t.KIND] == 1 else f"{t.KIND}_{seen[t.KIND]}")
    return tuple(out)


def check_extra(extra) -> tuple:
    """`extra` as a tuple of terms: a term, or a sequence of them; at most one filter."""
    if extra is None:
        return ()
    if isinstance(extra, _Term):
        extra = (extra,)
    if isinstance(extra, (str, bytes, Mapping)) or not isinstance(extra, (tuple, list)):
        raise TypeError("extra must be a tuple of terms such as (theory.GaussMarkov(sigma, Tc), "
                        f"theory.Sinusoid(A, f0), theory.MovingAverage(L)), not {type(extra).__name__}")
    for i, t in enumerate(extra):
        if not isinstance(t, _Term):
            raise TypeError(f"extra[{i}] is a {type(t).__name__}, not a term; use one of "
                            f"{[c.__name__ for c in EXTRA_TERMS]} (noisefit.theory)")
    filters = [t for t in extra if t.IS_FILTER]
    if len(filters) > 1:
        raise ValueError(f"extra holds {len(filters)} filters ({[t.KIND for t in filters]}); "
                         "at most one filter (MovingAverage or LowPass) is supported")
    return tuple(extra)


def extra_avar(term, tau, *, dt: float | None = None) -> jax.Array:
    """AVAR of one extra term, in ``u^2`` (differentiable in the term's float fields).

    Parameters
    ----------
    term : GaussMarkov | Sinusoid | MovingAverage | LowPass
    tau : array_like, s
        Averaging times (> 0); with `dt` concrete positive multiples of `dt`.
    dt : float, optional, s
        ``None``: the continuous forms. Given: the exact expectation of the AVAR estimator
        for interval-mean samples (the data convention, and what :func:`noisefit.simulate`
        draws).

    The forms (``r = tau/Tc``, ``x = pi f0 tau``, ``m = tau/dt``):

    * GaussMarkov (IEEE 952 C.1.7): ``sigma^2 (2 r - 3 + 4 e^-r - e^-2r) / r^2``, with and
      without `dt` (interval means of the continuous process: exact at every m).
    * Sinusoid (IEEE 952 C.1.6): ``A^2 sin^4(x) / x^2``, with and without `dt` (same reason).
    * MovingAverage(L), LowPass(a): the AVAR of white noise with ``N = 1 u s^1/2``
      (variance ``1/dt`` per sample) after the filter, per unit ``N^2``. MovingAverage, from
      the structure function ``AVAR(m) = (4 D(m) - D(2m)) / (2 m^2)`` with
      ``D(m) L^2 / s2 = sum_{|h|<m} (m - |h|)(L - |h|)^+`` (exact integers in NumPy; for
      m >= L it is ``1/m - (L^2 - 1)/(2 L m^2)`` per s2). LowPass: an AR(1) with phi = a and
      variance ``(1-a)/(1+a)`` per s2, the AR(1) formula of :func:`gauss_markov_avar`.
      Without `dt` both return the white asymptote ``1/tau``.

    Returns
    -------
    jax.Array of shape ``term-batch + tau.shape`` (``tau.shape`` for scalar fields).
    """
    (term,) = check_extra((term,))
    tau_arr, m = _check_tau(tau, dt)
    tail_shape = np.shape(tau_arr) if m is None else np.shape(m)
    tail = (1,) * len(tail_shape)
    tau_j = tau_arr if m is None else jnp.asarray(m * float(dt), dtype=jnp.float64)

    def leaf(v):
        v = jnp.asarray(v, dtype=jnp.float64)
        return jnp.reshape(v, jnp.shape(v) + tail)

    if isinstance(term, GaussMarkov):
        sigma, Tc = leaf(term.sigma), leaf(term.Tc)
        return sigma**2 * _gm_continuous_unit(tau_j / Tc)
    if isinstance(term, Sinusoid):
        A, f0 = leaf(term.A), leaf(term.f0)
        x = math.pi * f0 * tau_j
        return A**2 * jnp.sin(x) ** 4 / x**2
    if m is None:
        return 1.0 / tau_j if isinstance(term, MovingAverage) else \
            1.0 / tau_j + jnp.zeros_like(leaf(term.a))
    if isinstance(term, MovingAverage):
        return jnp.asarray(_moving_average_unit(m, term.L) / float(dt), dtype=jnp.float64)
    a = leaf(term.a)
    return _low_pass_unit(a, jnp.asarray(m, dtype=jnp.float64)) / float(dt)


def extra_autocovariance(term, lags, *, dt: float) -> jax.Array:
    """Autocovariance of the interval-mean samples of one extra term at integer `lags`
    (samples, any sign), in ``u^2``: what the AVAR likelihood needs (``Cov(y[k], y[k+h])``).

    * GaussMarkov, ``a = dt/Tc``: ``r_0 = 2 sigma^2 (a - 1 + e^-a) / a^2``,
      ``r_h = sigma^2 ((1 - e^-a)/a)^2 e^{-(|h|-1) a}`` for h != 0 (an ARMA(1, 1)).
    * Sinusoid: ``(A^2/2) sinc(f0 dt)^2 cos(2 pi f0 h dt)``, ``sinc(x) = sin(pi x)/(pi x)``.
    * MovingAverage(L), per unit N^2: ``(1/dt) (L - |h|) / L^2`` for |h| < L, else 0.
    * LowPass(a), per unit N^2: ``(1/dt) (1 - a)/(1 + a) a^|h|``.

    The AVAR follows by the structure function (design.md): ``D(m) = sum_{|h|<m} (m-|h|) r_h``,
    ``AVAR(m) = (4 D(m) - D(2m)) / (2 m^2)``; that equals :func:`extra_avar` with `dt`. For
    the Gaussian terms (GaussMarkov, the filtered white noise) the Toeplitz matrix S of these
    values gives the covariance of AVAR estimates, ``Cov(avar_i, avar_j) = 2 tr(A_i S A_j S)``
    (tested by Monte Carlo). A random-phase Sinusoid is not Gaussian: S is its covariance, but
    the formula overstates the scatter of its AVAR estimates (they converge to the curve with
    the record length, the phase being the only randomness).

    Returns
    -------
    jax.Array of shape ``term-batch + lags.shape``.
    """
    (term,) = check_extra((term,))
    dt_f = check_dt(dt)
    h = np.asarray(lags)
    if h.dtype.kind not in "iu":
        if h.dtype.kind != "f" or not np.all(np.isfinite(h)) or not np.all(h == np.round(h)):
            raise ValueError("lags must be integers (samples)")
    h = np.abs(h.astype(np.int64))
    tail = (1,) * h.ndim
    hj = jnp.asarray(h, dtype=jnp.float64)

    def leaf(v):
        v = jnp.asarray(v, dtype=jnp.float64)
        return jnp.reshape(v, jnp.shape(v) + tail)

    if isinstance(term, GaussMarkov):
        sigma, Tc = leaf(term.sigma), leaf(term.Tc)
        a = dt_f / Tc
        c1 = -jnp.expm1(-a) / a
        r0 = 2.0 * _am1_over_a2(a)
        rh = c1**2 * jnp.exp(-(jnp.maximum(hj, 1.0) - 1.0) * a)
        return sigma**2 * jnp.where(hj == 0, r0, rh)
    if isinstance(term, Sinusoid):
        A, f0 = leaf(term.A), leaf(term.f0)
        return 0.5 * A**2 * jnp.sinc(f0 * dt_f) ** 2 * jnp.cos(2.0 * math.pi * f0 * dt_f * hj)
    if isinstance(term, MovingAverage):
        L = term.L
        return jnp.asarray(np.maximum(L - h, 0) / (L * L * dt_f), dtype=jnp.float64)
    a = leaf(term.a)
    a_safe = jnp.where(a > 0, a, 0.5)
    power = jnp.where(hj == 0, 1.0, jnp.where(a > 0, a_safe ** hj, 0.0))
    return (1.0 - a) / (1.0 + a) * power / dt_f


def _moving_average_unit(m: np.ndarray, L: int) -> np.ndarray:
    """AVAR per s2 = 1 of the L-sample moving average of unit white noise at m (NumPy,
    exact integer sums; float only in the final division)."""
    m = np.asarray(m, dtype=np.int64)
    big = m >= L
    out = np.empty(m.shape, dtype=np.float64)
    mb = m[big].astype(np.float64)
    out[big] = 1.0 / mb - (L * L - 1) / (2.0 * L * mb * mb)
    ms = m[~big]
    if ms.size:
        num = 4 * _ma_sum6(ms, L) - _ma_sum6(2 * ms, L)      # 6 L^2 (4 D(m) - D(2m))
        out[~big] = num.astype(np.float64) / (12.0 * L * L * ms.astype(np.float64) ** 2)
    return out


def _ma_sum6(m: np.ndarray, L: int) -> np.ndarray:
    """6 * sum_{|h|<m} (m - |h|)(L - |h|)^+ (int64), i.e. 6 L^2 D(m)/s2 for the L-point mean."""
    m = np.asarray(m, dtype=np.int64)
    j = np.minimum(m, L)          # |h| < j contribute
    # sum_{h=1}^{j-1} (m - h)(L - h) = (j-1) m L - (m + L) S1 + S2, S1 = (j-1) j / 2,
    # S2 = (j-1) j (2j-1) / 6
    s1x6 = 3 * (j - 1) * j
    s2x6 = (j - 1) * j * (2 * j - 1)
    return 6 * m * L + 2 * (6 * (j - 1) * m * L - (m + L) * s1x6 + s2x6)


def _low_pass_unit(a, m):
    """AVAR per s2 = 1 of x[k] = a x[k-1] + (1-a) w[k]: an AR(1) with phi = a and variance
    (1-a)/(1+a), so AVAR = tanh(alpha/2) * _ar1_unit(alpha, m), alpha = -ln a; 1/m at a = 0."""
    pos = a > 0
    a_s = jnp.where(pos, a, 0.5)
    alpha = -jnp.log(a_s)
    val = (1.0 - a_s) / (1.0 + a_s) * _ar1_unit(alpha, m)
    return jnp.where(pos, val, 1.0 / m)


# (a - 1 + e^-a)/a^2 = sum_{k>=2} (-1)^k a^(k-2) / k!, for a < 1
_AM1_SERIES = tuple((-1) ** k / math.factorial(k) for k in range(2, 22))


def _am1_over_a2(a):
    """(a - 1 + e^-a) / a^2 for a > 0 without cancellation (series below 1)."""
    small = a < 1.0
    a_s = jnp.where(small, a, 0.5)
    a_l = jnp.where(small, 2.0, a)
    return jnp.where(small, _horner(_AM1_SERIES, a_s), (a_l + jnp.expm1(-a_l)) / a_l**2)


def _check_term_field(kind: str, name: str, v, rule: str) -> None:
    if rule == "int>=1":
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
            raise TypeError(f"{kind}.{name} must be an integer number of samples, not "
                            f"{type(v).__name__} ({v!r})")
        if v < 1:
            raise ValueError(f"{kind}.{name} = {v} must be >= 1 (L = 1 is no filter)")
        return
    if isinstance(v, (str, bytes, bool, np.bool_, Mapping, set, frozenset)) or v is None:
        raise TypeError(f"{kind}.{name} must be a number, not {type(v).__name__} ({v!r})")
    if not isinstance(v, (int, float, np.number, np.ndarray, list, tuple, jax.Array)) \
            or _is_tracer(v):
        return   # tracers and JAX's placeholder leaves
    arr = np.asarray(v)
    if not np.issubdtype(arr.dtype, np.number):
        raise TypeError(f"{kind}.{name} must be a number, not {type(v).__name__}")
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError(f"{kind}.{name} = {v!r} must be finite")
    unit = {"sigma": " u", "A": " u", "Tc": " s", "f0": " Hz"}.get(name, "")
    if rule == ">=0" and np.any(arr < 0):
        raise ValueError(f"{kind}.{name} = {v!r} must be >= 0{unit} (an amplitude, not signed)")
    if rule == ">0" and np.any(arr <= 0):
        raise ValueError(f"{kind}.{name} = {v!r} must be > 0{unit}")
    if rule == "[0,1)" and np.any((arr < 0) | (arr >= 1)):
        raise ValueError(f"{kind}.{name} = {v!r} must be in [0, 1) (0: no filter; "
                         "a = exp(-dt/T) for a time constant T)")


# ----------------------------------------------------------------------------- numerics


def _psi_minus_log(x):
    """psi(x) - ln(x) by its asymptotic series (Abramowitz & Stegun 6.3.18); |error| < 1e-17
    for x >= 20."""
    x2 = 1.0 / (x * x)
    return -0.5 / x - x2 * (1.0 / 12 - x2 * (1.0 / 120 - x2 * (1.0 / 252 - x2 * (
        1.0 / 240 - x2 * (1.0 / 132)))))


# g(x)/x^3 = sum_{k>=3} (-1)^k (4 - 2^k) x^(k-3) / k!   (from 4 e^-x - e^-2x), for x < 1
_G_SERIES = tuple((-1) ** k * (4 - 2**k) / math.factorial(k) for k in range(3, 34))
# (sinh a - a)/a^2 = sum_{k>=1} a^(2k-1) / (2k+1)!, for a < 1
_SH_SERIES = tuple(1.0 / math.factorial(2 * k + 1) for k in range(1, 12))


def _horner(coefs, x):
    acc = jnp.zeros_like(x) + coefs[-1]
    for c in coefs[-2::-1]:
        acc = acc * x + c
    return acc


def _g_over_x3(x):
    """(2x - 3 + 4 e^-x - e^-2x) / x^3 for x > 0, accurate for every x (series below 1)."""
    small = x < 1.0
    xs = jnp.where(small, x, 0.5)
    xl = jnp.where(small, 2.0, x)
    series = _horner(_G_SERIES, xs)
    direct = (2.0 * xl - 3.0 + 4.0 * jnp.exp(-xl) - jnp.exp(-2.0 * xl)) / xl**3
    return jnp.where(small, series, direct)


def _gm_continuous_unit(r):
    """AVAR / sigma^2 of a continuous first-order GM averaged over tau, r = tau/T:
    g(r)/r^2 = r * (g(r)/r^3)."""
    return r * _g_over_x3(r)


def _ar1_unit(a, m):
    """AVAR / sigma^2 of m-sample means of a stationary AR(1) with phi = exp(-a):
    [e^-a g(m a) + 2 m e^-a (sinh a - a)] / (m^2 (1 - e^-a)^2), both terms >= 0."""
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
    sh_small = ea * a_over_u**2 * _horner(_SH_SERIES, a_s * a_s) * a_s  # e^-a (sinh a - a)/u^2
    u_l = -jnp.expm1(-a_l)
    e_l = -0.5 * jnp.expm1(-2.0 * a_l) - a_l * jnp.exp(-a_l)           # e^-a (sinh a - a)
    sh_large = e_l / u_l**2
    term2 = 2.0 * jnp.where(small, sh_small, sh_large) / m
    return term1 + term2


# ----------------------------------------------------------------------------- validation


def _is_tracer(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def _check_params(params) -> dict:
    if not isinstance(params, NoiseParams):
        raise TypeError(f"params must be a noisefit.NoiseParams, not {type(params).__name__}; "
                        "build one with NoiseParams(Q=..., N=..., B=..., K=..., R=...)")
    values = params.filled().as_dict()
    for name, v in values.items():
        if _is_tracer(v):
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
    if _is_tracer(v):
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


def _check_tau(tau, dt):
    """Return (tau as a float64 array, m) where m is the int64 array tau/dt or None."""
    if dt is not None:
        dt_f = check_dt(dt)
    if _is_tracer(tau):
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
    off = (m < 1) | (np.abs(ratio - m) > _REL_TOL_MULTIPLE * np.maximum(ratio, 1.0))
    if np.any(off):
        i = int(np.flatnonzero(off.ravel())[0])
        raise ValueError(f"tau must be positive integer multiples of dt = {dt_f!r} s: "
                         f"tau[{i}] = {t.ravel()[i]!r} s is {ratio.ravel()[i]:.6g} dt; "
                         "use tau = m * dt with integers m >= 1")
    return jnp.asarray(t), m.astype(np.int64)
