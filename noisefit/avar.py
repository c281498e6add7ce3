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

import numpy as np

from noisefit.avar_edf import ALPHAS, check_alpha, edf_array, greenhall_edf  # noqa: F401  (public name kept at its old path)
from noisefit.avar_grid import TAU_GRIDS, averaging_factors, count_terms, grid_factors  # noqa: F401  (public name kept at its old path)
from noisefit.avar_input import ConstantChannelError, prepare, scale_back  # noqa: F401  (public name kept at its old path)
from noisefit.avar_kernels import (
    FUSED_MAX_TAUS,
    balanced_bins,
    centered_cumsum,
    nonoverlapping_sums,
    overlapping_binned,
    overlapping_fused,
    valid_counts,
)
from noisefit.avar_missing import Gaps, gapped_edf, gapped_grid, gapped_sums, runs_of
from noisefit.avar_noise_id import (  # noqa: F401  (public name kept at its old path)
    edf_alpha,
    gapped_identify_alpha,
    group_trend,
    id_factors,
    identify_alpha,
    noise_alpha,
)
from noisefit.avar_result import AllanVariance  # noqa: F401  (public name kept at its old path)
from noisefit.clock_data import PHASE_UNITS, to_freq
from noisefit.validation import check_bool, check_dt, check_units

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
        from the data by the lag-1 autocorrelation (`noise_alpha`), and caps it where fewer
        than 100 averaged points remain (`edf_alpha`: a misread type there makes the edf
        several times too large).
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
        integrated signal such as phase or angle, and still above it up to m = 64) gives a
        :class:`PhaseDataWarning`.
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
    s = prepare(y)
    n, c = s.y2.shape
    m, gaps = _factors_and_gaps(s, taus, dt, overlapping)
    alphas = None if alpha is None else _given_alpha(alpha, m, s)
    avar, terms, ident = _channel_avars(s, m, gaps, overlapping, identify=alphas is None)
    alpha_arr = edf_alpha(ident[:, 0] if s.one_d else ident, m, n) if alphas is None else alphas
    edf = _edf_all(alpha_arr[:, None] if s.one_d else alpha_arr, m, n, overlapping, gaps)
    if s.one_d:
        avar, edf, terms = avar[:, 0], edf[:, 0], terms[:, 0]
    if as_rate:
        _warn_if_phase_like(m, avar)
    return AllanVariance(tau=m * dt, m=m, avar=avar, n_samples=n, dt=dt, edf=edf, alpha=alpha_arr,
                         overlapping=overlapping, units=units, n_terms=terms,
                         missing=int(s.missing[0]) if s.one_d else s.missing,
                         runs=runs_of(gaps, c, s.one_d))


def _factors_and_gaps(s, taus, dt: float, overlapping: bool) -> tuple[np.ndarray, dict]:
    """The averaging factors m of ``taus`` for the prepared series ``s`` and the `Gaps` of each
    channel with missing samples (channel index -> Gaps); with gaps, m is cut to the factors
    every gapped channel supports (`gapped_grid`)."""
    n, c = s.y2.shape
    m = averaging_factors(taus, n, dt, overlapping=overlapping)
    gaps = {j: Gaps.of(s.cols[j], 0) for j in range(c) if s.missing[j]}
    if gaps:
        m = gapped_grid(m, gaps, n, dt, overlapping, explicit=not isinstance(taus, str),
                        one_d=s.one_d)
    return m, gaps


def _given_alpha(alpha, m: np.ndarray, s) -> np.ndarray:
    """The caller's ``alpha`` checked and broadcast to the output shape: (n_tau,) for 1-D data,
    (n_tau, c) for c channels (a 1-D ``alpha`` is one per tau, the same for every channel)."""
    out_shape = (m.size,) if s.one_d else (m.size, s.y2.shape[1])
    a = np.asarray(alpha)
    if not s.one_d and a.ndim == 1:
        a = a[:, None]  # one alpha per tau, the same for every channel
    return check_alpha(a, out_shape)


def _channel_avars(s, m: np.ndarray, gaps: dict, overlapping: bool, *, identify: bool):
    """AVAR (n_tau, c) in units^2, the number of terms averaged (n_tau, c) and, if
    ``identify``, the lag-1 alpha (n_tau, c; zeros otherwise) of every channel of ``s``.

    Per channel: the centered cumulative sum x of ``y * p`` (no dt), the sums of squared second
    differences (over the windows without a missing sample where the channel has gaps),
    ``sum / (2 m^2 terms)`` (NIST SP 1065 eq. (11) with tau = m dt, the dt^2 cancelling with
    x's), and the power-of-two scale p taken out again (`scale_back`)."""
    n, c = s.y2.shape
    avar = np.empty((m.size, c))
    terms = np.empty((m.size, c), dtype=np.int64)
    ident = np.zeros((m.size, c), dtype=np.int64)
    x = np.empty(n + 1)
    cnt = None
    for j in range(c):
        col, jc = s.cols[j], 0
        sx = centered_cumsum(col, jc, s.mean[j], s.scale[j], x)
        if j in gaps:
            if cnt is None:
                cnt = np.empty(n + 1, dtype=np.int32 if n < 2**31 - 1 else np.int64)
            valid_counts(col, jc, cnt)
            sums, terms[:, j] = gapped_sums(x, cnt, m, overlapping)
            if identify:
                ident[:, j] = gapped_identify_alpha(x, cnt, m)
        else:
            terms[:, j] = count_terms(n, m, overlapping)
            sums, idm = _gapfree_sums(x, m, overlapping, identify=identify, sx=sx)
            if identify:
                ident[:, j] = idm
        with np.errstate(divide="ignore", invalid="ignore"):
            scaled = sums / (2.0 * m.astype(np.float64) ** 2 * terms[:, j])
        avar[:, j] = scale_back(scaled, s.scale[j], j, s.one_d)
    return avar, terms, ident


