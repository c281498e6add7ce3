"""Non-negative least squares of eq. (14) on an Allan variance curve (:func:`lsq_fit`).

The AVAR of eq. (14) of Siraya 2020,

    AVAR(tau) = 3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2   [u^2],

is linear in the squared parameters ``theta^2``, so ``theta^2 >= 0`` solves a weighted NNLS
problem (Lawson-Hanson, ``scipy.optimize.nnls``): with relative weights (the allan-variance
package's ``estimate_parameters``) or with the chi-square variance ``2 model^2 / edf`` of each
AVAR estimate (Greenhall-Riley edf, NIST SP 1065), iteratively reweighted at the model. The
intervals are linearised (or from a parametric bootstrap) and treat the taus as independent;
the chi-square of the fit tests whether eq. (14) explains the curve at all.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, NamedTuple

import numpy as np
import scipy.optimize
import scipy.stats

from noisefit.classic_input import check_curve, select_taus
from noisefit.params import NAMES, NoiseParams, parse_components
from noisefit.predictive import EdfPredictive
from noisefit.results import Estimate
from noisefit.validation import check_level, check_units

__all__ = ["lsq_fit", "lsq_params", "weighted_nnls", "LsqDiagnostics", "ModelRejectedWarning",
           "REJECT_P", "WEIGHTS"]

WEIGHTS = ("edf", "relative")
#: lsq_fit warns (ModelRejectedWarning) when the chi-square p-value is below this
REJECT_P = 1e-3
_MAX_IRLS = 50


class ModelRejectedWarning(UserWarning):
    """The fitted model does not explain the AVAR curve (chi-square p-value below 0.001)."""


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
    av, comps, units, level = _check_args(av, components, weights, bootstrap, level,
                                          tau_min, tau_max, units)
    A = _design(av.tau, comps)
    x, sigma, n_iter = _nnls(A, av.avar, av.edf, weights)
    cov = _covariance(A, av.avar, x, sigma, weights)
    z = scipy.stats.norm.ppf(0.5 * (1 + level))
    values = {n: 0.0 for n in NAMES}
    values.update({name: float(math.sqrt(x[k])) for k, name in enumerate(comps)})
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    intervals: dict[str, Any] = {n: None for n in NAMES}
    intervals.update(_lin_intervals(x, sd, z, comps))
    method = f"lsq_fit[{weights}]"
    chi2, dof, p_value, warning = _goodness_of_fit(A, x, av.avar, sigma, comps, weights)
    params = NoiseParams(**values)
    boot, lin = None, None
    if bootstrap:
        boot = _bootstrap(av, params, comps, weights, int(bootstrap), seed)
        intervals.update(_percentile_intervals(boot, comps, level))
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


def _check_args(av, components, weights, bootstrap, level, tau_min, tau_max, units):
    """lsq_fit's arguments checked in order: (av restricted to the tau range, components,
    units, level); ValueError naming the fix for a bad weights or bootstrap."""
    comps = parse_components(components)
    av = check_curve(select_taus(av, tau_min, tau_max), "lsq_fit", min_taus=len(comps) + 1)
    units = av.units if units is None else check_units(units)
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: use 'edf' (chi-square variance of each AVAR "
                         "estimate, the default) or 'relative' (the allan-variance package)")
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, (int, np.integer)) or bootstrap < 0:
        raise ValueError(f"bootstrap={bootstrap!r} must be a non-negative int (number of "
                         "simulated refits, e.g. 200)")
    return av, comps, units, check_level(level)


def _goodness_of_fit(A, x, avar, sigma, comps, weights) -> tuple[float, int, float, str]:
    """(chi2, dof, p_value, warning) of the fit: ``chi2 = sum ((A x - avar) / sigma)^2`` on
    ``n_taus - n_components`` degrees of freedom; the p-value for edf weights only (NaN for
    relative ones, whose scale is unknown). Below :data:`REJECT_P` the warning says why and a
    ModelRejectedWarning is issued (attributed to lsq_fit's caller)."""
    chi2 = float(np.sum(((A @ x - avar) / sigma) ** 2))
    dof = max(avar.size - len(comps), 1)
    p_value = float(scipy.stats.chi2.sf(chi2, dof)) if weights == "edf" else math.nan
    warning = ""
    if p_value < REJECT_P:
        warning = (f"eq. (14) with {''.join(comps)} does not explain this curve: chi-square "
                   f"{chi2:.4g} on {dof} degrees of freedom (chi2/dof = {chi2 / dof:.3g}, "
                   f"p = {p_value:.2g}); the values are not to be trusted where the predictive "
                   "check flags misfit (a filter, a sinusoid, a term the model lacks)")
        # stacklevel 3: this helper, lsq_fit, then lsq_fit's caller
        warnings.warn(f"lsq_fit: {warning}", ModelRejectedWarning, stacklevel=3)
    return chi2, dof, p_value, warning


def _percentile_intervals(boot, comps, level) -> dict:
    """Central `level` percentile intervals of the bootstrap refits (columns in `comps` order)."""
    q = [50 * (1 - level), 50 * (1 + level)]
    out = {}
    for k, name in enumerate(comps):
        lo, hi = np.percentile(boot[:, k], q)
        out[name] = (float(lo), float(hi))
    return out


def lsq_params(av, components="QNBKR") -> NoiseParams:
    """The lsq_fit point estimate (edf weights) alone, without intervals or warnings: a start
    point or a reference line for the Bayesian paths, which judge the fit by their own
    predictive check."""
    comps = parse_components(components)
    av = check_curve(av, "lsq_params", min_taus=len(comps) + 1)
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
        return weighted_nnls(A, avar, sigma), sigma, 1
    sigma = avar * np.sqrt(2.0 / edf)
    x = weighted_nnls(A, avar, sigma)
    floor = 1e-12 * avar  # a model that is 0 at some tau would give that tau infinite weight
    for it in range(1, _MAX_IRLS + 1):
        model = np.maximum(A @ x, floor)
        sigma = model * np.sqrt(2.0 / edf)
        x_new = weighted_nnls(A, avar, sigma)
        if np.allclose(x_new, x, rtol=1e-10, atol=1e-300):
            return x_new, sigma, it
        x = x_new
    return x, sigma, _MAX_IRLS


def weighted_nnls(A, b, sigma) -> np.ndarray:
    """Non-negative x minimising ``||(A x - b) / sigma||``: NNLS of (A / sigma) x = b / sigma
    (Lawson-Hanson, ``scipy.optimize.nnls``), with the columns scaled to unit norm for
    conditioning (the unit curves span many decades; scaling does not change the solution).
    Where Lawson-Hanson stops at its iteration cap (nearly collinear columns, e.g. a grid of
    filter or sinusoid shapes), the bounded-variable solver ``scipy.optimize.lsq_linear``
    solves the same problem."""
    As = A / sigma[:, None]
    bs = b / sigma
    norms = np.linalg.norm(As, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    try:
        xs, _ = scipy.optimize.nnls(As / norms, bs, maxiter=50 * A.shape[1])
    except RuntimeError:  # "Maximum number of iterations reached"
        xs = scipy.optimize.lsq_linear(As / norms, bs, bounds=(0.0, np.inf), method="bvls").x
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
