"""Priors, starting values and the likelihood maximum of an AVAR model with extra terms.

Priors (log-uniform in each parameter, on the box; :func:`model_prior`):

* the five: :func:`noisefit.priors.default_prior` (bounds and knee from the curve);
* ``GaussMarkov.sigma`` and ``Sinusoid.A``: ``[0.01 sqrt(min avar), 10 sqrt(max avar)]`` [u]
  (a GM's AVAR peaks at 0.381 sigma^2, a sinusoid's at 0.525 A^2);
* ``GaussMarkov.Tc``: ``[dt, T/2]`` s (T the record length);
* ``Sinusoid.f0``: ``[4/T, 0.5/dt]`` Hz (a period longer than a quarter of the record is a
  drift; above Nyquist the interval means alias);
* ``LowPass.a``: ``[1e-3, 0.995]``.
* ``FlickerPM.h1``: ``[1e-4, 100] x cap``, ``cap = min over tau of avar / u_h1(tau)``
  [u^2 s^2], u_h1 its AVAR per unit h1 (the factors of the amplitudes' 0.01 and 10, squared:
  h1 is a variance), with a knee at ``cap`` of power 1 (``LogUniformPrior.knee_power``):
  log-uniform above the h1 that alone explains the AVAR at its most constraining tau and
  uniform in h1 below it, the default prior's rule for the five (uniform in the variance a
  term adds). Without the knee, white PM's knee held Q up while h1, on the same tau^-1 slope
  of the ADEV, had four flat decades below: on 120 clocks with all five power laws and the
  default prior, h1's 90% interval covered its truth in 0.733, with 17 upper limits below
  the truth; with it 0.867 and 1 (benchmarks/README.md, clock calibration).

The start takes the shapes (Tc, f0, a, L) from a grid and the amplitudes from a weighted
non-negative least-squares fit of the mean curve (weights ``1 / (avar sqrt(2/edf))``);
:func:`fit_max` then finds the log posterior mode (L-BFGS-B with the JAX gradient of
:class:`noisefit.avar_model_likelihood.ModelLikelihood`), rebuilds the likelihood's tensor at
the shapes found there (the plug-in shapes) and maximises once more, and records the
Bayesian information criterion ``BIC = -2 log L_max + k ln(n_tau)`` and the taus where the
predictive check at the maximum flags misfit (p < MISFIT_P).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from noisefit import theory
from noisefit._lbfgsb import minimize_bounded
from noisefit.avar_model_likelihood import ModelLikelihood
from noisefit.avar_model_terms import GM_PEAK_TC, MA_MAX_L, SIN_PEAK_F0TAU, AvarModel
from noisefit.lsq import weighted_nnls
from noisefit.priors import LogUniformPrior, default_prior
from noisefit.theory_extra import moving_average_unit

__all__ = ["model_prior", "ModelMax", "fit_max"]


def model_prior(av, model: AvarModel, base: LogUniformPrior | None = None) -> LogUniformPrior:
    """The default prior of a model (module docstring)."""
    base = default_prior(av, model.components) if base is None else base.subset(model.components)
    avar = np.asarray(av.avar, dtype=float)
    T = av.n_samples * av.dt
    amp = (0.01 * math.sqrt(avar.min()), 10.0 * math.sqrt(avar.max()))
    bounds, knee, power = dict(base.bounds), dict(base.knee), dict(base.knee_power)
    if "N" in bounds and any(t.IS_FILTER for t in model.extra):
        bounds["N"] = _filtered_n_bounds(av, model)
    for key, t in zip(model.keys, model.extra):
        if isinstance(t, theory.GaussMarkov):
            bounds[f"{key}.sigma"] = amp
            bounds[f"{key}.Tc"] = (av.dt, T / 2)
        elif isinstance(t, theory.Sinusoid):
            bounds[f"{key}.A"] = amp
            bounds[f"{key}.f0"] = (4.0 / T, 0.5 / av.dt)
        elif isinstance(t, theory.LowPass):
            bounds[f"{key}.a"] = (1e-3, 0.995)
        elif isinstance(t, theory.FlickerPM):
            cap = float(np.min(avar / _fpm_unit_np(av, t)))
            bounds[f"{key}.h1"] = (1e-4 * cap, 100.0 * cap)
            knee[f"{key}.h1"], power[f"{key}.h1"] = cap, 1.0
    return LogUniformPrior({n: bounds[n] for n in model.names}, knee, power)


def _filtered_n_bounds(av, model: AvarModel) -> tuple[float, float]:
    """N's bounds where a filter term divides white noise at the first taus: the default
    prior's rule (PRIOR_LO, PRIOR_HI times min over tau of sqrt(avar / unit_N)), with unit_N
    the white-noise curve through the strongest filter the model's prior allows (a moving
    average of max(L, MA_MAX_L) taps, a LowPass at a = 0.995). The unfiltered unit curve
    would cap N at the filtered AVAR of m = 1, below the sensor's true N (a 13-tap moving
    average puts AVAR(1) 169x under the white line, and the cap 13x under the truth)."""
    from noisefit.priors import PRIOR_HI, PRIOR_LO

    avar = np.asarray(av.avar, float)
    m = np.rint(np.asarray(av.tau, float) / av.dt).astype(np.int64)
    unit = 1.0 / (m * av.dt)
    for t in model.extra:
        if isinstance(t, theory.MovingAverage):
            unit = np.minimum(unit, moving_average_unit(m, max(int(t.L), MA_MAX_L)) / av.dt)
        elif isinstance(t, theory.LowPass):
            unit = np.minimum(unit, _lp_unit_np(0.995, m, av.dt))
    base = float(np.min(np.sqrt(avar / unit)))
    return base * PRIOR_LO, base * PRIOR_HI


def _fpm_unit_np(av, term) -> np.ndarray:
    """FlickerPM's AVAR per unit h1 (s^-2) at the curve's taus (its f_h fixed)."""
    from noisefit.theory_flicker_pm import flicker_pm_unit_avar

    return flicker_pm_unit_avar(np.asarray(av.tau, float), float(term.f_h))


def _lp_unit_np(a, m, dt):
    """AVAR per N^2 of LowPass(a)-filtered white noise at m (NumPy; the AR(1) formula)."""
    m = np.asarray(m, dtype=float)
    return (m * (1 - a * a) - 3 * a + 4 * a ** (m + 1) - a ** (2 * m + 1)) / (
        m * m * dt * (1 - a * a))


def _unit_columns(av) -> dict:
    """The five terms' unit mean curves (AVAR per Q^2, N^2, B^2, K^2, R^2) at the curve's taus."""
    tau = np.asarray(av.tau, float)
    m = np.rint(tau / av.dt).astype(np.int64)
    return {"Q": 3.0 / tau**2, "N": 1.0 / tau, "B": theory.flicker_unit(m), "K": tau / 3.0,
            "R": tau**2 / 2.0}


def _term_unit(av, t) -> tuple[bool, np.ndarray]:
    """(is_filter, column) of an extra term at fixed shape: a filter's white-noise curve per
    N^2, which replaces N's column, or the unit curve of the term's own amplitude."""
    tau = np.asarray(av.tau, float)
    m = np.rint(tau / av.dt).astype(np.int64)
    if isinstance(t, theory.LowPass):
        return True, _lp_unit_np(float(t.a), m, av.dt)
    if isinstance(t, theory.MovingAverage):
        return True, moving_average_unit(m, t.L) / av.dt
    if isinstance(t, theory.GaussMarkov):
        r = tau / float(t.Tc)
        return False, np.where(r < 1e-3, r / 3.0, (2 * r - 3 + 4 * np.exp(-r) - np.exp(-2 * r))
                               / np.maximum(r, 1e-300) ** 2)
    if isinstance(t, theory.Sinusoid):
        x = math.pi * float(t.f0) * tau
        return False, np.sin(x) ** 4 / x**2
    if isinstance(t, theory.FlickerPM):
        return False, _fpm_unit_np(av, t)
    raise TypeError(f"no unit curve for the term {t!r}")


def _assemble(base: dict, components, units) -> np.ndarray:
    """The design matrix (n_tau, d_amp): the five's columns in `components` order (N's through
    the last filter among `units`), then each amplitude term's column in order."""
    cols = dict(base)
    extra = []
    for is_filter, col in units:
        if is_filter:
            cols["N"] = col
        else:
            extra.append(col)
    return np.stack([np.asarray(cols[n], float) for n in components] + extra, axis=1)


