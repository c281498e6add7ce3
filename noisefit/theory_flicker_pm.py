"""Flicker phase modulation (flicker PM, the h1 term of the clock power law): its exact
discrete-time AVAR, MVAR/HVAR kernel, generalised covariance and rate autocovariance, and a
generator.

Definition (NIST SP 1065 sec. 5.2; IEEE Std 1139). The phase (time error, the integrated
signal ``theta = dt cumsum(y)``, in ``u s``; seconds for clock data) has the one-sided PSD

    S_x(f) = h1 / (4 pi^2 f),   0 < f <= f_h,   and 0 above f_h,

so that the fractional frequency (the rate y, in u) has ``S_y(f) = h1 f``; h1 in ``u^2 s^2``
(s^2 for clock data in fractional frequency, SP 1065's unit). ``f_h`` [Hz] is the
measurement bandwidth, a fixed stated input, ``f_h <= 1/(2 dt)`` (default the Nyquist
frequency ``1/(2 dt)``, :func:`noisefit.clock.nyquist_fh`). The samples are the phase at
``t = k dt`` whose discrete-time PSD is S_x on (0, f_h] (and zero on (f_h, 1/(2 dt)]), and
``y[k] = (theta[k+1] - theta[k]) / dt``.

With ``nu = f_h dt`` (cycles per sample) and ``Cin(x) = int_0^x (1 - cos t)/t dt = gamma +
ln x - Ci(x)`` (Abramowitz & Stegun 5.2.2), everything follows from

    G(h) = -int_0^f_h S_x(f) (1 - cos 2 pi f h dt) df = -h1 Cin(2 pi nu |h|) / (4 pi^2)

(the generalised covariance of the phase, u^2 s^2; of ``x = cumsum(y)``, the rate-sum units
of :mod:`noisefit.avar_lagcov`, it is ``G / dt^2``):

* AVAR(tau) = (1/(2 tau^2)) int_0^f_h S_x(f) 16 sin^4(pi f tau) df
  = h1 (4 Cin(a) - Cin(2a)) / (4 pi^2 tau^2),  ``a = 2 pi f_h tau``;
  for ``a >> 1``, ``Cin(a) ~ gamma + ln a`` gives SP 1065 Table 5's
  ``(1.038 + 3 ln(2 pi f_h tau)) h1 / (4 pi^2 tau^2)`` (1.038 = 3 gamma - ln 2).
  The integral is the same for point samples of a continuous phase band-limited to f_h, so
  the curve without ``dt`` is this one too.
* the rate autocovariance ``r_y(h) = -(G(h+1) - 2 G(h) + G(h-1)) / dt^2``.

The generator (:func:`flicker_pm_rates`) draws the stationary rate (the phase increments) by
circulant embedding of r_y (Davies & Harte 1987) on a 5-smooth length ``>= 2n``, exact
for every n at ``f_h = 1/(2 dt)`` (there ``r_y(h) < 0`` for h >= 1 and ``sum r_y = S_y(0) =
0``, so the embedding is non-negative definite, as for the Kasdin flicker of
:mod:`noisefit.simulation`); its eigenvalues are checked, and for ``f_h < 1/(2 dt)``, where
r_y oscillates and the embedding has negative eigenvalues (about -8% of the largest), the
generator refuses with a ValueError.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft
import scipy.special

__all__ = ["cin", "flicker_pm_unit_avar", "flicker_pm_gcov", "flicker_pm_autocov",
           "flicker_pm_rates", "resolve_fh"]

EULER_GAMMA = 0.5772156649015329
_CIN_SERIES_X = 2.0   # below this Cin by its power series (no cancellation)


def cin(x) -> np.ndarray:
    """``Cin(x) = int_0^x (1 - cos t)/t dt`` (even in x, entire), NumPy float64: the power
    series ``sum_k (-1)^(k+1) x^(2k) / (2k (2k)!)`` below |x| = 2, ``gamma + ln|x| - Ci(|x|)``
    above (scipy.special.sici; A&S 5.2.2)."""
    x = np.abs(np.asarray(x, dtype=np.float64))
    small = x < _CIN_SERIES_X
    xs = np.where(small, x, 0.0)
    acc = np.zeros_like(xs)
    term = np.ones_like(xs)
    for k in range(1, 14):
        term = term * xs * xs / ((2 * k - 1) * (2 * k))        # x^(2k) / (2k)!
        acc = acc + (-1) ** (k + 1) * term / (2 * k)
    xl = np.where(small, 1.0, x)
    _, ci = scipy.special.sici(xl)
    return np.where(small, acc, EULER_GAMMA + np.log(xl) - ci)


def resolve_fh(f_h, dt: float | None) -> float:
    """The bandwidth f_h [Hz] of a FlickerPM term: its own, or ``1/(2 dt)`` where it is None;
    ValueError where neither is known or ``f_h > 1/(2 dt)`` (the discrete-time PSD stops at
    the Nyquist frequency)."""
    if f_h is None:
        if dt is None:
            raise ValueError("FlickerPM(f_h=None) takes the Nyquist frequency 1/(2 dt): pass dt, "
                             "or give f_h in Hz (FlickerPM(h1, f_h=...))")
        return 0.5 / float(dt)
    f_h = float(f_h)
    if dt is not None and f_h > 0.5 / float(dt) * (1 + 1e-12):
        raise ValueError(f"FlickerPM.f_h = {f_h!r} Hz is above the Nyquist frequency "
                         f"1/(2 dt) = {0.5 / float(dt)!r} Hz of the samples; use f_h <= 1/(2 dt)")
    return f_h


def flicker_pm_unit_avar(tau, f_h: float) -> np.ndarray:
    """AVAR per unit h1 (u^2 per u^2 s^2 = s^-2) at averaging times `tau` (s), bandwidth
    `f_h` (Hz): ``(4 Cin(a) - Cin(2a)) / (4 pi^2 tau^2)``, ``a = 2 pi f_h tau`` (module
    docstring). Exact for the sampled phase of the definition at every ``tau = m dt``."""
    tau = np.asarray(tau, dtype=np.float64)
    a = 2.0 * math.pi * float(f_h) * tau
    return (4.0 * cin(a) - cin(2.0 * a)) / (4.0 * math.pi**2 * tau**2)


def flicker_pm_gcov(h, f_h: float, dt: float) -> np.ndarray:
    """Generalised covariance of ``x = cumsum(y)`` (rate-sum units) per unit h1 at lags `h`
    (samples, real or integer): ``-Cin(2 pi f_h dt |h|) / (4 pi^2 dt^2)`` (G(0) = 0)."""
    nu = float(f_h) * float(dt)
    return -cin(2.0 * math.pi * nu * np.asarray(h, dtype=np.float64)) / (4.0 * math.pi**2 * dt**2)


def flicker_pm_autocov(h, f_h: float, dt: float) -> np.ndarray:
    """Autocovariance of the rate samples ``y[k] = (theta[k+1] - theta[k]) / dt`` per unit h1
    (s^-2) at integer lags `h`: ``-(G(h+1) - 2 G(h) + G(h-1))`` with G of
    :func:`flicker_pm_gcov`."""
    h = np.abs(np.asarray(h, dtype=np.float64))
    g = lambda v: flicker_pm_gcov(v, f_h, dt)  # noqa: E731
    return -(g(h + 1.0) - 2.0 * g(h) + g(h - 1.0))


def flicker_pm_rates(n: int, c: int, h1: float, f_h: float, dt: float,
                     rng: np.random.Generator) -> np.ndarray:
    """(c, n) rate samples [u] of flicker PM (h1 [u^2 s^2], bandwidth f_h [Hz] <= 1/(2 dt)):
    the first differences of the phase over dt, a stationary Gaussian sequence with the
    autocovariance :func:`flicker_pm_autocov`, drawn exactly by circulant embedding on a
    5-smooth length >= 2n (module docstring)."""
    L = scipy.fft.next_fast_len(2 * n, real=True)
    half = L // 2
    r = flicker_pm_autocov(np.arange(half + 1), f_h, dt) * h1
    row = np.concatenate([r, r[half - 1:0:-1]]) if L % 2 == 0 else \
        np.concatenate([r, r[half:0:-1]])
    lam = scipy.fft.rfft(row).real
    if lam.min() < -1e-10 * lam.max():
        raise ValueError(f"FlickerPM(f_h = {f_h:g} Hz): the circulant embedding of the rate "
                         f"autocovariance is not non-negative (min eigenvalue "
                         f"{lam.min() / lam.max():.2e} of the largest) at n = {n}; use "
                         "f_h = 1/(2 dt)")
    lam = np.maximum(lam, 0.0)
    out = np.empty((c, n))
    for j in range(c):
        z = rng.standard_normal(L)
        out[j] = scipy.fft.irfft(scipy.fft.rfft(z) * np.sqrt(lam), L)[:n]   # C^(1/2) z
    return out
