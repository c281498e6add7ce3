"""The result protocol: what every estimator returns and every consumer reads.

Four estimators make results: :func:`noisefit.slope_fit` and :func:`noisefit.lsq_fit`
(:class:`Estimate`), :func:`noisefit.avar_posterior` and :func:`noisefit.kalman_posterior`
(:class:`noisefit.Posterior`). :func:`noisefit.compare`, :func:`noisefit.check_datasheet`,
:mod:`noisefit.plot` and :mod:`noisefit.report` read only what :class:`Result` names:

* ``params`` (NoiseParams in the data's rate units ``u`` and seconds; a field is None where
  the method did not identify the term), ``intervals`` (name -> (lo, hi) or None) at
  confidence or credible ``level``, ``upper_limits`` (name -> bool: the interval is the
  one-sided ``(0, hi)``), ``method`` and ``units``;
* ``diagnostics``: a NamedTuple of the method's own numbers (regions and lines of the slope
  reading, chi-square of the least squares, the sampler's autocorrelation times, ...);
* ``predictive``: a :class:`Predictive` supplied by the method, or None: the AVAR the fitted
  model predicts at the observed taus and a per-tau check of the observed curve against it
  (``misfit`` marks the taus the model does not explain);
* ``to_frame(datasheet=False)``: one row per parameter.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from noisefit.params import NAMES, NoiseParams

__all__ = ["Result", "Predictive", "PredictiveAVAR", "Estimate", "result_frame", "is_posterior",
           "misfit_taus"]

#: a tau is flagged as misfit when its two-sided predictive p-value is below this
MISFIT_P = 0.01


class PredictiveAVAR(NamedTuple):
    """Predictive bands of the AVAR.

    ``tau`` (n_tau,) s; ``levels`` the quantile levels; ``model`` (len(levels), n_tau): quantiles
    of the model AVAR curve, u^2; ``replicated`` (len(levels), n_tau): quantiles of a replicated
    empirical AVAR of a record like the observed one, u^2.
    """

    tau: np.ndarray
    levels: tuple[float, ...]
    model: np.ndarray
    replicated: np.ndarray


@runtime_checkable
class Predictive(Protocol):
    """What a result's model predicts for the empirical AVAR of its data."""

    def band(self, tau=None, levels=(0.05, 0.5, 0.95)) -> PredictiveAVAR:
        """Quantile bands of the model AVAR and of a replicated AVAR at `tau` (s)."""

    def check(self) -> Any:
        """pandas DataFrame per observed tau: tau, avar, lo, hi, p_value, misfit, direction,
        used_in_fit."""


@runtime_checkable
class Result(Protocol):
    """The contract of every estimator's result (module docstring)."""

    params: NoiseParams
    intervals: Mapping
    level: float
    method: str
    units: str | None
    upper_limits: Mapping
    diagnostics: Any
    predictive: Predictive | None

    def to_frame(self, datasheet: bool = False, *, h: bool = False) -> Any: ...


def is_posterior(result) -> bool:
    """True for a result that carries posterior draws (``samples``)."""
    return isinstance(getattr(result, "samples", None), Mapping) and bool(result.samples)


def misfit_taus(result) -> np.ndarray:
    """The taus (s) where the result's predictive check flags misfit (empty without one)."""
    pred = getattr(result, "predictive", None)
    if pred is None:
        return np.zeros(0)
    chk = pred.check()
    return np.asarray(chk["tau"][chk["misfit"].astype(bool)], dtype=float)


def result_frame(result, datasheet: bool = False, *, h: bool = False):
    """One row per parameter of `result`: value, lo, hi, upper_limit, unit (and the datasheet
    quantity with ``datasheet=True``, which needs the result's units). Shared by every
    result type's ``to_frame``. ``h=True``: clock data (fractional frequency) as the
    power-law coefficients h2 .. h-2 and the drift D (:func:`noisefit.clock.h_frame`)."""
    import pandas as pd

    if h:
        if datasheet:
            raise ValueError("to_frame: give datasheet=True (gyro/accelerometer quantities) or "
                             "h=True (clock power-law coefficients), not both")
        from noisefit.clock import h_frame

        return h_frame(result)

    from noisefit import units as _units
    from noisefit.quantities import datasheet_values

    if datasheet and result.units is None:
        raise ValueError("to_frame(datasheet=True) needs the data's rate units; this result has "
                         "units=None (give units= to allan_variance or to the posterior)")
    rows = []
    for name in NAMES:
        value = getattr(result.params, name)
        iv = (result.intervals or {}).get(name)
        lo, hi = (None, None) if iv is None else iv
        upper = bool((result.upper_limits or {}).get(name, False))
        if datasheet:
            quantity, value, lo, hi, unit = datasheet_values(name, value, lo, hi, result.units)
            rows.append({"parameter": name, "quantity": quantity, "value": value, "lo": lo,
                         "hi": hi, "upper_limit": upper, "unit": unit})
        else:
            unit = _units.param_unit(name, result.units) if result.units else "-"
            rows.append({"parameter": name, "value": value, "lo": lo, "hi": hi,
                         "upper_limit": upper, "unit": unit})
    return pd.DataFrame(rows).set_index("parameter")


