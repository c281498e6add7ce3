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
Sinusoid or GaussMarkov may be added), up to four extra terms (a real accelerometer, the
ADIS16405's, needs its filter, two sinusoids and a Gauss-Markov bump at ~100 s). A Sinusoid
or GaussMarkov candidate is maximised from two starts, the grid start of the whole model and
the nested start (the current maximum plus the new term placed where the current model
misfits, :func:`_nested_start`), and the higher maximum is kept. The reason for each decision is kept
in ``AvarModelFit.selection``.

Assessability (:func:`assessability`): a parameter is not assessable when the result's
predictive check flags misfit at a tau that informs it (:func:`informing_taus`, where its term
carries a large share of the model AVAR), or when a stand-in (below) fits as well; a check
that cannot run gives no confident verdict.

Stand-ins (:func:`stand_in_limits`, issue 11). A term the selection did not add can still
take the place of part of a chosen one. A Gauss-Markov bump (IEEE 952 C.1.7: AVAR rising as
tau, peaking at 1.89 Tc, falling as 1/tau) over the decade or two where the flicker plateau
(2 ln2/pi) B^2 decides B is the case that matters: eq. (14) then puts the bump into B, the
curve is fitted well (no misfit, no BIC gain for the GM: the likelihood gains at most about
1.4 in the simulations, against the k ln(n_tau) / 2 = 2.7 of two more parameters), and B's
interval is confident and too high. No criterion that compares the two models can settle
it, since the data do not; the likelihood of the larger model does say how low B may go. So
for each reported parameter with a stand-in (``STAND_INS``: B with a GaussMarkov) among the
candidates, the larger model (chosen + stand-in) is maximised with the parameter held at or
below its detection level (:func:`detection_level`: where it adds one standard error of the
AVAR at its most sensitive tau, the level of the upper-limit rule of
:func:`noisefit.posterior.upper_limits_from_avar`), from ``TC_STARTS`` starts with Tc at the
informing taus / 1.89. Where that maximum comes within ``chi2_1(level) / 2`` (1.35 at 90%)
of the larger model's unconstrained maximum, the parameter's profile-likelihood interval in
the larger model (Wilks) reaches the undetected values: the data cannot tell the two models
apart, and the parameter is reported as an upper limit, as any term the data do not support
is (its level quantile: a stand-in adds AVAR, so it can only lower the parameter), and as
not assessable (a claim's verdict would come from the chosen model's draws). Where
the stand-in can take only part of the term (a flicker plateau over two or more decades: a
GM bump is about one decade wide), the interval stays as it is.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from noisefit import theory
from noisefit.avar_model_fit import ModelMax, fit_max, model_prior, start_sd
from noisefit.avar_model_posterior import ModelPredictive
from noisefit.avar_model_terms import GM_PEAK, GM_PEAK_TC, SIN_PEAK, SIN_PEAK_F0TAU, AvarModel
from noisefit.params import NAMES, NoiseParams
from noisefit.priors import LogUniformPrior

__all__ = ["AUTO_DELTA_BIC", "AUTO_CANDIDATES", "AUTO_MAX_TERMS", "Selection", "choose_model",
           "informing_taus", "assessability", "STAND_INS", "TC_STARTS", "stand_in_limits", "limit_stand_ins",
           "detection_level"]

AUTO_DELTA_BIC = 10.0
AUTO_CANDIDATES = ("LowPass", "MovingAverage", "Sinusoid", "GaussMarkov")
AUTO_MAX_TERMS = 4   # extra terms auto may add (module docstring)
STAND_INS = {"B": ("GaussMarkov",)}   # parameter -> candidate terms that can stand in for it
TC_STARTS = 4                         # Tc starts of a stand-in GaussMarkov (module docstring)
FLICKER_ASYMPTOTE = 2.0 * math.log(2.0) / math.pi   # flicker AVAR / B^2 (eq. (14))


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
    second filter is not tried); a candidate whose every start fails is recorded in `steps`
    as a rejected step.
    Each candidate is maximised from the grid start of the whole model and, for a Sinusoid or
    GaussMarkov, also from the nested start (:func:`_nested_start`); the higher maximum is
    kept."""
    trials = []
    for cand in pool:
        if cand in ("LowPass", "MovingAverage") and any(t.IS_FILTER for t in current.model.extra):
            continue
        label = f"{current.model.label()} + {cand}"
        try:
            mdl = AvarModel.make(current.model.components, current.model.extra + (cand,), av.dt)
            prior = model_prior(av, mdl)
        except ValueError as err:
            steps.append(Selection(label, math.nan, math.nan, current.misfit_taus, False,
                                   f"fit failed: {err}"))
            continue
        starts = [lambda mdl=mdl, prior=prior: fit_max(av, mdl, prior)]
        if cand in ("Sinusoid", "GaussMarkov"):
            starts.append(lambda mdl=mdl, prior=prior: fit_max(
                av, *_nested_start(av, current, mdl, prior)))
        fits, errors = [], []
        for start in starts:   # one start that fails does not discard the other's maximum
            try:
                fits.append(start())
            except (ValueError, np.linalg.LinAlgError) as err:
                errors.append(str(err))
        if fits:
            trials.append((cand, max(fits, key=lambda f: f.loglik)))
        else:
            steps.append(Selection(label, math.nan, math.nan, current.misfit_taus, False,
                                   "fit failed: " + "; ".join(errors)))
    return trials


def _nested_start(av, current: ModelMax, mdl: AvarModel, prior: LogUniformPrior):
    """(model, prior, x0) for `mdl` = the current model + one Sinusoid or GaussMarkov, started
    at the current maximum: every current parameter at its value there, and the new term
    placed where the current model fails, at the median of its misfit taus (else at the tau
    of its largest standardised residual) tau_*: its AVAR peak there (GaussMarkov Tc = tau_* /
    1.89, Sinusoid f0 = 0.371 / tau_*, IEEE 952 C.1.6-7) with half the observed AVAR
    (GM_PEAK sigma^2 and SIN_PEAK A^2 at the peaks). The grid start of the whole model fits every
    amplitude at once to the mean curve, where the short taus' precision outweighs the long
    ones; from it a Gauss-Markov bump at hundreds of seconds beside a filter and two
    sinusoids (the ADIS16405 accelerometers, where rate random walk then overshoots the
    curve) is not found, and the larger model's maximum lies below the smaller one's."""
    tau = np.asarray(av.tau, float)
    avar = np.asarray(av.avar, float)
    if current.misfit_taus:
        t_star = float(np.median(current.misfit_taus))
    else:
        mean, _ = current.likelihood.moments(10.0 ** current.x[None])
        t_star = float(tau[np.argmax((avar - np.asarray(mean[0], float)) / start_sd(av))])
    a_star = 0.5 * float(np.interp(np.log(t_star), np.log(tau), avar))
    key = mdl.keys[-1]
    vals = dict(zip(current.model.names, 10.0 ** current.x))
    if mdl.extra[-1].KIND == "GaussMarkov":
        term = theory.GaussMarkov(math.sqrt(a_star / GM_PEAK), t_star / GM_PEAK_TC)
        vals.update({f"{key}.sigma": term.sigma, f"{key}.Tc": term.Tc})
    else:
        term = theory.Sinusoid(math.sqrt(a_star / SIN_PEAK), SIN_PEAK_F0TAU / t_star)
        vals.update({f"{key}.A": term.A, f"{key}.f0": term.f0})
    x0 = np.log10([vals[n] for n in mdl.names])
    model = AvarModel(mdl.components, current.model.extra + (term,))
    return model, prior, prior.clip(x0, margin=0.01)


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
                 delta_bic: float = AUTO_DELTA_BIC, max_terms: int = AUTO_MAX_TERMS):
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
    check: not assessable when the check flags misfit at a tau that informs the parameter,
    or when a rejected candidate stands in for it (``fit.stand_ins``, :func:`stand_in_limits`:
    the draws are the chosen model's, which the data cannot tell from the stand-in's)."""
    for n, why in getattr(getattr(result, "fit", None), "stand_ins", ()) or ():
        if n == name:
            return False, why, ()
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



