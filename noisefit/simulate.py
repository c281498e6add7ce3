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
"""

from __future__ import annotations

import functools
import math
import numbers

import numpy as np
import scipy.fft

from noisefit._rng import as_generator
from noisefit.params import NAMES, NoiseParams

__all__ = ["simulate"]

_CHUNK = 1 << 23  # elements of FFT work per flicker batch (bounds the temporary memory)


def simulate(params: NoiseParams, n: int, dt: float, *, seed=None, channels: int | None = None
             ) -> np.ndarray:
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
        Randomness (see ``noisefit._rng.as_generator``).
    channels : int, optional
        Number of independent channels; the output then has shape ``(n, channels)``.

    Returns
    -------
    numpy.ndarray of float64, shape ``(n,)`` or ``(n, channels)``, in ``u``.
    ``y[k]`` is the mean rate over ``[k dt, (k+1) dt]``; its expected AVAR is
    ``noisefit.theory.avar(params, tau, dt=dt)``.
    """
    values = _check_params(params)
    n = _check_int(n, "n", minimum=2, fix="simulate needs at least 2 samples")
    dt = _check_dt(dt)
    c = 1 if channels is None else _check_int(channels, "channels", minimum=1,
                                               fix="pass channels=None for a 1-D series")
    rngs = dict(zip(("Q", "N", "B", "K"), as_generator(seed).spawn(4)))
    Q, N, B, K, R = (values[name] for name in NAMES)
    y = np.zeros((c, n))                          # channel-major while building: contiguous rows
    if Q > 0:
        e = rngs["Q"].standard_normal((c, n + 1))
        y += np.diff(e, axis=1) * (Q / dt)
    if N > 0:
        y += rngs["N"].standard_normal((c, n)) * (N / math.sqrt(dt))
    if B > 0:
        y += _flicker(n, c, rngs["B"]) * B
    if K > 0:
        y += _wiener_means(n, c, K * math.sqrt(dt), rngs["K"])
    if R > 0:
        y += (R * dt) * (np.arange(n, dtype=np.float64) + 0.5)
    return y[0] if channels is None else np.ascontiguousarray(y.T)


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


def _check_int(v, name: str, *, minimum: int, fix: str) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise TypeError(f"{name} must be an integer, not {type(v).__name__} ({v!r}); "
                        f"pass int({name})")
    v = int(v)
    if v < minimum:
        raise ValueError(f"{name} = {v} must be >= {minimum}: {fix}")
    return v


def _check_dt(dt) -> float:
    if isinstance(dt, (str, bytes, bool)):
        raise TypeError(f"dt must be a number of seconds, not {type(dt).__name__} ({dt!r})")
    try:
        f = float(dt)
    except (TypeError, ValueError):
        raise TypeError(f"dt must be a number of seconds, not {type(dt).__name__}") from None
    if not math.isfinite(f) or f <= 0:
        raise ValueError(f"dt = {dt!r} must be a positive finite number of seconds "
                         "(the sampling interval)")
    return f