def format_value(value, lo, hi, unit=None, upper: bool = False, *, digits: int = 4,
                 bound_digits: int | None = None) -> str:
    """``value [lo, hi] unit``, ``< hi unit`` for an upper limit, or "not identified": the
    value to `digits` significant digits, the interval ends and bounds to `bound_digits`
    (default `digits`); no unit where `unit` is None or empty."""
    bd = digits if bound_digits is None else bound_digits
    tail = f" {unit}" if unit else ""
    if upper and hi is not None:  # a bound, with or without a point value
        return f"< {hi:.{bd}g}{tail}"
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "not identified"
    text = f"{value:.{digits}g}"
    if lo is not None and hi is not None and not (isinstance(lo, float) and math.isnan(lo)):
        text += f" [{lo:.{bd}g}, {hi:.{bd}g}]"
    return text + tail


@dataclasses.dataclass(frozen=True, eq=False)
class Estimate:
    """A point estimate of the noise parameters with classic intervals (a :class:`Result`).

    Attributes
    ----------
    params : NoiseParams
        Estimates in the data's rate units ``u`` and seconds (Q u s, N u s^1/2, B u,
        K u s^-1/2, R u s^-1). ``None`` for a term the method could not identify (the reason
        is in ``diagnostics.reasons``); 0.0 for a term left out of ``components``.
    intervals : dict name -> (lo, hi) or None
        Interval at confidence ``level`` in the same units; ``None`` where there is none.
    method : str
        e.g. ``"slope_fit"``, ``"lsq_fit[edf]"``.
    diagnostics : NamedTuple
        The method's own numbers (``SlopeDiagnostics``, ``LsqDiagnostics`` in
        :mod:`noisefit.classic`).
    units : str or None
        Rate units of the data (``"deg/s"``, ``"m/s^2"``, ...), from the AllanVariance.
    level : float
        Confidence level of ``intervals``.
    upper_limits : dict name -> bool
        Terms reported only as the one-sided interval ``(0, hi)``.
    predictive : Predictive or None
        The fitted model's prediction of the AVAR and its per-tau check (lsq_fit).
    """

    params: NoiseParams
    intervals: dict
    method: str
    diagnostics: Any = None
    units: str | None = None
    level: float = 0.9
    upper_limits: dict = dataclasses.field(default_factory=lambda: {n: False for n in NAMES})
    predictive: Any = None

    @property
    def details(self) -> dict:
        """Deprecated alias (one release): ``diagnostics`` as a dict."""
        d = self.diagnostics
        return dict(d._asdict()) if hasattr(d, "_asdict") else dict(d or {})

    def to_frame(self, datasheet: bool = False, *, h: bool = False):
        """A table, one row per parameter: value, lo, hi, upper_limit, unit (:func:`result_frame`).

        ``datasheet=True`` converts to datasheet quantities (ARW, bias instability as the ADEV
        floor 0.664 B, RRW, ...; :mod:`noisefit.quantities`), which needs ``units``;
        ``h=True`` to a clock's power-law coefficients (:func:`noisefit.clock.h_frame`).
        """
        return result_frame(self, datasheet, h=h)

    def __str__(self) -> str:
        lines = [f"{self.method}: {100 * self.level:g}% intervals, rate units "
                 f"{self.units or '(not given)'}"]
        rate = self.to_frame()
        from noisefit.quantities import has_datasheet

        sheet = self.to_frame(datasheet=True) if has_datasheet(self.units) else None
        fitted = getattr(self.diagnostics, "components", NAMES)
        reasons = getattr(self.diagnostics, "reasons", None) or {}
        for name in NAMES:
            if name not in fitted:
                lines.append(f"  {name}  fixed at 0 (not in components)")
                continue
            r = rate.loc[name]
            up = bool(r["upper_limit"])
            text = f"  {name}  {format_value(r['value'], r['lo'], r['hi'], r['unit'], up)}"
            if sheet is not None:
                s = sheet.loc[name]
                text += (f"   | {s['quantity']} "
                         f"{format_value(s['value'], s['lo'], s['hi'], s['unit'], up)}")
            if getattr(self.params, name) is None and reasons.get(name):
                text += f"   ({reasons[name]})"
            lines.append(text)
        warning = getattr(self.diagnostics, "warning", "")
        if warning:
            lines.append(f"  WARNING: {warning}")
        if self.predictive is not None:
            bad = misfit_taus(self)
            lines.append("  predictive check: " + ("every tau explained" if bad.size == 0 else
                         "misfit at tau = " + ", ".join(f"{t:.4g}" for t in bad) + " s"))
        return "\n".join(lines)
