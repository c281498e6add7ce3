"""Flicker PM in the AVAR likelihood: its lag-covariance column of the covariance tensor, and
whether a posterior's h1 is an upper limit.

The column is ``C_ij(lag) = sum_pq a_p a_q G(lag + o_j[q] - o_i[p])`` (:mod:`noisefit.avar_lagcov`)
with flicker PM's generalised covariance of ``x = cumsum(y)`` per unit h1 (rate-sum units),
``G(h) = -Cin(2 pi f_h dt |h|) / (4 pi^2 dt^2)`` (:mod:`noisefit.theory_flicker_pm`).

Smoothness. The quadrature of :mod:`noisefit.avar_tensor` sums integer lags exactly within
16 of each breakpoint and treats the rest as a smooth function of a real lag. At
``f_h = 1/(2 dt)`` (the only bandwidth supported here) G is, at the integers, a smooth part
plus a Nyquist alternation,

    G(h) = G_s(h) + (-1)^h G_a(h),   G_s(h) = -(gamma + ln(pi |h|)) / (4 pi^2 dt^2),
    G_a(h) = -g(pi |h|) / (4 pi^2 dt^2),   g(x) ~ 1/x^2 (A&S 5.2.7, 5.2.38),

(from ``Ci(pi h) = -(-1)^h g(pi h)``). So the column is the exact value at the integers
within 16 of a breakpoint and the smooth ``C_s`` (the nine G_s terms; far out, where the
arguments' spread is under 1/16 of the distance, their multipole series ``sum_{r=4..15}
G_s^(r)(u) mu_r / r!``) elsewhere. What this leaves out, the alternating part beyond 16 lags
from every breakpoint, is ``|G_a| <= 1/(4 pi^4 17^2 dt^2)``, 1.3e-4 of ``|G_s|`` there; its
sums over a gap are boundary terms of that size (Euler-Boole), and the column's contribution
to the covariance moves by under 1e-5 relative (tests/test_flicker_pm.py checks it against
the exact sum over every integer lag, and against the Toeplitz form and Monte Carlo).
A bandwidth below the Nyquist frequency would put a 1/lag oscillation at f_h into the far
field, which this quadrature cannot integrate: it is refused.

Upper limit (:func:`flicker_pm_upper_limit`): the precision rule of
:func:`noisefit.posterior.upper_limits_from_avar` for the five, applied to h1: an upper limit
when the 5% quantile over the draws of ``max_tau (h1 u(tau) / AVAR_model(tau)) / rel_sd(tau)``
is below 1 (``rel_sd = sqrt(2/edf)``, u the unit curve, the model AVAR at the posterior
median): the lower end of its interval adds less than one standard error of the AVAR
estimate at every tau.
"""

from __future__ import annotations

import math

import numpy as np

from noisefit.avar_lagcov import H_NEAR, second_difference_offsets
from noisefit.theory_flicker_pm import EULER_GAMMA, flicker_pm_gcov

__all__ = ["check_nyquist_fh", "flicker_pm_column", "flicker_pm_upper_limit"]

_MULTIPOLE = 16.0        # far field: |lag - centre| > 16 x the spread of the nine arguments
_ORDERS = range(4, 16)   # multipole orders (the second differences annihilate r < 4)


def check_nyquist_fh(f_h: float, dt: float) -> float:
    """`f_h` [Hz] if it is the Nyquist frequency ``1/(2 dt)`` (to 1e-9), else ValueError: the
    AVAR likelihood handles flicker PM at that bandwidth only (module docstring)."""
    f_h, nyq = float(f_h), 0.5 / float(dt)
    if abs(f_h - nyq) > 1e-9 * nyq:
        raise ValueError(f"FlickerPM.f_h = {f_h!r} Hz: the AVAR likelihood handles flicker PM "
                         f"with f_h = 1/(2 dt) = {nyq!r} Hz only (f_h=None gives it)")
    return f_h


def _g_smooth(h, dt):
    """G_s(h) = -(gamma + ln(pi |h|)) / (4 pi^2 dt^2) at real h != 0."""
    return -(EULER_GAMMA + np.log(math.pi * np.abs(h))) / (4.0 * math.pi**2 * dt**2)


def _smooth_far(u, e, aa, centre, dt):
    """C_s at lags far from the breakpoints by the multipole series in u = lag - centre:
    ``G_s^(r)(u) / r! = -(-1)^(r-1) / (r u^r 4 pi^2 dt^2)``."""
    ec = (e + centre).ravel()
    a2 = aa.ravel()
    acc = np.zeros(u.size)
    for r in _ORDERS:
        mu = np.sum(a2[None, :] * (ec[None, :] / u[:, None]) ** r, axis=1)
        acc += (-1) ** r * mu / r
    return acc / (4.0 * math.pi**2 * dt**2)


def flicker_pm_column(lag, mi: int, mj: int, dt: float, f_h: float) -> np.ndarray:
    """Flicker PM's ``C_ij(lag)`` per unit h1 (rate-sum units, u^2 per u^2 s^2) at real `lag`
    (samples) for averaging factors `mi`, `mj`: exact at the integers within 16 of a
    breakpoint ``p mi - q mj``, the smooth part elsewhere (module docstring)."""
    check_nyquist_fh(f_h, dt)
    lag = np.asarray(lag, dtype=float).ravel()
    e, aa = second_difference_offsets(int(mi), int(mj))
    bps = np.unique((-e).ravel())                       # p mi - q mj
    dist = np.min(np.abs(lag[:, None] - bps[None, :]), axis=1)
    near = (lag == np.round(lag)) & (dist <= H_NEAR)
    out = np.zeros(lag.size)
    if near.any():
        args = lag[near, None, None] + e[None]
        out[near] = np.sum(aa * flicker_pm_gcov(args, f_h, dt), axis=(1, 2))
    centre = float(mi - mj)
    spread = float(np.max(np.abs(e + centre)))
    u = lag - centre
    far = ~near & (np.abs(u) > _MULTIPOLE * max(spread, 1.0))
    mid = ~near & ~far
    if mid.any():
        args = lag[mid, None, None] + e[None]
        out[mid] = np.sum(aa * _g_smooth(args, dt), axis=(1, 2))
    if far.any():
        out[far] = _smooth_far(u[far], e, aa, centre, dt)
    return out


def flicker_pm_upper_limit(h1_draws, unit, model_avar, edf, tau_ok=None) -> bool:
    """Whether h1 is an upper limit (module docstring): `h1_draws` (S,) [u^2 s^2], `unit`
    (n_tau,) its AVAR per unit h1, `model_avar` (n_tau,) the model's AVAR at the posterior
    median [u^2], `edf` (n_tau,) the curve's edf, `tau_ok` (n_tau,) bool the fitted taus."""
    from noisefit.posterior import UPPER_LIMIT_QUANTILE, relative_sd

    edf = np.asarray(edf, dtype=float)
    rel_sd = relative_sd(edf)
    ok = np.ones(rel_sd.size, bool) if tau_ok is None else np.asarray(tau_ok, bool)
    share = np.asarray(unit, float)[ok] / np.asarray(model_avar, float)[ok] / rel_sd[ok]
    stat = np.asarray(h1_draws, dtype=float)[:, None] * share[None, :]
    return bool(np.quantile(np.max(stat, axis=1), UPPER_LIMIT_QUANTILE) < 1.0)
