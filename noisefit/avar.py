"""Empirical Allan variance of rate data: tau grids, compiled kernels, gaps, edf and intervals.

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

Scale: the statistics are scale-covariant, so each channel is computed on a copy scaled by a
power of two (exact: no digit changes) to unit mean square and the AVAR is scaled back. Data
of any magnitude whose AVAR is a normal float64 (about 2.2e-308 .. 1.8e308 units^2 at every
tau) work; outside that range a ValueError says to change units.

Gaps (NaN samples): a NaN marks a missing sample. Only the averaging windows that hold no
missing sample are used: the second difference at ``k`` needs ``y[k .. k + 2m - 1]`` all
present (overlapping; the same at ``k = 0, m, 2m, ...`` non-overlapping), and the AVAR is the
mean over those windows (``AllanVariance.n_terms`` counts them per tau and channel,
``AllanVariance.missing`` counts the NaN samples). Infinities are refused. A named grid stops
before the first tau with fewer than two windows in some channel; an explicit tau with fewer
raises. The gap-free computation is unchanged.

Uncertainty: ``AVAR_hat ~ AVAR chi2_edf / edf`` with the equivalent degrees of freedom of
C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances based on finite
differences", Proc. 35th PTTI (2003), for the power-law noise type ``alpha`` at each tau
(frequency-data convention: S_y(f) ~ f^alpha; 2 white PM (= quantization Q), 1 flicker PM,
0 white FM (= white rate noise N), -1 flicker FM (= bias instability B), -2 random-walk FM
(= rate random walk K)). ``alpha`` is identified per tau from the data by the lag-1
autocorrelation method (W. J. Riley and C. A. Greenhall, "Power law noise identification using
the lag 1 autocorrelation", Proc. 18th EFTF (2004); NIST SP 1065 section 5.6), as Stable32 does.

With gaps, the edf is an approximation (checked by Monte Carlo in tests/test_avar_gaps.py):
the surviving windows fall into clusters of consecutive windows (one per gap-free stretch of
the record); each cluster of ``c`` windows is taken as an independent gap-free estimate with
Greenhall's edf ``e_c`` for the record that gives ``c`` windows (edf 1 for a single window),
and the clusters pool as a count-weighted mean: ``edf = (sum c)^2 / sum(c^2 / e_c)``, capped at
the gap-free edf of the whole span. Second differences farther apart than 2m are independent for
white and random-walk rate noise and white phase noise, so this is exact up to Greenhall's own
approximation there; for flicker noise (long-range correlated) it is optimistic across short
gaps. The lag-1 noise identification uses the groups of m samples with no missing sample
(lag-1 products over pairs of present groups).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numba
import numpy as np
import scipy.stats
from numba import njit, prange

from noisefit.validation import check_bool, check_dt, check_level, check_units

__all__ = [
    "AllanVariance",
    "ConstantChannelError",
    "PhaseDataWarning",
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
_MIN_ID_PAIRS = 10  # with gaps: present lag-1 pairs needed at each difference order
_REL_TAU_TOL = 1e-9  # an explicit tau must be within this relative distance of m * dt
_TINY = np.finfo(np.float64).tiny  # smallest normal float64: below it AVARs lose digits
_HUGE = np.finfo(np.float64).max


class ConstantChannelError(ValueError):
    """A channel whose present samples are all equal (a stuck sensor, a disconnected input,
    a constant fill value): its Allan variance is zero at every tau and no noise model applies.

    ``channels`` holds the indices of every such channel of the call (all are found before
    any AVAR is computed; ``(0,)`` for 1-D data), so that a multi-channel caller can drop them
    and analyse the others: ``allan_variance(np.delete(y, e.channels, axis=1), dt)``.
    """

    def __init__(self, message: str = "", channels=()):
        super().__init__(message)
        self.channels = tuple(int(c) for c in channels)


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
    n_samples : int, number of rate samples the curve was computed from (the span of the
        record, missing samples included).
    dt : float, sample interval in s.
    edf : array shaped like ``avar``, equivalent degrees of freedom (Greenhall & Riley 2003;
        with gaps, pooled over the gap-free stretches: see the module docstring).
    alpha : int array shaped like ``avar``, power-law noise type used for ``edf``
        (2 white PM, 1 flicker PM, 0 white FM = N, -1 flicker FM = B, -2 random-walk FM = K).
    overlapping : bool, overlapping (True) or non-overlapping estimator.
    units : str or None, rate units of the data (e.g. ``"deg/s"``); AVAR is in units squared.
    n_terms : int array shaped like ``avar``, number of second differences (averaging windows
        without a missing sample) averaged at each tau and channel (Stable32's "#" column;
        ``n - 2m + 1`` overlapping, ``n // m - 1`` non-overlapping without gaps). Default: the
        gap-free counts.
    missing : int (1-D curve) or (c,) int array, number of missing (NaN) samples per channel.
    runs : None, or the present stretches behind a gapped curve: for a 1-D curve an (r, 2) int
        array of (start, length) of the runs of samples without NaN; for several channels a
        tuple with one such array (None for a gap-free channel) per channel. None: no gaps
        (or unknown). Used by the gapped covariance (:mod:`noisefit.avar_gaps`).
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
    n_terms: np.ndarray | None = None
    missing: int | np.ndarray = 0
    runs: object = None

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
        n_samples = int(self.n_samples)
        overlapping = bool(self.overlapping)
        if self.n_terms is None:
            full = _n_terms(n_samples, m, overlapping)
            n_terms = np.array(full if avar.ndim == 1 else np.broadcast_to(full[:, None], avar.shape))
        else:
            n_terms = np.array(np.broadcast_to(self.n_terms, avar.shape), dtype=np.int64)
        missing = np.array(np.broadcast_to(self.missing, avar.shape[1:]), dtype=np.int64)
        for name, arr in (("tau", tau), ("m", m), ("avar", avar), ("edf", edf), ("alpha", alpha),
                          ("n_terms", n_terms.astype(np.int64, copy=False)), ("missing", missing)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if avar.ndim == 1:
            object.__setattr__(self, "missing", int(missing))
        object.__setattr__(self, "n_samples", n_samples)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "overlapping", overlapping)

    # --- views -----------------------------------------------------------------------------

    @property
    def adev(self) -> np.ndarray:
        """Allan deviation ``sqrt(avar)`` in ``units``."""
        return np.sqrt(self.avar)

    @property
    def n_channels(self) -> int:
        """Number of channels: 1 for a 1-D curve, ``c`` for ``avar`` of shape (n_tau, c)."""
        return 1 if self.avar.ndim == 1 else self.avar.shape[1]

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
            units=self.units, n_terms=self.n_terms[:, i], missing=int(self.missing[i]),
            runs=None if self.runs is None else self.runs[i],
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
            units=self.units, n_terms=self.n_terms[keep], missing=self.missing, runs=self.runs,
        )

    # --- uncertainty -----------------------------------------------------------------------

    def avar_ci(self, level: float = 0.683) -> tuple[np.ndarray, np.ndarray]:
        """Two-sided chi-square interval of the AVAR at confidence ``level`` (units^2).

        ``lo = avar edf / chi2.ppf((1 + level)/2, edf)``, ``hi = avar edf / chi2.ppf((1 - level)/2, edf)``
        (NIST SP 1065 eq. (45)); ``level=0.683`` is Stable32's default confidence factor.
        """
        level = check_level(level)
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
        dt = check_dt(dt)
        overlapping = check_bool(overlapping, "overlapping")
        units = check_units(units)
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
                   units: str | None = None, data_type: str = "rate",
                   nominal_hz: float | None = None) -> AllanVariance:
    """Empirical Allan variance of rate samples.

    Parameters
    ----------
    y : array (n,) or (n, c)
        Rate samples in ``units`` (mean rate over each sample interval), time along axis 0.
        Real numbers: float64, float32, float16 and integer types are converted to float64;
        complex, boolean, object and other dtypes raise TypeError. NaN marks a missing sample
        (see "Gaps" in the module docstring); infinities raise ValueError. A 2-D array with
        more columns than rows raises ValueError (it is most likely transposed: pass ``y.T``).
        A channel whose present samples are all equal raises `ConstantChannelError` (a
        ValueError) naming every such channel.
    dt : float
        Sample interval in s, positive.
    taus : "octave" | "decade" | "dense" | "all" | array of float
        Averaging times: m = 1, 2, 4, 8, ... ("octave"); 1, 2, 4 per decade as Stable32 and
        allantools ("decade"); about 10 log-spaced distinct m per decade ("dense"); every m
        ("all"); or explicit taus in s, increasing, each a positive multiple of ``dt`` (within
        1e-9 relative). Named grids stop at the longest possible tau (``n >= 2m + 1``
        overlapping, ``n >= 3m`` non-overlapping; with gaps, the last tau before one with fewer
        than two windows in some channel); explicit taus beyond it raise.
    overlapping : bool
        Overlapping estimator (default; NIST SP 1065 eq. (11)) or non-overlapping (eq. (7)).
    alpha : None, int or array
        Power-law noise type per tau for the edf (see module docstring). None identifies it
        from the data by the lag-1 autocorrelation (`noise_alpha`).
    units : str or None
        Rate units of ``y``, carried along for reports. With ``data_type="phase"`` the phase
        unit (s (default), ms, us, ns, ps, fs); with ``"freq"`` the frequency unit ("1"
        (default), ppm, ppb, ppt, or "Hz" with ``nominal_hz``).
    data_type : "rate" | "phase" | "freq"
        "rate" (default): ``y`` is the rate as above. "phase": ``y`` is a clock's time error
        x (n + 1 points at spacing ``dt`` = tau0), converted once to fractional frequency
        ``(x[i+1] - x[i]) / tau0`` (:func:`noisefit.deviations.to_freq`), so the overlapping
        ADEV equals Stable32's and allantools' ``oadev`` on the phase; a NaN phase point
        makes the two frequencies beside it missing. "freq": fractional frequency, treated
        as rate data. Both give ``units="1"`` (fractional frequency). Phase data passed as
        rate are not converted: a time unit in ``units`` then raises, and a curve that rises
        from the first tau (ADEV slope above +0.25 over m = 1..4, the signature of an
        integrated signal such as phase or angle) gives a :class:`PhaseDataWarning`.
    nominal_hz : float or None
        The nominal frequency f0 in Hz for ``data_type="freq"`` with ``units="Hz"``.

    Returns
    -------
    AllanVariance with avar in ``units**2`` of shape (n_tau,) for 1-D ``y``, (n_tau, c) for 2-D,
    ``n_terms`` the windows averaged per tau and channel and ``missing`` the NaN samples.
    """
    dt = check_dt(dt)
    overlapping = check_bool(overlapping, "overlapping")
    units = check_units(units)
    y, units, as_rate = _clock_input(y, dt, data_type, units, nominal_hz)
    s = _prepare(y)
    n, c = s.y2.shape
    m = averaging_factors(taus, n, dt, overlapping=overlapping)
    gaps = {j: _Gaps.of(s.cols[j], 0) for j in range(c) if s.missing[j]}
    if gaps:
        m = _gapped_grid(m, gaps, n, dt, overlapping, explicit=not isinstance(taus, str),
                         one_d=s.one_d)
    out_shape = (m.size,) if s.one_d else (m.size, c)
    alphas = None
    if alpha is not None:
        a = np.asarray(alpha)
        if not s.one_d and a.ndim == 1:
            a = a[:, None]  # one alpha per tau, the same for every channel
        alphas = _check_alpha(a, out_shape)
    avar = np.empty((m.size, c))
    terms = np.empty((m.size, c), dtype=np.int64)
    ident = np.zeros((m.size, c), dtype=np.int64)
    x = np.empty(n + 1)
    cnt = None
    for j in range(c):
        col, jc = s.cols[j], 0
        _, sx = _centered_cumsum(col, jc, s.mean[j], s.scale[j], x)
        if j in gaps:
            if cnt is None:
                cnt = np.empty(n + 1, dtype=np.int32 if n < 2**31 - 1 else np.int64)
            _valid_counts(col, jc, cnt)
            sums, terms[:, j] = _gapped_sums(x, cnt, m, overlapping)
            if alphas is None:
                ident[:, j] = _gapped_identify(x, cnt, m)
        else:
            terms[:, j] = _n_terms(n, m, overlapping)
            sums, idm = _gapfree_sums(x, m, overlapping, identify=alphas is None, sx=sx)
            if alphas is None:
                ident[:, j] = idm
        with np.errstate(divide="ignore", invalid="ignore"):
            scaled = sums / (2.0 * m.astype(np.float64) ** 2 * terms[:, j])
        avar[:, j] = _scale_back(scaled, s.scale[j], j, s.one_d)
    alpha_arr = (ident[:, 0] if s.one_d else ident) if alphas is None else alphas
    a2 = alpha_arr[:, None] if s.one_d else alpha_arr
    edf = np.empty((m.size, c))
    free = [j for j in range(c) if j not in gaps]
    if free:
        edf[:, free] = _edf_array(a2[:, free], m, n, overlapping)
    seen: dict = {}  # channels with the same gaps and alphas (a Monte Carlo batch) share it
    for j, g in gaps.items():
        key = (a2[:, j].tobytes(), g.starts.tobytes(), g.lengths.tobytes())
        if key not in seen:
            seen[key] = _gapped_edf(a2[:, j], m, n, overlapping, g)
        edf[:, j] = seen[key]
    if s.one_d:
        avar, edf, terms = avar[:, 0], edf[:, 0], terms[:, 0]
    if as_rate:
        _warn_if_phase_like(m, avar)
    return AllanVariance(tau=m * dt, m=m, avar=avar, n_samples=n, dt=dt, edf=edf, alpha=alpha_arr,
                         overlapping=overlapping, units=units, n_terms=terms,
                         missing=int(s.missing[0]) if s.one_d else s.missing,
                         runs=_runs_of(gaps, c, s.one_d))


class PhaseDataWarning(UserWarning):
    """The rate data look like an integrated signal (phase, angle): pass data_type="phase"."""


_TIME_UNITS = ("s", "ms", "us", "ns", "ps", "fs")


def _clock_input(y, dt, data_type, units, nominal_hz):
    """(rate samples, units, is rate data) for `allan_variance`'s data_type."""
    if data_type == "rate":
        if nominal_hz is not None:
            raise ValueError("nominal_hz is for data_type='freq' with units='Hz'")
        if units in _TIME_UNITS:
            raise ValueError(f"units={units!r} is a time unit, not a rate unit: for a clock's "
                             "time error (phase) pass data_type='phase' (and units= its unit)")
        return y, units, True
    if data_type not in ("phase", "freq"):
        raise ValueError(f"data_type = {data_type!r}; use 'rate' (default), 'phase' (time error "
                         "in s) or 'freq' (fractional frequency)")
    from noisefit.deviations import to_freq

    return to_freq(y, dt, data_type=data_type, units=units, nominal_hz=nominal_hz), "1", False


