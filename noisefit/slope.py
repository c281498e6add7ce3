"""The slope reading of IEEE Std 952-1997 Annex C (C.1, figure C.10): :func:`slope_fit`.

On the log-log ADEV plot each term of eq. (14) of Siraya 2020,

    AVAR(tau) = 3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2   [u^2],

is a straight line of ADEV slope -1 (Q), -1/2 (N), 0 (B), +1/2 (K), +1 (R) (table C.1). Where
one term dominates (a *region*, decided by the chi-square of the fixed-slope lines against
the Greenhall-Riley confidence intervals), a line of that slope is fitted and read at the
standard tau: Q at sqrt(3) s, N at 1 s, K at 3 s, R at sqrt(2) s; B is the flat floor divided
by ``sqrt(2 ln2/pi) = 0.664`` (:data:`noisefit.params.BI_FACTOR`). A term without a region
gets the tangent upper bound: the highest line of its slope below the upper confidence limits.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import scipy.stats

from noisefit.classic_input import check_curve, select_taus
from noisefit.lsq import weighted_nnls
from noisefit.params import BI_FACTOR, NAMES, NoiseParams, parse_components
from noisefit.results import Estimate
from noisefit.validation import check_bool, check_level, check_units

__all__ = ["slope_fit", "SLOPES", "READ_TAU", "SlopeDiagnostics"]

#: ADEV log-log slope of each term of eq. (14) (IEEE Std 952-1997 Annex C, table C.1).
SLOPES = {"Q": -1.0, "N": -0.5, "B": 0.0, "K": 0.5, "R": 1.0}
#: Averaging time (s) at which the fixed-slope line is read (IEEE Std 952-1997 C.1):
#: ADEV(sqrt 3) = Q, ADEV(1) = N, ADEV(3) = K, ADEV(sqrt 2) = R; B is the floor / 0.664.
READ_TAU = {"Q": math.sqrt(3.0), "N": 1.0, "B": None, "K": 3.0, "R": math.sqrt(2.0)}

_MIN_POINTS = {"Q": 2, "N": 2, "B": 3, "K": 2, "R": 2}  # taus a region needs (a flat floor: 3)
_REGION_LEVEL = 0.95  # chi-square level of the consistency / distinguishability tests
_LINE_TOL = 0.02  # log10 ADEV: how far a region may bend from a pure power law (about 5%)
_MAX_REFINE = 100
_MIN_LEFT = 0.5  # refine: a line is fitted only where the other lines leave >= half the AVAR
_REGION_PENALTY = 0.5  # per region in the assignment score: prefer fewer, longer regions


class SlopeDiagnostics(NamedTuple):
    """The slope reading's own numbers: ``components`` looked for; per identified term
    ``regions`` (taus the line was fitted on), ``windows`` (the region's full tau span) and
    ``lines`` (slope, log10_intercept, tau, read_tau, read_adev: for plotting); ``reasons``
    why a term has no region; ``tau_range`` (s) of the curve read; ``bounds``: per term
    without a region its tangent upper bound (slope, log10_intercept, touch_tau, read_tau,
    bound, level; for B also ``min_adev_reading``, the ADEV minimum / 0.664)."""

    components: tuple
    regions: dict
    windows: dict
    lines: dict
    reasons: dict
    tau_range: tuple
    bounds: dict = {}


def slope_fit(av, *, components="QNBKR", level: float = 0.9, refine: bool = True,
              tau_min: float | None = None, tau_max: float | None = None,
              units: str | None = None) -> Estimate:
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
    tau_min, tau_max : float or None, s
        Read only this part of the curve (default: all of it).
    units : rate units of the data; None: ``av.units``.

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

    5. A requested term without a region is ``None`` (not identified as a number, never 0),
       with the reason in ``diagnostics.reasons``, but it gets the *tangent bound* the curve
       implies: the term's AVAR is part of the total at every tau, so its line of slope
       ``p`` lies below the ADEV everywhere; the highest such line that stays below the
       upper `level` confidence limits of the ADEV (``av.ci(level)``, each a one-sided
       ``(1 + level)/2`` bound) at every tau is read at the standard tau. The interval is
       ``(0, bound)`` and ``upper_limits[name]`` is True. For B (slope 0) this is the lowest upper
       confidence limit of the ADEV (at or near its minimum) / 0.664: where the floor is not
       flat, B is read at the minimum as an upper bound (the plain ``min ADEV / 0.664`` is in
       ``diagnostics.bounds["B"]["min_adev_reading"]``). ``diagnostics.bounds`` has the
       line and the tau it touches.

    ``diagnostics.regions[name]`` holds the taus used and
    ``diagnostics.lines[name]`` the slope, log10 intercept, taus, read-off tau and read-off
    ADEV, for plotting (:class:`SlopeDiagnostics`).

    Returns
    -------
    Estimate with method ``"slope_fit"`` (``"slope_fit[plain]"`` without refine).
    """
    av, comps, level, refine, units = _check_args(av, components, level, refine, tau_min,
                                                  tau_max, units)
    curve = _log_curve(av, level)
    candidates = {name: _regions(curve.x, curve.y, curve.w, name, _MIN_POINTS[name])
                  for name in comps}
    chosen = _assign_regions(candidates, comps)
    values, intervals, upper, diag = _read_terms(av, curve, comps, candidates, chosen, refine,
                                                 level)
    method = "slope_fit" if refine else "slope_fit[plain]"
    return Estimate(params=NoiseParams(**values), intervals=intervals, method=method,
                    diagnostics=diag, units=units, level=level, upper_limits=upper)


def _check_args(av, components, level, refine, tau_min, tau_max, units):
    """slope_fit's arguments checked in order: (av restricted to the tau range, components,
    level, refine, units)."""
    av = check_curve(select_taus(av, tau_min, tau_max), "slope_fit", min_taus=3)
    comps = parse_components(components)
    level = check_level(level)
    refine = check_bool(refine, "refine")
    units = av.units if units is None else check_units(units)
    return av, comps, level, refine, units


class _LogCurve(NamedTuple):
    """The ADEV curve in log10: ``x = log10 tau`` (s), ``y = log10 ADEV`` (u), the line-fit
    weights ``w = 1 / (s^2 + 0.02^2)`` (``s`` half the width of the 68.3% interval in log10),
    and ``ylo``, ``yhi``: log10 of the bounds of the `level` confidence intervals."""

    x: np.ndarray
    y: np.ndarray
    w: np.ndarray
    ylo: np.ndarray
    yhi: np.ndarray


def _log_curve(av, level) -> _LogCurve:
    """The curve of `av` in log10 with its weights and `level` interval bounds (Greenhall-Riley
    edf, ``av.ci``)."""
    x = np.log10(av.tau)
    y = np.log10(av.adev)
    lo68, hi68 = av.ci(0.683)
    sig = 0.5 * (np.log10(hi68) - np.log10(lo68))
    w = 1.0 / (sig**2 + _LINE_TOL**2)
    lo_l, hi_l = av.ci(level)
    return _LogCurve(x, y, w, np.log10(lo_l), np.log10(hi_l))


def _read_terms(av, curve, comps, candidates, chosen, refine, level):
    """(values, intervals, upper_limits, SlopeDiagnostics): each requested term read off its
    fixed-slope line where it has a region, else None with its tangent upper bound."""
    intercepts, cores = _read_lines(curve.x, curve.y, curve.w, chosen, refine)
    values: dict[str, Any] = {n: 0.0 for n in NAMES}
    intervals: dict[str, Any] = {n: None for n in NAMES}
    regions, windows, lines, reasons, bounds = {}, {}, {}, {}, {}
    upper = {n: False for n in NAMES}
    for name in comps:
        if name not in chosen:
            values[name] = None
            bounds[name], reasons[name] = _bound_term(name, curve, level, bool(candidates[name]))
            intervals[name] = (0.0, bounds[name]["bound"])
            upper[name] = True
            continue
        i, j = chosen[name]
        sl = cores[name]
        values[name], intervals[name], lines[name] = _line_term(name, av.tau, curve, sl,
                                                                intercepts[name])
        regions[name] = av.tau[sl].copy()
        windows[name] = av.tau[i:j + 1].copy()
    diag = SlopeDiagnostics(components=comps, regions=regions, windows=windows, lines=lines,
                            reasons=reasons, tau_range=(float(av.tau[0]), float(av.tau[-1])),
                            bounds=bounds)
    return values, intervals, upper, diag


def _line_term(name, tau, curve, sl, c) -> tuple[float, tuple[float, float], dict]:
    """(value, interval, line) of term `name` from the log10 intercept `c` of its line fitted
    on the taus `sl`: the interval is the same weighted mean of the points' interval bounds,
    moved by the same neighbour correction as y (IEEE 952 C.1 read-off)."""
    p = SLOPES[name]
    x, y, w = curve.x, curve.y, curve.w
    ww = w[sl] / w[sl].sum()
    shift = c - float(np.sum(ww * (y[sl] - p * x[sl])))
    c_lo = float(np.sum(ww * (curve.ylo[sl] - p * x[sl]))) + shift
    c_hi = float(np.sum(ww * (curve.yhi[sl] - p * x[sl]))) + shift
    tau0 = READ_TAU[name]
    line = {"slope": p, "log10_intercept": c, "tau": tau[sl].copy(), "read_tau": tau0,
            "read_adev": 10 ** c if tau0 is None else 10 ** (c + p * math.log10(tau0))}
    return _read_line(name, c), (_read_line(name, c_lo), _read_line(name, c_hi)), line


def _bound_term(name, curve, level, has_candidates) -> tuple[dict, str]:
    """(tangent bound, reason) for a requested term without a region."""
    p = SLOPES[name]
    bound = _tangent_bound(name, curve.x, curve.y, curve.yhi, level)
    if has_candidates:
        reason = (f"the taus where a slope {p:+g} line fits are better explained "
                  "by the neighbouring terms' regions")
    else:
        near = " and ".join(f"{q:+g}" for q in (p - 0.5, p + 0.5) if -1 <= q <= 1)
        reason = (f"no run of >= {_MIN_POINTS[name]} taus where the ADEV slope is "
                  f"consistent with {p:+g} and, within the confidence intervals, not "
                  f"with {near}" + (" nor their sum" if name == "B" else ""))
    reason += (f"; upper bound {bound['bound']:.4g}: the highest slope "
               f"{p:+g} line below the {level:g} upper confidence limits of the "
               f"ADEV, touching at tau = {bound['touch_tau']:.4g} s")
    return bound, reason


def _tangent_bound(name, x, y, yhi, level) -> dict:
    """The highest line of term `name`'s ADEV slope below the upper confidence limits ``yhi``
    (log10) at every tau, read at the standard tau (IEEE 952 C.1; B: the floor / 0.664)."""
    p = SLOPES[name]
    gap = yhi - p * x
    k = int(np.argmin(gap))
    c = float(gap[k])
    tau0 = READ_TAU[name]
    out = {"slope": p, "log10_intercept": c, "touch_tau": float(10.0 ** x[k]),
           "read_tau": tau0, "bound": _read_line(name, c), "level": level}
    if name == "B":
        out["min_adev_reading"] = float(10.0 ** np.min(y)) / BI_FACTOR
    return out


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
    a = weighted_nnls(A, avar, avar * rel)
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