def _design(av, model, shapes):
    """Unit mean curves (n_tau, d_amp) of each amplitude at fixed shapes."""
    return _assemble(_unit_columns(av), model.components, [_term_unit(av, t) for t in shapes])


def _shape_grids(av, model: AvarModel, prior: LogUniformPrior, fixed_l: bool) -> list:
    """One list of candidate shape terms per extra term of `model` (Tc, f0 from the taus
    inside the prior box; LowPass a on a fixed grid; MovingAverage L = 2..16 unless given)."""
    tau = np.asarray(av.tau, float)
    grids = []
    for key, t in zip(model.keys, model.extra):
        if isinstance(t, theory.GaussMarkov):
            lo, hi = prior.bounds[f"{key}.Tc"]
            g = np.unique(np.clip(np.concatenate([tau / GM_PEAK_TC, tau / 4, tau]), lo * 1.01, hi * 0.99))
            grids.append([theory.GaussMarkov(1.0, float(v)) for v in g])
        elif isinstance(t, theory.Sinusoid):
            lo, hi = prior.bounds[f"{key}.f0"]
            peak_f0 = SIN_PEAK_F0TAU / tau
            base = np.concatenate([peak_f0, peak_f0 * 2 ** 0.5,
                                   0.5 / av.dt * np.array([0.5, 0.7, 0.9, 0.99])])
            g = np.unique(np.clip(base, lo * 1.01, hi * 0.99))
            grids.append([theory.Sinusoid(1.0, float(v)) for v in g])
        elif isinstance(t, theory.LowPass):
            grids.append([theory.LowPass(v) for v in (0.01, 0.1, 0.25, 0.4, 0.55, 0.7, 0.8, 0.9,
                                                       0.95, 0.98)])
        elif isinstance(t, theory.MovingAverage) and t.L == 2 and not fixed_l:
            grids.append([theory.MovingAverage(L) for L in range(2, MA_MAX_L + 1)])
        else:
            grids.append([t])
    return grids