_PHASE_SLOPE = 0.25


def _warn_if_phase_like(m, avar) -> None:
    """PhaseDataWarning when the ADEV rises from m = 1 to m = 4 with slope > +0.25 in every
    channel: rate data of a sensor are white noise or quantization there (slope -1/2 or -1);
    phase or angle passed as rate is a random walk or smoother (+1/2 or more)."""
    import warnings

    idx = np.flatnonzero(np.isin(m, (1, 4)))
    if idx.size != 2:
        return
    a = np.atleast_2d(np.asarray(avar).T).T[idx]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = 0.5 * np.log(a[1] / a[0]) / math.log(4.0)
    if np.all(np.isfinite(slope)) and np.all(slope > _PHASE_SLOPE):
        warnings.warn(f"the Allan deviation rises from the first tau (slope {float(np.min(slope)):+.2f} "
                      "over m = 1..4): rate data of a sensor fall there. If these are a clock's "
                      "time error (phase) or an integrated angle, pass data_type='phase'; if the "
                      "rate really is a random walk, ignore this warning", PhaseDataWarning,
                      stacklevel=3)


def grid_factors(name: str, m_max: int) -> np.ndarray:
    """Averaging factors m <= `m_max` (int64, increasing) of the named tau grid: "octave"
    (powers of 2), "decade" (1, 2, 4 per decade), "dense" (10 per decade), "all" (every m).
    Shared by the Allan variance and the clock deviations."""
    if name == "octave":
        m = 2 ** np.arange(int(math.log2(m_max)) + 1, dtype=np.int64)
    elif name == "decade":
        dec = 10 ** np.arange(int(math.log10(m_max)) + 1, dtype=np.int64)
        m = (dec[:, None] * np.array([1, 2, 4], dtype=np.int64)).ravel()
    elif name == "dense":
        k = np.arange(int(10 * math.log10(m_max)) + 2)
        m = np.unique(np.round(10.0 ** (k / 10)).astype(np.int64))
    elif name == "all":
        m = np.arange(1, m_max + 1, dtype=np.int64)
    else:
        raise ValueError(f"taus = {name!r} is not a grid name; use one of {TAU_GRIDS} or an "
                         "array of taus in s")
    return m[m <= m_max]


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
        return grid_factors(taus, m_max)
    return _explicit_factors(taus, n_samples, dt, overlapping)


