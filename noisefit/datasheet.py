"""Datasheet checks and exports of fitted noise models.

:func:`check_datasheet` compares a result (a posterior or a classic estimate) with datasheet
claims; :func:`kalibr_yaml` writes the noise model in the form Kalibr, OpenVINS, VINS-Mono and
similar tools read (``imu.yaml``); :func:`results_dict` / :func:`write_results_json` serialise
every result with its intervals, datasheet values and diagnostics.

Results follow the result protocol (:class:`noisefit.results.Result`); a posterior also has
``.samples`` (name -> draws in rate units). Quantities and factors: :mod:`noisefit.quantities`.

Datasheet quantities (keys of ``NoiseParams.to_datasheet``): ``quantization`` (Q),
``arw``/``vrw``/``noise_density`` (N), ``bias_instability`` (B; read as the ADEV floor
``0.664 B`` unless ``bias_convention="coefficient"``), ``rrw`` (K), ``rate_ramp`` (R).
"""

from __future__ import annotations

import datetime
import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from noisefit import units as _units
from noisefit._files import atomic_write_text
from noisefit.json_safe import jsonable
from noisefit.params import NAMES
from noisefit.population_claims import CLAIM_OPS  # the operators, one table for both claim kinds
from noisefit.quantities import BI_FACTOR, datasheet_factor, default_unit, has_datasheet
from noisefit.results import is_posterior
from noisefit.validation import check_level

__all__ = ["Claim", "parse_claim", "check_datasheet", "datasheet_factor", "kalibr_yaml",
           "write_kalibr_yaml", "results_dict", "write_results_json", "VERDICTS"]

VERDICTS = ("consistent", "inconsistent", "undecided", "not assessable", "not identified")