def _start_values(model: AvarModel, shapes, coef) -> dict:
    """Linear start values (name -> value) from the NNLS amplitudes `coef` (squared, in
    :func:`_design`'s column order) at the shape terms `shapes`."""
    vals = {}
    k = 0
    for n in model.components:
        vals[n] = math.sqrt(coef[k]) if coef[k] > 0 else 0.0
        k += 1
    for key, t in zip(model.keys, shapes):
        if isinstance(t, theory.GaussMarkov):
            vals[f"{key}.sigma"] = math.sqrt(max(coef[k], 0.0))
            vals[f"{key}.Tc"] = float(t.Tc)
            k += 1
        elif isinstance(t, theory.Sinusoid):
            vals[f"{key}.A"] = math.sqrt(max(coef[k], 0.0))
            vals[f"{key}.f0"] = float(t.f0)
            k += 1
        elif isinstance(t, theory.LowPass):
            vals[f"{key}.a"] = float(t.a)
        elif isinstance(t, theory.FlickerPM):
            vals[f"{key}.h1"] = max(float(coef[k]), 0.0)   # h1 itself, not squared
            k += 1
    return vals


def start_sd(av) -> np.ndarray:
    """The standard error the starts weight each AVAR estimate by, ``avar sqrt(2/edf)``
    (u^2; Greenhall's edf, 1 where it is not known)."""
    edf = np.asarray(av.edf, float)
    return np.asarray(av.avar, float) * np.sqrt(2.0 / np.where(np.isfinite(edf) & (edf > 0),
                                                               edf, 1.0))


def _residual_bounds(base, components, units, idx, bw, sig, chunk: int = 8192) -> np.ndarray:
    """A lower bound of each grid combination's weighted NNLS residual: the unconstrained
    least-squares residual ``|bw|^2 - |Q' bw|^2`` (Q from the QR of the weighted design, whose
    span contains the columns'), batched. Evaluating the NNLS in ascending order of the bound
    and stopping where it passes the best residual found gives the same minimum as the full
    scan, at a few NNLS solves instead of one per combination (381,480 for the ADIS16405
    accelerometer's four extra terms)."""
    filt = [k for k, u in enumerate(units) if u[0][0]]   # a grid holds one kind of term
    amp = [k for k, u in enumerate(units) if not u[0][0]]
    fixed = np.stack([np.asarray(base[n], float) for n in components], axis=1) / sig[:, None]
    n_pos = components.index("N") if "N" in components else None
    banks = [np.stack([c for _, c in u]) / sig for u in units]   # (n_grid_k, n_tau)
    out = np.empty(idx.shape[0])
    for s0 in range(0, idx.shape[0], chunk):
        ii = idx[s0:s0 + chunk]
        X = np.broadcast_to(fixed, (ii.shape[0],) + fixed.shape).copy()
        if filt and n_pos is not None:
            X[:, :, n_pos] = banks[filt[-1]][ii[:, filt[-1]]]
        if amp:
            X = np.concatenate([X] + [banks[k][ii[:, k]][:, :, None] for k in amp], axis=2)
        norms = np.linalg.norm(X, axis=1, keepdims=True)
        q, _ = np.linalg.qr(X / np.where(norms > 0, norms, 1.0))
        out[s0:s0 + chunk] = bw @ bw - np.sum(np.einsum("cnd,n->cd", q, bw) ** 2, axis=1)
    return out


