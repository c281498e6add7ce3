"""Classic estimates of the noise parameters from an Allan variance curve.

Two estimators, both on an :class:`noisefit.AllanVariance` of rate data in units ``u``:

* :func:`slope_fit`, the slope reading of IEEE Std 952-1997 Annex C (C.1, figure C.10): on
  the log-log ADEV plot each term of eq. (14) of Siraya 2020,

      AVAR(tau) = 3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2,

  is a straight line of ADEV slope -1 (Q), -1/2 (N), 0 (B), +1/2 (K), +1 (R). Where one term
  dominates, a line of that fixed slope is fitted and read at the standard tau: Q at
  sqrt(3) s, N at 1 s, K at 3 s, R at sqrt(2) s; B is the flat floor divided by
  ``sqrt(2 ln2/pi) = 0.664`` (:data:`noisefit.params.BI_FACTOR`).
* :func:`lsq_fit`, non-negative least squares of eq. (14) on the AVAR values (the common
  practice of the allan-variance package, ``weights="relative"``), or weighted by the
  chi-square variance of each AVAR estimate (``weights="edf"``, the default).

Both return an :class:`Estimate`. Neither models the strong correlation between the AVAR
at neighbouring taus (design.md, "Numerical notes"); their intervals are classic error
bars, not posterior intervals, and ``benchmarks/bench_estimators.py`` measures how often they
cover the truth.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pandas as pd
import scipy.optimize
import scipy.stats

from noisefit import units as _units
from noisefit.params import BI_FACTOR, NAMES, NoiseParams, parse_components

__all__ = ["Estimate", "slope_fit", "lsq_fit", "SLOPES", "READ_TAU"]

#: ADEV log-log slope of each term of eq. (14) (IEEE Std 952-1997 Annex C, table C.1).
SLOPES = {"Q": -1.0, "N": -0.5, "B": 0.0, "K": 0.5, "R": 1.0}
#: Averaging time (s) at which the fixed-slope line is read (IEEE Std 952-1997 C.1):
#: ADEV(sqrt 3) = Q, ADEV(1) = N, ADEV(3) = K, ADEV(sqrt 2) = R; B is the floor / 0.664.
READ_TAU = {"Q": math.sqrt(3.0), "N": 1.0, "B": None, "K": 3.0, "R": math.sqrt(2.0)}
WEIGHTS = ("edf", "relative")

_MIN_POINTS = {"Q": 2, "N": 2, "B": 3, "K": 2, "R": 2}  # taus a region needs (a flat floor: 3)
_REGION_LEVEL = 0.95  # chi-square level of the consistency / distinguishability tests
_LINE_TOL = 0.02  # log10 ADEV: how far a region may bend from a pure power law (about 5%)
_MAX_REFINE = 100
_MIN_LEFT = 0.5  # refine: a line is fitted only where the other lines leave >= half the AVAR
_REGION_PENALTY = 0.5  # per region in the assignment score: prefer fewer, longer regions
_MAX_IRLS = 50


# ----------------------------------------------------------------------------- result type


@dataclasses.dataclass(frozen=True, eq=False)
class Estimate:
    """A point estimate of the noise parameters with classic intervals.

    Attributes
    ----------
    params : NoiseParams
        Estimates in the data's rate units ``u`` and seconds (Q u s, N u s^1/2, B u,
        K u s^-1/2, R u s^-1). ``None`` for a term the method could not identify (the reason
        is in ``details["reasons"]``); 0.0 for a term left out of ``components``.
    intervals : dict name -> (lo, hi) or None
        Interval at confidence ``level`` in the same units; ``None`` where there is none.
    method : str
        e.g. ``"slope_fit"``, ``"lsq_fit[edf]"``.
    details : dict
        Method-specific: taus used, fitted lines, covariance, bootstrap draws, ...
    units : str or None
        Rate units of the data (``"deg/s"``, ``"m/s^2"``, ...), from the AllanVariance.
    level : float
        Confidence level of ``intervals``.
    """

    params: NoiseParams
    intervals: dict
    method: str
    details: dict = dataclasses.field(default_factory=dict)
    units: str | None = None
    level: float = 0.9

    @property
    def upper_limits(self) -> dict[str, bool]:
        """Which parameters are reported only as upper limits: none, for classic estimates."""
        return {n: False for n in NAMES}

    def to_frame(self, datasheet: bool = False) -> pd.DataFrame:
        """A table, one row per parameter: value, lo, hi, unit.

        ``datasheet=True`` converts to datasheet quantities (ARW, bias instability as the ADEV
        floor 0.664 B, RRW, ...; :meth:`NoiseParams.to_datasheet`), which needs ``units``.
        """
        rows = []
        for name in NAMES:
            value = getattr(self.params, name)
            iv = self.intervals.get(name)
            lo, hi = (None, None) if iv is None else iv
            if datasheet:
                if self.units is None:
                    raise ValueError("to_frame(datasheet=True) needs the data's rate units; this "
                                     "estimate has units=None (give units= to allan_variance)")
                quantity, value, lo, hi, unit = datasheet_values(name, value, lo, hi, self.units)
                rows.append({"parameter": name, "quantity": quantity, "value": value, "lo": lo,
                             "hi": hi, "unit": unit})
            else:
                unit = _units.param_unit(name, self.units) if self.units else "-"
                rows.append({"parameter": name, "value": value, "lo": lo, "hi": hi, "unit": unit})
        return pd.DataFrame(rows).set_index("parameter")

    def __str__(self) -> str:
        lines = [f"{self.method}: {100 * self.level:g}% intervals, rate units "
                 f"{self.units or '(not given)'}"]
        rate = self.to_frame()
        sheet = self.to_frame(datasheet=True) if self.units is not None else None
        fitted = self.details.get("components", NAMES)
        for name in NAMES:
            if name not in fitted:
                lines.append(f"  {name}  fixed at 0 (not in components)")
                continue
            r = rate.loc[name]
            text = f"  {name}  {_fmt(r['value'], r['lo'], r['hi'], r['unit'])}"
            if sheet is not None:
                s = sheet.loc[name]
                text += f"   | {s['quantity']} {_fmt(s['value'], s['lo'], s['hi'], s['unit'])}"
            reason = self.details.get("reasons", {}).get(name)
            if getattr(self.params, name) is None and reason:
                text += f"   ({reason})"
            lines.append(text)
        return "\n".join(lines)


def datasheet_values(name: str, value, lo, hi, units: str):
    """(quantity, value, lo, hi, unit) of parameter `name` as a datasheet writes it, for data
    in rate `units` (:meth:`NoiseParams.to_datasheet`).

    One quantity per parameter: quantization, arw (vrw for linear units), bias_instability
    (the ADEV floor 0.664 B), rrw, rate_ramp. ``None`` and NaN stay ``None``.
    """
    if name not in NAMES:
        raise ValueError(f"unknown parameter {name!r}; expected one of {NAMES}")
    sheet = NoiseParams(**{name: 1.0}).to_datasheet(units)
    quantity = next(k for k, v in _DATASHEET_KEYS.items() if v == name and k in sheet)
    factor, unit = sheet[quantity]

    def conv(v):
        if v is None or not math.isfinite(float(v)):
            return None
        return float(v) * factor  # every datasheet conversion is a pure scale factor

    return quantity, conv(value), conv(lo), conv(hi), unit


_DATASHEET_KEYS = {"quantization": "Q", "arw": "N", "vrw": "N", "bias_instability": "B",
                   "rrw": "K", "rate_ramp": "R"}


def _fmt(value, lo, hi, unit) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "not identified"
    text = f"{value:.4g}"
    if lo is not None and hi is not None and not (isinstance(lo, float) and math.isnan(lo)):
        text += f" [{lo:.4g}, {hi:.4g}]"
    return f"{text} {unit}"


# ----------------------------------------------------------------------------- slope reading


def slope_fit(av, *, components="QNBKR", level: float = 0.9, refine: bool = True) -> Estimate:
    """IEEE Std 952-1997 Annex C slope reading of an Allan deviation curve.

    Parameters
    ----------
    av : AllanVariance
        One channel (use ``av.channel(i)``), at least 3 taus; AVAR in ``u^2``.
    components : str or iterable
        Terms to look for; the others are fixed at 0.
    level : float
        Confidence level of the intervals.
    refine : bool
        Subtract the other identified terms' lines before fitting each line (default). Plain
        reading (``False``) leaves each line raised by its neighbours, by up to
        ``1/sqrt(share)`` where the term is only that share of the AVAR.

    Method
    ------
    With ``x = log10 tau``, ``y = log10 ADEV`` and the 68.3% chi-square interval of each point
    (``av.ci()``, Greenhall-Riley edf), ``s_i`` = half its width in log10, and weights
    ``w_i = 1 / (s_i^2 + 0.02^2)`` (about the edf, with a floor: a region may bend from a
    pure power law by some 5% in ADEV before it stops being one):

    1. A *region* of term T (ADEV slope ``p``: -1 Q, -1/2 N, 0 B, +1/2 K, +1 R) is a run of
       consecutive taus (at least 2; 3 for the flat floor of B) where a line of slope ``p``
       fits (chi-square below its 95% point) and the lines of the neighbouring slopes
       ``p -+ 1/2`` do not; for B also the best non-negative ``N^2/tau + K^2 tau/3`` must not,
       the V that white noise plus random walk make at their crossing (the classic false
       floor). So the confidence intervals decide: where they are wide, every slope fits and
       no region is claimed; noise alone does not make one.
    2. Terms dominate in the order Q, N, B, K, R of increasing tau, so regions are chosen
       disjoint and in that order, covering as many taus as possible with as few regions as
       possible (a small dynamic programme).
    3. In each region the intercept of the fixed-slope line is the ``w``-weighted mean of
       ``y - p x`` (with ``refine``, of the ADEV left after subtracting the other lines,
       iterated to convergence; points that the other lines explain for the most part are
       left out), and the line is read at the standard tau (:data:`READ_TAU`); B is the floor
       divided by ``sqrt(2 ln2/pi) = 0.664``.
    4. Interval: the same weighted mean of the bounds of the points' intervals at `level`, as
       if the AVAR errors over the region were fully correlated (neighbouring taus nearly
       are). It does not include the bias of a line that its neighbours still raise.

    A requested term without a region is ``None`` with the reason in ``details["reasons"]``,
    never 0. ``details["regions"][name]`` holds the taus used and ``details["lines"][name]``
    the slope, log10 intercept, taus, read-off tau and read-off ADEV, for plotting.

    Returns
    -------
    Estimate with method ``"slope_fit"`` (``"slope_fit[plain]"`` without refine).
    """
    av = _check_av(av, "slope_fit", min_taus=3)
    comps = parse_components(components)
    level = _check_level(level)
    if not isinstance(refine, (bool, np.bool_)):
        raise TypeError(f"refine must be True or False, not {refine!r}")
    x = np.log10(av.tau)
    y = np.log10(av.adev)
    lo68, hi68 = av.ci(0.683)
    sig = 0.5 * (np.log10(hi68) - np.log10(lo68))
    w = 1.0 / (sig**2 + _LINE_TOL**2)
    lo_l, hi_l = av.ci(level)
    ylo, yhi = np.log10(lo_l), np.log10(hi_l)

    candidates = {name: _regions(x, y, w, name, _MIN_POINTS[name]) for name in comps}
    chosen = _assign_regions(candidates, comps)

    intercepts, cores = _read_lines(x, y, w, chosen, refine)
    values: dict[str, Any] = {n: 0.0 for n in NAMES}
    intervals: dict[str, Any] = {n: None for n in NAMES}
    regions, windows, lines, reasons = {}, {}, {}, {}
    for name in comps:
        p = SLOPES[name]
        if name not in chosen:
            values[name] = None
            near = " and ".join(f"{q:+g}" for q in (p - 0.5, p + 0.5) if -1 <= q <= 1)
            reasons[name] = (f"no run of >= {_MIN_POINTS[name]} taus where the ADEV slope is "
                             f"consistent with {p:+g} and, within the confidence intervals, not "
                             f"with {near}" + (" nor their sum" if name == "B" else ""))
            if candidates[name]:
                reasons[name] = (f"the taus where a slope {p:+g} line fits are better explained "
                                 "by the neighbouring terms' regions")
            continue
        i, j = chosen[name]
        sl = cores[name]
        c = intercepts[name]
        # interval: the points' interval bounds, moved by the same neighbour correction as y
        ww = w[sl] / w[sl].sum()
        shift = c - float(np.sum(ww * (y[sl] - p * x[sl])))
        c_lo = float(np.sum(ww * (ylo[sl] - p * x[sl]))) + shift
        c_hi = float(np.sum(ww * (yhi[sl] - p * x[sl]))) + shift
        values[name] = _read_line(name, c)
        intervals[name] = (_read_line(name, c_lo), _read_line(name, c_hi))
        regions[name] = av.tau[sl].copy()
        windows[name] = av.tau[i:j + 1].copy()
        tau0 = READ_TAU[name]
        lines[name] = {"slope": p, "log10_intercept": c, "tau": av.tau[sl].copy(),
                       "read_tau": tau0,
                       "read_adev": 10 ** c if tau0 is None else 10 ** (c + p * math.log10(tau0))}
    details = {"regions": regions, "windows": windows, "lines": lines, "reasons": reasons,
               "components": comps,
               "level": level}
    method = "slope_fit" if refine else "slope_fit[plain]"
    return Estimate(params=NoiseParams(**values), intervals=intervals, method=method,
                    details=details, units=av.units, level=level)


def _read_lines(x, y, w, chosen, refine) -> tuple[dict, dict]:
    """log10 intercepts of the fixed-slope lines of the chosen regions, and the taus (indices)
    each was fitted on.

    ``refine``: the other identified terms' lines are subtracted from the AVAR before each
    line is fitted, repeated until the intercepts settle (Gauss-Seidel; each term is still
    read only where it dominates)."""
    avar = 10.0 ** (2 * y)
    intercepts: dict[str, float] = {}
    cores: dict[str, np.ndarray] = {}
    for _ in range(_MAX_REFINE if refine else 1):
        old = dict(intercepts)
        for name, (i, j) in chosen.items():
            p = SLOPES[name]
            others = sum((10.0 ** (2 * (intercepts[o] + SLOPES[o] * x)) for o in intercepts
                          if o != name and refine), np.zeros_like(x))
            yc = 0.5 * np.log10(np.maximum(avar - others, _MIN_LEFT * avar))
            core = np.arange(i, j + 1)
            # a point that the other lines explain for the most part is not where this term
            # dominates (by their own account): leave it out, keeping the least corrected one
            mine = others[core] <= (1.0 - _MIN_LEFT) * avar[core]
            core = core[mine] if mine.any() else core[[int(np.argmin(others[core] / avar[core]))]]
            ww = w[core] / w[core].sum()
            intercepts[name] = float(np.sum(ww * (yc[core] - p * x[core])))
            cores[name] = core
        if old and all(abs(intercepts[n] - old[n]) < 1e-9 for n in intercepts):
            break
    return intercepts, cores


def _read_line(name: str, c: float) -> float:
    """Parameter from the log10 intercept ``c`` of its fixed-slope ADEV line (IEEE 952 C.1)."""
    if name == "B":
        return 10.0**c / BI_FACTOR
    tau0 = READ_TAU[name]
    return 10.0 ** (c + SLOPES[name] * math.log10(tau0))


def _fixed_slope_chi2(x, y, w, p) -> float:
    r = y - p * x
    c = np.sum(w * r) / np.sum(w)
    return float(np.sum(w * (r - c) ** 2))


def _regions(x, y, w, name, min_points) -> list[tuple[int, int, float]]:
    """All windows [i, j] (inclusive) of at least `min_points` taus where a line of the slope p
    of term `name` fits (chi-square below its 95% point) and the neighbouring terms do not:
    each line of slope p -+ 1/2 must be rejected at the same level, and for the flat floor of
    B also the best non-negative sum N^2/tau + K^2 tau/3 (the V that a white-plus-random-walk
    curve makes near its minimum, the classic false floor). So a region is only claimed where
    the data need that term; where the intervals are wide every slope fits and none is."""
    p = SLOPES[name]
    neighbours = [q for q in (p - 0.5, p + 0.5) if -1.0 <= q <= 1.0]
    n = x.size
    crits = scipy.stats.chi2.ppf(_REGION_LEVEL, np.maximum(np.arange(n + 1), 1))  # by dof
    out = []
    for i in range(n):
        for j in range(i + min_points - 1, n):
            sl = slice(i, j + 1)
            k = j - i + 1
            crit = crits[k - 1]
            chi = _fixed_slope_chi2(x[sl], y[sl], w[sl], p)
            if chi > crit:
                continue
            if any(_fixed_slope_chi2(x[sl], y[sl], w[sl], q) <= crit for q in neighbours):
                continue
            if name == "B" and _neighbours_chi2(x[sl], y[sl], w[sl], neighbours) <= crits[k - 2]:
                continue
            out.append((i, j, chi))
    return out


def _neighbours_chi2(x, y, w, slopes) -> float:
    """Chi-square (in log10 ADEV, weights w) of the best non-negative sum of power laws
    ADEV^2 = sum_q a_q tau^(2q) over the points, by NNLS on the AVAR with relative errors
    2 ln(10) / sqrt(w) (the linearisation of the log10 ADEV errors), polished in log space."""
    tau = 10.0**x
    avar = 10.0 ** (2 * y)
    rel = 2.0 * math.log(10.0) / np.sqrt(w)
    A = np.stack([tau ** (2 * q) for q in slopes], axis=1)
    a = _solve(A, avar, avar * rel)
    model = np.maximum(A @ a, 1e-300 * avar)
    return float(np.sum(w * (0.5 * np.log10(model) - y) ** 2))


def _assign_regions(candidates, comps) -> dict[str, tuple[int, int]]:
    """Disjoint regions in the order Q, N, B, K, R maximising covered taus minus a penalty per
    region (ties: the smaller total chi-square)."""
    # state: index of the last tau used -> (score, -chi2, assignment)
    states: dict[int, tuple[float, float, dict]] = {-1: (0.0, 0.0, {})}
    for name in comps:
        new = dict(states)
        for last, (score, negchi, asg) in states.items():
            for i, j, chi in candidates[name]:
                if i <= last:
                    continue
                cand = (score + (j - i + 1) - _REGION_PENALTY, negchi - chi, {**asg, name: (i, j)})
                if j not in new or cand[:2] > new[j][:2]:
                    new[j] = cand
        states = new
    best = max(states.values(), key=lambda s: s[:2])
    return best[2]


# ----------------------------------------------------------------------------- least squares


def lsq_fit(av, *, components="QNBKR", weights: str = "edf", bootstrap: int = 0, seed=None,
            level: float = 0.9) -> Estimate:
    """Non-negative least squares of eq. (14) on an Allan variance curve.

    The AVAR is linear in the squared parameters, ``AVAR(tau) = A(tau) @ theta^2`` with the
    unit curves ``A = theory.component_avar(NoiseParams(1, 1, 1, 1, 1), tau)`` (eq. (14) of
    Siraya 2020), so ``theta^2 >= 0`` solves a weighted NNLS problem (Lawson-Hanson,
    ``scipy.optimize.nnls``).

    Parameters
    ----------
    av : AllanVariance
        One channel, more taus than components; AVAR in ``u^2``.
    components : str or iterable
        Terms to fit; the others are fixed at 0.
    weights : "edf" or "relative"
        ``"relative"``: minimise ``sum ((model - avar)/avar)^2``, the allan-variance package's
        ``estimate_parameters`` (same numbers). ``"edf"``: minimise
        ``sum (model - avar)^2 / var`` with the chi-square variance of each estimate,
        ``var = 2 model^2 / edf`` (the chi-square law of AVAR estimates with the Greenhall-Riley
        edf, NIST SP 1065; Greenhall & Riley, PTTI 2003), evaluated at the model and
        iterated to convergence (iteratively reweighted; weighting at the data would favour
        the points that happened to come out low).
    bootstrap : int
        If > 0, intervals from a parametric bootstrap: this many series simulated from the
        fit (:func:`noisefit.simulate`, same n and dt), their AVAR at the same taus and the
        same noise types, refitted; percentile intervals. Otherwise intervals from the
        linearised covariance of ``theta^2`` (scaled by the residual variance for
        ``"relative"``), which ignores the correlation between taus and is therefore too
        narrow (design.md: about x1.8).
    seed : int, numpy Generator or None
        For the bootstrap.
    level : float
        Confidence level of the intervals.

    Returns
    -------
    Estimate with method ``"lsq_fit[edf]"`` / ``"lsq_fit[relative]"`` (``+bootstrap``).
    A term estimated at the bound is 0.0 with an interval ``(0, hi)``.
    """
    comps = parse_components(components)
    av = _check_av(av, "lsq_fit", min_taus=len(comps) + 1)
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: use 'edf' (chi-square variance of each AVAR "
                         "estimate, the default) or 'relative' (the allan-variance package)")
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, (int, np.integer)) or bootstrap < 0:
        raise ValueError(f"bootstrap={bootstrap!r} must be a non-negative int (number of "
                         "simulated refits, e.g. 200)")
    level = _check_level(level)
    A = _design(av.tau, comps)
    x, sigma, n_iter = _nnls(A, av.avar, av.edf, weights)
    cov = _covariance(A, av.avar, x, sigma, weights)
    z = scipy.stats.norm.ppf(0.5 * (1 + level))
    values = {n: 0.0 for n in NAMES}
    intervals: dict[str, Any] = {n: None for n in NAMES}
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    for k, name in enumerate(comps):
        values[name] = float(math.sqrt(x[k]))
    intervals.update(_lin_intervals(x, sd, z, comps))
    method = f"lsq_fit[{weights}]"
    details = {"components": comps, "weights": weights, "theta2": x, "covariance": cov,
               "prediction": A @ x, "tau": av.tau.copy(), "iterations": n_iter, "level": level,
               "chi2": float(np.sum(((A @ x - av.avar) / sigma) ** 2))}
    params = NoiseParams(**values)
    if bootstrap:
        draws = _bootstrap(av, params, comps, weights, int(bootstrap), seed)
        q = [50 * (1 - level), 50 * (1 + level)]
        for k, name in enumerate(comps):
            lo, hi = np.percentile(draws[:, k], q)
            intervals[name] = (float(lo), float(hi))
        details["bootstrap"] = draws
        details["linearised_intervals"] = _lin_intervals(x, sd, z, comps)
        method += "+bootstrap"
    return Estimate(params=params, intervals=intervals, method=method, details=details,
                    units=av.units, level=level)


def _lin_intervals(x, sd, z, comps):
    return {name: (math.sqrt(max(x[k] - z * sd[k], 0.0)), math.sqrt(x[k] + z * sd[k]))
            for k, name in enumerate(comps)}


def _design(tau, comps) -> np.ndarray:
    """Unit curves of eq. (14), columns in `comps` order (u^2 per unit squared parameter)."""
    from noisefit import theory

    unit = theory.component_avar(NoiseParams(1.0, 1.0, 1.0, 1.0, 1.0), np.asarray(tau))
    return np.stack([np.asarray(unit[n], dtype=np.float64) for n in comps], axis=1)


def _nnls(A, avar, edf, weights):
    """Solve for theta^2 >= 0; return (theta^2, sd used for each residual, iterations)."""
    if weights == "relative":
        sigma = avar.copy()
        return _solve(A, avar, sigma), sigma, 1
    sigma = avar * np.sqrt(2.0 / edf)
    x = _solve(A, avar, sigma)
    floor = 1e-12 * avar  # a model that is 0 at some tau would give that tau infinite weight
    for it in range(1, _MAX_IRLS + 1):
        model = np.maximum(A @ x, floor)
        sigma = model * np.sqrt(2.0 / edf)
        x_new = _solve(A, avar, sigma)
        if np.allclose(x_new, x, rtol=1e-10, atol=1e-300):
            return x_new, sigma, it
        x = x_new
    return x, sigma, _MAX_IRLS


def _solve(A, b, sigma) -> np.ndarray:
    """NNLS of (A / sigma) x = b / sigma, with the columns scaled to unit norm for conditioning
    (the unit curves span many decades; scaling does not change the solution)."""
    As = A / sigma[:, None]
    bs = b / sigma
    norms = np.linalg.norm(As, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    xs, _ = scipy.optimize.nnls(As / norms, bs, maxiter=50 * A.shape[1])
    return xs / norms


def _covariance(A, avar, x, sigma, weights) -> np.ndarray:
    """Linearised covariance of theta^2: (A' W A)^-1 with W = 1/sigma^2, times the residual
    variance per degree of freedom for relative weights (whose scale is unknown)."""
    As = A / sigma[:, None]
    norms = np.linalg.norm(As, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    An = As / norms
    cov = np.linalg.pinv(An.T @ An) / np.outer(norms, norms)
    if weights == "relative":
        dof = max(A.shape[0] - A.shape[1], 1)
        cov = cov * float(np.sum(((A @ x - avar) / sigma) ** 2)) / dof
    return cov


def _bootstrap(av, params, comps, weights, n_boot, seed) -> np.ndarray:
    """(n_boot, len(comps)) refitted parameters from series simulated at `params`."""
    from noisefit._rng import as_generator
    from noisefit.avar import allan_variance
    from noisefit.simulate import simulate

    rng = as_generator(seed)
    A = _design(av.tau, comps)
    out = np.empty((n_boot, len(comps)))
    for b in range(n_boot):
        y = simulate(params, av.n_samples, av.dt, seed=rng)
        avb = allan_variance(y, av.dt, taus=av.tau, overlapping=av.overlapping, alpha=av.alpha)
        xb, _, _ = _nnls(A, avb.avar, avb.edf, weights)
        out[b] = np.sqrt(xb)
    return out


# ----------------------------------------------------------------------------- validation


def _check_av(av, func: str, *, min_taus: int):
    from noisefit.avar import AllanVariance

    if not isinstance(av, AllanVariance):
        raise TypeError(f"{func}: av must be a noisefit.AllanVariance (from "
                        f"noisefit.allan_variance(y, dt) or AllanVariance.from_curve), not "
                        f"{type(av).__name__}")
    if av.avar.ndim != 1:
        raise ValueError(f"{func}: av has {av.n_channels} channels; fit one at a time with "
                         "av.channel(i)")
    if av.tau.size < min_taus:
        raise ValueError(f"{func}: av has {av.tau.size} tau(s); this fit needs at least {min_taus} "
                         "(use a longer record or a denser grid, e.g. taus='octave' or 'dense')")
    bad = ~(np.isfinite(av.avar) & (av.avar > 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{func}: av.avar must be positive and finite; {int(bad.sum())} value(s) "
                         f"are not (first at tau = {av.tau[i]:g} s): is the signal constant?")
    return av


def _check_level(level) -> float:
    if isinstance(level, bool) or not isinstance(level, (int, float, np.floating)) \
            or not 0 < float(level) < 1:
        raise ValueError(f"level={level!r} must be a probability strictly between 0 and 1, "
                         "e.g. 0.9")
    return float(level)