def noise_alpha(y, m) -> np.ndarray:
    """Power-law noise type (frequency-data alpha, integer in -2..2) of rate data at each m.

    Lag-1 autocorrelation method (Riley & Greenhall 2004; NIST SP 1065 sec. 5.6): average ``y``
    over non-overlapping groups of m, remove a linear trend, then difference until the lag-1
    autocorrelation r1 gives ``delta = r1 / (1 + r1) < 0.25`` (at most twice, as for AVAR);
    ``alpha = -round(2 delta) - 2 d``. Where fewer than 30 averaged points remain, the alpha of
    the longest identifiable tau is used (0, white FM, if none is). With NaN samples, only the
    groups without a missing sample count, and r1 is taken over pairs of present groups.
    """
    s = _prepare(y)
    m = np.atleast_1d(np.asarray(m, dtype=np.int64))
    if s.y2.shape[1] != 1:
        raise ValueError("noise_alpha: y must be 1-D (one channel); loop over channels")
    n = s.y2.shape[0]
    x = np.empty(n + 1)
    _, sx = _centered_cumsum(s.cols[0], 0, s.mean[0], s.scale[0], x)
    if s.missing[0]:
        cnt = np.empty(n + 1, dtype=np.int64)
        _valid_counts(s.cols[0], 0, cnt)
        return _gapped_identify(x, cnt, m)
    return _identify(x, m, _id_factors(n, m), sx)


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


# --------------------------------------------------------------------------------------------
# Input, scale, gaps
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Series:
    y2: np.ndarray  # (n, c) float64, C-contiguous (a view of float64 input)
    cols: tuple  # channel j as a contiguous (n, 1) array (a view of y2 for one channel)
    one_d: bool
    scale: np.ndarray  # (c,) power of two p: the channel is computed as y * p (exact)
    mean: np.ndarray  # (c,) mean of the present samples of y * p
    missing: np.ndarray  # (c,) number of NaN samples


_MS_LO, _MS_HI = 1e-200, 1e200  # mean squares in this range need no rescaling pass


