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

import math
import warnings
from typing import Any, NamedTuple

import numpy as np
import scipy.optimize
import scipy.stats

from noisefit.params import BI_FACTOR, NAMES, NoiseParams, parse_components
from noisefit.predictive import EdfPredictive
from noisefit.quantities import datasheet_values  # noqa: F401  (its old home, for one release)
from noisefit.results import Estimate
from noisefit.validation import check_bool, check_level, check_units

__all__ = ["Estimate", "slope_fit", "lsq_fit", "lsq_params", "SLOPES", "READ_TAU",
           "SlopeDiagnostics", "LsqDiagnostics", "ModelRejectedWarning"]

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


class ModelRejectedWarning(UserWarning):
    """The fitted model does not explain the AVAR curve (chi-square p-value below 0.001)."""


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


class LsqDiagnostics(NamedTuple):
    """The least squares' own numbers: ``theta2`` (squared parameters, ``components``
    order) and their linearised ``covariance``; the fitted AVAR ``prediction`` at ``tau``;
    IRLS ``iterations``; ``chi2`` on ``dof`` degrees of freedom (edf weights: the chi-square
    variance of each estimate; taus treated as independent) and its ``p_value``; ``warning``
    ("" or why the model is rejected); ``bootstrap`` draws and ``linearised_intervals`` with
    a bootstrap (else None)."""

    components: tuple
    weights: str
    theta2: np.ndarray
    covariance: np.ndarray
    prediction: np.ndarray
    tau: np.ndarray
    iterations: int
    chi2: float
    dof: int
    p_value: float
    warning: str
    tau_range: tuple
    bootstrap: np.ndarray | None = None
    linearised_intervals: dict | None = None


#: lsq_fit warns (ModelRejectedWarning) when the chi-square p-value is below this
REJECT_P = 1e-3


# ----------------------------------------------------------------------------- slope reading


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
    av = _check_av(_select(av, tau_min, tau_max), "slope_fit", min_taus=3)
    comps = parse_components(components)
    level = check_level(level)
    refine = check_bool(refine, "refine")
    units = av.units if units is None else check_units(units)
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
    regions, windows, lines, reasons, bounds = {}, {}, {}, {}, {}
    upper = {n: False for n in NAMES}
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
            bounds[name] = _tangent_bound(name, x, y, yhi, level)
            intervals[name] = (0.0, bounds[name]["bound"])
            upper[name] = True
            reasons[name] += (f"; upper bound {bounds[name]['bound']:.4g}: the highest slope "
                              f"{p:+g} line below the {level:g} upper confidence limits of the "
                              f"ADEV, touching at tau = {bounds[name]['touch_tau']:.4g} s")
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
    diag = SlopeDiagnostics(components=comps, regions=regions, windows=windows, lines=lines,
                            reasons=reasons, tau_range=(float(av.tau[0]), float(av.tau[-1])),
                            bounds=bounds)
    method = "slope_fit" if refine else "slope_fit[plain]"
    return Estimate(params=NoiseParams(**values), intervals=intervals, method=method,
                    diagnostics=diag, units=units, level=level, upper_limits=upper)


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


def lsq_fit(av, *, components="QNBKR", weights: str = "edf", bootstrap: int = 0, seed=0,
            level: float = 0.9, tau_min: float | None = None, tau_max: float | None = None,
            units: str | None = None) -> Estimate:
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
    tau_min, tau_max : float or None, s
        Fit only this part of the curve (default: all of it).
    units : rate units of the data; None: ``av.units``.

    Returns
    -------
    Estimate with method ``"lsq_fit[edf]"`` / ``"lsq_fit[relative]"`` (``+bootstrap``).
    A term estimated at the bound is 0.0 with an interval ``(0, hi)``, marked as an upper
    limit. ``diagnostics`` (:class:`LsqDiagnostics`) has the chi-square of the fit with its
    degrees of freedom and p-value; below ``REJECT_P = 0.001`` a ModelRejectedWarning says
    that eq. (14) does not explain the curve (edf weights), and ``predictive``
    (:class:`~noisefit.predictive.EdfPredictive`) names the taus it misses.
    """
    comps = parse_components(components)
    av = _check_av(_select(av, tau_min, tau_max), "lsq_fit", min_taus=len(comps) + 1)
    units = av.units if units is None else check_units(units)
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: use 'edf' (chi-square variance of each AVAR "
                         "estimate, the default) or 'relative' (the allan-variance package)")
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, (int, np.integer)) or bootstrap < 0:
        raise ValueError(f"bootstrap={bootstrap!r} must be a non-negative int (number of "
                         "simulated refits, e.g. 200)")
    level = check_level(level)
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
    chi2 = float(np.sum(((A @ x - av.avar) / sigma) ** 2))
    dof = max(av.tau.size - len(comps), 1)
    p_value = float(scipy.stats.chi2.sf(chi2, dof)) if weights == "edf" else math.nan
    warning = ""
    if p_value < REJECT_P:
        warning = (f"eq. (14) with {''.join(comps)} does not explain this curve: chi-square "
                   f"{chi2:.4g} on {dof} degrees of freedom (chi2/dof = {chi2 / dof:.3g}, "
                   f"p = {p_value:.2g}); the values are not to be trusted where the predictive "
                   "check flags misfit (a filter, a sinusoid, a term the model lacks)")
        warnings.warn(f"lsq_fit: {warning}", ModelRejectedWarning, stacklevel=2)
    params = NoiseParams(**values)
    boot, lin = None, None
    if bootstrap:
        boot = _bootstrap(av, params, comps, weights, int(bootstrap), seed)
        q = [50 * (1 - level), 50 * (1 + level)]
        for k, name in enumerate(comps):
            lo, hi = np.percentile(boot[:, k], q)
            intervals[name] = (float(lo), float(hi))
        lin = _lin_intervals(x, sd, z, comps)
        method += "+bootstrap"
    diag = LsqDiagnostics(components=comps, weights=weights, theta2=x, covariance=cov,
                          prediction=A @ x, tau=av.tau.copy(), iterations=n_iter, chi2=chi2,
                          dof=dof, p_value=p_value, warning=warning,
                          tau_range=(float(av.tau[0]), float(av.tau[-1])), bootstrap=boot,
                          linearised_intervals=lin)
    upper = {n: bool(n in comps and values[n] == 0.0) for n in NAMES}
    return Estimate(params=params, intervals=intervals, method=method, diagnostics=diag,
                    units=units, level=level, upper_limits=upper,
                    predictive=EdfPredictive(av, np.maximum(A @ x, 1e-300 * av.avar)))


def lsq_params(av, components="QNBKR") -> NoiseParams:
    """The lsq_fit point estimate (edf weights) alone, without intervals or warnings: a start
    point or a reference line for the Bayesian paths, which judge the fit by their own
    predictive check."""
    comps = parse_components(components)
    av = _check_av(av, "lsq_params", min_taus=len(comps) + 1)
    x, _, _ = _nnls(_design(av.tau, comps), av.avar, av.edf, "edf")
    return NoiseParams(**{n: (float(math.sqrt(x[comps.index(n)])) if n in comps else 0.0)
                          for n in NAMES})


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
    from noisefit.avar import allan_variance
    from noisefit.simulation import simulate
    from noisefit.validation import as_generator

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


def _select(av, tau_min, tau_max):
    if tau_min is None and tau_max is None:
        return av
    if not hasattr(av, "select"):
        return av  # _check_av names the type
    return av.select(tau_min=tau_min, tau_max=tau_max)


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
