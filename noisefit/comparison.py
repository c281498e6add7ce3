"""Side-by-side comparison of noise-parameter estimates, optionally against a known truth.

Reads only the result protocol (:class:`noisefit.results.Result`): ``params``, ``intervals``
at ``level``, ``upper_limits``, ``method``, ``units`` and ``predictive`` (whether the
parameter is assessable).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from noisefit import units as _units
from noisefit.params import NAMES, NoiseParams

__all__ = ["compare"]

_REQUIRED = ("params", "intervals", "level", "method", "units", "upper_limits")


def compare(*results, truth=None, datasheet: bool = False) -> pd.DataFrame:
    """One row per (parameter, method): the point value, the interval and, given `truth`, how
    they relate to it.

    Parameters
    ----------
    *results : Estimate, Posterior, ...
        Results in the same rate units (u); see the module docstring for what they need.
    truth : NoiseParams or dict name -> float, optional
        Known parameters (simulations), in the same units.
    datasheet : bool
        Convert values to datasheet quantities (ARW, bias instability as the ADEV floor
        0.664 B, RRW, ...; :meth:`NoiseParams.to_datasheet`); needs the results' units.

    Returns
    -------
    pandas.DataFrame indexed by (parameter, method), parameters in Q N B K R order and methods
    in argument order (a repeated method name gets " #2", " #3"), with columns

    - ``value``: the estimate (NaN where the method did not identify the term);
    - ``lo``, ``hi``: the interval (NaN where there is none; ``lo`` is 0 for an upper limit);
    - ``level``: the interval's confidence level where the result says (``.level``);
    - ``upper_limit``: the term is reported only as an upper limit ``hi``;
    - ``identified``: the method gave a value;
    - ``unit``: the parameter's unit (e.g. ``(deg/s)*sqrt(s)``), or the datasheet unit;
    - ``assessable``: False where the result's own predictive check fails at a tau that
      informs the parameter (:func:`noisefit.avar_model.assessability`): the curve
      contradicts the model there, so neither the value nor the interval is to be trusted;
      ``reason`` then names those taus ("" otherwise). A result without a predictive check
      is assessable;
    - with `truth`: ``truth``, ``ratio`` = value / truth (NaN if either is missing or truth is
      0) and ``covered`` = lo <= truth <= hi (for an upper limit: truth <= hi; where there is
      no interval, value == truth, so a term fixed at 0 covers a truth of 0 and nothing else).
    """
    if not results:
        raise ValueError("compare needs at least one result (an Estimate or a Posterior)")
    for k, r in enumerate(results):
        missing = [a for a in _REQUIRED if not hasattr(r, a)]
        if missing:
            raise TypeError(f"compare: result {k} ({type(r).__name__}) has no {', '.join(missing)}; "
                            "pass the outputs of slope_fit, lsq_fit, avar_posterior or "
                            "kalman_posterior")
    units = _common_units(results)
    if datasheet and units is None:
        raise ValueError("compare(datasheet=True) needs the results' rate units; these have "
                         "units=None (give units= to allan_variance)")
    truth_d = _truth_dict(truth)
    methods = _method_names(results)
    rows = []
    for name in NAMES:
        for r, method in zip(results, methods):
            rows.append(_row(name, r, method, units, truth_d, datasheet))
    df = pd.DataFrame(rows).set_index(["parameter", "method"])
    return df


def _row(name, r, method, units, truth_d, datasheet) -> dict:
    from noisefit.avar_model import assessability
    from noisefit.quantities import datasheet_values

    value = _num(getattr(r.params, name))
    iv = (r.intervals or {}).get(name)
    lo, hi = (math.nan, math.nan) if iv is None else (_num(iv[0]), _num(iv[1]))
    upper = bool((r.upper_limits or {}).get(name, False))
    if upper and iv is not None:
        lo = 0.0
    t = None if truth_d is None else _num(truth_d.get(name, 0.0))
    covered = None
    if t is not None:
        if math.isnan(hi):
            covered = value == t  # no interval: only an exact value (a term fixed at 0) covers
        elif upper:
            covered = t <= hi
        else:
            covered = lo <= t <= hi
    if datasheet:
        quantity, value_s, lo_s, hi_s, unit = datasheet_values(name, value, lo, hi, units)
        t_s = None if t is None else datasheet_values(name, t, None, None, units)[1]
        value, lo, hi = (_num(v) for v in (value_s, lo_s, hi_s))
        t = None if t is None else _num(t_s)
    else:
        unit = _units.param_unit(name, units) if units else "-"
    ok, why, _ = assessability(r, name)   # assessable where the result has no predictive
    row = {"parameter": name, "method": method, "value": value, "lo": lo, "hi": hi,
           "level": _num(r.level), "upper_limit": upper, "identified": not math.isnan(value),
           "unit": unit, "assessable": ok, "reason": "" if ok else f"not assessable: {why}"}
    if t is not None:
        row["truth"] = t
        row["ratio"] = value / t if t > 0 and not math.isnan(value) else math.nan
        row["covered"] = bool(covered)
    return row


def _num(v) -> float:
    if v is None:
        return math.nan
    return float(np.asarray(v))


def _common_units(results):
    found = {r.units for r in results} - {None}
    if len(found) > 1:
        raise ValueError(f"compare: the results are in different units {sorted(found)}; convert "
                         "them to one rate unit first")
    return found.pop() if found else None


def _truth_dict(truth):
    if truth is None:
        return None
    if isinstance(truth, NoiseParams):
        return truth.filled().as_dict()
    if isinstance(truth, dict):
        bad = [k for k in truth if k not in NAMES]
        if bad:
            raise ValueError(f"truth has unknown parameter(s) {bad}; use names of {NAMES}")
        return dict(truth)
    raise TypeError(f"truth must be a NoiseParams or a dict name -> value, not {type(truth).__name__}")


def _method_names(results) -> list[str]:
    names, seen = [], {}
    for r in results:
        m = str(r.method)
        seen[m] = seen.get(m, 0) + 1
        names.append(m if seen[m] == 1 else f"{m} #{seen[m]}")
    return names
