"""Equivalent degrees of freedom of the clock deviations (ADEV, MDEV, TDEV, HDEV, TOTDEV).

``var_hat ~ var chi2(edf) / edf``. ADEV, MDEV, TDEV and HDEV: C. A. Greenhall and W. J. Riley,
"Uncertainty of stability variances based on finite differences", Proc. 35th PTTI (2003),
section 4, cases 1 to 4 (eqs. (7) to (10), Tables 1 to 3, Jmax = 100), for modified and
unmodified variances of d-th phase differences and noise types alpha = 2..-4 (`greenhall_edf`;
the compiled :func:`noisefit.avar.greenhall_edf` covers the unmodified Allan case). TOTDEV:
the ``b (T / tau) - c`` fit of NIST SP 1065 Table 7 (sec. 5.2.11) with ``T = N tau0`` as
Stable32 does, the Allan edf for the PM noises outside the table (`totdev_edf`).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.special

from noisefit.deviation_kernels import DIFFERENCE_ORDER

__all__ = ["greenhall_edf", "totdev_edf", "edf_for"]


def edf_for(kind: str, alpha: np.ndarray, m: np.ndarray, N: int) -> np.ndarray:
    """edf of `kind` at each (alpha, m) for N phase points: `totdev_edf` for totdev, else
    `greenhall_edf` (overlapping; d = 3 for hdev, 2 otherwise; modified for mdev and tdev)."""
    out = np.empty(m.size)
    for i, (a, mi) in enumerate(zip(alpha, m)):
        a, mi = int(a), int(mi)
        if kind == "totdev":
            out[i] = totdev_edf(a, mi, N)
        else:
            out[i] = greenhall_edf(a, mi, N, d=DIFFERENCE_ORDER[kind], modified=kind in ("mdev", "tdev"),
                                   overlapping=True)
    return out


def totdev_edf(alpha: int, m: int, n_phase: int) -> float:
    """edf of TOTVAR: ``b (N / m) - c`` (SP 1065 Table 7: white FM b = 1.50, c = 0; flicker
    FM 1.17, 0.22; random-walk FM 0.93, 0.36), N phase points, as Stable32. For the PM noises,
    outside the table, the overlapping Allan variance's Greenhall edf."""
    table = {0: (1.50, 0.0), -1: (1.17, 0.22), -2: (0.93, 0.36)}
    if alpha in table:
        b, c = table[alpha]
        return b * n_phase / m - c
    return greenhall_edf(alpha, m, n_phase, d=2, overlapping=True)


_JMAX = 100
# Greenhall & Riley 2003, Table 1 (modified variances, F = 1) and Table 2 (unmodified, F = m):
# (a0, a1) for alpha = 2..-4 (rows) and d = 1, 2, 3 (columns); None where alpha + 2d <= 1.
_TABLE1 = {
    2: ((2 / 3, 1 / 3), (7 / 9, 1 / 2), (22 / 25, 2 / 3)),
    1: ((0.840, 0.345), (0.997, 0.616), (1.141, 0.843)),
    0: ((1.079, 0.368), (1.033, 0.607), (1.184, 0.848)),
    -1: (None, (1.048, 0.534), (1.180, 0.816)),
    -2: (None, (1.302, 0.535), (1.175, 0.777)),
    -3: (None, None, (1.194, 0.703)),
    -4: (None, None, (1.489, 0.702)),
}
_TABLE2 = {
    2: ((3 / 2, 1 / 2), (35 / 18, 1.0), (231 / 100, 3 / 2)),
    1: ((78.6, 25.2), (790.0, 410.0), (9950.0, 6520.0)),
    0: ((2 / 3, 1 / 6), (2 / 3, 1 / 3), (7 / 9, 1 / 2)),
    -1: (None, (0.852, 0.375), (0.997, 0.617)),
    -2: (None, (1.079, 0.368), (1.033, 0.607)),
    -3: (None, None, (1.053, 0.553)),
    -4: (None, None, (1.302, 0.535)),
}
_TABLE3 = ((6.0, 4.0), (15.23, 12.0), (47.8, 40.0))  # (b0, b1), alpha = 1, d = 1, 2, 3


def _sw(t, alpha: int):
    """Greenhall & Riley 2003 eq. (7): -|t| (alpha = 2), |t|^(3 - alpha) (alpha = 0, -2, -4),
    t^(3 - alpha) ln|t| (alpha = 1, -1, -3)."""
    a = np.abs(np.asarray(t, dtype=np.float64))
    if alpha == 2:
        return -a
    if alpha % 2 == 0:
        return a ** (3 - alpha)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.where(a > 0, np.log(np.where(a > 0, a, 1.0)), 0.0)
    return a ** (3 - alpha) * lg


