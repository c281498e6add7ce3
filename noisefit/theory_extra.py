"""Terms beyond eq. (14): their parameters, their AVAR and their sample autocovariance.

Design.md, "Real sensors are not eq. (14)". Each term is a frozen dataclass and a JAX pytree
(its float fields are leaves, so it can be traced, differentiated and vmapped;
MovingAverage.L and FlickerPM.f_h are static), passed as ``extra=(...)`` to :func:`noisefit.theory.avar`,
:func:`noisefit.theory.component_avar` and :func:`noisefit.simulate`, named in results by
:func:`extra_names` and serialised by ``term.as_dict()`` / :func:`term_from_dict`;
``UNITS`` names the unit of every field (``u`` the data's rate unit):

* :class:`GaussMarkov` ``(sigma [u], Tc [s])``, IEEE 952 C.1.7 exponentially correlated noise;
* :class:`Sinusoid` ``(A [u], f0 [Hz])``, IEEE 952 C.1.6 sinusoidal noise, random phase;
* :class:`MovingAverage` ``(L)`` and :class:`LowPass` ``(a)``, the sensor's filter on the
  white (N) part: they replace the ``"N"`` curve rather than add one;
* :class:`FlickerPM` ``(h1 [u^2 s^2], f_h [Hz])``, flicker phase modulation of clocks (the h1
  term of the power law, ``S_y(f) = h1 f`` up to the bandwidth f_h; its mathematics in
  :mod:`noisefit.theory_flicker_pm`).

Under the data convention the samples of GaussMarkov and Sinusoid are exact interval means
of the continuous processes, so their continuous IEEE 952 curves are also their exact
discrete AVAR at every ``tau = m dt`` (unlike :func:`noisefit.theory.gauss_markov_avar` with
``dt``, the point-sampled AR(1)). The filters act on samples; their exact AVAR comes from the
structure function (:func:`extra_avar`), and :func:`extra_autocovariance` gives every term's
sample autocovariance (what a covariance of the AVAR estimates needs).

Every name here is also importable from :mod:`noisefit.theory` (``theory.GaussMarkov``).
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

from noisefit.theory_kernels import ar1_unit, check_tau, gm_continuous_unit, horner
from noisefit.validation import check_dt, is_tracer

__all__ = ["EXTRA_TERMS", "FlickerPM", "GaussMarkov", "LowPass", "MovingAverage", "Sinusoid", "check_extra",
           "extra_autocovariance", "extra_avar", "extra_names", "low_pass_unit",
           "moving_average_unit", "term_from_dict"]


class _Term:
    """Shared behaviour of the extra terms (not public)."""

    KIND: ClassVar[str]
    LONG_NAME: ClassVar[str]
    UNITS: ClassVar[dict[str, str]]
    IS_FILTER: ClassVar[bool] = False
    _RULES: ClassVar[dict[str, str]]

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
            if concrete and not is_tracer(v) and np.ndim(v) == 0:
                v = int(v) if f.name == "L" else float(v)
            out[f.name] = v
        return out


def _term(kind: str, long_name: str, units: dict[str, str], rules: dict[str, str], *,
          is_filter: bool = False):
    """Class decorator of a term: its class constants (``KIND``, ``LONG_NAME``, ``UNITS`` of
    every field, ``IS_FILTER``, the validation rule of every field), a frozen dataclass, and
    a JAX pytree (:func:`_register`; the float fields are leaves, ``L`` and ``f_h`` are
    static, :data:`_STATIC`)."""

    def wrap(cls):
        cls.KIND, cls.LONG_NAME, cls.UNITS, cls._RULES = kind, long_name, units, rules
        cls.IS_FILTER = is_filter
        cls = dataclasses.dataclass(frozen=True)(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        _register(cls, tuple(n for n in names if n not in _STATIC),
                  tuple(n for n in names if n in _STATIC))
        return cls

    return wrap


_STATIC = ("L", "f_h")   # fixed metadata of a term (not leaves, never sampled)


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


@_term("GaussMarkov", "exponentially correlated (Gauss-Markov) noise",
       units={"sigma": "u", "Tc": "s"}, rules={"sigma": ">=0", "Tc": ">0"})
class GaussMarkov(_Term):
    """First-order Gauss-Markov (exponentially correlated) rate noise, IEEE Std 952-1997
    Annex C.1.7: a stationary rate of standard deviation ``sigma`` [u] and autocovariance
    ``sigma^2 exp(-|t|/Tc)``, correlation time ``Tc`` [s].

    Samples follow the data convention: each is the exact mean of the continuous process over
    its interval (what :func:`noisefit.simulate` draws), so the continuous AVAR below is exact
    at every ``tau = m dt`` (:func:`extra_avar`). This differs from
    :func:`noisefit.theory.gauss_markov_avar` with ``dt``, which is the point-sampled AR(1)
    of design.md.
    """

    sigma: Any
    Tc: Any


@_term("Sinusoid", "sinusoidal noise", units={"A": "u", "f0": "Hz"},
       rules={"A": ">=0", "f0": ">0"})
class Sinusoid(_Term):
    """Sinusoidal rate ``A sin(2 pi f0 t + phase)`` with a uniformly random phase, IEEE Std
    952-1997 Annex C.1.6: amplitude ``A`` [u] (zero to peak), frequency ``f0`` [Hz].

    ADEV = A sin^2(pi f0 tau) / (pi f0 tau); exact for interval-mean samples at every
    ``tau = m dt`` (the samples are ``A sinc(f0 dt) sin(2 pi f0 (k + 1/2) dt + phase)``).
    """

    A: Any
    f0: Any


@_term("MovingAverage", "moving-average filter on the white noise", units={"L": "samples"},
       rules={"L": "int>=1"}, is_filter=True)
class MovingAverage(_Term):
    """The sensor's filter as a moving average of ``L`` samples (L >= 1, an integer, static):
    ``x[k] = (w[k] + ... + w[k-L+1]) / L``, applied to the white rate noise (the N term) only.

    A filter is not an added noise: in :func:`noisefit.theory.avar` /
    :func:`noisefit.theory.component_avar` it replaces the ``"N"`` curve by the AVAR of the
    filtered white noise (exact for m >= 1: ``N^2/tau - N^2 dt (L^2 - 1) / (2 L tau^2)`` for
    m >= L), and it needs ``dt`` (without ``dt`` the asymptote ``N^2/tau`` is returned).
    """

    L: int


@_term("LowPass", "first-order low-pass filter on the white noise", units={"a": "1"},
       rules={"a": "[0,1)"}, is_filter=True)
class LowPass(_Term):
    """The sensor's filter as a first-order low-pass (one pole, unit DC gain) on the white rate
    noise: ``x[k] = a x[k-1] + (1 - a) w[k]``, ``0 <= a < 1`` (a = 0: no filter; for a
    continuous RC filter of time constant T sampled at dt, ``a = exp(-dt/T)``).

    Like :class:`MovingAverage`, it replaces the ``"N"`` curve (an AR(1) with phi = a and
    variance ``(N^2/dt) (1 - a)/(1 + a)``) and needs ``dt``.
    """

    a: Any


@_term("FlickerPM", "flicker phase modulation (flicker PM, h1)",
       units={"h1": "u^2 s^2", "f_h": "Hz"}, rules={"h1": ">=0", "f_h": "None|>0"})
class FlickerPM(_Term):
    """Flicker phase modulation, the h1 term of the clock power law (NIST SP 1065 sec. 5.2,
    IEEE Std 1139): the phase ``theta = dt cumsum(y)`` [u s] has the one-sided PSD
    ``S_x(f) = h1 / (4 pi^2 f)`` for ``0 < f <= f_h``, so ``S_y(f) = h1 f``; ``h1`` [u^2 s^2]
    (s^2 for clock data in fractional frequency), the measurement bandwidth ``f_h`` [Hz]
    fixed (static, not sampled), ``f_h <= 1/(2 dt)``; None (the default): the Nyquist
    frequency ``1/(2 dt)`` of the data (:func:`noisefit.clock.nyquist_fh`).

    Exact AVAR of the sampled phase at every ``tau = m dt``: ``h1 (4 Cin(a) - Cin(2a)) /
    (4 pi^2 tau^2)``, ``a = 2 pi f_h tau`` (:mod:`noisefit.theory_flicker_pm`); SP 1065's
    ``(1.038 + 3 ln(2 pi f_h tau)) h1 / (4 pi^2 tau^2)`` for ``a >> 1``. No finite
    state-space form: the Kalman path refuses it (use the AVAR path).
    """

    h1: Any
    f_h: Any = None


EXTRA_TERMS = (GaussMarkov, Sinusoid, MovingAverage, LowPass, FlickerPM)
"""The term classes that ``extra=`` accepts."""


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
    """The keys that :func:`noisefit.theory.component_avar` gives the additive terms of `extra` (filters have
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
    * FlickerPM(h1, f_h): ``h1 (4 Cin(a) - Cin(2a)) / (4 pi^2 tau^2)``, ``a = 2 pi f_h tau``,
      with and without `dt` (point samples of the band-limited phase; f_h None needs `dt`);
      `tau` concrete (NumPy Cin).
    * MovingAverage(L), LowPass(a): the AVAR of white noise with ``N = 1 u s^1/2``
      (variance ``1/dt`` per sample) after the filter, per unit ``N^2``. MovingAverage, from
      the structure function ``AVAR(m) = (4 D(m) - D(2m)) / (2 m^2)`` with
      ``D(m) L^2 / s2 = sum_{|h|<m} (m - |h|)(L - |h|)^+`` (exact integers in NumPy; for
      m >= L it is ``1/m - (L^2 - 1)/(2 L m^2)`` per s2). LowPass: an AR(1) with phi = a and
      variance ``(1-a)/(1+a)`` per s2, the AR(1) formula of :func:`noisefit.theory.gauss_markov_avar`.
      Without `dt` both return the white asymptote ``1/tau``.

    Returns
    -------
    jax.Array of shape ``term-batch + tau.shape`` (``tau.shape`` for scalar fields).
    """
    (term,) = check_extra((term,))
    tau_arr, m = check_tau(tau, dt)
    tail_shape = np.shape(tau_arr) if m is None else np.shape(m)
    tail = (1,) * len(tail_shape)
    tau_j = tau_arr if m is None else jnp.asarray(m * float(dt), dtype=jnp.float64)

    def leaf(v):
        v = jnp.asarray(v, dtype=jnp.float64)
        return jnp.reshape(v, jnp.shape(v) + tail)

    if isinstance(term, GaussMarkov):
        sigma, Tc = leaf(term.sigma), leaf(term.Tc)
        return sigma**2 * gm_continuous_unit(tau_j / Tc)
    if isinstance(term, Sinusoid):
        A, f0 = leaf(term.A), leaf(term.f0)
        x = math.pi * f0 * tau_j
        return A**2 * jnp.sin(x) ** 4 / x**2
    if isinstance(term, FlickerPM):
        return leaf(term.h1) * _fpm_unit(term, tau_arr if m is None else m * float(dt), dt)
    if m is None:
        return 1.0 / tau_j if isinstance(term, MovingAverage) else \
            1.0 / tau_j + jnp.zeros_like(leaf(term.a))
    if isinstance(term, MovingAverage):
        return jnp.asarray(moving_average_unit(m, term.L) / float(dt), dtype=jnp.float64)
    a = leaf(term.a)
    return low_pass_unit(a, jnp.asarray(m, dtype=jnp.float64)) / float(dt)


def extra_autocovariance(term, lags, *, dt: float) -> jax.Array:
    """Autocovariance of the interval-mean samples of one extra term at integer `lags`
    (samples, any sign), in ``u^2``: what the AVAR likelihood needs (``Cov(y[k], y[k+h])``).

    * GaussMarkov, ``a = dt/Tc``: ``r_0 = 2 sigma^2 (a - 1 + e^-a) / a^2``,
      ``r_h = sigma^2 ((1 - e^-a)/a)^2 e^{-(|h|-1) a}`` for h != 0 (an ARMA(1, 1)).
    * Sinusoid: ``(A^2/2) sinc(f0 dt)^2 cos(2 pi f0 h dt)``, ``sinc(x) = sin(pi x)/(pi x)``.
    * MovingAverage(L), per unit N^2: ``(1/dt) (L - |h|) / L^2`` for |h| < L, else 0.
    * LowPass(a), per unit N^2: ``(1/dt) (1 - a)/(1 + a) a^|h|``.
    * FlickerPM(h1, f_h): ``-h1 (G(h+1) - 2 G(h) + G(h-1))``, ``G(h) = -Cin(2 pi f_h dt |h|)
      / (4 pi^2 dt^2)`` (:mod:`noisefit.theory_flicker_pm`).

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
    if isinstance(term, FlickerPM):
        from noisefit.theory_flicker_pm import flicker_pm_autocov, resolve_fh

        unit = flicker_pm_autocov(h, resolve_fh(term.f_h, dt_f), dt_f)
        return leaf(term.h1) * jnp.asarray(unit, dtype=jnp.float64)
    a = leaf(term.a)
    a_safe = jnp.where(a > 0, a, 0.5)
    power = jnp.where(hj == 0, 1.0, jnp.where(a > 0, a_safe ** hj, 0.0))
    return (1.0 - a) / (1.0 + a) * power / dt_f


def _fpm_unit(term, tau, dt) -> jax.Array:
    """FlickerPM's AVAR per unit h1 (s^-2) at concrete `tau` (s)."""
    from noisefit.theory_flicker_pm import flicker_pm_unit_avar, resolve_fh

    if is_tracer(tau):
        raise TypeError("FlickerPM's AVAR needs concrete tau (NumPy Cin): close over tau "
                        "instead of tracing it")
    f_h = resolve_fh(term.f_h, dt)
    return jnp.asarray(flicker_pm_unit_avar(np.asarray(tau, dtype=np.float64), f_h),
                       dtype=jnp.float64)


def moving_average_unit(m: np.ndarray, L: int) -> np.ndarray:
    """AVAR per s2 = 1 (dimensionless per unit sample variance) of the L-sample moving
    average of unit white noise at integer m (any shape): the structure function
    ``(4 D(m) - D(2m)) / (2 m^2)`` for m < L, ``1/m - (L^2 - 1)/(2 L m^2)`` for m >= L
    (NumPy, exact integer sums; float only in the final division)."""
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


def low_pass_unit(a, m):
    """AVAR per s2 = 1 (per unit sample variance) of m-sample means of the low-pass
    ``x[k] = a x[k-1] + (1-a) w[k]``: an AR(1) with phi = a and variance (1-a)/(1+a), so
    AVAR = tanh(alpha/2) * ar1_unit(alpha, m), alpha = -ln a; 1/m at a = 0 (JAX)."""
    pos = a > 0
    a_s = jnp.where(pos, a, 0.5)
    alpha = -jnp.log(a_s)
    val = (1.0 - a_s) / (1.0 + a_s) * ar1_unit(alpha, m)
    return jnp.where(pos, val, 1.0 / m)


# (a - 1 + e^-a)/a^2 = sum_{k>=2} (-1)^k a^(k-2) / k!, for a < 1
_AM1_SERIES = tuple((-1) ** k / math.factorial(k) for k in range(2, 22))


def _am1_over_a2(a):
    """(a - 1 + e^-a) / a^2 for a > 0 without cancellation (series below 1)."""
    small = a < 1.0
    a_s = jnp.where(small, a, 0.5)
    a_l = jnp.where(small, 2.0, a)
    return jnp.where(small, horner(_AM1_SERIES, a_s), (a_l + jnp.expm1(-a_l)) / a_l**2)


def _check_term_field(kind: str, name: str, v, rule: str) -> None:
    if rule == "int>=1":
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
            raise TypeError(f"{kind}.{name} must be an integer number of samples, not "
                            f"{type(v).__name__} ({v!r})")
        if v < 1:
            raise ValueError(f"{kind}.{name} = {v} must be >= 1 (L = 1 is no filter)")
        return
    if rule == "None|>0" and v is None:
        return
    if isinstance(v, (str, bytes, bool, np.bool_, Mapping, set, frozenset)) or v is None:
        raise TypeError(f"{kind}.{name} must be a number, not {type(v).__name__} ({v!r})")
    if not isinstance(v, (int, float, np.number, np.ndarray, list, tuple, jax.Array)) \
            or is_tracer(v):
        return   # tracers and JAX's placeholder leaves
    arr = np.asarray(v)
    if not np.issubdtype(arr.dtype, np.number):
        raise TypeError(f"{kind}.{name} must be a number, not {type(v).__name__}")
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError(f"{kind}.{name} = {v!r} must be finite")
    unit = {"sigma": " u", "A": " u", "Tc": " s", "f0": " Hz", "h1": " u^2 s^2",
            "f_h": " Hz"}.get(name, "")
    if rule == ">=0" and np.any(arr < 0):
        raise ValueError(f"{kind}.{name} = {v!r} must be >= 0{unit} (an amplitude, not signed)")
    if rule in (">0", "None|>0") and np.any(arr <= 0):
        raise ValueError(f"{kind}.{name} = {v!r} must be > 0{unit}")
    if rule == "[0,1)" and np.any((arr < 0) | (arr >= 1)):
        raise ValueError(f"{kind}.{name} = {v!r} must be in [0, 1) (0: no filter; "
                         "a = exp(-dt/T) for a time constant T)")