def _grid_start(av, model: AvarModel, prior: LogUniformPrior, fixed_l: bool = False):
    """Shapes (Tc, f0, a) from a grid, amplitudes from a weighted NNLS of the mean curve
    (weights 1 / (avar sqrt(2/edf))), keeping the best weighted residual over the grid
    product (searched in the order of :func:`_residual_bounds`). Returns (log10 start in
    names order, shape terms, residual)."""
    avar = np.asarray(av.avar, float)
    sig = start_sd(av)
    grids = _shape_grids(av, model, prior, fixed_l)
    base = _unit_columns(av)
    units = [[_term_unit(av, t) for t in g] for g in grids]
    idx = (np.stack(np.meshgrid(*[np.arange(len(g)) for g in grids], indexing="ij"),
                    axis=-1).reshape(-1, len(grids)) if grids
           else np.zeros((1, 0), np.int64))   # the grid product, the last term fastest
    bound = _residual_bounds(base, model.components, units, idx, avar / sig, sig)
    best = (np.inf, -1, None, None)
    for j in np.argsort(bound, kind="stable"):
        if bound[j] > best[0] * (1 + 1e-9) + 1e-12:
            break   # no later combination can do better than the best NNLS residual
        X = _assemble(base, model.components, [units[k][i] for k, i in enumerate(idx[j])])
        coef = weighted_nnls(X, avar, sig)
        res = float(np.sum(((X @ coef - avar) / sig) ** 2))
        if (res, j) < best[:2]:
            best = (res, j, [grids[k][i] for k, i in enumerate(idx[j])], coef)
    res, _, shapes, coef = best
    vals = _start_values(model, shapes, coef)
    lb = prior.log10_bounds
    x0 = []
    for r, n in enumerate(prior.names):
        v = vals.get(n, 0.0)
        x0.append(math.log10(v) if v > 0 else lb[r, 0] + 0.25 * (lb[r, 1] - lb[r, 0]))
    return prior.clip(np.array(x0), margin=0.01), model.with_terms(shapes).terms_at(vals), res


def _maximise(lik: ModelLikelihood, prior: LogUniformPrior, x0):
    """log posterior mode inside the prior box from x0 (L-BFGS-B, JAX gradient)."""
    lb = prior.log10_bounds

    def f(x):
        v, g = lik.value_and_grad(x)
        lp = float(prior.logpdf(x))
        if not (math.isfinite(v) and math.isfinite(lp)):
            return 1e300, np.zeros_like(x)
        h = 1e-6   # prior gradient by differences (knee shapes)
        gp = np.array([(prior.logpdf(np.where(np.arange(x.size) == k, x + h, x)) - lp) / h
                       if x[k] + h <= lb[k, 1] else 0.0 for k in range(x.size)])
        return -(v + lp), -(g + gp)

    x0 = prior.clip(np.asarray(x0, float), margin=1e-6)
    res = minimize_bounded(f, x0, [tuple(b) for b in lb], maxiter=500)
    x = prior.clip(res.x, margin=1e-9)
    return x, float(lik(x))


class ModelMax(NamedTuple):
    """A model at the maximum of its likelihood: ``model`` (plug-in shapes at the maximum),
    ``likelihood`` (rebuilt there), ``prior``, ``x`` (log10, names order), ``loglik`` (at x),
    ``bic``, ``misfit_taus`` (s, the predictive check at x), ``seconds``."""

    model: AvarModel
    likelihood: ModelLikelihood
    prior: LogUniformPrior
    x: np.ndarray
    loglik: float
    bic: float
    misfit_taus: tuple
    seconds: float


def fit_max(av, model: AvarModel, prior: LogUniformPrior | None = None, x0=None, *,
            fixed_l: bool = False) -> ModelMax:
    """The model at the maximum of its exact likelihood (the plug-in shapes rebuilt once)."""
    from noisefit.results import MISFIT_P

    t0 = time.perf_counter()
    prior = model_prior(av, model) if prior is None else prior
    if x0 is None:
        x0, shapes, _ = _grid_start(av, model, prior, fixed_l)
        model = model.with_terms(shapes)
    lik = ModelLikelihood.from_av(model, av)
    x, ll = _maximise(lik, prior, x0)
    vals = dict(zip(model.names, 10.0 ** x))
    model = model.with_terms(model.terms_at(vals))
    lik = ModelLikelihood.from_av(model, av)
    x, ll = _maximise(lik, prior, x)
    c = lik.marginal_cdf(10.0 ** x[None], av.avar)[0]
    p = 2 * np.minimum(c, 1 - c)
    bad = tuple(float(t) for t in np.asarray(av.tau)[p < MISFIT_P])
    bic = -2.0 * ll + len(model.names) * math.log(len(av.tau))
    return ModelMax(model, lik, prior, x, ll, bic, bad, time.perf_counter() - t0)