def _prepare(y) -> _Series:
    """Check y, find NaN/inf, constant channels and each channel's power-of-two scale."""
    arr = np.asarray(y)
    if arr.dtype.kind not in "iuf":
        hint = {"c": " (complex: pass the real part explicitly, y.real)",
                "b": " (a boolean mask?)",
                "O": " (object: mixed or missing cells? convert with np.asarray(y, dtype=float), "
                     "NaN for a missing sample)",
                "M": " (timestamps are not rate samples)",
                "m": " (time differences are not rate samples)"}.get(arr.dtype.kind, "")
        raise TypeError(f"y must hold real numbers (float or int), not dtype {arr.dtype}{hint}; "
                        "pass the rate samples as a float array")
    if arr.ndim not in (1, 2):
        raise ValueError(f"y has shape {arr.shape}; it must be (n,) or (n, channels) with time along "
                         "axis 0 (use y.reshape(n, -1) or one channel at a time)")
    if arr.shape[0] == 0 or (arr.ndim == 2 and arr.shape[1] == 0):
        raise ValueError(f"y is empty (shape {arr.shape}); pass at least 3 rate samples")
    # a few rows of many columns is a transposed record (a Monte Carlo ensemble of many short
    # channels, e.g. (1024, 2000), is not)
    if arr.ndim == 2 and arr.shape[1] > arr.shape[0] and arr.shape[0] <= 64:
        raise ValueError(f"y has shape {arr.shape}: {arr.shape[0]} samples of {arr.shape[1]} "
                         f"channels? Time runs along axis 0; for {arr.shape[1]} samples of "
                         f"{arr.shape[0]} channels pass y.T")
    if arr.shape[0] < 3:
        raise ValueError(f"y has {arr.shape[0]} samples; the Allan variance needs at least 3 "
                         "(two second differences at tau = dt)")
    y2 = np.ascontiguousarray(arr.reshape(arr.shape[0], -1), dtype=np.float64)
    n, c = y2.shape
    one_d = arr.ndim == 1
    if c > 1:  # channel-major copy (one pass): every kernel then streams contiguous memory
        yt = np.ascontiguousarray(y2.T)
        cols = tuple(yt[j].reshape(n, 1) for j in range(c))
    else:
        cols = (y2,)
    total = np.empty(c)
    sq = np.empty(c)
    for j in range(c):
        t, q = _column_sums(cols[j])
        total[j], sq[j] = t[0], q[0]
    scale = np.ones(c)
    mean = np.zeros(c)
    missing = np.zeros(c, dtype=np.int64)
    for j in range(c):
        ms = sq[j] / n
        if math.isfinite(total[j]) and _MS_LO < ms < _MS_HI:
            p = 2.0 ** -round(0.5 * math.log2(ms))
            scale[j] = p
            mean[j] = total[j] * p / n
            continue
        nnan, ninf, first_inf, amax = _robust_stats(cols[j], 0)
        if ninf:
            where = f"index {first_inf}" if one_d else f"row {first_inf}, channel {j}"
            raise ValueError(f"y has {ninf} infinite sample(s), the first at {where}; remove them "
                             "or replace them by NaN to mark missing samples")
        missing[j] = nnan
        if amax > 0:
            scale[j] = 2.0 ** -math.frexp(amax)[1]
        s, _ = _scaled_sums(cols[j], 0, scale[j])
        mean[j] = s / (n - nnan) if nnan < n else 0.0
    _check_channels(cols, missing, one_d)
    return _Series(y2=y2, cols=cols, one_d=one_d, scale=scale, mean=mean, missing=missing)


def _check_channels(cols, missing, one_d):
    c = len(cols)
    n = cols[0].shape[0]
    empty = [j for j in range(c) if missing[j] == n]
    if empty:
        who = "y is" if one_d else f"channel(s) {empty} are"
        raise ValueError(f"{who} all NaN: no sample is present")
    const = [j for j in range(c) if _is_constant(cols[j], 0)]
    if const:
        values = ", ".join(f"{_first_present(cols[j], 0)!r}" for j in const[:3])
        if one_d:
            msg = (f"y is constant (every present sample equals {values}): a stuck sensor or a "
                   "fill value? Its Allan variance is zero at every tau")
        else:
            which = "channel " + str(const[0]) if len(const) == 1 else f"channels {const}"
            msg = (f"{which} {'is' if len(const) == 1 else 'are'} constant (every present sample "
                   f"equals {values}: stuck sensor?); its Allan variance is zero at every tau. "
                   f"Analyse the others with np.delete(y, {const}, axis=1)")
        raise ConstantChannelError(msg, const)


def _first_present(y2, j) -> float:
    col = y2[:, j]
    i = int(np.argmax(~np.isnan(col)))
    return float(col[i])


def _scale_back(scaled: np.ndarray, p: float, j: int, one_d: bool) -> np.ndarray:
    """AVAR of y from the AVAR of y * p (p a power of two: exact unless it leaves float64)."""
    e = -math.frexp(p)[1] + 1  # p = 2**-e
    with np.errstate(over="ignore", under="ignore"):
        out = np.ldexp(scaled, 2 * e)
    bad = (scaled > 0) & ~((out >= _TINY) & (out <= _HUGE))
    if bad.any():
        adev = math.sqrt(float(scaled[bad][0])) * 2.0 ** e
        who = "y" if one_d else f"channel {j} of y"
        raise ValueError(f"the Allan variance of {who} leaves the float64 range (ADEV about "
                         f"{adev:.3g} units; AVAR must lie in {_TINY:.3g} .. {_HUGE:.3g} "
                         "units^2 at every tau): express y in other units (multiply it by a "
                         "power of ten and pass units= accordingly)")
    return out


@dataclass(frozen=True)
class _Gaps:
    """The present stretches of one channel: start index and length of each run of samples
    without NaN."""

    starts: np.ndarray
    lengths: np.ndarray

    @classmethod
    def of(cls, y2, j) -> _Gaps:
        ok = ~np.isnan(y2[:, j])
        edges = np.diff(np.concatenate(([0], ok.view(np.int8), [0])))
        starts = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1)
        return cls(starts=starts.astype(np.int64), lengths=(ends - starts).astype(np.int64))

    def clusters(self, m: int, overlapping: bool) -> np.ndarray:
        """Sizes of the clusters of consecutive windows without a missing sample at factor m
        (one per present stretch that holds a window)."""
        if overlapping:
            c = self.lengths - 2 * m + 1
        else:
            ends = self.starts + self.lengths
            c = ends // m - 2 - (self.starts + m - 1) // m + 1
        return c[c > 0]

    def counts(self, m: np.ndarray, overlapping: bool) -> np.ndarray:
        return np.array([int(self.clusters(int(k), overlapping).sum()) for k in m], dtype=np.int64)


def _gapped_grid(m, gaps, n, dt, overlapping, *, explicit, one_d):
    """The factors m that every gapped channel supports (>= 2 windows): a named grid stops
    before the first one that fails; an explicit tau that fails raises."""
    ok = np.ones(m.size, dtype=bool)
    first_bad = {}
    for j, g in gaps.items():
        cnt = g.counts(m, overlapping)
        bad = cnt < 2
        if bad.any():
            first_bad[j] = (int(np.argmax(bad)), cnt)
        ok &= ~bad
    if ok.all():
        return m
    i = min(i for i, _ in first_bad.values())
    j = next(j for j, (k, _) in first_bad.items() if k == i)
    cnt = first_bad[j][1]
    who = "y" if one_d else f"channel {j}"
    top = min(_longest_factor(g, _max_factor(n, overlapping), overlapping) for g in gaps.values())
    longest = (f"the longest tau with two is {float(top * dt)!r} s (m = {top})" if top
               else "no tau has two: the record has too many gaps")
    msg = (f"tau = {float(m[i] * dt)!r} s (m = {m[i]}) has {cnt[i]} averaging window(s) without "
           f"a missing sample in {who} (at least 2 are needed; {longest})")
    if explicit or not ok[0]:
        raise ValueError(("taus: " if explicit else "") + msg)
    return m[: int(np.argmin(ok))]


