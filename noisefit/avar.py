"""Empirical Allan variance of rate data: tau grids, a compiled kernel, edf and confidence intervals.

Data convention (design.md): ``y[k]`` is the mean rate over ``[k dt, (k + 1) dt]`` in rate units
``u`` (deg/s, m/s^2, fractional frequency ...). With the integrated signal (phase)
``x[k] = dt * sum_{j<k} (y[j] - mean(y))``, ``k = 0..n``, and ``tau = m dt``:

- overlapping AVAR (NIST SP 1065 eq. (11); IEEE Std 952-1997 Annex C eq. (C.11)):
  ``sum_{k=0}^{n-2m} (x[k+2m] - 2 x[k+m] + x[k])^2 / (2 tau^2 (n - 2m + 1))``;
- non-overlapping AVAR (NIST SP 1065 eq. (7)): the same sum over ``k = 0, m, 2m, ...``,
  ``floor(n/m) - 1`` terms.

Both need at least two terms, so a tau is possible when ``n >= 2m + 1`` (overlapping) or
``n >= 3m`` (non-overlapping). The mean is removed before the cumulative sum, so a large offset
(1 g on an accelerometer, 10 MHz on a counter) costs no digits.

Uncertainty: ``AVAR_hat ~ AVAR chi2_edf / edf`` with the equivalent degrees of freedom of
C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances based on finite
differences", Proc. 35th PTTI (2003), for the power-law noise type ``alpha`` at each tau
(frequency-data convention: S_y(f) ~ f^alpha; 2 white PM (= quantization Q), 1 flicker PM,
0 white FM (= white rate noise N), -1 flicker FM (= bias instability B), -2 random-walk FM
(= rate random walk K)). ``alpha`` is identified per tau from the data by the lag-1
autocorrelation method (W. J. Riley and C. A. Greenhall, "Power law noise identification using
the lag 1 autocorrelation", Proc. 18th EFTF (2004); NIST SP 1065 section 5.6), as Stable32 does.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numba
import numpy as np
import scipy.special
import scipy.stats
from numba import njit, prange

__all__ = [
    "AllanVariance",
    "allan_variance",
    "averaging_factors",
    "greenhall_edf",
    "noise_alpha",
    "ALPHAS",
    "TAU_GRIDS",
]

#: Power-law noise types an AVAR edf can be computed for (frequency-data alpha).
ALPHAS = (2, 1, 0, -1, -2)
#: Named tau grids accepted by `allan_variance` and `averaging_factors`.
TAU_GRIDS = ("octave", "decade", "dense", "all")

_MIN_ID_POINTS = 30  # Riley & Greenhall 2004: the lag-1 ACF needs about 30 averaged points
_REL_TAU_TOL = 1e-9  # an explicit tau must be within this relative distance of m * dt


# --------------------------------------------------------------------------------------------
# Result type
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class AllanVariance:
    """An Allan variance curve with what is needed to judge it.

    Attributes
    ----------
    tau : (n_tau,) float array, averaging times in s (``m * dt``), increasing.
    m : (n_tau,) int array, averaging factors.
    avar : (n_tau,) or (n_tau, c) float array, Allan variance in ``units**2``.
    n_samples : int, number of rate samples the curve was computed from.
    dt : float, sample interval in s.
    edf : array shaped like ``avar``, equivalent degrees of freedom (Greenhall & Riley 2003).
    alpha : int array shaped like ``avar``, power-law noise type used for ``edf``
        (2 white PM, 1 flicker PM, 0 white FM = N, -1 flicker FM = B, -2 random-walk FM = K).
    overlapping : bool, overlapping (True) or non-overlapping estimator.
    units : str or None, rate units of the data (e.g. ``"deg/s"``); AVAR is in units squared.
    """

    tau: np.ndarray
    m: np.ndarray
    avar: np.ndarray
    n_samples: int
    dt: float
    edf: np.ndarray
    alpha: np.ndarray
    overlapping: bool = True
    units: str | None = None

    def __post_init__(self):
        tau = np.array(self.tau, dtype=np.float64)
        m = np.array(self.m, dtype=np.int64)
        avar = np.array(self.avar, dtype=np.float64)
        edf = np.array(np.broadcast_to(self.edf, avar.shape), dtype=np.float64)
        alpha = np.array(np.broadcast_to(self.alpha, avar.shape), dtype=np.int64)
        if tau.ndim != 1 or m.shape != tau.shape or avar.shape[:1] != tau.shape or avar.ndim > 2:
            raise ValueError(
                f"AllanVariance: tau {tau.shape}, m {m.shape} and avar {avar.shape} must be "
                "(n_tau,), (n_tau,) and (n_tau,) or (n_tau, channels)"
            )
        for name, arr in (("tau", tau), ("m", m), ("avar", avar), ("edf", edf), ("alpha", alpha)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "n_samples", int(self.n_samples))
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "overlapping", bool(self.overlapping))

    # --- views -----------------------------------------------------------------------------

    @property
    def adev(self) -> np.ndarray:
        """Allan deviation ``sqrt(avar)`` in ``units``."""
        return np.sqrt(self.avar)

    @property
    def n_channels(self) -> int:
        """Number of channels: 1 for a 1-D curve, ``c`` for ``avar`` of shape (n_tau, c)."""
        return 1 if self.avar.ndim == 1 else self.avar.shape[1]

    @property
    def n_terms(self) -> np.ndarray:
        """Number of second differences averaged at each tau (Stable32's "#" column)."""
        return _n_terms(self.n_samples, self.m, self.overlapping)

    def channel(self, i: int) -> AllanVariance:
        """The 1-D curve of channel ``i`` (a 1-D curve has the single channel 0)."""
        if not isinstance(i, numbers.Integral) or isinstance(i, bool):
            raise TypeError(f"channel: i must be an int, not {type(i).__name__}")
        c = self.n_channels
        if not -c <= i < c:
            raise ValueError(f"channel: i = {i} is out of range for {c} channel(s); use 0..{c - 1}")
        if self.avar.ndim == 1:
            return self
        return AllanVariance(
            tau=self.tau, m=self.m, avar=self.avar[:, i], n_samples=self.n_samples, dt=self.dt,
            edf=self.edf[:, i], alpha=self.alpha[:, i], overlapping=self.overlapping,
            units=self.units,
        )

    def select(self, tau_min: float | None = None, tau_max: float | None = None) -> AllanVariance:
        """The curve restricted to ``tau_min <= tau <= tau_max`` (s; None means no bound)."""
        lo = -np.inf if tau_min is None else float(tau_min)
        hi = np.inf if tau_max is None else float(tau_max)
        # a bound given as k * dt should keep that tau despite rounding in the caller's product
        keep = (self.tau >= lo * (1 - 1e-12)) & (self.tau <= hi * (1 + 1e-12))
        if not keep.any():
            raise ValueError(
                f"select: no tau in [{tau_min}, {tau_max}] s; this curve spans "
                f"{self.tau[0]:g} .. {self.tau[-1]:g} s"
            )
        return AllanVariance(
            tau=self.tau[keep], m=self.m[keep], avar=self.avar[keep], n_samples=self.n_samples,
            dt=self.dt, edf=self.edf[keep], alpha=self.alpha[keep], overlapping=self.overlapping,
            units=self.units,
        )

    # --- uncertainty -----------------------------------------------------------------------

    def avar_ci(self, level: float = 0.683) -> tuple[np.ndarray, np.ndarray]:
        """Two-sided chi-square interval of the AVAR at confidence ``level`` (units^2).

        ``lo = avar edf / chi2.ppf((1 + level)/2, edf)``, ``hi = avar edf / chi2.ppf((1 - level)/2, edf)``
        (NIST SP 1065 eq. (45)); ``level=0.683`` is Stable32's default confidence factor.
        """
        level = _check_level(level)
        lo = self.avar * self.edf / scipy.stats.chi2.ppf(0.5 * (1 + level), self.edf)
        hi = self.avar * self.edf / scipy.stats.chi2.ppf(0.5 * (1 - level), self.edf)
        return lo, hi

    def ci(self, level: float = 0.683) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (lo, hi) of the Allan deviation at confidence ``level`` (units), like
        Stable32's Min Sigma / Max Sigma columns: the square roots of `avar_ci`."""
        lo, hi = self.avar_ci(level)
        return np.sqrt(lo), np.sqrt(hi)

    # --- construction from elsewhere -------------------------------------------------------

    @classmethod
    def from_curve(cls, tau, avar, n_samples: int, dt: float, *, alpha=None, edf=None,
                   overlapping: bool = True, units: str | None = None) -> AllanVariance:
        """Build an `AllanVariance` from a curve computed elsewhere (Stable32, MATLAB, ...).

        tau: (n_tau,) in s, positive multiples of ``dt``, increasing; avar: (n_tau,) or
        (n_tau, c) in units^2, positive; n_samples: number of rate samples behind the curve;
        dt: sample interval in s. ``edf`` if given is used as is; otherwise it is Greenhall's edf
        for ``alpha`` (an int or an array like ``avar``; default 0, white rate noise).
        """
        dt = _check_dt(dt)
        overlapping = _check_bool(overlapping, "overlapping")
        units = _check_units(units)
        if not isinstance(n_samples, numbers.Integral) or isinstance(n_samples, bool):
            raise TypeError(f"n_samples must be an int (the number of rate samples), not "
                            f"{type(n_samples).__name__}")
        n_samples = int(n_samples)
        m = _explicit_factors(tau, n_samples, dt, overlapping, name="tau")
        avar = _as_float_array(avar, "avar")
        if avar.ndim not in (1, 2) or avar.shape[0] != m.size:
            raise ValueError(f"avar has shape {avar.shape}; it must be ({m.size},) or ({m.size}, "
                             "channels), one row per tau")
        bad = ~np.isfinite(avar) | (avar <= 0)
        if bad.any():
            raise ValueError(f"avar must be positive and finite; {int(bad.sum())} value(s) are not "
                             f"(first at row {int(np.argwhere(bad)[0][0])})")
        if edf is not None:
            edf = _as_float_array(edf, "edf")
            try:
                edf = np.broadcast_to(edf, avar.shape)
            except ValueError:
                raise ValueError(f"edf has shape {edf.shape}; it must broadcast to avar's "
                                 f"{avar.shape}") from None
            if not np.all(np.isfinite(edf) & (edf > 0)):
                raise ValueError("edf must be positive and finite")
            alpha = _check_alpha(0 if alpha is None else alpha, avar.shape)
        else:
            alpha = _check_alpha(0 if alpha is None else alpha, avar.shape)
            edf = _edf_array(alpha, m, n_samples, overlapping)
        return cls(tau=m * dt, m=m, avar=avar, n_samples=n_samples, dt=dt, edf=edf, alpha=alpha,
                   overlapping=overlapping, units=units)


# --------------------------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------------------------


def allan_variance(y, dt: float, *, taus="octave", overlapping: bool = True, alpha=None,
                   units: str | None = None) -> AllanVariance:
    """Empirical Allan variance of rate samples.

    Parameters
    ----------
    y : array (n,) or (n, c)
        Rate samples in ``units`` (mean rate over each sample interval), float or int.
    dt : float
        Sample interval in s, positive.
    taus : "octave" | "decade" | "dense" | "all" | array of float
        Averaging times: m = 1, 2, 4, 8, ... ("octave"); 1, 2, 4 per decade as Stable32 and
        allantools ("decade"); about 10 log-spaced distinct m per decade ("dense"); every m
        ("all"); or explicit taus in s, increasing, each a positive multiple of ``dt`` (within
        1e-9 relative). Named grids stop at the longest possible tau (``n >= 2m + 1``
        overlapping, ``n >= 3m`` non-overlapping); explicit taus beyond it raise.
    overlapping : bool
        Overlapping estimator (default; NIST SP 1065 eq. (11)) or non-overlapping (eq. (7)).
    alpha : None, int or array
        Power-law noise type per tau for the edf (see module docstring). None identifies it
        from the data by the lag-1 autocorrelation (`noise_alpha`).
    units : str or None
        Rate units of ``y``, carried along for reports.

    Returns
    -------
    AllanVariance with avar in ``units**2`` of shape (n_tau,) for 1-D ``y``, (n_tau, c) for 2-D.
    """
    dt = _check_dt(dt)
    overlapping = _check_bool(overlapping, "overlapping")
    units = _check_units(units)
    y2, means = _check_samples(y)
    n, c = y2.shape
    m = averaging_factors(taus, n, dt, overlapping=overlapping)
    avar = np.empty((m.size, c))
    out_shape = (m.size,) if np.ndim(y) == 1 else (m.size, c)
    alphas = None
    if alpha is not None:
        a = np.asarray(alpha)
        if np.ndim(y) == 2 and a.ndim == 1:
            a = a[:, None]  # one alpha per tau, the same for every channel
        alphas = _check_alpha(a, out_shape)
    ident = np.empty((m.size, c), dtype=np.int64)
    x = np.empty(n + 1)
    for j in range(c):
        _centered_cumsum(y2, j, means[j], x)
        avar[:, j] = _avar_from_phase(x, m, overlapping)
        if alphas is None:
            ident[:, j] = _identify_from_phase(x, m)
    if np.ndim(y) == 1:
        avar = avar[:, 0]
        ident = ident[:, 0]
    alpha_arr = ident if alphas is None else alphas
    edf = _edf_array(alpha_arr, m, n, overlapping)
    return AllanVariance(tau=m * dt, m=m, avar=avar, n_samples=n, dt=dt, edf=edf, alpha=alpha_arr,
                         overlapping=overlapping, units=units)


def averaging_factors(taus, n_samples: int, dt: float, *, overlapping: bool = True) -> np.ndarray:
    """Averaging factors m (int64, increasing) of a tau grid for ``n_samples`` rate samples.

    ``taus`` is a grid name (see `allan_variance`) or an array of taus in s. Raises
    ValueError if the record is too short for any tau, or for an explicit tau.
    """
    n_samples = int(n_samples)
    m_max = _max_factor(n_samples, overlapping)
    if m_max < 1:
        need = 3
        raise ValueError(f"y has {n_samples} samples; the Allan variance needs at least {need} "
                         "(two second differences at tau = dt)")
    if isinstance(taus, str):
        if taus == "octave":
            m = 2 ** np.arange(int(math.log2(m_max)) + 1, dtype=np.int64)
        elif taus == "decade":
            dec = 10 ** np.arange(int(math.log10(m_max)) + 1, dtype=np.int64)
            m = (dec[:, None] * np.array([1, 2, 4], dtype=np.int64)).ravel()
        elif taus == "dense":
            k = np.arange(int(10 * math.log10(m_max)) + 2)
            m = np.unique(np.round(10.0 ** (k / 10)).astype(np.int64))
        elif taus == "all":
            m = np.arange(1, m_max + 1, dtype=np.int64)
        else:
            raise ValueError(f"taus = {taus!r} is not a grid name; use one of {TAU_GRIDS} or an "
                             "array of taus in s")
        return m[m <= m_max]
    return _explicit_factors(taus, n_samples, dt, overlapping)


def noise_alpha(y, m) -> np.ndarray:
    """Power-law noise type (frequency-data alpha, integer in -2..2) of rate data at each m.

    Lag-1 autocorrelation method (Riley & Greenhall 2004; NIST SP 1065 sec. 5.6): average ``y``
    over non-overlapping groups of m, remove a linear trend, then difference until the lag-1
    autocorrelation r1 gives ``delta = r1 / (1 + r1) < 0.25`` (at most twice, as for AVAR);
    ``alpha = -round(2 delta) - 2 d``. Where fewer than 30 averaged points remain, the alpha of
    the longest identifiable tau is used (0, white FM, if none is).
    """
    y2, means = _check_samples(y)
    m = np.atleast_1d(np.asarray(m, dtype=np.int64))
    if y2.shape[1] != 1:
        raise ValueError("noise_alpha: y must be 1-D (one channel); loop over channels")
    x = np.empty(y2.shape[0] + 1)
    _centered_cumsum(y2, 0, means[0], x)
    return _identify_from_phase(x, m)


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
    N = int(n_samples) + 1
    F = m
    S = m if overlapping else 1
    L = m // F + m * d
    if N < L + 1 or m < 1:
        raise ValueError(f"greenhall_edf: {n_samples} samples are too few for m = {m}")
    M = 1 + math.floor(S * (N - L) / m)
    J = min(M, (d + 1) * S)
    r = M / S
    jmax = _JMAX
    if alpha <= 0:  # case 2
        if J <= jmax:
            mp = m if m * (d + 1) <= jmax else math.inf
            inv = _basic_sum(J, M, S, mp, alpha, d) / (_sz(0.0, mp, alpha, d) ** 2 * M)
        elif r > d + 1:
            a0, a1 = _TABLE2[alpha][d - 1]
            inv = (a0 - a1 / r) / r
        else:
            mp = jmax / r
            inv = _basic_sum(jmax, jmax, mp, math.inf, alpha, d) / (_sz(0.0, math.inf, alpha, d) ** 2 * jmax)
    elif alpha == 1:  # case 3
        if J <= jmax:
            inv = _basic_sum(J, M, S, m, 1, d) / (_sz(0.0, m, 1, d) ** 2 * M)
        elif r > d + 1:
            a0, a1 = _TABLE2[1][d - 1]
            b0, b1 = _TABLE3[d - 1]
            inv = (a0 - a1 / r) / ((b0 + b1 * math.log(m)) ** 2 * r)
        else:
            # as allantools reads the paper: the basic sum at F = m' normalised by the
            # large-m approximation (b0 + b1 ln m)^2 of sz(0, m, 1, d)
            mp = jmax / r
            b0, b1 = _TABLE3[d - 1]
            inv = _basic_sum(jmax, jmax, mp, mp, 1, d) / ((b0 + b1 * math.log(m)) ** 2 * jmax)
    else:  # case 4, white PM: exact for every r (the paper's a0 - a1/r form when ceil(r) > d)
        lags = np.arange(-d, d + 1)
        rho2 = (scipy.special.comb(2 * d, d + lags) / scipy.special.comb(2 * d, d)) ** 2
        w = np.clip(1.0 - np.abs(lags) / r, 0.0, None)
        inv = float(np.sum(w * rho2)) / M
    return 1.0 / inv


# --------------------------------------------------------------------------------------------
# Greenhall & Riley (2003) edf helpers
# --------------------------------------------------------------------------------------------

_JMAX = 100
# Table 2 of Greenhall & Riley 2003 (a0, a1) for d = 1, 2, 3, unmodified variances
_TABLE2 = {
    2: ((3 / 2, 1 / 2), (35 / 18, 1.0), (231 / 100, 3 / 2)),
    1: ((78.6, 25.2), (790.0, 410.0), (9950.0, 6520.0)),
    0: ((2 / 3, 1 / 6), (2 / 3, 1 / 3), (7 / 9, 1 / 2)),
    -1: ((math.nan, math.nan), (0.852, 0.375), (0.997, 0.617)),
    -2: ((math.nan, math.nan), (1.079, 0.368), (1.033, 0.607)),
}
# Table 3: (b0, b1) for alpha = 1, d = 1, 2, 3
_TABLE3 = ((6.0, 4.0), (15.23, 12.0), (47.8, 40.0))


def _sw(t: np.ndarray, alpha: int) -> np.ndarray:
    """Eq. (7): the generalized autocovariance of the power-law phase process."""
    t = np.asarray(t, dtype=np.float64)
    a = np.abs(t)
    if alpha in (2, 0, -2, -4):
        return {2: -a, 0: a**3, -2: a**5, -4: a**7}[alpha]
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.where(a > 0, np.log(np.where(a > 0, a, 1.0)), 0.0)
    p = {1: 2, -1: 4, -3: 6}[alpha]
    return a**p * lg


def _sx(t, F, alpha: int):
    """Eq. (8): F^2 (2 sw(t) - sw(t - 1/F) - sw(t + 1/F))."""
    if math.isinf(F):
        return _sw(t, alpha + 2)
    if alpha == 1 and F >= _SX_SERIES_F:
        return _sx_flicker_pm_series(t, F)
    return F * F * (2 * _sw(t, alpha) - _sw(t - 1 / F, alpha) - _sw(t + 1 / F, alpha))


_SX_SERIES_F = 1000.0


def _sx_flicker_pm_series(t, F):
    """Eq. (8) for alpha = 1 and large F, where the second difference with step h = 1/F of
    f(t) = t^2 ln|t| loses eps F^2 of accuracy (5e-5 at F = 1e6: the non-overlapping case 3.1
    at long taus). At t = 0 it is exactly 2 ln F; for |t| >= 1 (t a multiple of 1/S, S = 1
    there) the Taylor series -(f2 + h^2 f4 / 12 + h^4 f6 / 360) with the derivatives
    f2 = 2 ln|t| + 3, f4 = -2 / t^2, f6 = -12 / t^4 is exact to order h^6."""
    t = np.asarray(t, dtype=np.float64)
    a = np.abs(t)
    if np.any((a > 0) & (a < 1)):
        # not reached by greenhall_edf (S = 1 whenever F = m is large); stay with eq. (8)
        return F * F * (2 * _sw(t, 1) - _sw(t - 1 / F, 1) - _sw(t + 1 / F, 1))
    h2 = 1.0 / (F * F)
    safe = np.where(a > 0, a, 1.0)
    series = -(2 * np.log(safe) + 3) + h2 / (6 * safe**2) + h2 * h2 / (30 * safe**4)
    out = np.where(a > 0, series, 2 * math.log(F))
    return out if out.ndim else float(out)


def _sz(t, F, alpha: int, d: int):
    """Eq. (9): sum_k (-1)^k C(2d, d+k) sx(t + k)."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros_like(t)
    for k in range(-d, d + 1):
        out = out + (-1) ** abs(k) * math.comb(2 * d, d + k) * _sx(t + k, F, alpha)
    return out if out.ndim else float(out)


def _basic_sum(J, M, S, F, alpha: int, d: int) -> float:
    """Eq. (10)."""
    J = int(J)
    j = np.arange(1, J)
    first = _sz(0.0, F, alpha, d) ** 2
    second = (1 - J / M) * _sz(J / S, F, alpha, d) ** 2
    third = np.sum(2 * (1 - j / M) * _sz(j / S, F, alpha, d) ** 2) if J > 1 else 0.0
    return float(first + second + third)


def _edf_array(alpha: np.ndarray, m: np.ndarray, n: int, overlapping: bool) -> np.ndarray:
    alpha = np.asarray(alpha)
    out = np.empty(alpha.shape)
    cache: dict[tuple[int, int], float] = {}
    for idx in np.ndindex(alpha.shape):
        key = (int(alpha[idx]), int(m[idx[0]]))
        if key not in cache:
            cache[key] = greenhall_edf(key[0], key[1], n, overlapping=overlapping)
        out[idx] = cache[key]
    return out


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _check_dt(dt) -> float:
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise TypeError(f"dt must be a real number (the sample interval in s), not {type(dt).__name__}")
    dt = float(dt)
    if not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt = {dt} must be a positive, finite sample interval in s "
                         "(e.g. dt = 1 / rate_hz)")
    return dt


def _check_bool(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, not {value!r}")
    return bool(value)


def _check_units(units):
    if units is not None and not isinstance(units, str):
        raise TypeError(f"units must be a string such as 'deg/s' or None, not {type(units).__name__}")
    return units


def _check_level(level) -> float:
    if isinstance(level, bool) or not isinstance(level, numbers.Real) or not 0 < float(level) < 1:
        raise ValueError(f"level = {level!r} must be a confidence level strictly between 0 and 1 "
                         "(e.g. 0.683 for one sigma, 0.95)")
    return float(level)


def _as_float_array(values, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers (float or int), not dtype {arr.dtype}; "
                        f"convert it with np.asarray({name}, dtype=float)")
    return arr.astype(np.float64, copy=False)


def _check_samples(y) -> tuple[np.ndarray, np.ndarray]:
    """y as a C-contiguous float64 (n, c) array (a view for float64 input), checked finite,
    and the mean of each column."""
    arr = np.asarray(y)
    if arr.dtype.kind not in "iuf":
        hint = " (a boolean mask?)" if arr.dtype.kind == "b" else ""
        raise TypeError(f"y must hold real numbers (float or int), not dtype {arr.dtype}{hint}; "
                        "pass the rate samples as a float array")
    if arr.ndim not in (1, 2):
        raise ValueError(f"y has shape {arr.shape}; it must be (n,) or (n, channels) with time along "
                         "axis 0 (use y.reshape(n, -1) or one channel at a time)")
    if arr.shape[0] == 0 or (arr.ndim == 2 and arr.shape[1] == 0):
        raise ValueError(f"y is empty (shape {arr.shape}); pass at least 3 rate samples")
    y2 = np.ascontiguousarray(arr.reshape(arr.shape[0], -1), dtype=np.float64)
    total = _column_sums(y2)
    if not np.all(np.isfinite(total)):
        bad = ~np.isfinite(y2)
        count = int(bad.sum())
        if count:
            first = np.argwhere(bad)[0]
            where = (f"index {int(first[0])}" if arr.ndim == 1
                     else f"row {int(first[0])}, channel {int(first[1])}")
            raise ValueError(f"y has {count} NaN or infinite sample(s), the first at {where}; remove "
                             "or interpolate them (the Allan variance needs an unbroken series)")
        raise ValueError("y has values so large that their sum overflows float64; rescale y "
                         "(e.g. to other units)")
    return y2, total / y2.shape[0]


def _max_factor(n: int, overlapping: bool) -> int:
    """Largest m with at least two second differences."""
    return (n - 1) // 2 if overlapping else n // 3


def _n_terms(n: int, m: np.ndarray, overlapping: bool) -> np.ndarray:
    m = np.asarray(m, dtype=np.int64)
    return n - 2 * m + 1 if overlapping else n // m - 1


def _explicit_factors(taus, n: int, dt: float, overlapping: bool, name: str = "taus") -> np.ndarray:
    if isinstance(taus, str):
        raise ValueError(f"{name} = {taus!r} is not a grid name; use one of {TAU_GRIDS}")
    tau = np.asarray(taus)
    if tau.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a grid name {TAU_GRIDS} or an array of taus in s, not dtype "
                        f"{tau.dtype}")
    tau = np.atleast_1d(tau.astype(np.float64))
    if tau.ndim != 1 or tau.size == 0:
        raise ValueError(f"{name} has shape {tau.shape}; pass a non-empty 1-D array of taus in s")
    if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
        raise ValueError(f"{name} must be positive and finite (in s); got "
                         f"{tau[~(np.isfinite(tau) & (tau > 0))][:3]}")
    ratio = tau / dt
    m = np.round(ratio).astype(np.int64)
    off = (m < 1) | (np.abs(ratio - m) > _REL_TAU_TOL * np.maximum(ratio, 1.0))
    if off.any():
        bad = float(tau[off][0])
        raise ValueError(f"{name}: tau = {bad!r} s is not a positive integer multiple of dt = {dt!r} s; "
                         "use taus = m * dt with integer m >= 1 (e.g. np.array([1, 2, 5, 10]) * dt)")
    if np.any(np.diff(m) <= 0):
        raise ValueError(f"{name} must be strictly increasing with distinct multiples of dt; "
                         f"sort them and drop duplicates (np.unique({name}))")
    m_max = _max_factor(n, overlapping)
    if m[-1] > m_max:
        last = int(m[-1])
        need = 2 * last + 1 if overlapping else 3 * last
        kind = "overlapping" if overlapping else "non-overlapping"
        longest = f"{m_max * dt!r} s (m = {m_max})" if m_max >= 1 else "none"
        raise ValueError(f"{name}: tau = {last * dt!r} s (m = {last}) needs at least {need} samples "
                         f"for the {kind} estimator but the record has {n}; the longest tau "
                         f"possible is {longest}")
    return m


def _check_alpha(alpha, shape) -> np.ndarray:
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


# --------------------------------------------------------------------------------------------
# Compiled kernels (numba). x is the centered cumulative sum in units of y (no dt): the
# overlapping sum over (x[k+2m] - 2x[k+m] + x[k])^2 divided by 2 m^2 terms is the AVAR.
# fastmath only allows reassociation, which lets the reductions vectorize; every operation
# stays IEEE float64.
# --------------------------------------------------------------------------------------------

_FM = {"reassoc"}
_BLOCK = 4096  # terms per block of the overlapping sweep: x[k .. k + 2m] stays in cache for small m


@njit(parallel=True, fastmath=_FM, cache=True)
def _column_sums(y):  # pragma: no cover - compiled
    n, c = y.shape
    out = np.zeros(c)
    for j in range(c):
        s = 0.0
        for i in prange(n):
            s += y[i, j]
        out[j] = s
    return out


@njit(parallel=True, cache=True)
def _centered_cumsum(y, col, mean, x):  # pragma: no cover - compiled
    """x[0] = 0, x[k+1] = sum_{i<=k} (y[i, col] - mean), in two parallel passes over blocks.

    The block offsets are sums of the centered values, so a large offset in y (1 g, 10 MHz)
    does not put rounding jumps of order eps * offset * block at the block boundaries.
    """
    n = y.shape[0]
    nblk = max(1, min(n // 65536, 64))
    blk = (n + nblk - 1) // nblk
    sums = np.zeros(nblk)
    for b in prange(nblk):
        s = 0.0
        for i in range(b * blk, min(n, (b + 1) * blk)):
            s += y[i, col] - mean
        sums[b] = s
    offs = np.zeros(nblk)
    for b in range(1, nblk):
        offs[b] = offs[b - 1] + sums[b - 1]
    x[0] = 0.0
    for b in prange(nblk):
        acc = offs[b]
        for i in range(b * blk, min(n, (b + 1) * blk)):
            acc += y[i, col] - mean
            x[i + 1] = acc


@njit(parallel=True, fastmath=_FM, cache=True)
def _overlapping_sums(x, ms):  # pragma: no cover - compiled
    """sum_{k=0}^{N-1-2m} (x[k+2m] - 2x[k+m] + x[k])^2 for every m in ms, one blocked sweep."""
    N = x.shape[0]
    nm = ms.shape[0]
    nterm = N - 2 * ms[0]
    nblk = (nterm + _BLOCK - 1) // _BLOCK
    part = np.zeros((nblk, nm))
    for b in prange(nblk):
        lo = b * _BLOCK
        for j in range(nm):
            m = ms[j]
            hi = min(lo + _BLOCK, N - 2 * m)
            if hi <= lo:
                continue
            # slices start the loop at 0, so the indices are provably non-negative and the
            # loop vectorizes (indexing x[k + m] with k from lo does not)
            x0 = x[lo:hi]
            x1 = x[lo + m:hi + m]
            x2 = x[lo + 2 * m:hi + 2 * m]
            s = 0.0
            for k in range(hi - lo):
                v = x2[k] - 2.0 * x1[k] + x0[k]
                s += v * v
            part[b, j] = s
    out = np.zeros(nm)
    for b in range(nblk):
        for j in range(nm):
            out[j] += part[b, j]
    return out


@njit(parallel=True, fastmath=_FM, cache=True)
def _nonoverlapping_sums(x, ms):  # pragma: no cover - compiled
    """sum over k = 0, m, 2m, ... (floor(n/m) - 1 terms) of (x[k+2m] - 2x[k+m] + x[k])^2 for
    every m, in one parallel region over blocks of k."""
    N = x.shape[0]
    nm = ms.shape[0]
    nblk = (N + _BLOCK - 1) // _BLOCK
    part = np.zeros((nblk, nm))
    for b in prange(nblk):
        lo = b * _BLOCK
        hi = min(lo + _BLOCK, N)
        for j in range(nm):
            m = ms[j]
            K = (N - 1) // m - 1  # terms i = 0 .. K-1 at k = i m
            i0 = (lo + m - 1) // m
            i1 = min((hi + m - 1) // m, K)
            s = 0.0
            for i in range(i0, i1):
                k = i * m
                v = x[k + 2 * m] - 2.0 * x[k + m] + x[k]
                s += v * v
            part[b, j] = s
    out = np.zeros(nm)
    for b in range(nblk):
        for j in range(nm):
            out[j] += part[b, j]
    return out


def _avar_from_phase(x: np.ndarray, m: np.ndarray, overlapping: bool) -> np.ndarray:
    n = x.shape[0] - 1
    if overlapping:
        sums = _overlapping_sums(x, m)
    else:
        sums = _nonoverlapping_sums(x, m)
    mf = m.astype(np.float64)
    return sums / (2.0 * mf * mf * _n_terms(n, m, overlapping))


@njit(inline="always", cache=True)
def _resid(xs, i, a, b):  # pragma: no cover - compiled
    """r_i = w_i - (a + b i): the detrended group sum i."""
    return xs[i + 1] - xs[i] - (a + b * i)


@njit(cache=True)
def _lag1_deltas(xs):  # pragma: no cover - compiled
    """delta_d = r1 / (1 + r1) for d = 0, 1, 2 differences of the detrended m-group means.

    ``xs = x[::m]`` (a view; contiguous for m = 1, so that case vectorizes): the group sums
    w_j = xs[j+1] - xs[j] (j < K; m times the group means, and r1 is scale-free). The
    least-squares line a + b j is removed (residuals r_j), the result differenced d times
    (g_j = sum_u c_u r_{j+u}, c = (1), (-1, 1), (1, -2, 1)), and r1 is the lag-1
    autocorrelation of g about its mean (Riley & Greenhall 2004, eq. (2), as
    allantools.autocorr_noise_id). Two passes: a strided sum for the line, then the lag 0..3
    sums of r, from which every d follows with a few edge terms.
    """
    K = xs.shape[0] - 1
    # least squares through (j, w_j): sum_j j w_j = (K - 1) xs[K] - sum_{i=1}^{K-1} xs[i] + 0 xs[0]
    sx = _strided_sum(xs, 1, K)
    kf = float(K)
    sw = xs[K] - xs[0]
    sjw = (kf - 1.0) * xs[K] - sx
    sj = kf * (kf - 1.0) / 2.0
    sjj = (kf - 1.0) * kf * (2.0 * kf - 1.0) / 6.0
    b = (sjw - sj / kf * sw) / (sjj - sj * sj / kf)
    a = (sw - b * sj) / kf
    rs, lag = _resid_lag_sums(xs, a, b)
    out = np.empty(3)
    for d in range(3):
        c = np.zeros(3)
        if d == 0:
            c[0] = 1.0
        elif d == 1:
            c[0] = -1.0
            c[1] = 1.0
        else:
            c[0] = 1.0
            c[1] = -2.0
            c[2] = 1.0
        L = K - d  # length of the d-times differenced series
        g0sq = 0.0  # sum_{j<L} g_j^2
        g01 = 0.0  # sum_{j<L-1} g_j g_{j+1}
        gsum = 0.0  # sum_{j<L} g_j
        for u in range(d + 1):
            gsum += c[u] * _range_sum(xs, a, b, K, rs, u, L - 1 + u)
            for v in range(d + 1):
                g0sq += c[u] * c[v] * _range_lag_sum(xs, a, b, K, lag, u, v, 0, L - 1)
                g01 += c[u] * c[v] * _range_lag_sum(xs, a, b, K, lag, u, v + 1, 0, L - 2)
        g_first = 0.0
        g_last = 0.0
        for u in range(d + 1):
            g_first += c[u] * _resid(xs, u, a, b)
            g_last += c[u] * _resid(xs, L - 1 + u, a, b)
        mu = gsum / L
        c0 = g0sq - L * mu * mu
        c1 = g01 - mu * ((gsum - g_last) + (gsum - g_first)) + (L - 1) * mu * mu
        out[d] = c1 / (c0 + c1)
    return out


@njit(fastmath=_FM, cache=True)
def _strided_sum(xs, lo, hi):  # pragma: no cover - compiled
    s = 0.0
    for i in range(lo, hi):
        s += xs[i]
    return s


@njit(fastmath=_FM, cache=True)
def _resid_lag_sums(xs, a, b):  # pragma: no cover - compiled
    """sum_i r_i and lag[l] = sum_{i=0}^{K-1-l} r_i r_{i+l} for l = 0..3 (one pass)."""
    K = xs.shape[0] - 1
    s = 0.0
    l0 = 0.0
    l1 = 0.0
    l2 = 0.0
    l3 = 0.0
    for j in range(K - 3):
        c = a + b * j
        r0 = xs[j + 1] - xs[j] - c
        r1 = xs[j + 2] - xs[j + 1] - (c + b)
        r2 = xs[j + 3] - xs[j + 2] - (c + 2.0 * b)
        r3 = xs[j + 4] - xs[j + 3] - (c + 3.0 * b)
        s += r0
        l0 += r0 * r0
        l1 += r0 * r1
        l2 += r0 * r2
        l3 += r0 * r3
    for j in range(K - 3, K):  # the last three, without a full window
        r0 = _resid(xs, j, a, b)
        s += r0
        l0 += r0 * r0
        if j + 1 < K:
            l1 += r0 * _resid(xs, j + 1, a, b)
        if j + 2 < K:
            l2 += r0 * _resid(xs, j + 2, a, b)
    lag = np.empty(4)
    lag[0] = l0
    lag[1] = l1
    lag[2] = l2
    lag[3] = l3
    return s, lag


@njit(cache=True)
def _range_sum(xs, a, b, K, total, lo, hi):  # pragma: no cover - compiled
    """sum_{i=lo}^{hi} r_i from the full sum by removing the few edge terms."""
    s = total
    for i in range(0, lo):
        s -= _resid(xs, i, a, b)
    for i in range(hi + 1, K):
        s -= _resid(xs, i, a, b)
    return s


@njit(cache=True)
def _range_lag_sum(xs, a, b, K, lag, u, v, p, q):  # pragma: no cover - compiled
    """sum_{j=p}^{q} r_{j+u} r_{j+v} from lag[|u - v|] by removing the few edge products."""
    l = abs(v - u)
    lo = min(u, v)
    s = lag[l]
    for i in range(0, p + lo):
        s -= _resid(xs, i, a, b) * _resid(xs, i + l, a, b)
    for i in range(q + lo + 1, K - l):
        s -= _resid(xs, i, a, b) * _resid(xs, i + l, a, b)
    return s


@njit(parallel=True, cache=True)
def _lag1_all(x, ms, bins):  # pragma: no cover - compiled
    """`_lag1_deltas` for every m in ms in one parallel region: bins[i] is the worker of tau i
    (balanced by `_balance`: m = 1 carries as much work as all the others together)."""
    out = np.empty((ms.shape[0], 3))
    nbins = bins.max() + 1
    for w in prange(nbins):
        for i in range(ms.shape[0]):
            if bins[i] != w:
                continue
            m = ms[i]
            if m == 1:
                d = _lag1_deltas(x)  # contiguous: vectorizes
            else:
                d = _lag1_deltas(x[::m])
            for k in range(3):
                out[i, k] = d[k]
    return out


def _balance(work: np.ndarray, nbins: int) -> np.ndarray:
    """Greedy longest-first assignment of jobs to nbins workers; returns the bin of each job."""
    bins = np.zeros(work.size, dtype=np.int64)
    load = np.zeros(max(1, nbins))
    for i in np.argsort(-work, kind="stable"):
        b = int(np.argmin(load))
        bins[i] = b
        load[b] += work[i]
    return bins


def _identify_from_phase(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    dmax = 2
    n = x.shape[0] - 1
    out = np.zeros(m.size, dtype=np.int64)
    known = n // m >= _MIN_ID_POINTS
    mk = m[known]
    # cost of one tau ~ n / m points, strided loads (m > 1) about twice as slow per point
    work = (n // mk) * np.where(mk == 1, 1.0, 2.0)
    deltas = (_lag1_all(x, mk, _balance(work, numba.get_num_threads())) if mk.size
              else np.empty((0, 3)))
    for i, row in zip(np.flatnonzero(known), deltas):
        d = 0
        while row[d] >= 0.25 and d < dmax:
            d += 1
        a = int(-np.round(2 * row[d]) - 2 * d)
        out[i] = min(2, max(-2, a))
    if not known.all():
        idx = np.flatnonzero(known)
        for i in np.flatnonzero(~known):
            # nearest identified tau (the longest one below, else the shortest above); 0 if none
            if idx.size:
                below = idx[idx < i]
                out[i] = out[below[-1]] if below.size else out[idx[0]]
    return out
