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
import scipy.stats

from noisefit.avar_grid import grid_factors
from noisefit.clock_data import (  # noqa: F401  (public name kept at its old path)
    FREQ_UNITS,
    PHASE_UNITS,
    check_input_kind,
    freq_to_phase,
    phase_to_freq,
    to_freq,
    to_phase,
)
from noisefit.deviation_edf import edf_for, greenhall_edf, totdev_edf  # noqa: F401  (public name kept at its old path)
from noisefit.deviation_kernels import count_terms, detrend_line, term_sums
from noisefit.deviation_noise_id import noise_id  # noqa: F401  (public name kept at its old path)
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
#: Named tau grids.
TAU_GRIDS = ("octave", "decade", "all")
#: Stable32's stop ratio: named grids end at m <= N / ratio (N phase points; W. J. Riley,
#: "Evolution of frequency stability analysis software", table III).
STOP_RATIO = {"adev": 4, "mdev": 4, "tdev": 4, "hdev": 4, "totdev": 2}

_REL_TAU_TOL = 1e-9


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
    data_type, _, _ = check_input_kind(data_type, units, nominal_hz)
    x = to_phase(data, tau0, data_type=data_type, units=units, nominal_hz=nominal_hz)
    N = x.size
    m = _factors(taus, kind, N, tau0)
    xd = detrend_line(np.ascontiguousarray(x))
    n = count_terms(kind, N, m)
    dev = _dev_from_sums(kind, term_sums(xd, kind, m), m, n, tau0)
    if alpha is None:
        al = noise_id(xd, m, kind=kind, tau0=tau0)
    else:
        al = _check_alpha(alpha, m.shape, kind)
    if kind == "totdev" and bias_correction:
        a = np.where(al == -1, 1.0 / (3.0 * math.log(2.0)), np.where(al == -2, 0.75, 0.0))
        dev = dev / np.sqrt(1.0 - a * m / (N - 1.0))
    edf = edf_for(kind, al, m, N)
    return Deviation(kind=kind, tau=m * tau0, m=m, dev=dev, n=n, alpha=al, edf=edf, tau0=tau0,
                     n_phase=N)


def stability_table(data, tau0: float, *, kind: str = "adev", level: float = 0.683, **kwargs):
    """The Stable32 table of `deviation` (same arguments) as a pandas DataFrame.

    Columns: ``AF`` (m), ``tau`` (s), ``N`` (number of terms), ``alpha``, ``min_sigma``,
    ``sigma``, ``max_sigma`` (the chi-square interval at ``level``, SP 1065 eq. (45)), ``edf``
    (`Deviation.to_frame`).
    """
    level = check_level(level)
    return deviation(data, tau0, kind=kind, **kwargs).to_frame(level)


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
# Tau grid and normalisation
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
