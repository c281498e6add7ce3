"""Clock and oscillator stability: the Stable32 family of deviations from phase or frequency data.

Conventions (NIST SP 1065, "Handbook of Frequency Stability Analysis", W. J. Riley, 2008):
phase (time error) ``x[i]`` in s, ``i = 0..N-1``, at spacing ``tau0`` in s; fractional frequency
``y[i] = (x[i+1] - x[i]) / tau0`` (dimensionless), ``N - 1`` values. An averaging time is
``tau = m tau0`` with integer ``m``. Every estimator here is a sum of squares of stride-m
differences of the phase:

========  ==========================================================  ==================  =========
kind      term (k = 0, 1, ...)                                        terms ``n``         SP 1065
========  ==========================================================  ==================  =========
adev      ``x[k+2m] - 2x[k+m] + x[k]`` (overlapping)                  ``N - 2m``          eq. (11)
mdev      ``sum_{j=k}^{k+m-1} (x[j+2m] - 2x[j+m] + x[j])``            ``N - 3m + 1``      eq. (14)
tdev      ``tau / sqrt(3) * mdev``                                    ``N - 3m + 1``      eq. (15)
hdev      ``x[k+3m] - 3x[k+2m] + 3x[k+m] - x[k]`` (overlapping)       ``N - 3m``          eq. (18)
totdev    adev's term on the series extended by reflection            ``N - 2``           eq. (25)
========  ==========================================================  ==================  =========

with ``AVAR = sum / (2 tau^2 n)``, ``MVAR = sum / (2 m^2 tau^2 n)``, ``HVAR = sum / (6 tau^2 n)``.
MDEV's inner sum is a third difference with stride m of the running sum of the phase; it is
kept as a running sum of third differences (``v[k+1] = v[k] + x[k+3m] - 3x[k+2m] + 3x[k+m] - x[k]``),
restarted from a direct sum every chunk, so no large cumulative sum loses digits. TOTDEV
(SP 1065 eq. (25)) reflects the phase about both ends, ``x*[-j] = 2x[0] - x[j]`` and
``x*[N-1+j] = 2x[N-1] - x[N-1-j]``, and averages the ``N - 2`` second differences centred
on ``i = 1..N-2``.

Uncertainty: ``var_hat ~ var chi2(edf) / edf``. The edf of ADEV, MDEV, TDEV and HDEV is
Greenhall & Riley's (C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances
based on finite differences", Proc. 35th PTTI, 2003; `greenhall_edf`), that of TOTDEV the
``b (T / tau) - c`` fit of SP 1065 Table 7 (sec. 5.2.11) with ``T = N tau0`` as Stable32
does (the Allan edf for the PM noises outside the table). The interval is SP 1065 eq. (45).

Noise identification (``alpha``, frequency-data power law ``S_y(f) ~ f^alpha``: 2 white PM,
1 flicker PM, 0 white FM, -1 flicker FM, -2 random-walk FM, -3 flicker-walk FM, -4
random-run FM) is Stable32's: the lag-1 autocorrelation (W. J. Riley and C. A. Greenhall,
"Power law noise identification using the lag 1 autocorrelation", Proc. 18th EFTF, 2004;
SP 1065 sec. 5.6) where at least 30 averaged points remain, otherwise the B1 bias ratio
with R(n) for the two PM noises (SP 1065 sec. 5.6; D. A. Howe, R. Beard, C. Greenhall,
W. Riley, "Enhancements to GPS operations and clock evaluations using a total Hadamard
deviation", IEEE UFFC 52 (2005)).

Nothing here touches JAX: the kernels are numba, compiled and cached on first use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.special
import scipy.stats
from numba import njit, prange

from noisefit.avar import grid_factors
from noisefit.avar import noise_alpha as _avar_noise_alpha
from noisefit.validation import check_bool, check_dt, check_level

__all__ = [
    "Deviation",
    "deviation",
    "stability_table",
    "phase_to_freq",
    "freq_to_phase",
    "to_phase",
    "to_freq",
    "greenhall_edf",
    "totdev_edf",
    "noise_id",
    "KINDS",
    "PHASE_UNITS",
    "FREQ_UNITS",
]

#: Deviations `deviation` computes.
KINDS = ("adev", "mdev", "tdev", "hdev", "totdev")
#: Phase units and their factor to s.
PHASE_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "ps": 1e-12, "fs": 1e-15}
#: Frequency units and their factor to fractional frequency ("Hz" needs ``nominal_hz``).
FREQ_UNITS = {"1": 1.0, "ppm": 1e-6, "ppb": 1e-9, "ppt": 1e-12, "Hz": None}
#: Named tau grids.
TAU_GRIDS = ("octave", "decade", "all")
#: Stable32's stop ratio: named grids end at m <= N / ratio (N phase points; W. J. Riley,
#: "Evolution of frequency stability analysis software", table III).
STOP_RATIO = {"adev": 4, "mdev": 4, "tdev": 4, "hdev": 4, "totdev": 2}

_DATA_TYPES = ("phase", "freq")
_MIN_ACF_POINTS = 30  # Riley & Greenhall 2004: the lag-1 ACF needs about 30 averaged points
_REL_TAU_TOL = 1e-9
_VAR_D = {"adev": 2, "mdev": 2, "tdev": 2, "hdev": 3, "totdev": 2}


# --------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Deviation:
    """A stability curve with its counts, noise types and degrees of freedom.

    Attributes
    ----------
    kind : str, one of `KINDS`.
    tau : (n_tau,) float, averaging times in s (``m * tau0``).
    m : (n_tau,) int, averaging factors.
    dev : (n_tau,) float, the deviation: fractional frequency (dimensionless) for adev, mdev,
        hdev, totdev; time in s for tdev.
    n : (n_tau,) int, number of terms averaged (Stable32's "#" column).
    alpha : (n_tau,) int, power-law noise type used for the edf (module docstring).
    edf : (n_tau,) float, equivalent degrees of freedom.
    tau0 : float, sample spacing in s.
    n_phase : int, number of phase points the curve was computed from.
    """

    kind: str
    tau: np.ndarray
    m: np.ndarray
    dev: np.ndarray
    n: np.ndarray
    alpha: np.ndarray
    edf: np.ndarray
    tau0: float
    n_phase: int

    def __post_init__(self):
        for name, dtype in (("tau", np.float64), ("m", np.int64), ("dev", np.float64),
                            ("n", np.int64), ("alpha", np.int64), ("edf", np.float64)):
            arr = np.array(getattr(self, name), dtype=dtype)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not all(getattr(self, f).shape == self.tau.shape for f in ("m", "dev", "n", "alpha", "edf")):
            raise ValueError("Deviation: tau, m, dev, n, alpha and edf must have the same shape")

    @property
    def var(self) -> np.ndarray:
        """The variance ``dev**2`` (s^2 for tdev, dimensionless otherwise)."""
        return self.dev**2

    @property
    def units(self) -> str:
        """Units of `dev`: "s" for tdev, "1" (fractional frequency) otherwise."""
        return "s" if self.kind == "tdev" else "1"

    def to_frame(self, level: float = 0.683):
        """The Stable32 table as a pandas DataFrame: ``AF`` (m), ``tau`` (s), ``N`` (terms),
        ``alpha``, ``min_sigma``, ``sigma``, ``max_sigma`` (`ci` at ``level``), ``edf``; the
        deviation in `units`."""
        import pandas as pd

        lo, hi = self.ci(level)
        return pd.DataFrame({"AF": self.m, "tau": self.tau, "N": self.n, "alpha": self.alpha,
                             "min_sigma": lo, "sigma": self.dev, "max_sigma": hi, "edf": self.edf})

    def ci(self, level: float = 0.683) -> tuple[np.ndarray, np.ndarray]:
        """Chi-square interval (lo, hi) of the deviation at confidence ``level``.

        ``lo = dev sqrt(edf / chi2.ppf((1 + level) / 2, edf))``,
        ``hi = dev sqrt(edf / chi2.ppf((1 - level) / 2, edf))`` (NIST SP 1065 eq. (45));
        0.683 is Stable32's default confidence factor (its Min Sigma / Max Sigma).
        """
        level = check_level(level)
        lo = self.dev * np.sqrt(self.edf / scipy.stats.chi2.ppf(0.5 * (1 + level), self.edf))
        hi = self.dev * np.sqrt(self.edf / scipy.stats.chi2.ppf(0.5 * (1 - level), self.edf))
        return lo, hi


# --------------------------------------------------------------------------------------------
# Input: converters and units
# --------------------------------------------------------------------------------------------


def phase_to_freq(x, tau0: float) -> np.ndarray:
    """Fractional frequency ``y[i] = (x[i+1] - x[i]) / tau0`` of phase ``x`` (s), tau0 in s."""
    tau0 = check_dt(tau0, "tau0")
    return np.diff(_series(x, "x")) / tau0


def freq_to_phase(y, tau0: float) -> np.ndarray:
    """Phase ``x[0] = 0``, ``x[i+1] = tau0 * sum_{j<=i} y[j]`` (s) of fractional frequency
    ``y``; the inverse of `phase_to_freq`. tau0 in s; the result has ``len(y) + 1`` points."""
    tau0 = check_dt(tau0, "tau0")
    y = _series(y, "y")
    x = np.empty(y.size + 1)
    x[0] = 0.0
    np.cumsum(y, out=x[1:])
    x[1:] *= tau0
    return x


def to_phase(data, tau0: float, *, data_type: str = "phase", units: str | None = None,
             nominal_hz: float | None = None) -> np.ndarray:
    """Phase in s from phase or frequency data in the given units (see `deviation`).

    Frequency data are centred on their mean before the sum (a linear phase ramp, to which
    every deviation here is blind), so a large offset (10 MHz, 1e-8) costs no digits.
    """
    tau0 = check_dt(tau0, "tau0")
    data_type, scale, offset = _check_input_kind(data_type, units, nominal_hz)
    arr = _series(data, "data")
    if data_type == "phase":
        if arr.size < 3:
            raise ValueError(f"data has {arr.size} phase points; pass at least 3")
        return arr * scale if scale != 1.0 else arr
    if arr.size < 2:
        raise ValueError(f"data has {arr.size} frequency values; pass at least 2")
    if offset is not None:  # Hz: y = (f - f0) / f0
        y = (arr - offset) / offset
    else:
        y = arr * scale
    return freq_to_phase(y - y.mean(), tau0)


def to_freq(data, tau0: float, *, data_type: str = "phase", units: str | None = None,
            nominal_hz: float | None = None) -> np.ndarray:
    """Fractional frequency (dimensionless) from phase or frequency data, for
    :func:`noisefit.allan_variance`'s ``data_type``.

    ``data`` (n,) or (n, c), time along axis 0. Phase (time error, ``units`` s (default), ms,
    us, ns, ps, fs): ``y[i] = (x[i+1] - x[i]) / tau0`` (`phase_to_freq`), n - 1 values; a NaN
    phase point (a gap) makes both frequencies beside it NaN. Frequency (``units`` "1"
    (default), ppm, ppb, ppt, or "Hz" with ``nominal_hz`` f0: ``y = (f - f0) / f0``): scaled,
    NaN kept. tau0 in s.
    """
    tau0 = check_dt(tau0, "tau0")
    data_type, scale, offset = _check_input_kind(data_type, units, nominal_hz)
    arr = np.asarray(data)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"data must hold real numbers (float or int), not dtype {arr.dtype}")
    if arr.ndim not in (1, 2):
        raise ValueError(f"data has shape {arr.shape}; pass (n,) or (n, channels)")
    arr = arr.astype(np.float64, copy=False)
    if np.isinf(arr).any():
        raise ValueError("data has infinite values; remove them (NaN marks a missing point)")
    if data_type == "phase":
        if arr.shape[0] < 4:
            raise ValueError(f"data has {arr.shape[0]} phase points; pass at least 4")
        if arr.ndim == 1 and np.isfinite(arr).all():
            return phase_to_freq(arr * scale if scale != 1.0 else arr, tau0)
        return np.diff(arr * scale, axis=0) / tau0
    if offset is not None:
        return (arr - offset) / offset
    return arr * scale if scale != 1.0 else arr


def _series(values, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype.kind not in "iuf":
        hint = {"c": " (complex: pass the real part)", "b": " (a boolean mask?)"}.get(arr.dtype.kind, "")
        raise TypeError(f"{name} must hold real numbers (float or int), not dtype {arr.dtype}{hint}")
    if arr.ndim != 1:
        raise ValueError(f"{name} has shape {arr.shape}; pass one 1-D series (one clock at a time)")
    arr = arr.astype(np.float64, copy=False)
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f"{name} has {int(bad.sum())} NaN or infinite value(s), the first at index "
                         f"{int(np.flatnonzero(bad)[0])}; remove or fill the gaps first")
    return arr


def _check_input_kind(data_type, units, nominal_hz):
    if not isinstance(data_type, str) or data_type not in _DATA_TYPES:
        raise ValueError(f"data_type = {data_type!r}; use 'phase' (time error in s) or 'freq' "
                         "(fractional frequency)")
    table = PHASE_UNITS if data_type == "phase" else FREQ_UNITS
    if units is None:
        units = "s" if data_type == "phase" else "1"
    if not isinstance(units, str):
        raise TypeError(f"units must be a string such as {list(table)}, not {type(units).__name__}")
    if units not in table:
        other = FREQ_UNITS if data_type == "phase" else PHASE_UNITS
        hint = (f" ({units!r} is a {'frequency' if data_type == 'phase' else 'phase'} unit: "
                f"pass data_type={'freq' if data_type == 'phase' else 'phase'!r})"
                if units in other else "")
        raise ValueError(f"units = {units!r} is not a {data_type} unit; use one of {list(table)}{hint}")
    if units == "Hz":
        if nominal_hz is None:
            raise ValueError("units='Hz' needs nominal_hz, the nominal frequency f0 in Hz "
                             "(y = (f - f0) / f0), e.g. nominal_hz=10e6")
        nominal_hz = check_dt(nominal_hz, "nominal_hz")
        return data_type, 1.0, nominal_hz
    if nominal_hz is not None:
        raise ValueError(f"nominal_hz is only used with units='Hz'; drop it for units={units!r}")
    return data_type, table[units], None


# --------------------------------------------------------------------------------------------
# Tau grid
# --------------------------------------------------------------------------------------------


def _max_m(kind: str, N: int) -> int:
    """Largest m with at least one term."""
    if kind == "adev":
        return (N - 1) // 2
    if kind == "totdev":
        return N - 1
    return N // 3  # mdev, tdev: N - 3m + 1 >= 1 (hdev: N - 3m >= 1, handled by the caller)

def _factors(taus, kind: str, N: int, tau0: float) -> np.ndarray:
    hard = _max_m(kind, N) if kind != "hdev" else (N - 1) // 3
    if hard < 1:
        raise ValueError(f"{kind}: {N} phase points are too few for tau = tau0; pass more data")
    if isinstance(taus, str):
        stop = max(1, min(hard, N // STOP_RATIO[kind]))
        if taus not in TAU_GRIDS:
            raise ValueError(f"taus = {taus!r} is not a grid name; use one of {TAU_GRIDS} or an "
                             "array of taus in s (multiples of tau0)")
        return grid_factors(taus, stop)
    tau = np.asarray(taus)
    if tau.dtype.kind not in "iuf":
        raise TypeError(f"taus must be a grid name {TAU_GRIDS} or an array of taus in s, not dtype "
                        f"{tau.dtype}")
    tau = np.atleast_1d(tau.astype(np.float64))
    if tau.ndim != 1 or tau.size == 0 or not np.all(np.isfinite(tau) & (tau > 0)):
        raise ValueError("taus must be a non-empty 1-D array of positive, finite taus in s")
    ratio = tau / tau0
    m = np.round(ratio).astype(np.int64)
    off = (m < 1) | (np.abs(ratio - m) > _REL_TAU_TOL * np.maximum(ratio, 1.0))
    if off.any():
        raise ValueError(f"taus: tau = {float(tau[off][0])!r} s is not a positive integer multiple of "
                         f"tau0 = {tau0!r} s; use taus = m * tau0 with integer m >= 1")
    if np.any(np.diff(m) <= 0):
        raise ValueError("taus must be strictly increasing multiples of tau0; use np.unique(taus)")
    if m[-1] > hard:
        raise ValueError(f"taus: tau = {int(m[-1]) * tau0!r} s (m = {int(m[-1])}) is too long for "
                         f"{kind} on {N} phase points; the longest is m = {hard} "
                         f"({hard * tau0!r} s)")
    return m


def _n_terms(kind: str, N: int, m: np.ndarray) -> np.ndarray:
    if kind == "adev":
        return N - 2 * m
    if kind in ("mdev", "tdev"):
        return N - 3 * m + 1
    if kind == "hdev":
        return N - 3 * m
    return np.full(m.shape, N - 2, dtype=np.int64)


# --------------------------------------------------------------------------------------------
# Kernels: sums of squares of stride-m differences, over (tau, chunk) jobs in one parallel loop
# --------------------------------------------------------------------------------------------

_FM = {"reassoc"}
_CHUNK = 1 << 16


@njit(parallel=True, fastmath=_FM, cache=True)
def _diff_sq_sums(x, ms, job_tau, job_lo, job_hi, order):  # pragma: no cover - compiled
    """sum_{k=lo}^{hi-1} (D^order_m x)[k]^2 per job, D^2 = x[k+2m]-2x[k+m]+x[k], D^3 its
    next difference; the loop over slices starting at 0 vectorises."""
    nj = job_tau.shape[0]
    out = np.zeros(nj)
    for j in prange(nj):
        m = ms[job_tau[j]]
        lo = job_lo[j]
        hi = job_hi[j]
        s = 0.0
        x0 = x[lo:hi]
        x1 = x[lo + m:hi + m]
        x2 = x[lo + 2 * m:hi + 2 * m]
        if order == 2:
            for k in range(hi - lo):
                v = x2[k] - 2.0 * x1[k] + x0[k]
                s += v * v
        else:
            x3 = x[lo + 3 * m:hi + 3 * m]
            for k in range(hi - lo):
                v = x3[k] - 3.0 * x2[k] + 3.0 * x1[k] - x0[k]
                s += v * v
        out[j] = s
    return out


@njit(parallel=True, cache=True)
def _modified_sq_sums(x, ms, job_tau, job_lo, job_hi):  # pragma: no cover - compiled
    """sum_{k=lo}^{hi-1} v[k]^2 with v[k] = sum_{j=k}^{k+m-1} (x[j+2m] - 2x[j+m] + x[j]):
    v[lo] summed directly, then v[k+1] = v[k] + x[k+3m] - 3x[k+2m] + 3x[k+m] - x[k]."""
    nj = job_tau.shape[0]
    out = np.zeros(nj)
    for j in prange(nj):
        m = ms[job_tau[j]]
        lo = job_lo[j]
        hi = job_hi[j]
        v = 0.0
        for i in range(lo, lo + m):
            v += x[i + 2 * m] - 2.0 * x[i + m] + x[i]
        s = v * v
        for k in range(lo, hi - 1):
            v += x[k + 3 * m] - 3.0 * x[k + 2 * m] + 3.0 * x[k + m] - x[k]
            s += v * v
        out[j] = s
    return out


@njit(parallel=True, fastmath=_FM, cache=True)
def _detrend_line(x):  # pragma: no cover - compiled
    """x minus its least-squares line (every deviation here is blind to a line in the phase)."""
    n = x.shape[0]
    c = 0.5 * (n - 1)
    sx = 0.0
    stx = 0.0
    for i in prange(n):
        sx += x[i]
        stx += (i - c) * x[i]
    stt = n * (n * n - 1.0) / 12.0
    a = sx / n
    b = stx / stt if n > 1 else 0.0
    out = np.empty(n)
    for i in prange(n):
        out[i] = x[i] - (a + b * (i - c))
    return out


def _jobs(m: np.ndarray, nterm: np.ndarray, start: np.ndarray, min_len: np.ndarray):
    """Split the k-range [start, start + nterm) of each tau into chunks of at least
    max(_CHUNK, min_len) terms: the (tau index, lo, hi) of each job."""
    tau_idx, los, his = [], [], []
    for i in range(m.size):
        L = int(max(_CHUNK, min_len[i]))
        lo = np.arange(int(start[i]), int(start[i] + nterm[i]), L, dtype=np.int64)
        tau_idx.append(np.full(lo.size, i, dtype=np.int64))
        los.append(lo)
        his.append(np.minimum(lo + L, start[i] + nterm[i]))
    return np.concatenate(tau_idx), np.concatenate(los), np.concatenate(his)


def _sums(x: np.ndarray, kind: str, m: np.ndarray) -> np.ndarray:
    """Sum of the squared terms of `kind` at every m (x: phase, detrended)."""
    N = x.size
    nterm = _n_terms(kind, N, m)
    if kind == "totdev":
        pad = int(m.max())
        xs = np.empty(N + 2 * pad)
        xs[pad:pad + N] = x
        # x*[-j] = 2 x[0] - x[j], x*[N-1+j] = 2 x[N-1] - x[N-1-j], j = 1..pad
        xs[:pad] = 2.0 * x[0] - x[1:pad + 1][::-1]
        xs[pad + N:] = 2.0 * x[-1] - x[N - 1 - pad:N - 1][::-1]
        start = pad + 1 - m  # term centred on i = 1 starts at x*[1 - m]
        jt, lo, hi = _jobs(m, nterm, start, np.zeros_like(m))
        part = _diff_sq_sums(xs, m, jt, lo, hi, 2)
    elif kind in ("mdev", "tdev"):
        jt, lo, hi = _jobs(m, nterm, np.zeros_like(m), 8 * m)  # the direct start costs m
        part = _modified_sq_sums(x, m, jt, lo, hi)
    else:
        jt, lo, hi = _jobs(m, nterm, np.zeros_like(m), np.zeros_like(m))
        part = _diff_sq_sums(x, m, jt, lo, hi, _VAR_D[kind])
    return np.bincount(jt, weights=part, minlength=m.size)


def _dev_from_sums(kind: str, sums: np.ndarray, m: np.ndarray, n: np.ndarray, tau0: float):
    mf = m.astype(np.float64)
    tau = mf * tau0
    if kind in ("adev", "totdev"):
        var = sums / (2.0 * tau**2 * n)  # SP 1065 eqs. (11), (25)
    elif kind == "hdev":
        var = sums / (6.0 * tau**2 * n)  # eq. (18)
    else:
        var = sums / (2.0 * mf**2 * tau**2 * n)  # eq. (14)
        if kind == "tdev":
            var = var * tau**2 / 3.0  # eq. (15)
    return np.sqrt(var)


# --------------------------------------------------------------------------------------------
# Public: the deviation
# --------------------------------------------------------------------------------------------


def deviation(data, tau0: float, *, kind: str = "adev", data_type: str = "phase",
              taus="octave", units: str | None = None, nominal_hz: float | None = None,
              alpha=None, bias_correction: bool = True) -> Deviation:
    """A Stable32-style stability deviation of phase or frequency data.

    Parameters
    ----------
    data : 1-D array
        Phase (time error) when ``data_type="phase"``: in ``units`` "s" (default), "ms", "us",
        "ns", "ps" or "fs". Frequency when ``data_type="freq"``: fractional ("1", default),
        "ppm", "ppb", "ppt", or absolute "Hz" with ``nominal_hz`` (``y = (f - f0) / f0``).
    tau0 : float
        Sample spacing in s.
    kind : "adev" | "mdev" | "tdev" | "hdev" | "totdev"
        Overlapping Allan (NIST SP 1065 eq. (11)), modified Allan (eq. (14)), time (eq. (15)),
        overlapping Hadamard (eq. (18)), total (eq. (25)) deviation (module docstring).
    taus : "octave" | "decade" | "all" | array of float
        m = 1, 2, 4, ... ("octave"), 1, 2, 4, 10, 20, 40, ... ("decade") or every m ("all"),
        up to Stable32's stop ratio ``m <= N/4`` (``N/2`` for totdev), N phase points; or
        explicit taus in s, increasing multiples of tau0, up to the longest tau with one term.
    alpha : None, int or array of int
        Noise type per tau for the edf; None identifies it from the data (`noise_id`).
    bias_correction : bool
        TOTDEV only: divide TOTVAR by Stable32's bias factor ``1 - a tau / T`` for flicker FM
        (``a = 1 / (3 ln 2)``) and random-walk FM (``a = 3/4``), ``T = (N - 1) tau0``
        (SP 1065 sec. 5.2.11), at the taus where ``alpha`` says so.

    Returns
    -------
    Deviation, with ``dev`` dimensionless (fractional frequency) or, for tdev, in s.
    """
    tau0 = check_dt(tau0, "tau0")
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"kind = {kind!r}; use one of {KINDS}")
    bias_correction = check_bool(bias_correction, "bias_correction")
    data_type, _, _ = _check_input_kind(data_type, units, nominal_hz)
    x = to_phase(data, tau0, data_type=data_type, units=units, nominal_hz=nominal_hz)
    N = x.size
    m = _factors(taus, kind, N, tau0)
    xd = _detrend_line(np.ascontiguousarray(x))
    n = _n_terms(kind, N, m)
    dev = _dev_from_sums(kind, _sums(xd, kind, m), m, n, tau0)
    if alpha is None:
        al = noise_id(xd, m, kind=kind, tau0=tau0)
    else:
        al = _check_alpha(alpha, m.shape, kind)
    if kind == "totdev" and bias_correction:
        a = np.where(al == -1, 1.0 / (3.0 * math.log(2.0)), np.where(al == -2, 0.75, 0.0))
        dev = dev / np.sqrt(1.0 - a * m / (N - 1.0))
    edf = _edf_for(kind, al, m, N)
    return Deviation(kind=kind, tau=m * tau0, m=m, dev=dev, n=n, alpha=al, edf=edf, tau0=tau0,
                     n_phase=N)


def stability_table(data, tau0: float, *, kind: str = "adev", level: float = 0.683, **kwargs):
    """The Stable32 table of `deviation` (same arguments) as a pandas DataFrame.

    Columns: ``AF`` (m), ``tau`` (s), ``N`` (number of terms), ``alpha``, ``min_sigma``,
    ``sigma``, ``max_sigma`` (the chi-square interval at ``level``, SP 1065 eq. (45)), ``edf``.
    """
    import pandas as pd

    level = check_level(level)
    d = deviation(data, tau0, kind=kind, **kwargs)
    lo, hi = d.ci(level)
    return pd.DataFrame({"AF": d.m, "tau": d.tau, "N": d.n, "alpha": d.alpha, "min_sigma": lo,
                         "sigma": d.dev, "max_sigma": hi, "edf": d.edf})


def _check_alpha(alpha, shape, kind) -> np.ndarray:
    arr = np.asarray(alpha)
    allowed = (2, 1, 0, -1, -2, -3, -4) if kind == "hdev" else (2, 1, 0, -1, -2)
    if arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)) \
            or not np.all(np.isin(arr, allowed)):
        raise ValueError(f"alpha must hold integer noise types in {allowed} for {kind} (2 white PM, "
                         "1 flicker PM, 0 white FM, -1 flicker FM, -2 random-walk FM"
                         + (", -3 flicker-walk FM, -4 random-run FM)" if kind == "hdev" else ")"))
    try:
        return np.array(np.broadcast_to(arr.astype(np.int64), shape))
    except ValueError:
        raise ValueError(f"alpha has shape {arr.shape}; pass an int or one per tau {shape}") from None


# --------------------------------------------------------------------------------------------
# Noise identification
# --------------------------------------------------------------------------------------------


def noise_id(x, m, *, kind: str = "adev", tau0: float = 1.0) -> np.ndarray:
    """Power-law noise type alpha (int) of phase ``x`` (s, spacing tau0) at each factor m.

    Lag-1 autocorrelation (Riley & Greenhall 2004; SP 1065 sec. 5.6) as Stable32 applies it:
    the ``K = floor((N - 1) / m)`` non-overlapping m-averages of the fractional frequency
    (for phase input as well: this reproduces every Stable32 alpha of the 5071A phase
    tables), a least-squares line removed, differenced until ``delta = r1 / (1 + r1) < 0.25``
    or d = dmax (2; 3 for hdev); ``alpha = -round(2 delta) - 2 d``, clipped to -2..2 (-4..2
    for hdev). Where ``K < 30`` it is the B1 ratio method (`_b1_alpha`), with
    R(n) = MVAR/AVAR between white and flicker PM.
    """
    x = _series(x, "x")
    m = np.atleast_1d(np.asarray(m, dtype=np.int64))
    dmax = 3 if kind == "hdev" else 2
    lo_alpha = -4 if kind == "hdev" else -2
    out = np.zeros(m.size, dtype=np.int64)
    N = x.size
    acf = (N - 1) // m >= _MIN_ACF_POINTS
    if acf.any():
        # the compiled lag-1 kernel of noisefit.avar (the same method on the same m-averaged
        # frequencies, d <= 2, alpha clipped to -2..2); it is scale-free, so y = diff(x)
        out[acf] = _avar_noise_alpha(np.diff(x), m[acf])
    for i, mi in enumerate(m):
        mi = int(mi)
        K = (N - 1) // mi
        if K >= _MIN_ACF_POINTS:
            if dmax == 3 and out[i] == -2:  # Hadamard: a third difference may be needed
                z = x[mi:K * mi + 1:mi] - x[0:(K - 1) * mi + 1:mi]  # m tau0 x group means
                out[i] = max(lo_alpha, _acf_alpha(z, 1, dmax))
        else:
            out[i] = min(2, max(lo_alpha, _b1_alpha(x, mi, tau0)))
    return out


def _acf_alpha(z: np.ndarray, deg: int, dmax: int) -> int:
    z = _detrend_poly(z, deg)
    d = 0
    while True:
        zc = z - z.mean()
        r1 = float(np.dot(zc[:-1], zc[1:]) / np.dot(zc, zc))
        delta = r1 / (1.0 + r1)
        if delta < 0.25 or d >= dmax:
            return int(-round(2.0 * delta) - 2 * d)  # Python round: half to even, as numpy
        z = np.diff(z)
        d += 1


def _detrend_poly(z: np.ndarray, deg: int) -> np.ndarray:
    """z minus its least-squares polynomial of degree deg (1 or 2) in a well-scaled basis."""
    n = z.size
    t = np.linspace(-1.0, 1.0, n)
    basis = [np.ones(n), t]
    if deg == 2:
        basis.append(t * t - np.mean(t * t))
    A = np.stack(basis)
    coef = np.linalg.solve(A @ A.T, A @ z)
    return z - coef @ A


def _b1_theory(K: int, mu: int) -> float:
    """Expected B1 = (standard variance) / (Allan variance) of K values for tau^mu AVAR
    (Barnes 1969; SP 1065 sec. 5.6)."""
    K = float(K)
    if mu == 0:
        return K * math.log(K) / (2.0 * (K - 1.0) * math.log(2.0))
    return K * (1.0 - K**mu) / (2.0 * (K - 1.0) * (1.0 - 2.0**mu))


def _b1_alpha(x: np.ndarray, m: int, tau0: float) -> int:
    """B1 ratio noise identification at m (for fewer than 30 averaged points).

    B1 = s^2 / AVAR of the K = floor((N-1)/m) m-averaged frequencies (non-overlapping),
    compared with the expected values for mu = 1 (RW FM), 0 (flicker FM), -1 (white FM),
    -2 (PM) at the geometric-mean boundaries; for PM the ratio R(n) = MVAR/AVAR at m against
    1/m (white PM) and its flicker PM value separates alpha = 2 from 1."""
    N = x.size
    K = (N - 1) // m
    if K < 3:
        return 0
    yb = (x[m:K * m + 1:m] - x[0:(K - 1) * m + 1:m]) / (m * tau0)
    avar = 0.5 * np.mean(np.diff(yb) ** 2)
    if not avar > 0:
        return 0
    b1 = np.var(yb, ddof=1) / avar
    mus = (1, 0, -1, -2)  # alpha = -2, -1, 0, PM
    mu_hat = -2
    for hi_mu, lo_mu in zip(mus[:-1], mus[1:]):
        bound = math.sqrt(_b1_theory(K, hi_mu) * _b1_theory(K, lo_mu))
        if b1 > bound:
            mu_hat = hi_mu
            break
    if mu_hat > -2:
        return {1: -2, 0: -1, -1: 0}[mu_hat]
    # R(n) between white PM (1/m) and flicker PM
    if N < 3 * m + 1:
        return 2
    ms = np.array([m])
    mvar = _sums(x, "mdev", ms)[0] / (2.0 * m**4 * _n_terms("mdev", N, ms)[0])
    av = _sums(x, "adev", ms)[0] / (2.0 * m**2 * _n_terms("adev", N, ms)[0])
    if not av > 0:
        return 2
    r = mvar / av
    bound = math.sqrt(_rn_theory(m, 2) * _rn_theory(m, 1))
    return 2 if r < bound else 1


def _rn_theory(m: int, alpha: int) -> float:
    """Expected R(n) = MVAR/AVAR at m for white PM (1/m) and flicker PM (IEEE 1139; SP 1065
    sec. 5.6: AVAR ~ (1.038 + 3 ln(2 pi f_h tau)) / (4 pi^2), f_h = 1/(2 tau0),
    MVAR ~ 3 ln(256/27) / (8 pi^2))."""
    if alpha == 2:
        return 1.0 / m
    avar = (1.038 + 3.0 * math.log(math.pi * m)) / (4.0 * math.pi**2)
    mvar = 3.0 * math.log(256.0 / 27.0) / (8.0 * math.pi**2)
    return mvar / avar


# --------------------------------------------------------------------------------------------
# Equivalent degrees of freedom
# --------------------------------------------------------------------------------------------


def _edf_for(kind: str, alpha: np.ndarray, m: np.ndarray, N: int) -> np.ndarray:
    out = np.empty(m.size)
    for i, (a, mi) in enumerate(zip(alpha, m)):
        a, mi = int(a), int(mi)
        if kind == "totdev":
            out[i] = totdev_edf(a, mi, N)
        else:
            out[i] = greenhall_edf(a, mi, N, d=_VAR_D[kind], modified=kind in ("mdev", "tdev"),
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

