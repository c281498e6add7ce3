"""The choice of an AVAR model's extra terms by BIC ("auto"), and whether a fitted model can
vouch for a parameter (assessability).

Model choice (:func:`choose_model`, ``components="auto"``). Start from eq. (14) (all of
"QNBKR"), fit it at the maximum of the exact likelihood (log posterior mode with the priors
of :mod:`noisefit.avar_model_fit`), and add, one at a time, the candidate (a LowPass filter, a
MovingAverage filter with L = 2..16 picked by the start's grid, a Sinusoid, a GaussMarkov)
that lowers the Bayesian information criterion ``BIC = -2 log L_max + k ln(n_tau)`` most;
accept it only if ``BIC`` falls by at least ``AUTO_DELTA_BIC = 10`` ("very strong" on Kass
and Raftery's scale; the look-elsewhere effect of f0 and Tc needs the margin) and the current
model's predictive check at its maximum flags misfit (p < MISFIT_P) at some tau, or the BIC
falls by ``2 AUTO_DELTA_BIC`` (a feature can be fitted well enough to pass every per-tau test
while the whole curve still rejects it). Repeat with the remaining candidates (a second
Sinusoid or GaussMarkov may be added). The reason for each decision is kept in
``AvarModelFit.selection``.

Assessability (:func:`assessability`): a parameter is not assessable when the result's
predictive check flags misfit at a tau that informs it (:func:`informing_taus`, where its term
carries a large share of the model AVAR); a check that cannot run gives no confident verdict.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from noisefit import theory
from noisefit.avar_model_fit import ModelMax, fit_max
from noisefit.avar_model_posterior import ModelPredictive
from noisefit.avar_model_terms import AvarModel
from noisefit.params import NAMES, NoiseParams

__all__ = ["AUTO_DELTA_BIC", "AUTO_CANDIDATES", "Selection", "choose_model", "informing_taus",
           "assessability"]

AUTO_DELTA_BIC = 10.0
AUTO_CANDIDATES = ("LowPass", "MovingAverage", "Sinusoid", "GaussMarkov")


class Selection(NamedTuple):
    """One step of :func:`choose_model`: ``model`` label, ``bic``, ``delta_bic`` against the
    model it extends, ``misfit_taus`` of that model, ``accepted``, ``reason``."""

    model: str
    bic: float
    delta_bic: float
    misfit_taus: tuple
    accepted: bool
    reason: str


def _trials(av, current: ModelMax, pool, steps: list) -> list:
    """(candidate, ModelMax) for each candidate of `pool` added to the current model (a
    second filter is not tried); a fit that fails is recorded in `steps` as a rejected step."""
    trials = []
    for cand in pool:
        if cand in ("LowPass", "MovingAverage") and any(t.IS_FILTER for t in current.model.extra):
            continue
        try:
            mdl = AvarModel.make(current.model.components, current.model.extra + (cand,), av.dt)
            trials.append((cand, fit_max(av, mdl)))
        except (ValueError, np.linalg.LinAlgError) as err:
            steps.append(Selection(f"{current.model.label()} + {cand}", math.nan, math.nan,
                                   current.misfit_taus, False, f"fit failed: {err}"))
    return trials


def _decision(current: ModelMax, d: float, delta_bic: float) -> tuple[bool, str]:
    """(accepted, reason) for a candidate that lowers the current model's BIC by `d`: at
    least `delta_bic` with a per-tau misfit of the current model, or twice that without."""
    misfit = bool(current.misfit_taus)
    ok = d >= 2 * delta_bic or (d >= delta_bic and misfit)
    if ok:
        why = (f"BIC falls by {d:.1f} >= {delta_bic:g}" +
               (f" and {current.model.label()} misfits at tau = "
                + ", ".join(f"{t:.3g}" for t in current.misfit_taus) + " s" if misfit
                else f" (>= {2 * delta_bic:g} without per-tau misfit)"))
    else:
        why = (f"BIC falls by only {d:.1f}" + ("" if d >= delta_bic else f" < {delta_bic:g}")
               + ("" if misfit or d < delta_bic else
                  f" and {current.model.label()} passes its predictive check"))
    return ok, why


def choose_model(av, components="QNBKR", candidates=AUTO_CANDIDATES, *,
                 delta_bic: float = AUTO_DELTA_BIC, max_terms: int = 3):
    """Forward selection of extra terms (module docstring). Returns (ModelMax of the chosen
    model, tuple of Selection steps)."""
    current = fit_max(av, AvarModel.make(components, (), av.dt))
    steps = [Selection(current.model.label(), current.bic, 0.0, current.misfit_taus, True,
                       "eq. (14), the starting model")]
    pool = list(candidates)
    while pool and len(current.model.extra) < max_terms:
        trials = _trials(av, current, pool, steps)
        if not trials:
            break
        cand, best = min(trials, key=lambda t: t[1].bic)
        d = current.bic - best.bic
        for _c, tr in trials:
            if tr is not best:
                steps.append(Selection(tr.model.label(), tr.bic, current.bic - tr.bic,
                                       current.misfit_taus, False,
                                       f"not the best candidate (BIC {tr.bic:.1f} vs {best.bic:.1f})"))
        ok, why = _decision(current, d, delta_bic)
        steps.append(Selection(best.model.label(), best.bic, d, current.misfit_taus, ok, why))
        if not ok:
            break
        current = best
        if cand in ("LowPass", "MovingAverage"):
            pool = [c for c in pool if c not in ("LowPass", "MovingAverage")]
    return current, tuple(steps)


def informing_taus(result, name: str, share: float = 0.3) -> np.ndarray:
    """The observed taus (s) that inform parameter `name` of `result`: where its term carries
    at least `share` of its largest share of the model AVAR (and at least 10% of the AVAR),
    at the result's point values. The AVAR path with extra terms uses its own components;
    other results the five-term curve of their params."""
    av = getattr(result, "av", None)
    pred = getattr(result, "predictive", None)
    if av is None and pred is not None:
        av = getattr(pred, "av", None)
    if av is None or name not in NAMES:
        return np.zeros(0)
    tau = np.asarray(av.tau, dtype=float)
    if isinstance(pred, ModelPredictive):
        comp = pred.components()
    else:
        p = result.params
        vals = {n: (getattr(p, n) or 0.0) for n in NAMES}
        comp = {k: np.asarray(v, float) for k, v in
                theory.component_avar(NoiseParams(**vals), tau, dt=av.dt).items()}
    total = sum(comp.values())
    frac = np.asarray(comp[name], float) / np.where(total > 0, total, 1.0)
    if not np.any(frac > 0):
        return np.zeros(0)
    sel = (frac >= share * frac.max()) & (frac >= 0.1)
    if not sel.any():
        sel = frac == frac.max()
    return tau[sel]


def assessability(result, name: str) -> tuple[bool, str, tuple]:
    """(assessable, reason, misfit taus that inform `name`) from the result's predictive
    check: not assessable when the check flags misfit at a tau that informs the parameter."""
    pred = getattr(result, "predictive", None)
    if pred is None:
        return True, "", ()
    try:
        chk = pred.check()
    except (ValueError, np.linalg.LinAlgError) as err:
        # a check that cannot run cannot vouch for the model: no confident verdict on it
        return False, f"the predictive check could not run ({err})", ()
    bad = np.asarray(chk["tau"][chk["misfit"].astype(bool)], dtype=float)
    if bad.size == 0:
        return True, "", ()
    inf = informing_taus(result, name)
    hit = [float(t) for t in bad if np.any(np.isclose(inf, t, rtol=1e-9))]
    if not hit:
        return True, "", ()
    reason = ("the model fails its predictive check (p < 0.01) at tau = "
              + ", ".join(f"{t:.3g}" for t in hit) + f" s, where {name} is decided")
    return False, reason, tuple(hit)

