"""Synthetic sensor noise with the five components of eq. (14) (Siraya 2020; IEEE Std 952-1997).

Data convention (design.md): ``y[k]`` is the mean rate over ``[k dt, (k+1) dt]``, in the rate
units ``u`` of the parameters. The expected AVAR of the output is exactly
``noisefit.theory.avar(params, tau, dt=dt)`` at every ``tau = m dt``, for the overlapping and
the non-overlapping estimator and for any record length, because every component has
stationary increments (the ramp is deterministic).

Components (each drawn from its own child of the seed's generator, so switching one
component on or off leaves the others' realisations unchanged):

* Q  quantization: white noise ``e`` of std Q [u s] in the integrated signal, differenced:
  ``(e[k+1] - e[k]) / dt``.
* N  angle random walk: white rate noise of std ``N / sqrt(dt)``.
* B  bias instability: flicker rate noise, Kasdin-Walter fractional integration of order
  d = 1/2 of white noise of variance ``B^2`` (Kasdin, Proc. IEEE 83 (1995) 802). The rate
  itself is not stationary at d = 1/2, so the generator is realised through its stationary
  increments: ``y[k] - y[k-1]`` is the fractional difference of order -1/2 of the white
  noise, with autocovariance ``s_k = -4 B^2 / (pi (4k^2 - 1))``, drawn exactly by
  circulant embedding (Davies & Harte 1987; the embedding is non-negative definite for
  every size because ``s_k < 0`` for k >= 1 and ``sum_k s_k = 0``, Craigmile 2003) with one
  real FFT of a 5-smooth length >= 2n, O(n log n); then ``y = cumsum`` of the increments.
  This is the Kasdin generator started in the infinite past (no warm-up transient), so the
  discrete theory (``theory.flicker_unit``, ratio 1/ln2 at m = 1) holds exactly at every m.
  The level of the flicker term is arbitrary (it starts at its first increment).
* K  rate random walk: a Wiener rate ``W`` with increments ``dW ~ N(0, K^2 dt)``; each
  sample is its exact interval mean ``W_k + dW_k / 2 + sqrt(K^2 dt / 12) z_k`` (Brownian
  bridge), so the AVAR is ``K^2 tau / 3`` exactly (no point-sampling term).
* R  rate ramp: ``R * (k + 0.5) * dt``, the interval mean of ``R t``.

Beyond eq. (14) (``extra=``, ``lsb=``, ``outliers=``; terms from :mod:`noisefit.theory`):

* GaussMarkov(sigma, Tc): exact interval means of a stationary Ornstein-Uhlenbeck rate
  (IEEE 952 C.1.7). With ``a = dt/Tc``, ``phi = e^-a`` and the point values ``x[k]``
  (``x[0] ~ N(0, sigma^2)``): ``x[k+1] = phi x[k] + e1``, ``y[k] = c x[k] + e2``,
  ``c = (1 - phi)/a``, with ``(e1, e2)`` jointly Gaussian (Var e1 = sigma^2 (1 - phi^2),
  Var e2 = Var y - c^2 sigma^2, Cov = sigma^2 c (1 - phi)). Expected AVAR: the continuous
  C.1.7 formula exactly at every m (``theory.extra_avar(term, tau, dt=dt)``).
* Sinusoid(A, f0): ``A sinc(f0 dt) sin(2 pi f0 (k + 1/2) dt + phase)``, the interval means of
  ``A sin(2 pi f0 t + phase)``, the phase uniform on [0, 2 pi) per channel (C.1.6).
* MovingAverage(L) / LowPass(a): the filter acts on the white rate noise (the N part) only,
  started in its stationary state (L - 1 earlier white samples; an initial low-pass output
  of the stationary variance), so the N realisation before filtering is unchanged.
* FlickerPM(h1, f_h): the rate ``(theta[k+1] - theta[k]) / dt`` of a flicker PM phase with
  the discrete-time PSD ``h1 / (4 pi^2 f)`` on (0, f_h] (f_h None: 1/(2 dt)), drawn exactly by
  circulant embedding (:func:`noisefit.theory_flicker_pm.flicker_pm_rates`; f_h below the
  Nyquist frequency is refused there when the embedding is not non-negative).
* ``lsb``: the output (every term, outliers included) rounded to the nearest multiple of
  ``lsb`` [u], last. No exact theory: for a noise sd of the order of the LSB or more, the
  error is close to white with variance ``lsb^2/12`` (Widrow), i.e. an added
  ``N^2 = lsb^2 dt / 12``.
* ``outliers=(count, size)``: per channel, `count` distinct samples drawn uniformly get an
  added spike of random sign and magnitude ``size`` (or uniform in ``(lo, hi)``) times
  ``sigma1 = sqrt(theory.avar(params, dt, dt=dt, extra=extra))``, the model ADEV at
  tau = dt (the sample-to-sample noise sd; for white noise the sample sd). They are added
  before the quantization. Their positions are where the output differs from the same call
  with ``outliers=None`` (every other term keeps its stream).

Every random piece comes from its own child of the seed's generator (children 0-3 Q, N, B, K
as before; 4 the outliers; 5 + i the i-th extra term), so the five-term output of a call
without the new keywords is bit for bit what it was.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers

import numpy as np
import scipy.fft
import scipy.signal

from noisefit.params import NAMES, NoiseParams
from noisefit.validation import as_generator, check_dt, check_int, is_tracer

__all__ = ["simulate"]

_CHUNK = 1 << 23  # elements of FFT work per flicker batch (bounds the temporary memory)


def simulate(params: NoiseParams, n: int, dt: float, *, seed=None, channels: int | None = None,
             extra=(), lsb: float | None = None, outliers=None) -> np.ndarray:
    """Simulate ``n`` rate samples (interval means) of the five-term noise model.

    Parameters
    ----------
    params : NoiseParams
        Q [u s], N [u s^1/2], B [u], K [u s^-1/2], R [u s^-1]; ``None`` or 0 adds nothing.
    n : int
        Number of samples, >= 2.
    dt : float
        Sampling interval in seconds, > 0.
    seed : int, numpy.random.Generator or None
        Randomness (see ``noisefit.validation.as_generator``).
    channels : int, optional
        Number of independent channels; the output then has shape ``(n, channels)``.
    extra : tuple of noisefit.theory terms, optional
        ``GaussMarkov(sigma, Tc)``, ``Sinusoid(A, f0)``, ``FlickerPM(h1)`` (added; flicker
        PM with f_h = 1/(2 dt) only), and at most one filter
        ``MovingAverage(L)`` or ``LowPass(a)`` (applied to the white N part); see the module
        docstring. Their expected AVAR is ``theory.avar(params, tau, dt=dt, extra=extra)``.
    lsb : float, optional
        Output quantization step in ``u`` (> 0): the result is rounded to multiples of it.
    outliers : (count, size) or (count, (lo, hi)), optional
        `count` spikes per channel (0 <= count <= n) of magnitude `size` (or uniform in
        [lo, hi]) in units of the model ADEV at tau = dt, random signs.

    Returns
    -------
    numpy.ndarray of float64, shape ``(n,)`` or ``(n, channels)``, in ``u``.
    ``y[k]`` is the mean rate over ``[k dt, (k+1) dt]``; its expected AVAR is
    ``noisefit.theory.avar(params, tau, dt=dt, extra=extra)`` (without ``lsb`` and
    ``outliers``).
    """
    values = _check_params(params)
    n = check_int(n, "n", minimum=2, fix="simulate needs at least 2 samples")
    dt = check_dt(dt)
    c = 1 if channels is None else check_int(channels, "channels", minimum=1,
                                               fix="pass channels=None for a 1-D series")
    terms = _check_extra(extra)            # imports noisefit.theory (JAX) only when needed
    lsb = None if lsb is None else _check_positive(lsb, "lsb", "the output step in u, e.g. 0.05")
    spikes = _check_outliers(outliers, n)
    more = bool(terms) or spikes is not None
    children = as_generator(seed).spawn(5 + len(terms) if more else 4)
    rngs = dict(zip(("Q", "N", "B", "K"), children[:4]))
    Q, N, B, K, R = (values[name] for name in NAMES)
    y = np.zeros((c, n))                          # channel-major while building: contiguous rows
    if Q > 0:
        e = rngs["Q"].standard_normal((c, n + 1))
        y += np.diff(e, axis=1) * (Q / dt)
    if N > 0:
        white = rngs["N"].standard_normal((c, n)) * (N / math.sqrt(dt))
        for i, t in enumerate(terms):
            if t.IS_FILTER:
                white = _apply_filter(t, white, N / math.sqrt(dt), children[5 + i])
        y += white
    if B > 0:
        y += _flicker(n, c, rngs["B"]) * B
    if K > 0:
        y += _wiener_means(n, c, K * math.sqrt(dt), rngs["K"])
    if R > 0:
        y += (R * dt) * (np.arange(n, dtype=np.float64) + 0.5)
    for i, t in enumerate(terms):
        if t.KIND == "GaussMarkov" and t.sigma > 0:
            y += _gauss_markov_means(n, c, float(t.sigma), float(t.Tc), dt, children[5 + i])
        elif t.KIND == "Sinusoid" and t.A > 0:
            y += _sinusoid_means(n, c, float(t.A), float(t.f0), dt, children[5 + i])
        elif t.KIND == "FlickerPM" and t.h1 > 0:
            from noisefit.theory_flicker_pm import flicker_pm_rates, resolve_fh

            y += flicker_pm_rates(n, c, float(t.h1), resolve_fh(t.f_h, dt), dt, children[5 + i])
    if spikes is not None and spikes[0] > 0:
        _add_spikes(y, spikes, _model_sigma1(params, dt, terms), children[4])
    if lsb is not None:
        y = np.round(y / lsb) * lsb
    return y[0] if channels is None else np.ascontiguousarray(y.T)


def _model_sigma1(params: NoiseParams, dt: float, terms: tuple) -> float:
    """The model ADEV at tau = dt, ``sqrt(theory.avar(params, dt, dt=dt, extra=terms))`` [u]:
    the unit of the spike sizes; ValueError where it is 0."""
    from noisefit import theory

    sigma1 = float(np.sqrt(theory.avar(params.filled(), np.array([dt]), dt=dt, extra=terms)[0]))
    if not sigma1 > 0:
        raise ValueError("outliers are sized in units of the model ADEV at tau = dt, which "
                         "is 0 here: give the model some noise (e.g. N > 0)")
    return sigma1


def _add_spikes(y: np.ndarray, spikes: tuple, sigma1: float, rng: np.random.Generator) -> None:
    """Add spikes to `y` (c, n) in place [u]: per channel `count` distinct samples drawn
    uniformly, each of random sign and of magnitude `lo` (or uniform in ``(lo, hi)``) times
    `sigma1` (in place: `y` may be large)."""
    count, lo, hi = spikes
    c, n = y.shape
    for j in range(c):
        idx = rng.choice(n, size=count, replace=False)
        size = rng.uniform(lo, hi, count) if hi > lo else np.full(count, lo)
        sign = np.where(rng.random(count) < 0.5, -1.0, 1.0)
        y[j, idx] += sign * size * sigma1


def _apply_filter(term, white: np.ndarray, sd: float, rng: np.random.Generator) -> np.ndarray:
    """The white rate (c, n) of sample sd `sd` through a MovingAverage or LowPass term, started
    stationary (earlier inputs / the initial state drawn from `rng`)."""
    c, n = white.shape
    if term.KIND == "MovingAverage":
        L = term.L
        if L == 1:
            return white
        x = np.concatenate([rng.standard_normal((c, L - 1)) * sd, white], axis=1)
        s = np.cumsum(x, axis=1)
        s = np.concatenate([np.zeros((c, 1)), s], axis=1)
        return (s[:, L:] - s[:, :-L]) / L
    a = float(term.a)
    if a == 0.0:
        return white
    y_prev = rng.standard_normal((c, 1)) * (sd * math.sqrt((1.0 - a) / (1.0 + a)))
    out, _ = scipy.signal.lfilter([1.0 - a], [1.0, -a], white, axis=1, zi=a * y_prev)
    return out


def _gauss_markov_means(n: int, c: int, sigma: float, Tc: float, dt: float,
                        rng: np.random.Generator) -> np.ndarray:
    """Exact interval means (c, n) of a stationary OU rate (sd sigma, correlation time Tc)."""
    a = dt / Tc
    phi = math.exp(-a)
    cm = -math.expm1(-a) / a                               # E[y | x] = cm x
    var_y = 2.0 * _am1_over_a2(a)                           # Var y / sigma^2
    v1 = -math.expm1(-2.0 * a)                             # Var e1 / sigma^2
    v2 = max(var_y - cm * cm, 0.0)
    c12 = cm * -math.expm1(-a)
    l11 = math.sqrt(v1)
    l21 = c12 / l11 if l11 > 0 else 0.0
    l22 = math.sqrt(max(v2 - l21 * l21, 0.0))
    z = rng.standard_normal((c, n, 2))
    x0 = rng.standard_normal((c, 1))
    e1 = l11 * z[..., 0]
    e2 = l21 * z[..., 0] + l22 * z[..., 1]
    # x[0] = x0; x[k] = phi x[k-1] + e1[k-1]
    drive = np.concatenate([x0, e1[:, :-1]], axis=1)
    x = scipy.signal.lfilter([1.0], [1.0, -phi], drive, axis=1)
    return sigma * (cm * x + e2)


# (a - 1 + e^-a)/a^2 = sum_{k>=2} (-1)^k a^(k-2) / k!, for a < 1 (as in theory.py)
_AM1_SERIES = tuple((-1) ** k / math.factorial(k) for k in range(2, 22))


def _am1_over_a2(a: float) -> float:
    """(a - 1 + e^-a) / a^2 for a > 0 without cancellation."""
    if a >= 1.0:
        return (a + math.expm1(-a)) / (a * a)
    acc = 0.0
    for coef in reversed(_AM1_SERIES):
        acc = acc * a + coef
    return acc


def _sinusoid_means(n: int, c: int, A: float, f0: float, dt: float,
                    rng: np.random.Generator) -> np.ndarray:
    """Interval means (c, n) of A sin(2 pi f0 t + phase), one uniform phase per channel."""
    phase = rng.uniform(0.0, 2.0 * math.pi, (c, 1))
    cycles = np.mod(f0 * dt * (np.arange(n, dtype=np.float64) + 0.5), 1.0)
    return A * float(np.sinc(f0 * dt)) * np.sin(2.0 * math.pi * cycles + phase)


def _flicker(n: int, c: int, rng: np.random.Generator) -> np.ndarray:
    """Unit flicker rate (innovation variance 1), shape (c, n): cumulative sum of exactly
    stationary increments with autocovariance -4/(pi (4k^2 - 1)), by circulant embedding."""
    half = scipy.fft.next_fast_len(n, real=True)   # embedding of lags 0..half, length 2*half
    size = 2 * half
    scale = _embedding_scale(half)
    out = np.empty((c, n))
    per = max(1, _CHUNK // size)
    for start in range(0, c, per):
        k = min(per, c - start)
        # complex bins: real and imaginary parts N(0, lam/2); DC and Nyquist real, N(0, lam)
        z = rng.standard_normal((k, half + 1, 2)).view(np.complex128)[..., 0]
        z[:, 0] = z[:, 0].real
        z[:, half] = z[:, half].real
        z *= scale
        inc = scipy.fft.irfft(z, n=size, axis=1)[:, :n]
        out[start:start + k] = np.cumsum(inc, axis=1)
    return out


@functools.lru_cache(maxsize=4)
def _embedding_scale_cached(half: int) -> np.ndarray:
    return _embedding_scale_uncached(half)


def _embedding_scale(half: int) -> np.ndarray:
    """sqrt of the circulant eigenvalues (scaled for numpy's irfft), cached for small sizes."""
    if half <= 1 << 22:
        return _embedding_scale_cached(half)
    return _embedding_scale_uncached(half)


def _embedding_scale_uncached(half: int) -> np.ndarray:
    # Eigenvalues of the circulant of length 2*half whose first row is s_0..s_half..s_1:
    # a DCT-I of s_0..s_half. All >= lam_0 = -2 sum_{k>half} s_k - s_half > 0 (s_k < 0 for
    # k >= 1, sum_k s_k = 0), so the clip only removes rounding.
    lags = np.arange(half + 1, dtype=np.float64)
    s = -4.0 / (math.pi * (4.0 * lags**2 - 1.0))
    lam = scipy.fft.dct(s, type=1)
    np.maximum(lam, 0.0, out=lam)
    # x = F^H V / sqrt(size) with E|V_j|^2 = lam_j has the circulant covariance; numpy's
    # irfft divides by size, so its input is z = sqrt(size) V.
    size = 2 * half
    scale = np.sqrt(lam * size)
    scale[1:half] *= math.sqrt(0.5)
    scale.setflags(write=False)
    return scale


def _wiener_means(n: int, c: int, step_sd: float, rng: np.random.Generator) -> np.ndarray:
    """Interval means of a Wiener process starting at 0 with increments of sd `step_sd`,
    shape (c, n)."""
    dw = rng.standard_normal((c, n)) * step_sd
    w_start = np.cumsum(dw, axis=1) - dw          # W at the start of each interval
    bridge = rng.standard_normal((c, n)) * (step_sd / math.sqrt(12.0))
    return w_start + 0.5 * dw + bridge


# ----------------------------------------------------------------------------- validation


def _check_params(params) -> dict[str, float]:
    if not isinstance(params, NoiseParams):
        raise TypeError(f"params must be a noisefit.NoiseParams, not {type(params).__name__}; "
                        "build one with NoiseParams(Q=..., N=..., B=..., K=..., R=...)")
    out = {}
    for name, v in params.filled().as_dict().items():
        arr = np.asarray(v)
        if arr.ndim != 0 or not np.issubdtype(arr.dtype, np.number):
            raise TypeError(f"params.{name} must be a scalar number to simulate, got {v!r}; "
                            "simulate one parameter set at a time")
        f = float(arr)
        if not math.isfinite(f):
            raise ValueError(f"params.{name} = {v!r} is not finite")
        if f < 0:
            raise ValueError(f"params.{name} = {v!r} is negative: parameters are amplitudes >= 0")
        out[name] = f
    return out


def _check_extra(extra) -> tuple:
    if extra is None or (isinstance(extra, (tuple, list)) and len(extra) == 0):
        return ()
    from noisefit import theory

    terms = theory.check_extra(extra)
    for t in terms:
        for f in dataclasses.fields(t):
            v = getattr(t, f.name)
            if np.ndim(v) != 0 or is_tracer(v):
                raise TypeError(f"{t.KIND}.{f.name} must be a scalar number to simulate, got "
                                f"{v!r}; simulate one parameter set at a time")
    return terms


def _check_positive(v, name: str, what: str) -> float:
    if isinstance(v, (bool, np.bool_, str, bytes)) or not isinstance(v, numbers.Real):
        raise TypeError(f"{name} must be a number ({what}), not {type(v).__name__} ({v!r})")
    f = float(v)
    if not math.isfinite(f) or f <= 0:
        raise ValueError(f"{name} = {v!r} must be positive and finite ({what})")
    return f


def _check_outliers(outliers, n: int):
    """(count, lo, hi) or None."""
    if outliers is None:
        return None
    if not isinstance(outliers, (tuple, list)) or len(outliers) != 2:
        raise TypeError("outliers must be a pair (count, size_in_sigma) or "
                        f"(count, (lo, hi)), e.g. (300, (10, 50)); got {outliers!r}")
    count = check_int(outliers[0], "outliers count", minimum=0)
    if count > n:
        raise ValueError(f"outliers count = {count} exceeds the n = {n} samples")
    size = outliers[1]
    if isinstance(size, (tuple, list)):
        if len(size) != 2:
            raise TypeError(f"outliers size must be a number or a pair (lo, hi), got {size!r}")
        lo = _check_positive(size[0], "outliers size lo", "in model sigmas, e.g. 10")
        hi = _check_positive(size[1], "outliers size hi", "in model sigmas, e.g. 50")
        if hi < lo:
            raise ValueError(f"outliers size (lo, hi) = {size!r} needs lo <= hi")
    else:
        lo = hi = _check_positive(size, "outliers size", "in model sigmas, e.g. 20")
    return count, lo, hi