def _longest_factor(g: _Gaps, m_max: int, overlapping: bool) -> int:
    """Largest m with at least two windows (bisection: the count falls with m; exactly so for
    the overlapping estimator), 0 if none."""
    def enough(k):
        return g.clusters(k, overlapping).sum() >= 2
    if m_max < 1 or not enough(1):
        return 0
    lo, hi = 1, m_max + 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if enough(mid) else (lo, mid)
    return lo


def _as_float_array(values, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers (float or int), not dtype {arr.dtype}; "
                        f"convert it with np.asarray({name}, dtype=float)")
    return arr.astype(np.float64, copy=False)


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
# Greenhall & Riley (2003) edf, compiled (taus="all" and gapped records need thousands)
# --------------------------------------------------------------------------------------------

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


def _edf_lookup(keys: np.ndarray, overlapping: bool) -> dict:
    """Greenhall edf for each distinct (alpha, m, n) row of ``keys``."""
    if keys.size == 0:
        return {}
    uniq = np.unique(keys.astype(np.int64), axis=0)
    vals = _greenhall_many(uniq[:, 0].copy(), uniq[:, 1].copy(), uniq[:, 2].copy(), overlapping)
    return {tuple(int(v) for v in k): float(e) for k, e in zip(uniq, vals)}


def _edf_array(alpha: np.ndarray, m: np.ndarray, n: int, overlapping: bool) -> np.ndarray:
    """Greenhall edf for alpha shaped (n_tau,) or (n_tau, c), gap-free records of n samples."""
    alpha = np.asarray(alpha, dtype=np.int64)
    mm = np.broadcast_to(m.reshape((-1,) + (1,) * (alpha.ndim - 1)), alpha.shape)
    keys = np.stack([alpha.ravel(), mm.ravel(), np.full(alpha.size, n)], axis=1)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    vals = _greenhall_many(uniq[:, 0].copy(), uniq[:, 1].copy(), uniq[:, 2].copy(), overlapping)
    return vals[inv.ravel()].reshape(alpha.shape)


def _gapped_edf(alpha: np.ndarray, m: np.ndarray, n: int, overlapping: bool, g: _Gaps) -> np.ndarray:
    """Pooled edf over the clusters of consecutive windows (module docstring), capped at the
    gap-free edf of the span."""
    clusters = [g.clusters(int(k), overlapping) for k in m]
    rows = []
    for a, k, cl in zip(alpha, m, clusters):
        big = cl[cl >= 2]
        n_eff = big + 2 * k - 1 if overlapping else (big + 1) * k
        rows.append(np.stack([np.full(big.size, a), np.full(big.size, k), n_eff], axis=1))
        rows.append(np.array([[a, k, n]]))
    table = _edf_lookup(np.concatenate(rows), overlapping)
    out = np.empty(m.size)
    for i, (a, k, cl) in enumerate(zip(alpha, m, clusters)):
        a, k = int(a), int(k)
        e = np.ones(cl.size)
        for t, c in enumerate(cl):
            if c >= 2:
                e[t] = table[(a, k, int(c + 2 * k - 1 if overlapping else (c + 1) * k))]
        c = cl.astype(np.float64)
        pooled = c.sum() ** 2 / np.sum(c * c / e)
        out[i] = min(pooled, table[(a, k, n)])
    return out


# --------------------------------------------------------------------------------------------
# Compiled kernels (numba). x is the centered cumulative sum of y * p (p the channel's power of
# two scale; no dt): the overlapping sum over (x[k+2m] - 2x[k+m] + x[k])^2 divided by 2 m^2
# terms is the AVAR of y * p. fastmath only allows reassociation, which lets the reductions
# vectorize; every operation stays IEEE float64. NaN (a missing sample) enters x as 0, and a
# window is used only where the count of present samples over it is full.
# --------------------------------------------------------------------------------------------

_FM = {"reassoc"}
_BLOCK = 4096  # terms per block of the overlapping sweep: x[k .. k + 2m] stays in cache for small m
_FUSED_MAX_TAUS = 128  # more taus than this (taus="all"): one streaming pass per tau instead


@njit(parallel=True, fastmath=_FM, cache=True)
def _column_sums(y):  # pragma: no cover - compiled
    """Sum and sum of squares of each column (NaN/inf propagate: the caller then looks closer)."""
    n, c = y.shape
    out = np.zeros(c)
    sq = np.zeros(c)
    for j in range(c):
        s = 0.0
        q = 0.0
        for i in prange(n):
            v = y[i, j]
            s += v
            q += v * v
        out[j] = s
        sq[j] = q
    return out, sq


@njit(cache=True)
def _robust_stats(y, col):  # pragma: no cover - compiled
    """(NaN count, inf count, index of the first inf, max |finite value|) of one column."""
    nnan = 0
    ninf = 0
    first = -1
    amax = 0.0
    for i in range(y.shape[0]):
        v = y[i, col]
        if v != v:
            nnan += 1
        elif math.isinf(v):
            ninf += 1
            if first < 0:
                first = i
        elif abs(v) > amax:
            amax = abs(v)
    return nnan, ninf, first, amax


@njit(parallel=True, fastmath=_FM, cache=True)
def _scaled_sums(y, col, p):  # pragma: no cover - compiled
    """Sum and sum of squares of the present (non-NaN) values of y[:, col] * p."""
    s = 0.0
    q = 0.0
    for i in prange(y.shape[0]):
        v = y[i, col]
        v = 0.0 if v != v else v * p
        s += v
        q += v * v
    return s, q


@njit(cache=True)
def _is_constant(y, col):  # pragma: no cover - compiled
    """True if every present sample of the column is equal (exits at the first change)."""
    n = y.shape[0]
    i = 0
    while i < n and y[i, col] != y[i, col]:
        i += 1
    if i == n:
        return False
    v0 = y[i, col]
    for k in range(i + 1, n):
        v = y[k, col]
        if v == v and v != v0:
            return False
    return True


