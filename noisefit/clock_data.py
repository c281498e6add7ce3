"""Clock data: phase (time error) and fractional frequency, their units and converters.

Conventions (NIST SP 1065, "Handbook of Frequency Stability Analysis", W. J. Riley, 2008):
phase ``x[i]`` in s, ``i = 0..N-1``, at spacing ``tau0`` in s; fractional frequency
``y[i] = (x[i+1] - x[i]) / tau0`` (dimensionless), ``N - 1`` values. Phase units (s, ms, us,
ns, ps, fs) and frequency units ("1", ppm, ppb, ppt, or Hz with a nominal frequency f0:
``y = (f - f0) / f0``) are checked in one place, `check_input_kind`, used by
:mod:`noisefit.deviations`, :func:`noisefit.allan_variance` and :mod:`noisefit.io`.
"""

from __future__ import annotations

import math

import numpy as np

from noisefit.validation import check_dt

__all__ = ["PHASE_UNITS", "FREQ_UNITS", "check_input_kind", "check_series", "phase_to_freq",
           "freq_to_phase", "to_phase", "to_freq"]

#: Phase units and their factor to s.
PHASE_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "ps": 1e-12, "fs": 1e-15}
#: Frequency units and their factor to fractional frequency ("Hz" needs ``nominal_hz``).
FREQ_UNITS = {"1": 1.0, "ppm": 1e-6, "ppb": 1e-9, "ppt": 1e-12, "Hz": None}

_DATA_TYPES = ("phase", "freq")


def phase_to_freq(x, tau0: float) -> np.ndarray:
    """Fractional frequency ``y[i] = (x[i+1] - x[i]) / tau0`` of phase ``x`` (s), tau0 in s."""
    tau0 = check_dt(tau0, "tau0")
    return np.diff(check_series(x, "x")) / tau0


def freq_to_phase(y, tau0: float) -> np.ndarray:
    """Phase ``x[0] = 0``, ``x[i+1] = tau0 * sum_{j<=i} y[j]`` (s) of fractional frequency
    ``y``; the inverse of `phase_to_freq`. tau0 in s; the result has ``len(y) + 1`` points."""
    tau0 = check_dt(tau0, "tau0")
    y = check_series(y, "y")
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
    data_type, scale, offset = check_input_kind(data_type, units, nominal_hz)
    arr = check_series(data, "data")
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
    data_type, scale, offset = check_input_kind(data_type, units, nominal_hz)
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


def check_series(values, name: str) -> np.ndarray:
    """``values`` as one finite 1-D float64 series (phase or frequency of one clock); TypeError
    or ValueError naming ``name`` and the fix otherwise (NaN and inf are refused here)."""
    arr = np.asarray(values)
    if arr.dtype.kind not in "iuf":
        hint = {"c": " (complex: pass the real part)", "b": " (a boolean mask?)"}.get(arr.dtype.kind, "")
        raise TypeError(f"{name} must hold real numbers (float or int), not dtype {arr.dtype}{hint}")
    if arr.ndim != 1:
        raise ValueError(f"{name} has shape {arr.shape}; pass one 1-D series (one clock at a time)")
    arr = arr.astype(np.float64, copy=False)
    if math.isfinite(float(np.add.reduce(arr))):  # a NaN or inf makes the sum NaN or inf
        return arr
    bad = ~np.isfinite(arr)  # (or a finite series whose sum overflows: it passes here)
    if bad.any():
        raise ValueError(f"{name} has {int(bad.sum())} NaN or infinite value(s), the first at index "
                         f"{int(np.flatnonzero(bad)[0])}; remove or fill the gaps first")
    return arr


def check_input_kind(data_type, units, nominal_hz):
    """Check a clock data kind and its units: ``(data_type, scale, nominal_hz)``.

    ``data_type`` "phase" (``units`` s (default), ms, us, ns, ps, fs; scale = the factor to s)
    or "freq" (``units`` "1" (default), ppm, ppb, ppt: scale = the factor to fractional
    frequency; or "Hz" with ``nominal_hz`` f0 in Hz: scale 1 and f0 returned, for
    ``y = (f - f0) / f0``). The third element is None unless ``units="Hz"``. ValueError or
    TypeError naming the fix (e.g. a frequency unit given for phase data) otherwise.
    """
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
