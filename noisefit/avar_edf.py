"""Equivalent degrees of freedom of the Allan variance: Greenhall & Riley (2003), compiled.

``AVAR_hat ~ AVAR chi2_edf / edf`` with the edf of C. A. Greenhall and W. J. Riley,
"Uncertainty of stability variances based on finite differences", Proc. 35th PTTI (2003),
section 4 (cases 2, 3, 4 for unmodified variances, Jmax = 100; eqs. (7) to (10), Tables 2
and 3), for the power-law noise type ``alpha`` (frequency-data convention S_y(f) ~ f^alpha:
2 white PM, 1 flicker PM, 0 white FM, -1 flicker FM, -2 random-walk FM). Compiled with numba
because ``taus="all"`` and gapped records need thousands of them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["ALPHAS", "greenhall_edf", "check_alpha", "edf_array", "edf_lookup"]

#: Power-law noise types an AVAR edf can be computed for (frequency-data alpha).
ALPHAS = (2, 1, 0, -1, -2)

_JMAX = 100
_SX_SERIES_F = 1000.0
# Table 2 of Greenhall & Riley 2003 (a0, a1) for d = 1, 2, 3, unmodified variances; row 2 - alpha
_TABLE2 = np.array([
    [[3 / 2, 1 / 2], [35 / 18, 1.0], [231 / 100, 3 / 2]],          # alpha = 2
    [[78.6, 25.2], [790.0, 410.0], [9950.0, 6520.0]],               # alpha = 1
    [[2 / 3, 1 / 6], [2 / 3, 1 / 3], [7 / 9, 1 / 2]],               # alpha = 0
    [[math.nan, math.nan], [0.852, 0.375], [0.997, 0.617]],         # alpha = -1
    [[math.nan, math.nan], [1.079, 0.368], [1.033, 0.607]],         # alpha = -2
])
# Table 3: (b0, b1) for alpha = 1, d = 1, 2, 3
_TABLE3 = np.array([[6.0, 4.0], [15.23, 12.0], [47.8, 40.0]])


def greenhall_edf(alpha: int, m: int, n_samples: int, *, overlapping: bool = True, d: int = 2) -> float:
    """Equivalent degrees of freedom of an unmodified Allan (d=2) variance estimate.

    Greenhall & Riley, PTTI 2003 (the algorithm of its section 4: cases 2, 3, 4 for
    unmodified variances, Jmax = 100). ``alpha`` frequency-data noise type (2..-2), ``m`` the
    averaging factor, ``n_samples`` the number of RATE samples (the paper's N is the number of
    phase points, ``n_samples + 1``), ``overlapping`` selects stride S = m (True) or S = 1.
    ``d`` = 1, 2, 3 gives the first-difference, Allan and Hadamard variances.
    """
    alpha = int(alpha)
    if d not in (1, 2, 3):
        raise ValueError(f"d = {d} must be 1 (first difference), 2 (Allan) or 3 (Hadamard)")
    if alpha not in ALPHAS or alpha + 2 * d <= 1:
        raise ValueError(f"alpha = {alpha} is not a supported noise type for d = {d}; use one of "
                         f"{[a for a in ALPHAS if a + 2 * d > 1]}")
    m = int(m)
    if int(n_samples) + 1 < 1 + m * d + 1 or m < 1:
        raise ValueError(f"greenhall_edf: {n_samples} samples are too few for m = {m}")
    return float(_greenhall(alpha, m, int(n_samples), bool(overlapping), int(d)))


def check_alpha(alpha, shape) -> np.ndarray:
    """``alpha`` (an int noise type in `ALPHAS`, or an array of them) checked and broadcast to
    ``shape`` (one per tau, or per tau and channel) as int64; TypeError or ValueError naming
    the fix otherwise."""
    arr = np.asarray(alpha)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"alpha must be an int noise type or an array of them, not dtype {arr.dtype}")
    if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)) or not np.all(np.isin(arr, ALPHAS)):
        raise ValueError(f"alpha must hold integer power-law noise types in {ALPHAS} (2 white PM, "
                         "1 flicker PM, 0 white FM, -1 flicker FM, -2 random-walk FM)")
    try:
        return np.broadcast_to(arr.astype(np.int64), shape)
    except ValueError:
        raise ValueError(f"alpha has shape {arr.shape}; it must be an int or broadcast to {shape} "
                         "(one per tau, or per tau and channel)") from None


@njit(cache=True)
def _sw(t, alpha):  # pragma: no cover - compiled
    """Eq. (7): the generalized autocovariance of the power-law phase process."""
    a = abs(t)
    a2 = a * a
    if alpha == 2:
        return -a
    if alpha == 0:
        return a2 * a
    if alpha == -2:
        return a2 * a2 * a
    if alpha == -4:
        return a2 * a2 * a2 * a
    if a == 0.0:
        return 0.0
    lg = math.log(a)
    if alpha == 1:
        return a2 * lg
    if alpha == -1:
        return a2 * a2 * lg
    return a2 * a2 * a2 * lg  # alpha = -3


@njit(cache=True)
def _sx(t, F, alpha):  # pragma: no cover - compiled
    """Eq. (8): F^2 (2 sw(t) - sw(t - 1/F) - sw(t + 1/F)); sw(t, alpha + 2) for F = inf.

    For alpha = 1 and large F the second difference with step h = 1/F of f(t) = t^2 ln|t| loses
    eps F^2 of accuracy (5e-5 at F = 1e6: the non-overlapping case 3.1 at long taus). At t = 0
    it is exactly 2 ln F; for |t| >= 1 the Taylor series -(f2 + h^2 f4 / 12 + h^4 f6 / 360)
    with f2 = 2 ln|t| + 3, f4 = -2 / t^2, f6 = -12 / t^4 is exact to order h^6."""
    if math.isinf(F):
        return _sw(t, alpha + 2)
    if alpha == 1 and F >= _SX_SERIES_F:
        a = abs(t)
        if a == 0.0:
            return 2.0 * math.log(F)
        if a >= 1.0:
            h2 = 1.0 / (F * F)
            return -(2.0 * math.log(a) + 3.0) + h2 / (6.0 * a * a) + h2 * h2 / (30.0 * a ** 4)
    return F * F * (2.0 * _sw(t, alpha) - _sw(t - 1.0 / F, alpha) - _sw(t + 1.0 / F, alpha))


@njit(cache=True)
def _binom(n, k):  # pragma: no cover - compiled
    out = 1.0
    for i in range(k):
        out = out * (n - i) / (i + 1)
    return out


@njit(cache=True)
def _sz(t, F, alpha, d):  # pragma: no cover - compiled
    """Eq. (9): sum_k (-1)^k C(2d, d+k) sx(t + k)."""
    s = 0.0
    for k in range(-d, d + 1):
        sign = -1.0 if abs(k) % 2 else 1.0
        s += sign * _binom(2 * d, d + k) * _sx(t + k, F, alpha)
    return s


@njit(cache=True)
def _basic_sum(J, M, S, F, alpha, d):  # pragma: no cover - compiled
    """Eq. (10)."""
    J = int(J)
    s = _sz(0.0, F, alpha, d) ** 2 + (1.0 - J / M) * _sz(J / S, F, alpha, d) ** 2
    for j in range(1, J):
        s += 2.0 * (1.0 - j / M) * _sz(j / S, F, alpha, d) ** 2
    return s


@njit(cache=True)
def _greenhall(alpha, m, n_samples, overlapping, d):  # pragma: no cover - compiled
    """Greenhall & Riley 2003 section 4 (cases 2, 3, 4); arguments as `greenhall_edf`, checked
    there (NaN where the record is too short)."""
    N = n_samples + 1
    F = float(m)
    S = float(m) if overlapping else 1.0
    L = m // m + m * d
    if N < L + 1 or m < 1:
        return math.nan
    M = 1 + math.floor(S * (N - L) / m)
    J = min(M, (d + 1) * S)
    r = M / S
    jmax = _JMAX
    inf = math.inf
    if alpha <= 0:  # case 2
        if J <= jmax:
            mp = F if m * (d + 1) <= jmax else inf
            inv = _basic_sum(J, M, S, mp, alpha, d) / (_sz(0.0, mp, alpha, d) ** 2 * M)
        elif r > d + 1:
            a0 = _TABLE2[2 - alpha, d - 1, 0]
            a1 = _TABLE2[2 - alpha, d - 1, 1]
            inv = (a0 - a1 / r) / r
        else:
            mp = jmax / r
            inv = _basic_sum(jmax, jmax, mp, inf, alpha, d) / (_sz(0.0, inf, alpha, d) ** 2 * jmax)
    elif alpha == 1:  # case 3
        b0 = _TABLE3[d - 1, 0]
        b1 = _TABLE3[d - 1, 1]
        if J <= jmax:
            inv = _basic_sum(J, M, S, F, 1, d) / (_sz(0.0, F, 1, d) ** 2 * M)
        elif r > d + 1:
            a0 = _TABLE2[1, d - 1, 0]
            a1 = _TABLE2[1, d - 1, 1]
            inv = (a0 - a1 / r) / ((b0 + b1 * math.log(m)) ** 2 * r)
        else:
            # as allantools reads the paper: the basic sum at F = m' normalised by the
            # large-m approximation (b0 + b1 ln m)^2 of sz(0, m, 1, d)
            mp = jmax / r
            inv = _basic_sum(jmax, jmax, mp, mp, 1, d) / ((b0 + b1 * math.log(m)) ** 2 * jmax)
    else:  # case 4, white PM: exact for every r (the paper's a0 - a1/r form when ceil(r) > d)
        c0 = _binom(2 * d, d)
        s = 0.0
        for lag in range(-d, d + 1):
            w = max(0.0, 1.0 - abs(lag) / r)
            s += w * (_binom(2 * d, d + lag) / c0) ** 2
        inv = s / M
    return 1.0 / inv


@njit(parallel=True, cache=True)
def _greenhall_many(alpha, m, n, overlapping):  # pragma: no cover - compiled
    out = np.empty(alpha.shape[0])
    for i in prange(alpha.shape[0]):
        out[i] = _greenhall(alpha[i], m[i], n[i], overlapping, 2)
    return out


def edf_lookup(keys: np.ndarray, overlapping: bool) -> dict:
    """Greenhall edf for each distinct (alpha, m, n) row of ``keys``."""
    if keys.size == 0:
        return {}
    uniq = np.unique(keys.astype(np.int64), axis=0)
    vals = _greenhall_many(uniq[:, 0].copy(), uniq[:, 1].copy(), uniq[:, 2].copy(), overlapping)
    return {tuple(int(v) for v in k): float(e) for k, e in zip(uniq, vals)}


def edf_array(alpha: np.ndarray, m: np.ndarray, n: int, overlapping: bool) -> np.ndarray:
    """Greenhall edf for alpha shaped (n_tau,) or (n_tau, c), gap-free records of n samples."""
    alpha = np.asarray(alpha, dtype=np.int64)
    mm = np.broadcast_to(m.reshape((-1,) + (1,) * (alpha.ndim - 1)), alpha.shape)
    keys = np.stack([alpha.ravel(), mm.ravel(), np.full(alpha.size, n)], axis=1)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    vals = _greenhall_many(uniq[:, 0].copy(), uniq[:, 1].copy(), uniq[:, 2].copy(), overlapping)
    return vals[inv.ravel()].reshape(alpha.shape)