def _sx(t, F, alpha: int):
    """Eq. (8)."""
    if math.isinf(F):
        return _sw(t, alpha + 2)
    return F * F * (2 * _sw(t, alpha) - _sw(t - 1 / F, alpha) - _sw(t + 1 / F, alpha))


def _sz(t, F, alpha: int, d: int):
    """Eq. (9)."""
    t = np.asarray(t, dtype=np.float64)
    return sum((-1) ** abs(k) * math.comb(2 * d, d + k) * _sx(t + k, F, alpha)
               for k in range(-d, d + 1))


def _basic_sum(J, M, S, F, alpha: int, d: int) -> float:
    """Eq. (10)."""
    J = int(J)
    j = np.arange(1, J)
    total = _sz(0.0, F, alpha, d) ** 2 + (1 - J / M) * _sz(J / S, F, alpha, d) ** 2
    if J > 1:
        total = total + np.sum(2 * (1 - j / M) * _sz(j / S, F, alpha, d) ** 2)
    return float(total)


def greenhall_edf(alpha: int, m: int, n_phase: int, *, d: int = 2, modified: bool = False,
                  overlapping: bool = True) -> float:
    """Equivalent degrees of freedom of a variance built from d-th differences of phase.

    C. A. Greenhall and W. J. Riley, PTTI 2003, section 4 (cases 1 to 4, Jmax = 100), for
    ``n_phase`` phase points (the paper's N), averaging factor m, noise type alpha (2..-4,
    ``alpha + 2 d > 1``): d = 2 Allan, d = 3 Hadamard; ``modified`` (F = 1: MVAR, TVAR) or
    not (F = m); ``overlapping`` (stride S = m) or not (S = 1). White PM unmodified (case 4)
    uses the exact ``sum_k (1 - |k|/r) rho_k^2`` form for every r.
    """
    alpha, m, N, d = int(alpha), int(m), int(n_phase), int(d)
    if d not in (1, 2, 3):
        raise ValueError(f"d = {d}; use 1 (first difference), 2 (Allan) or 3 (Hadamard)")
    if alpha not in _TABLE1 or alpha + 2 * d <= 1:
        raise ValueError(f"alpha = {alpha} is not a noise type for d = {d}; use one of "
                         f"{[a for a in _TABLE1 if a + 2 * d > 1]}")
    F = 1 if modified else m
    S = m if overlapping else 1
    L = m / F + m * d
    if m < 1 or N < L + 1:
        raise ValueError(f"greenhall_edf: {N} phase points are too few for m = {m}")
    M = 1 + math.floor(S * (N - L) / m)
    J = min(M, (d + 1) * S)
    r = M / S
    if modified:  # case 1
        if J <= _JMAX:
            inv = _basic_sum(J, M, S, 1, alpha, d) / (_sz(0.0, 1, alpha, d) ** 2 * M)
        elif r > d + 1:
            a0, a1 = _TABLE1[alpha][d - 1]
            inv = (a0 - a1 / r) / r
        else:
            mp = _JMAX / r
            inv = _basic_sum(_JMAX, _JMAX, mp, 1, alpha, d) / (_sz(0.0, 1, alpha, d) ** 2 * _JMAX)
    elif alpha <= 0:  # case 2
        if J <= _JMAX:
            mp = m if m * (d + 1) <= _JMAX else math.inf
            inv = _basic_sum(J, M, S, mp, alpha, d) / (_sz(0.0, mp, alpha, d) ** 2 * M)
        elif r > d + 1:
            a0, a1 = _TABLE2[alpha][d - 1]
            inv = (a0 - a1 / r) / r
        else:
            mp = _JMAX / r
            inv = (_basic_sum(_JMAX, _JMAX, mp, math.inf, alpha, d)
                   / (_sz(0.0, math.inf, alpha, d) ** 2 * _JMAX))
    elif alpha == 1:  # case 3
        b0, b1 = _TABLE3[d - 1]
        if J <= _JMAX:
            inv = _basic_sum(J, M, S, m, 1, d) / (_sz(0.0, m, 1, d) ** 2 * M)
        elif r > d + 1:
            a0, a1 = _TABLE2[1][d - 1]
            inv = (a0 - a1 / r) / ((b0 + b1 * math.log(m)) ** 2 * r)
        else:
            mp = _JMAX / r
            inv = _basic_sum(_JMAX, _JMAX, mp, mp, 1, d) / ((b0 + b1 * math.log(m)) ** 2 * _JMAX)
    else:  # case 4, white PM unmodified
        lags = np.arange(-d, d + 1)
        rho2 = (scipy.special.comb(2 * d, d + lags) / scipy.special.comb(2 * d, d)) ** 2
        w = np.clip(1.0 - np.abs(lags) / r, 0.0, None)
        inv = float(np.sum(w * rho2)) / M
    return 1.0 / inv