def detection_level(av, name: str) -> float:
    """The value (rate units) at which term `name` adds one standard error ``sqrt(2/edf)`` of
    the AVAR at its most sensitive tau of `av`: ``min_tau sqrt(avar rel_sd / unit)``, the
    detection level of :func:`noisefit.posterior.upper_limits_from_avar`."""
    from noisefit.posterior import relative_sd
    from noisefit.priors import unit_curves

    edf = np.asarray(av.edf, float)
    rel_sd = relative_sd(edf)
    unit = unit_curves(np.asarray(av.tau, float), av.dt)[name]
    return float(np.min(np.sqrt(np.asarray(av.avar, float) * rel_sd / unit)))


def _tc_starts(taus, prior: LogUniformPrior, key: str) -> np.ndarray:
    """Up to TC_STARTS log-spaced Tc starts (s) that put a GaussMarkov peak (1.89 Tc) on the
    informing taus `taus`, inside the prior box of ``key.Tc``."""
    lo, hi = prior.bounds[f"{key}.Tc"]
    t = np.asarray(taus, float) / GM_PEAK_TC
    g = np.geomspace(t.min(), t.max(), min(TC_STARTS, t.size)) if t.size else np.zeros(0)
    return np.unique(np.clip(g, lo * 1.01, hi * 0.99))