_OP_ALIASES = {"≤": "<=", "=<": "<=", "≥": ">=", "=>": ">="}
_CLAIM = re.compile(r"^\s*(<=|>=|=<|=>|<|>|≤|≥)?\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


class Claim(NamedTuple):
    """A datasheet claim ``quantity op value unit``, e.g. ``arw <= 0.15 deg/sqrt(h)``."""

    quantity: str
    op: str
    value: float
    unit: str

    def __str__(self) -> str:
        return f"{self.quantity} {self.op} {self.value:g} {self.unit}"


def parse_claim(quantity: str, claim, rate_unit: str) -> Claim:
    """Read a claim given as ``"<= 0.15 deg/sqrt(h)"``, ``("<=", 8, "deg/h")``, ``(8, "deg/h")``,
    ``"8"`` or ``8``.

    A missing operator means ``<=`` (a datasheet value is a bound the sensor should not exceed);
    a missing unit means the quantity's datasheet unit for data in `rate_unit` (deg/sqrt(h),
    deg/h, ... for gyros; m/s/sqrt(h), ug, ... for accelerometers).
    """
    default = default_unit(quantity, rate_unit)
    if isinstance(claim, str):
        mt = _CLAIM.match(claim)
        if mt is None:
            raise ValueError(f"{quantity}={claim!r}: write e.g. '<= 0.15 deg/sqrt(h)' "
                             "(an operator <=, <, >=, >, a number and a unit)")
        op, value, unit = mt.group(1) or "<=", float(mt.group(2)), mt.group(3) or default
    elif isinstance(claim, tuple) and len(claim) == 3:
        op, value, unit = claim
    elif isinstance(claim, tuple) and len(claim) == 2:
        if isinstance(claim[0], str) and claim[0].strip() in (*CLAIM_OPS, *_OP_ALIASES):
            (op, value), unit = claim, default
        else:
            (value, unit), op = claim, "<="
    elif isinstance(claim, (int, float, np.number)) and not isinstance(claim, bool):
        op, value, unit = "<=", float(claim), default
    else:
        raise TypeError(f"{quantity}={claim!r}: give a string '<= 0.15 deg/sqrt(h)' or a tuple "
                        "('<=', 0.15, 'deg/sqrt(h)')")
    op = _OP_ALIASES.get(str(op).strip(), str(op).strip())
    if op not in CLAIM_OPS:
        raise ValueError(f"{quantity}: operator {op!r} not understood; use <=, <, >= or >")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{quantity}: claim value {value!r} is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{quantity}: claim value {value!r} must be finite and >= 0")
    # the unit must measure the same thing as the quantity's datasheet unit
    try:
        _units.convert(1.0, unit, default)
    except ValueError as err:
        raise ValueError(f"{quantity}: unit {unit!r} does not fit ({err})") from None
    return Claim(quantity, op, value, unit)


def _units_of(result, units: str | None) -> str:
    u = units if units is not None else getattr(result, "units", None)
    if u is None:
        raise ValueError("the result has no units: pass units='deg/s' (the data's rate units) here, or "
                         "give units to allan_variance / load so results carry them")
    _units.rate_kind(u)
    return u


def check_datasheet(result, *, level: float = 0.95, bias_convention: str = "adev_floor",
                    interval_level: float | None = None, units: str | None = None,
                    interval: float | None = None, **claims):
    """Check datasheet claims against a result; one row per claim (a pandas DataFrame).

    Args:
        result: a posterior (``.samples``) or a classic estimate (``.params``, ``.intervals``).
        level: decision level. For a posterior, with ``p = P(claim holds | data)`` computed from
            the draws: ``"consistent"`` if ``p >= level``, ``"inconsistent"`` if
            ``p <= 1 - level``, else ``"undecided"``. For a classic estimate the verdict reads
            its interval: all of it on the claim's side -> consistent, none of it -> inconsistent,
            straddling the bound (or no interval) -> undecided. A parameter the method did not
            identify (None) -> ``"not identified"``.
        bias_convention: how a ``bias_instability`` claim is read: ``"adev_floor"`` (the ADEV
            minimum 0.664 B, what datasheets quote) or ``"coefficient"`` (B itself).
        interval_level: level of the posterior's central interval shown in ``lo``/``hi``
            (default: the result's own ``level``). ``interval=`` is its old name, kept as an
            alias for one release.
        units: the data's rate units if the result does not carry them.
        **claims: ``quantity=claim`` (see :func:`parse_claim`), e.g.
            ``arw="<= 0.15 deg/sqrt(h)"``, ``bias_instability=("<=", 8, "deg/h")``.

    Returns:
        DataFrame indexed by quantity with columns claim, method, estimate (posterior median or
        point value), lo, hi, unit (the claim's unit), p_holds (posterior only, else NaN),
        verdict, level (the decision level for a posterior; the interval's level, where the
        estimate states it, for a classic estimate), note, reason. The verdict is ``"not
        assessable"`` (``reason`` names the taus) when the result's predictive check flags
        misfit (p < 0.01) at a tau that informs the claimed parameter (where its term carries
        at least 30% of its largest share of the model AVAR and 10% of the AVAR,
        :func:`noisefit.avar_model.informing_taus`): the model does not explain the curve where
        the quantity is decided, so neither consistent nor inconsistent can be trusted.
    """
    import pandas as pd

    if not claims:
        raise ValueError("no claims given: e.g. check_datasheet(post, arw='<= 0.15 deg/sqrt(h)')")
    level, interval = _check_levels(result, level, interval_level, interval)
    rate_unit = _units_of(result, units)
    rows = [_claim_row(result, quantity, raw, rate_unit, level, interval, bias_convention)
            for quantity, raw in claims.items()]
    return pd.DataFrame(rows).set_index("quantity")


def _check_levels(result, level, interval_level, interval) -> tuple[float, float]:
    """(decision level in (0.5, 1), level of the posterior's shown interval; default the
    result's own), with ``interval`` the old name of ``interval_level``."""
    level = check_level(level)
    if not level > 0.5:
        raise ValueError(f"level={level!r} must be in (0.5, 1), e.g. 0.95")
    if interval is not None and interval_level is not None:
        raise TypeError("give interval_level only (interval is its old name)")
    interval = interval_level if interval_level is not None else interval
    interval = check_level(result.level if interval is None else interval, "interval_level")
    return level, interval


def _claim_row(result, quantity, raw, rate_unit, level, interval, bias_convention) -> dict:
    """One row of :func:`check_datasheet`: the claim, the result's value and interval in the
    claim's unit (datasheet factor of the quantity), the verdict, the reason and the notes."""
    claim = parse_claim(quantity, raw, rate_unit)
    name, factor = datasheet_factor(quantity, rate_unit, claim.unit, bias_convention=bias_convention)
    holds = CLAIM_OPS[claim.op]
    upper = result.upper_limits or {}
    notes = []
    if name == "B":
        read = "the ADEV floor 0.664 B" if bias_convention == "adev_floor" else "the coefficient B"
        notes.append(f"bias instability read as {read}")
    if upper.get(name):
        notes.append("the data give only an upper limit")
    row = dict(quantity=quantity, claim=f"{claim.op} {claim.value:g} {claim.unit}",
               method=result.method, estimate=np.nan, lo=np.nan, hi=np.nan, unit=claim.unit,
               p_holds=np.nan, verdict="undecided", level=level)
    if is_posterior(result):
        reading, more = _posterior_reading(result, name, factor, holds, claim.value, level,
                                           interval)
    else:
        reading, more = _estimate_reading(result, name, factor, holds, claim.value, upper)
    row.update(reading)
    notes += more
    why = _not_assessable(result, name, row["verdict"])
    row["reason"] = "" if why is None else why
    if why is not None:
        notes.append(f"not assessable instead of {row['verdict']}: {why}")
        row["verdict"] = "not assessable"
    row["note"] = "; ".join(notes)
    return row


def _posterior_reading(result, name, factor, holds, value, level, interval):
    """(row updates, notes) for a posterior: median and central `interval` of the draws in the
    claim's unit, ``p_holds = P(claim holds | data)`` and its verdict at `level`. For a term
    whose draws average the fits with and without it (``fit.averaged``: the data cannot tell
    whether the sensor has it), the median and interval are those of the draws where it is
    present (:meth:`noisefit.Posterior.present`), as its upper limit is, and p is that of the
    whole average, the term 0 in the fits without it: a claim ``<= c`` then holds at least
    half the time and is consistent where c is at or above the reported upper limit, and no
    claim on the term is inconsistent merely because the fits with it place it above c
    (issue 11's study: seed 6681, B an upper limit of 0.0086 deg/s, truth 0.002, was called
    inconsistent with ``B <= 0.0028``)."""
    notes = []
    # Posterior.draws: an averaged term's draws where it is present; any other result's all
    draws = (result.draws(name) if hasattr(result, "draws")
             else np.asarray(result.samples[name], dtype=float)) * factor
    mixture = draws
    if name in getattr(getattr(result, "fit", None), "averaged", ()):
        every = np.asarray(result.samples[name], dtype=float) * factor
        mixture = np.where(result.where_present(name), every, 0.0)
        notes.append(f"{name} unresolved: p over the fits with and without {name} (0 there); "
                     f"estimate and interval from the fits with {name}")
    fitted = getattr(result, "names", None)
    if fitted is not None and name not in fitted:
        notes.append(f"{name} is not in the model (fixed at 0)")
    p = float(np.mean(holds(mixture, value)))
    a = (1 - interval) / 2
    out = dict(estimate=float(np.median(draws)), lo=float(np.quantile(draws, a)),
               hi=float(np.quantile(draws, 1 - a)), p_holds=p,
               verdict="consistent" if p >= level else "inconsistent" if p <= 1 - level
               else "undecided")
    notes.append(f"{interval:.0%} interval; p from {draws.size} draws")
    return out, notes


def _estimate_reading(result, name, factor, holds, value, upper):
    """(row updates, notes) for a classic estimate: its point value and interval in the
    claim's unit and the verdict of the interval (a bound without a value: ``(0, bound)``)."""
    method = result.method
    out: dict[str, Any] = {"level": float(result.level)}
    v = getattr(result.params, name)
    ivl = (getattr(result, "intervals", None) or {}).get(name)
    if v is None and upper.get(name) and ivl is not None:
        # a bound without a point value (slope_fit's tangent bound): (0, hi)
        lo, hi = 0.0, float(ivl[1]) * factor
        out.update(lo=lo, hi=hi, verdict=_interval_verdict(holds, lo, hi, value))
        return out, [f"{method} bounds {name} from above only: verdict from (0, bound)"]
    if v is None:
        out["verdict"] = "not identified"
        return out, [f"{method} did not identify {name}"]
    out["estimate"] = float(v) * factor
    if ivl is None:
        side = "satisfies" if holds(out["estimate"], value) else "violates"
        return out, [f"no interval: the point value {side} the claim"]
    lo, hi = float(ivl[0]) * factor, float(ivl[1]) * factor
    out.update(lo=lo, hi=hi, verdict=_interval_verdict(holds, lo, hi, value))
    return out, ["verdict from the estimate's interval"]


def _interval_verdict(holds, lo: float, hi: float, value: float) -> str:
    """All of ``[lo, hi]`` on the claim's side: consistent; none of it: inconsistent; else
    undecided."""
    both = holds(lo, value), holds(hi, value)
    return "consistent" if all(both) else "inconsistent" if not any(both) else "undecided"


def _not_assessable(result, name: str, verdict: str) -> str | None:
    """Why a verdict on `name` cannot be trusted (the predictive check flags misfit at a tau
    that informs it, :func:`noisefit.avar_model.assessability`), or None."""
    if verdict not in ("consistent", "inconsistent", "undecided"):
        return None
    from noisefit.avar_model import assessability

    ok, why, _ = assessability(result, name)
    return None if ok else why


# ----------------------------------------------------------------------------------------------
# Kalibr-style imu.yaml

_KALIBR = {  # (parameter, unit for angular data, unit for linear data)
    "noise_density": ("N", "rad/s/sqrt(Hz)", "m/s^2/sqrt(Hz)"),
    "random_walk": ("K", "rad/s^2/sqrt(Hz)", "m/s^3/sqrt(Hz)"),
}


def _param_value(result, name: str, quantile: float) -> tuple[float | None, str]:
    """The value of parameter `name` (rate units) to export, and how it was obtained."""
    if is_posterior(result):
        draws = np.asarray(result.samples[name], dtype=float)
        return float(np.quantile(draws, quantile)), f"posterior {quantile:g} quantile"
    v = getattr(result.params, name)
    if quantile != 0.5:
        ivl = (getattr(result, "intervals", None) or {}).get(name)
        if ivl is not None and quantile > 0.5:
            return float(ivl[1]), "upper end of the estimate's interval"
        if ivl is not None and quantile < 0.5:
            return float(ivl[0]), "lower end of the estimate's interval"
    return (None if v is None else float(v)), "point estimate"


def _kalibr_block(results, kind: str, quantile: float, units: str | None) -> tuple[list[str], list[str]]:
    if results is None:
        return [], []
    seq = list(results) if isinstance(results, (list, tuple)) else [results]
    if not seq:
        return [], []
    lines, notes = [], []
    prefix = "gyroscope" if kind == "angular" else "accelerometer"
    for key, (name, ang, lin) in _KALIBR.items():
        target = ang if kind == "angular" else lin
        values, how = [], set()
        for r in seq:
            u = _units_of(r, units)
            if _units.rate_kind(u) != kind:
                raise ValueError(f"a {prefix} result must have {kind} units, got {u!r}")
            v, h = _param_value(r, name, quantile)
            how.add(h)
            if v is not None:
                values.append(float(_units.convert(v, _units.param_unit(name, u), target)))
        if not values:
            raise ValueError(f"no {prefix} result identifies {name}: {prefix}_{key} cannot be written")
        comment = ("white noise density sigma_c (continuous time)" if name == "N"
                   else "bias random walk sigma_bc (continuous time)")
        axes = f"; max over {len(values)} axes" if len(values) > 1 else ""
        lines.append(f"{prefix}_{key}: {max(values):.6e}   # {target}; {comment}; "
                     f"{', '.join(sorted(how))}{axes}")
    for r in seq:
        b, h = _param_value(r, "B", quantile)
        if b:
            notes.append(f"# {prefix}: bias instability B = {b:.3e} {_units_of(r, units)} ({r.method}, {h}) "
                         "is not part of this model and is left out")
            break
    return lines, notes


def kalibr_yaml(gyro=None, accel=None, *, quantile: float = 0.5, update_rate: float | None = None,
                rostopic: str = "/imu0", units: str | None = None) -> str:
    """The noise model as a Kalibr ``imu.yaml`` (text).

    Kalibr's IMU model (and OpenVINS', VINS'): white noise of continuous-time density
    ``*_noise_density`` (= N: rad/s/sqrt(Hz) for gyros, m/s^2/sqrt(Hz) for accelerometers) plus a
    bias random walk of density ``*_random_walk`` (= K: rad/s^2/sqrt(Hz), m/s^3/sqrt(Hz)). A
    discrete filter at rate f uses ``sigma_d = sigma_c * sqrt(f)`` for the white noise and
    ``sigma_c / sqrt(f)`` for the random walk (Kalibr wiki, "IMU Noise Model").

    Args:
        gyro, accel: a result or a list of results (one per axis; the largest value is written,
            since these tools take one number per sensor).
        quantile: for posteriors, the quantile written (0.5 = median; 0.95 for a deliberately
            pessimistic model instead of inflating the numbers by hand). For classic estimates
            a quantile above/below 0.5 takes the upper/lower end of the estimate's interval.
        update_rate: IMU rate in Hz written as ``update_rate`` (omitted when None).
    """
    if gyro is None and accel is None:
        raise ValueError("give gyro=... and/or accel=... results")
    if not 0 < quantile < 1:
        raise ValueError(f"quantile={quantile!r} must be in (0, 1), e.g. 0.5 or 0.95")
    g_lines, g_notes = _kalibr_block(gyro, "angular", quantile, units)
    a_lines, a_notes = _kalibr_block(accel, "linear", quantile, units)
    out = [
        "# IMU noise model written by noisefit",
        "# Continuous-time convention (Kalibr): noise densities are sigma_c of white noise with",
        "# two-sided PSD sigma_c^2; a filter at rate f discretises them as sigma_c*sqrt(f) (white)",
        "# and sigma_c/sqrt(f) (random walk). noise_density = N, random_walk = K of eq. (14).",
        *g_notes, *a_notes,
    ]
    if a_lines:
        out += ["#Accelerometers", *a_lines]
    if g_lines:
        out += ["#Gyroscopes", *g_lines]
    out.append(f"rostopic: {rostopic}")
    if update_rate is not None:
        out.append(f"update_rate: {float(update_rate):g}   # Hz")
    return "\n".join(out) + "\n"


def write_kalibr_yaml(path, gyro=None, accel=None, **kwargs) -> Path:
    """Write :func:`kalibr_yaml` to `path`; returns the path."""
    path = Path(path)
    atomic_write_text(path, kalibr_yaml(gyro, accel, **kwargs))
    return path


# ----------------------------------------------------------------------------------------------
# JSON

def results_dict(result, *, bias_convention: str = "adev_floor", interval: float = 0.9) -> dict:
    """One result as a JSON-safe dict: method, units, params and intervals in rate units, the
    parameter units, upper limits, datasheet values (with intervals) and diagnostics."""
    u = result.units
    params = result.params
    intervals = dict(result.intervals or {})
    out: dict[str, Any] = {
        "method": result.method,
        "type": type(result).__name__,
        "units": u,
        "params": jsonable(params),
        "param_units": {n: (_units.param_unit(n, u) if u else None) for n in NAMES},
        "intervals": {n: (None if intervals.get(n) is None else [float(x) for x in intervals[n]])
                      for n in NAMES},
        "upper_limits": jsonable(dict(result.upper_limits or {})),
        "level": float(result.level),
        "bias_convention": bias_convention,
    }
    if is_posterior(result):
        out["interval_level"] = interval
    if u == "1":  # clock data: fractional frequency, the power-law coefficients beside
        from noisefit.clock import h_frame

        out["h_coefficients"] = jsonable(h_frame(result).reset_index().to_dict(orient="records"))
    elif has_datasheet(u):
        sheet = {}
        posterior = is_posterior(result)
        for quantity in params.to_datasheet(u, bias_convention=bias_convention):
            name, factor = datasheet_factor(quantity, u, bias_convention=bias_convention)
            unit = default_unit(quantity, u)
            v = getattr(params, name)
            ivl = intervals.get(name)
            entry = {"value": None if v is None else float(v) * factor, "unit": unit, "parameter": name,
                     "lo": None if ivl is None else float(ivl[0]) * factor,
                     "hi": None if ivl is None else float(ivl[1]) * factor}
            if posterior:
                entry["median"] = entry["value"]   # Posterior.median (an averaged term: where present)
            sheet[quantity] = entry
        out["datasheet"] = jsonable(sheet)
    for attr in ("diagnostics", "fit"):
        if getattr(result, attr, None) is not None:
            out[attr] = jsonable(getattr(result, attr))
    if result.predictive is not None:
        chk = result.predictive.check()
        out["misfit_taus"] = [float(t) for t in chk["tau"][chk["misfit"].astype(bool)]]
        if "curve" in chk:   # a joint posterior judges each curve: which one misfits where
            bad = chk[chk["misfit"].astype(bool)]
            out["misfit_curves"] = [str(c) for c in bad["curve"]]
    fit = getattr(result, "fit", None)
    from noisefit.avar_model import is_model_fit

    if is_model_fit(fit):
        out["model"] = {"label": fit.model, "chosen_terms": list(fit.chosen),
                        "terms": jsonable(list(fit.terms)), "criterion": fit.criterion,
                        "selection": jsonable([s._asdict() for s in fit.selection])}
        extra = [n for n in getattr(result, "names", ()) if n not in NAMES]
        iv = result.interval() if extra else {}
        out["extra_params"] = {n: {"median": float(np.median(result.samples[n])),
                                   "interval": [float(v) for v in iv[n]]} for n in extra}
    else:
        out["model"] = {"label": "".join(getattr(getattr(result, "diagnostics", None),
                                                 "components", "") or
                                         getattr(result, "names", ()) or NAMES),
                        "chosen_terms": [], "criterion": "given (eq. (14))"}
    return out


def _stability_dict(d, level: float = 0.683) -> dict:
    frame = d.to_frame(level)
    cols = {c: [v.item() if hasattr(v, "item") else v for v in frame[c].to_numpy()]
            for c in frame.columns}
    return {"kind": d.kind, "units": d.units, "level": level, "tau0": d.tau0,
            "n_phase": int(d.n_phase), "columns": cols}


def write_results_json(path, channels, *, truth=None, meta: Mapping | None = None,
                       bias_convention: str = "adev_floor", stability=None, claims=None,
                       outliers=None) -> Path:
    """Write every result to a JSON file.

    Args:
        channels: ``{channel name: [results]}`` or a list of results (one unnamed channel).
        truth: NoiseParams used to simulate the data (or ``{channel: NoiseParams}``), written beside.
        meta: extra top-level information (command line, data file, seed, ...).
        stability: ``{channel name: [Deviation, ...]}``: Stable32 tables written under the
            channel's ``"stability"`` as ``{kind, units, level, columns: {AF, tau, N, alpha,
            min_sigma, sigma, max_sigma, edf}}``.
        claims: ``{channel name: [check_datasheet tables]}``: written under the channel's
            ``"claims"``, one entry per claim and method: quantity, claim, method, estimate,
            p_holds (None for classic fits), verdict and reason (why "not assessable").
        outliers: ``{channel name: Outliers}`` (noisefit.outliers), written as ``"outliers"``
            (counts, threshold, first times; and whether they were masked, ``"masked"``).
    """
    from noisefit import __version__

    if not isinstance(channels, Mapping):
        channels = {"data": list(channels) if isinstance(channels, Sequence) else [channels]}
    doc = {"noisefit_version": __version__,
           "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
           "bias_instability_note": f"datasheet bias_instability = {BI_FACTOR:.4f} B (ADEV floor)"
           if bias_convention == "adev_floor" else "datasheet bias_instability = B (coefficient)",
           "meta": jsonable(dict(meta or {})), "channels": []}
    for name, results in channels.items():
        t = truth.get(name) if isinstance(truth, Mapping) else truth
        entry = {"name": str(name), "truth": None if t is None else jsonable(t),
                 "results": [results_dict(r, bias_convention=bias_convention) for r in results]}
        if stability and stability.get(name):
            entry["stability"] = [_stability_dict(d) for d in stability[name]]
        if claims and claims.get(name):
            entry["claims"] = [
                {"quantity": q, "claim": str(r["claim"]), "method": str(r["method"]),
                 "estimate": jsonable(r["estimate"]), "p_holds": jsonable(r["p_holds"]),
                 "verdict": str(r["verdict"]), "reason": str(r.get("reason", "") or "")}
                for frame in claims[name] for q, r in frame.iterrows()]
        if outliers and outliers.get(name) is not None:
            o = outliers[name]
            entry["outliers"] = {"count": o[0].count, "beyond_10_sigma": o[0].beyond(10.0),
                                 "threshold": o[0].threshold, "expected_false": o[0].expected_false,
                                 "first_times_s": [float(t) for t in o[0].times[:50]],
                                 "masked": bool(o[1])}
        doc["channels"].append(entry)
    path = Path(path)
    atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=False))
    return path