@njit(parallel=True, cache=True)
def _centered_cumsum(y, col, mean, p, x):  # pragma: no cover - compiled
    """x[0] = 0, x[k+1] = sum_{i<=k} (y[i, col] p - mean) (NaN samples count 0), in two
    parallel passes over blocks. Returns (sum of squares of the centered values,
    sum_{k=1}^{n-1} x[k]) (the latter gives the record's linear trend for the noise id).

    The block offsets are sums of the centered values, so a large offset in y (1 g, 10 MHz)
    does not put rounding jumps of order eps * offset * block at the block boundaries.
    """
    n = y.shape[0]
    nblk = max(1, min(n // 65536, 64))
    blk = (n + nblk - 1) // nblk
    sums = np.zeros(nblk)
    sqs = np.zeros(nblk)
    for b in prange(nblk):
        s = 0.0
        q = 0.0
        for i in range(b * blk, min(n, (b + 1) * blk)):
            v = y[i, col]
            v = 0.0 if v != v else v * p - mean
            s += v
            q += v * v
        sums[b] = s
        sqs[b] = q
    offs = np.zeros(nblk)
    for b in range(1, nblk):
        offs[b] = offs[b - 1] + sums[b - 1]
    xs = np.zeros(nblk)
    x[0] = 0.0
    for b in prange(nblk):
        acc = offs[b]
        t = 0.0
        for i in range(b * blk, min(n, (b + 1) * blk)):
            v = y[i, col]
            v = 0.0 if v != v else v * p - mean
            acc += v
            x[i + 1] = acc
            t += acc
        xs[b] = t
    return sqs.sum(), xs.sum() - x[n]


@njit(parallel=True, cache=True)
def _valid_counts(y, col, cnt):  # pragma: no cover - compiled
    """cnt[k] = number of present (non-NaN) samples among y[:k, col]."""
    n = y.shape[0]
    nblk = max(1, min(n // 65536, 64))
    blk = (n + nblk - 1) // nblk
    sums = np.zeros(nblk, dtype=np.int64)
    for b in prange(nblk):
        s = 0
        for i in range(b * blk, min(n, (b + 1) * blk)):
            s += y[i, col] == y[i, col]
        sums[b] = s
    offs = np.zeros(nblk, dtype=np.int64)
    for b in range(1, nblk):
        offs[b] = offs[b - 1] + sums[b - 1]
    cnt[0] = 0
    for b in prange(nblk):
        acc = offs[b]
        for i in range(b * blk, min(n, (b + 1) * blk)):
            acc += y[i, col] == y[i, col]
            cnt[i + 1] = acc


@njit(fastmath=_FM, cache=True)
def _sq_block(x, m, lo, hi):  # pragma: no cover - compiled
    """sum_{k=lo}^{hi-1} (x[k+2m] - 2x[k+m] + x[k])^2."""
    # slices start the loop at 0, so the indices are provably non-negative and the loop
    # vectorizes (indexing x[k + m] with k from lo does not)
    x0 = x[lo:hi]
    x1 = x[lo + m:hi + m]
    x2 = x[lo + 2 * m:hi + 2 * m]
    s = 0.0
    for k in range(hi - lo):
        v = x2[k] - 2.0 * x1[k] + x0[k]
        s += v * v
    return s


@njit(fastmath=_FM, cache=True)
def _moments(xs, j0, T, al, be):  # pragma: no cover - compiled
    """Raw moments of the group sums for the lag-1 noise id, j = j0 .. j0 + T - 1.

    ``xs[t] = x[(j0 + t) m]`` (contiguous for m = 1, so that case vectorizes); the group sum
    w_j = x[(j+1) m] - x[j m] less the record's linear trend (al + be j) is w'_j. Returns
    sum w'_j, sum j w'_j and sum w'_j w'_{j+l} for l = 0..3."""
    a0 = 0.0
    a1 = 0.0
    p0 = 0.0
    p1 = 0.0
    p2 = 0.0
    p3 = 0.0
    for t in range(T):
        jf = float(j0 + t)
        c = al + be * jf
        w0 = xs[t + 1] - xs[t] - c
        w1 = xs[t + 2] - xs[t + 1] - (c + be)
        w2 = xs[t + 3] - xs[t + 2] - (c + 2.0 * be)
        w3 = xs[t + 4] - xs[t + 3] - (c + 3.0 * be)
        a0 += w0
        a1 += jf * w0
        p0 += w0 * w0
        p1 += w0 * w1
        p2 += w0 * w2
        p3 += w0 * w3
    return a0, a1, p0, p1, p2, p3


@njit(cache=True)
def _moments_range(x, m, j0, j1, al, be):  # pragma: no cover - compiled
    """`_moments` for j0 <= j < j1 (j1 <= K - 3: w'_{j+3} exists)."""
    T = j1 - j0
    if T <= 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if m == 1:
        return _moments(x[j0:j0 + T + 4], j0, T, al, be)
    return _moments(x[j0 * m:(j0 + T + 3) * m + 1:m], j0, T, al, be)


@njit(parallel=True, fastmath=_FM, cache=True)
def _overlapping_fused(x, ms, idk, alm, bem):  # pragma: no cover - compiled
    """One blocked sweep for every m in ms: the overlapping sums of squared second differences
    and, where idk[i] = K > 0, the noise-id moments of the K group sums (j <= K - 4; the last
    three are edge terms done in `_deltas`). Partials per block, added in block order, so the
    result does not depend on the number of threads."""
    N = x.shape[0]
    nm = ms.shape[0]
    nterm = N - 2 * ms[0]
    nblk = (nterm + _BLOCK - 1) // _BLOCK
    part = np.zeros((nblk, nm))
    mom = np.zeros((nblk, nm, 6))
    for b in prange(nblk):
        lo = b * _BLOCK
        for i in range(nm):
            m = ms[i]
            hi = min(lo + _BLOCK, N - 2 * m)
            if hi > lo:
                part[b, i] = _sq_block(x, m, lo, hi)
            K = idk[i]
            if K > 0:
                j0 = (lo + m - 1) // m
                j1 = min((lo + _BLOCK + m - 1) // m, K - 3)
                if j1 > j0:
                    r = _moments_range(x, m, j0, j1, alm[i], bem[i])
                    for q in range(6):
                        mom[b, i, q] = r[q]
    out = np.zeros(nm)
    tot = np.zeros((nm, 6))
    for b in range(nblk):
        for i in range(nm):
            out[i] += part[b, i]
            for q in range(6):
                tot[i, q] += mom[b, i, q]
    return out, tot


@njit(parallel=True, cache=True)
def _overlapping_binned(x, ms, bins, nbins):  # pragma: no cover - compiled
    """Overlapping sums, one streaming pass per m (for many taus); bins[i] is the worker of
    tau i (balanced by `_balance`). Partials per block of _BLOCK terms as in the fused sweep."""
    N = x.shape[0]
    out = np.zeros(ms.shape[0])
    for w in prange(nbins):
        for i in range(ms.shape[0]):
            if bins[i] != w:
                continue
            m = ms[i]
            nt = N - 2 * m
            s = 0.0
            for lo in range(0, nt, _BLOCK):
                s += _sq_block(x, m, lo, min(lo + _BLOCK, nt))
            out[i] = s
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


@njit(parallel=True, cache=True)
def _moments_binned(x, ms, idk, alm, bem, bins, nbins):  # pragma: no cover - compiled
    """The noise-id moments of `_overlapping_fused`, one strided pass per m."""
    tot = np.zeros((ms.shape[0], 6))
    for w in prange(nbins):
        for i in range(ms.shape[0]):
            if bins[i] != w or idk[i] == 0:
                continue
            r = _moments_range(x, ms[i], 0, idk[i] - 3, alm[i], bem[i])
            for q in range(6):
                tot[i, q] = r[q]
    return tot


@njit(fastmath=_FM, cache=True)
def _gapped_block(x, cnt, m, lo, hi, step):  # pragma: no cover - compiled
    """Sum of squared second differences and count over the windows k = lo, lo + step, ... < hi
    whose 2m samples are all present."""
    s = 0.0
    c = 0
    two = 2 * m
    for k in range(lo, hi, step):
        ok = (cnt[k + two] - cnt[k]) == two
        v = x[k + two] - 2.0 * x[k + m] + x[k]
        s += v * v * ok
        c += ok
    return s, c


@njit(parallel=True, cache=True)
def _gapped_binned(x, cnt, ms, overlapping, bins, nbins):  # pragma: no cover - compiled
    N = x.shape[0]
    out = np.zeros(ms.shape[0])
    terms = np.zeros(ms.shape[0], dtype=np.int64)
    for w in prange(nbins):
        for i in range(ms.shape[0]):
            if bins[i] != w:
                continue
            m = ms[i]
            if overlapping:
                nt = N - 2 * m
                step = 1
            else:
                nt = ((N - 1) // m - 1) * m
                step = m
            s = 0.0
            c = 0
            for lo in range(0, nt, _BLOCK * step):
                ps, pc = _gapped_block(x, cnt, m, lo, min(lo + _BLOCK * step, nt), step)
                s += ps
                c += pc
            out[i] = s
            terms[i] = c
    return out, terms


@njit(inline="always", cache=True)
def _resid(x, m, i, A, B):  # pragma: no cover - compiled
    """r_i = w_i - (A + B i): the detrended group sum i."""
    return x[(i + 1) * m] - x[i * m] - (A + B * i)


@njit(cache=True)
def _range_sum(x, m, A, B, K, total, lo, hi):  # pragma: no cover - compiled
    """sum_{i=lo}^{hi} r_i from the full sum by removing the few edge terms."""
    s = total
    for i in range(0, lo):
        s -= _resid(x, m, i, A, B)
    for i in range(hi + 1, K):
        s -= _resid(x, m, i, A, B)
    return s


@njit(cache=True)
def _range_lag_sum(x, m, A, B, K, lag, u, v, p, q):  # pragma: no cover - compiled
    """sum_{j=p}^{q} r_{j+u} r_{j+v} from lag[|u - v|] by removing the few edge products."""
    l = abs(v - u)
    lo = min(u, v)
    s = lag[l]
    for i in range(0, p + lo):
        s -= _resid(x, m, i, A, B) * _resid(x, m, i + l, A, B)
    for i in range(q + lo + 1, K - l):
        s -= _resid(x, m, i, A, B) * _resid(x, m, i + l, A, B)
    return s


@njit(cache=True)
def _deltas(x, m, K, al, be, mom):  # pragma: no cover - compiled
    """delta_d = r1 / (1 + r1) for d = 0, 1, 2 differences of the detrended m-group sums.

    The group sums w_j = x[(j+1)m] - x[jm] (j < K; m times the group means, and r1 is
    scale-free) less the record's linear trend (al + be j: removed first so that a strong ramp
    costs no digits) are w'_j; ``mom`` holds their raw moments for j <= K - 4 (`_moments`).
    The least-squares line a + b j of w' is removed algebraically (residuals r_j), the result
    differenced d times (g_j = sum_u c_u r_{j+u}, c = (1), (-1, 1), (1, -2, 1)), and r1 is the
    lag-1 autocorrelation of g about its mean (Riley & Greenhall 2004, eq. (2), as
    allantools.autocorr_noise_id). Where g is identically zero (a pure ramp) delta is 0.
    """
    a0 = mom[0]
    a1 = mom[1]
    P = np.empty(4)
    for q in range(4):
        P[q] = mom[2 + q]
    for j in range(K - 3, K):  # the last three, without a full window
        wj = _resid(x, m, j, al, be)
        a0 += wj
        a1 += j * wj
        P[0] += wj * wj
        if j + 1 < K:
            P[1] += wj * _resid(x, m, j + 1, al, be)
        if j + 2 < K:
            P[2] += wj * _resid(x, m, j + 2, al, be)
    kf = float(K)
    sj = kf * (kf - 1.0) / 2.0
    sjj = (kf - 1.0) * kf * (2.0 * kf - 1.0) / 6.0
    b = (a1 - sj / kf * a0) / (sjj - sj * sj / kf)
    a = (a0 - b * sj) / kf
    rs = a0 - kf * a - b * sj
    lag = np.empty(4)
    for l in range(4):
        t0 = 0.0
        t1 = 0.0
        for j in range(K - l, K):
            wj = _resid(x, m, j, al, be)
            t0 += wj
            t1 += j * wj
        h0 = 0.0
        h1 = 0.0
        for j in range(l):
            wj = _resid(x, m, j, al, be)
            h0 += wj
            h1 += j * wj
        L = kf - l
        poly = (L * a * (a + b * l) + b * (2.0 * a + b * l) * L * (L - 1.0) / 2.0
                + b * b * (L - 1.0) * L * (2.0 * L - 1.0) / 6.0)
        lag[l] = (P[l] - (a + b * l) * (a0 - t0) - b * (a1 - t1)
                  - (a - b * l) * (a0 - h0) - b * (a1 - h1) + poly)
    A = al + a
    B = be + b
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
            gsum += c[u] * _range_sum(x, m, A, B, K, rs, u, L - 1 + u)
            for v in range(d + 1):
                g0sq += c[u] * c[v] * _range_lag_sum(x, m, A, B, K, lag, u, v, 0, L - 1)
                g01 += c[u] * c[v] * _range_lag_sum(x, m, A, B, K, lag, u, v + 1, 0, L - 2)
        g_first = 0.0
        g_last = 0.0
        for u in range(d + 1):
            g_first += c[u] * _resid(x, m, u, A, B)
            g_last += c[u] * _resid(x, m, L - 1 + u, A, B)
        mu = gsum / L
        c0 = g0sq - L * mu * mu
        c1 = g01 - mu * ((gsum - g_last) + (gsum - g_first)) + (L - 1) * mu * mu
        den = c0 + c1
        out[d] = c1 / den if den > 0.0 and math.isfinite(den) else 0.0
    return out


@njit(cache=True)
def _deltas_all(x, ms, idk, alm, bem, mom):  # pragma: no cover - compiled
    out = np.zeros((ms.shape[0], 3))
    for i in range(ms.shape[0]):
        if idk[i] > 0:
            out[i] = _deltas(x, ms[i], idk[i], alm[i], bem[i], mom[i])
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


def _bins(work: np.ndarray) -> tuple[np.ndarray, int]:
    nb = numba.get_num_threads()
    work = np.asarray(work, dtype=np.float64)
    if work.size <= 256:
        return _balance(work, nb), nb
    # many jobs (taus="all"): longest first, dealt out in a snake 0 1 .. nb-1 nb-1 .. 0 0 1 ..
    order = np.argsort(-work, kind="stable")
    lap = np.arange(work.size) % (2 * nb)
    bins = np.empty(work.size, dtype=np.int64)
    bins[order] = np.where(lap < nb, lap, 2 * nb - 1 - lap)
    return bins, nb


def _id_factors(n: int, m: np.ndarray) -> np.ndarray:
    """K = n // m groups where the lag-1 id has at least 30 of them, else 0."""
    k = n // np.asarray(m, dtype=np.int64)
    return np.where(k >= _MIN_ID_POINTS, k, 0).astype(np.int64)


def _trend(n: int, m: np.ndarray, sx: float, xn: float) -> tuple[np.ndarray, np.ndarray]:
    """The record's least-squares rate trend beta (k - c) (c = (n-1)/2; from the cumulative sum:
    sum_k k y_k = (n - 1) x_n - sum_{k=1}^{n-1} x_k) as a line al + be j of the m-group sums."""
    c = 0.5 * (n - 1)
    skd = (n - 1) * xn - sx - c * xn  # sum_k (k - c) y_k
    beta = skd / (n * (n * n - 1.0) / 12.0) if n > 1 else 0.0
    mf = np.asarray(m, dtype=np.float64)
    return beta * mf * (0.5 * (mf - 1.0) - c), beta * mf * mf


def _alpha_from_deltas(deltas: np.ndarray, known: np.ndarray) -> np.ndarray:
    out = np.zeros(deltas.shape[0], dtype=np.int64)
    # d = the first difference order with delta < 0.25 (at most 2)
    d = np.where(deltas[:, 0] < 0.25, 0, np.where(deltas[:, 1] < 0.25, 1, 2))
    row = deltas[np.arange(deltas.shape[0]), d]
    ident = np.clip(-np.round(2 * row) - 2 * d, -2, 2).astype(np.int64)
    idx = np.flatnonzero(known)
    out[idx] = ident[idx]
    if idx.size and not known.all():
        # nearest identified tau: the longest one below, else the shortest above (0 if none)
        miss = np.flatnonzero(~known)
        below = np.searchsorted(idx, miss) - 1
        out[miss] = out[idx[np.maximum(below, 0)]]
    return out


def _identify(x: np.ndarray, m: np.ndarray, idk: np.ndarray, sx: float, mom=None) -> np.ndarray:
    """Lag-1 noise id of a gap-free channel from its cumulative sum (moments computed here
    unless the fused sweep gave them)."""
    n = x.shape[0] - 1
    alm, bem = _trend(n, m, sx, float(x[n]))
    if mom is None:
        bins, nb = _bins(np.where(idk > 0, idk * np.where(m == 1, 1.0, 2.0), 0.0))
        mom = _moments_binned(x, m, idk, alm, bem, bins, nb)
    deltas = _deltas_all(x, m, idk, alm, bem, mom)
    return _alpha_from_deltas(deltas, idk > 0)


def _gapfree_sums(x, m, overlapping, *, identify, sx):
    """Sums of squared second differences for every m, and the identified alpha (or None)."""
    n = x.shape[0] - 1
    idk = _id_factors(n, m) if identify else np.zeros(m.size, dtype=np.int64)
    if overlapping and m.size <= _FUSED_MAX_TAUS:
        alm, bem = _trend(n, m, sx, float(x[n]))
        sums, mom = _overlapping_fused(x, m, idk, alm, bem)
        return sums, (_identify(x, m, idk, sx, mom) if identify else None)
    if overlapping:
        bins, nb = _bins((n - 2 * m + 1).astype(np.float64))
        sums = _overlapping_binned(x, m, bins, nb)
    else:
        sums = _nonoverlapping_sums(x, m)
    return sums, (_identify(x, m, idk, sx) if identify else None)


def _gapped_sums(x, cnt, m, overlapping):
    n = x.shape[0] - 1
    work = (n - 2 * m + 1) if overlapping else n // m
    bins, nb = _bins(work.astype(np.float64))
    return _gapped_binned(x, cnt, m, overlapping, bins, nb)


def _gapped_identify(x: np.ndarray, cnt: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Lag-1 noise id over the m-groups without a missing sample (numpy, per m): the line is
    fitted to the present groups, a difference is present where all its groups are, and
    r1 = c1 / c0 * (L - 1) / (number of present pairs), L the number of present points (the
    gap-free formula when nothing is missing)."""
    n = x.shape[0] - 1
    deltas = np.zeros((m.size, 3))
    known = np.zeros(m.size, dtype=bool)
    for i, k in enumerate(np.asarray(m, dtype=np.int64)):
        K = n // k
        if K < _MIN_ID_POINTS:
            continue
        xs = x[: K * k + 1: k]
        ok = np.diff(cnt[: K * k + 1: k]) == k
        if ok.sum() < _MIN_ID_POINTS:
            continue
        known[i] = True
        w = np.diff(xs)
        j = np.arange(K, dtype=np.float64)
        jm, wm = j[ok].mean(), w[ok].mean()
        dj = j[ok] - jm
        b = float(np.dot(dj, w[ok] - wm) / np.dot(dj, dj))
        r = np.where(ok, w - wm - b * (j - jm), np.nan)
        for d in range(3):
            g = np.diff(r, d) if d else r
            fin = np.isfinite(g)
            L = int(fin.sum())
            if L < 2:
                break
            gc = np.where(fin, g - g[fin].mean(), 0.0)
            pairs = fin[:-1] & fin[1:]
            npairs = int(pairs.sum())
            if npairs < _MIN_ID_PAIRS:
                known[i] = False  # too few lag-1 pairs to decide: the nearest tau's alpha
                break
            c0 = float(np.dot(gc, gc))
            c1 = float(np.dot(gc[:-1], gc[1:])) * (L - 1) / npairs if npairs else 0.0
            den = c0 + c1
            deltas[i, d] = c1 / den if den > 0 else 0.0
    return _alpha_from_deltas(deltas, known)


def _runs_of(gaps: dict, c: int, one_d: bool):
    """AllanVariance.runs from the per-channel _Gaps (None when nothing is missing)."""
    if not gaps:
        return None
    runs = tuple(np.stack([gaps[j].starts, gaps[j].lengths], axis=1) if j in gaps else None
                 for j in range(c))
    return runs[0] if one_d else runs