def _stand_in_max(av, mm: ModelMax, name: str, kind: str, bound: float, taus):
    """Maximum log likelihood of the chosen model + `kind` with `name` <= `bound` (over the
    Tc starts) and of the same model unconstrained (started from the constrained best);
    (nan, nan) where the bound is under the prior box."""
    model = AvarModel.make(mm.model.components, mm.model.extra + (kind,), av.dt)
    prior = model_prior(av, model)
    key = model.keys[-1]
    b_lo = prior.bounds[name][0]
    if bound <= b_lo * 1.01:
        return math.nan, math.nan
    held = prior.with_bounds({**prior.bounds, name: (b_lo, bound)})
    vals = dict(zip(mm.model.names, 10.0 ** np.asarray(mm.x, float)))
    held_val = min(vals[name], bound) * 0.99
    # the stand-in carries the plateau AVAR taken off the term (its peak is GM_PEAK sigma^2)
    sigma = math.sqrt(max(FLICKER_ASYMPTOTE * (vals[name] ** 2 - held_val ** 2), 1e-300) / GM_PEAK)
    best = None
    for tc in _tc_starts(taus, prior, key):
        trial = model.with_terms(mm.model.extra + (theory.GaussMarkov(sigma, float(tc)),))
        start = {**vals, name: held_val, f"{key}.sigma": sigma, f"{key}.Tc": float(tc)}
        x0 = held.clip(np.log10([max(start[n], 1e-300) for n in model.names]), margin=0.01)
        try:
            fit = fit_max(av, trial, held, x0=x0)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or fit.loglik > best.loglik:
            best = fit
    if best is None:
        return math.nan, math.nan
    free = fit_max(av, best.model, prior, x0=best.x)
    return best.loglik, max(free.loglik, best.loglik)


def stand_in_limits(av, mm: ModelMax, post, candidates, level: float | None = None) -> dict:
    """name -> reason for each reported parameter of `post` (the posterior of `mm`'s model on
    `av`) that a candidate term not in the model can stand in for (module docstring: the
    larger model reaches the parameter's detection level within chi2_1(level) / 2 of its
    maximum). Such a
    parameter is to be reported as an upper limit."""
    import scipy.stats

    level = post.level if level is None else level
    iv = post.interval(level)
    tol = 0.5 * float(scipy.stats.chi2.ppf(level, 1))
    out = {}
    for name, kinds in STAND_INS.items():
        if name not in post.names or post.upper_limits.get(name, False) or iv[name][0] <= 0:
            continue
        lo, hi = iv[name]
        bound = min(detection_level(av, name), lo)
        for kind in (k for k in kinds if k in tuple(candidates)):
            held, free = _stand_in_max(av, mm, name, kind, bound, informing_taus(post, name))
            if math.isfinite(held) and held >= max(free, mm.loglik) - tol:
                out[name] = (f"{name} is an upper limit: {mm.model.label()} + {kind} fits as well "
                             f"with {name} <= {bound:.3g}, its detection level (log L "
                             f"{held:.2f}, within {tol:.2f} of its maximum "
                             f"{max(free, mm.loglik):.2f}), below the "
                             f"{level:.0%} interval [{lo:.3g}, {hi:.3g}] of {mm.model.label()}: "
                             f"the data do not tell a {kind} from {name} there")
                break
    return out


def limit_stand_ins(av, mm: ModelMax, post, candidates):
    """`post` with each parameter of :func:`stand_in_limits` reported as an upper limit, the
    reasons in ``fit.stand_ins`` and a note in ``fit.criterion`` (unchanged where none)."""
    import dataclasses

    found = stand_in_limits(av, mm, post, candidates)
    if not found:
        return post
    upper = {**post.upper_limits, **{n: True for n in found}}
    note = ("; stand-in check: " + ", ".join(found) + " reported as an upper limit (a rejected "
            "candidate fits as well with a lower value; fit.stand_ins)")
    fit = post.fit._replace(stand_ins=tuple(found.items()), criterion=post.fit.criterion + note)
    return dataclasses.replace(post, upper_limits=upper, fit=fit)