def _edf_all(a2: np.ndarray, m: np.ndarray, n: int, overlapping: bool, gaps: dict) -> np.ndarray:
    """edf (n_tau, c) for the alphas ``a2`` (n_tau, c): Greenhall's edf of the whole record for
    gap-free channels (`edf_array`), the pooled cluster edf for gapped ones (`gapped_edf`)."""
    c = a2.shape[1]
    edf = np.empty((m.size, c))
    free = [j for j in range(c) if j not in gaps]
    if free:
        edf[:, free] = edf_array(a2[:, free], m, n, overlapping)
    seen: dict = {}  # channels with the same gaps and alphas (a Monte Carlo batch) share it
    for j, g in gaps.items():
        key = (a2[:, j].tobytes(), g.starts.tobytes(), g.lengths.tobytes())
        if key not in seen:
            seen[key] = gapped_edf(a2[:, j], m, n, overlapping, g)
        edf[:, j] = seen[key]
    return edf


class PhaseDataWarning(UserWarning):
    """The rate data look like an integrated signal (phase, angle): pass data_type="phase"."""


def _clock_input(y, dt, data_type, units, nominal_hz):
    """(rate samples, units, is rate data) for `allan_variance`'s data_type."""
    if data_type == "rate":
        if nominal_hz is not None:
            raise ValueError("nominal_hz is for data_type='freq' with units='Hz'")
        if units in PHASE_UNITS:
            raise ValueError(f"units={units!r} is a time unit, not a rate unit: for a clock's "
                             "time error (phase) pass data_type='phase' (and units= its unit)")
        return y, units, True
    if data_type not in ("phase", "freq"):
        raise ValueError(f"data_type = {data_type!r}; use 'rate' (default), 'phase' (time error "
                         "in s) or 'freq' (fractional frequency)")
    return to_freq(y, dt, data_type=data_type, units=units, nominal_hz=nominal_hz), "1", False


_PHASE_SLOPE = 0.25


def _warn_if_phase_like(m, avar) -> None:
    """PhaseDataWarning when the ADEV rises with slope > +0.25 from m = 1 to 4 and again from
    m = 4 to 64 (or the longest m, if at least 16) in every channel: phase or angle passed as
    rate is a random walk or smoother there (+1/2 or more). Rate data of a sensor fall there
    (white noise -1/2, quantization -1); a sensor's filter raises only the first taus (a
    moving average of up to 16 taps, a low-pass of up to a 10-sample time constant: slope
    below +0.05 from m = 4 to 64), so it does not trigger the warning."""
    import warnings

    m = np.asarray(m)
    far = m[(m >= 16) & (m <= 64)]
    marks = (1, 4) + ((int(far.max()),) if far.size else ())
    idx = np.flatnonzero(np.isin(m, marks))
    if idx.size != len(marks):
        return
    a = np.atleast_2d(np.asarray(avar).T).T[idx]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = 0.5 * np.log(a[1:] / a[:-1]) / np.log(m[idx][1:] / m[idx][:-1])[:, None]
    if np.all(np.isfinite(slope)) and np.all(slope > _PHASE_SLOPE):
        warnings.warn(f"the Allan deviation rises from the first tau (slope {float(np.min(slope[0])):+.2f} "
                      f"over m = 1..4, {float(np.min(slope[-1])):+.2f} up to m = {marks[-1]}): rate "
                      "data of a sensor fall there. If these are a clock's time error (phase) or an "
                      "integrated angle, pass data_type='phase'; if the rate really is a random "
                      "walk, ignore this warning", PhaseDataWarning, stacklevel=3)


def _gapfree_sums(x, m, overlapping, *, identify, sx):
    """Sums of squared second differences for every m, and the identified alpha (or None)."""
    n = x.shape[0] - 1
    idk = id_factors(n, m) if identify else np.zeros(m.size, dtype=np.int64)
    if overlapping and m.size <= FUSED_MAX_TAUS:
        alm, bem = group_trend(n, m, sx, float(x[n]))
        sums, mom = overlapping_fused(x, m, idk, alm, bem, True)
        return sums, (identify_alpha(x, m, idk, sx, mom) if identify else None)
    if overlapping:
        bins, nb = balanced_bins((n - 2 * m + 1).astype(np.float64))
        sums = overlapping_binned(x, m, bins, nb)
    else:
        sums = nonoverlapping_sums(x, m)
    return sums, (identify_alpha(x, m, idk, sx) if identify else None)
