"""Shape terms inside the filter's taus: when the chosen filter is not the sensor's.

The filter terms (:class:`noisefit.theory.MovingAverage`, :class:`noisefit.theory.LowPass`)
are exact for the filters they name. A sensor whose filter is of another kind (a
second-order low-pass, a Butterworth or Bessel stage, a cascade) leaves a misfit at the first
taus that forward selection (:func:`noisefit.avar_model_select.choose_model`) fills with
Sinusoid and GaussMarkov terms placed among the filter's own taus. Those terms describe the
filter's shape, not a process of the sensor, the predictive check then passes, and the
parameters decided there lose their meaning (a 100 Hz gyro behind a second-order Butterworth
at 10 Hz: MovingAverage(4), two Sinusoids at 2 and 6.5 Hz and a GaussMarkov of Tc 0.08 s;
Q 10% and N 20% under the truth, each with an interval of a few percent):

* the parameters whose informing taus (:func:`noisefit.avar_model_select.informing_taus`)
  all lie in the filter's taus (Q, at the first taus): the shape terms share them;
* N, where a GaussMarkov is among the shape terms: above its peak a Gauss-Markov rate is
  white noise of density ``2 sigma^2 Tc`` (its AVAR tends to ``2 sigma^2 Tc / tau``, IEEE Std
  952-1997 C.1.7), so it takes part of the white noise wherever N is read, and the split
  between them rests on the misfitted filter's shape.

Without a filter term the same happens through a GaussMarkov alone: a Gauss-Markov rate is
white noise behind a first-order low-pass (``a = exp(-dt/Tc)``), so one with Tc of a sample
or two takes the whole white noise above the first taus and leaves N what passes at m = 1
(the Butterworth gyro with B and K: GaussMarkov Tc 0.010 s + Sinusoid 12 Hz, N 0.0008-0.0022
against 0.01, and "arw <= half the truth" consistent).

Rule. The filter's taus are those where the filter, at the posterior median, changes the
white-noise AVAR by more than ``FILTER_REGION`` (5%): for MovingAverage(L) the deficit is
about ``(L^2 - 1) / (2 L m)`` at ``m >> L``, so they reach about ``m = 10 L``. A Sinusoid whose
AVAR peaks there (``tau = 0.371 / f0``, where ``sin^4(x) / x^2`` peaks) or a GaussMarkov whose
AVAR peaks there (``tau = 1.89 Tc``) is a shape term; so is, with or without a filter term, a
GaussMarkov that peaks within the first ``FIRST_TAUS`` = 16 samples (the reach of
MovingAverage, L <= 16), and the filter's taus then extend to those 16. Each parameter above is then not
assessable (``fit.stand_ins``, read by :func:`noisefit.avar_model_select.assessability`; no
confident claim verdict), its reason naming the terms and, for N, the white-noise level with
the GaussMarkov's share, ``sqrt(N^2 + sum 2 sigma^2 Tc)``, that the data give as well.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from noisefit import theory
from noisefit.avar_model_terms import GM_PEAK_TC, SIN_PEAK_F0TAU
from noisefit.params import NoiseParams

__all__ = ["FILTER_REGION", "FIRST_TAUS", "filter_taus", "shape_terms", "limit_filter_shapes"]

FILTER_REGION = 0.05   # the filter's taus: it moves the white-noise AVAR by more than this
FIRST_TAUS = 16        # samples: a GaussMarkov peaking within them is a low-pass (docstring)


def filter_taus(filt, dt: float, tau_max: float) -> float:
    """The longest tau (s, <= `tau_max`) at which the filter term `filt` moves the AVAR of
    white noise by more than FILTER_REGION (0 where it never does), on a grid of 400
    log-spaced integer m."""
    m = np.unique(np.round(np.geomspace(1, max(tau_max / dt, 1.0), 400)))
    tau = m * dt
    white = np.asarray(theory.avar(NoiseParams(N=1.0), tau, dt=dt))
    ratio = np.asarray(theory.avar(NoiseParams(N=1.0), tau, dt=dt, extra=(filt,))) / white
    moved = np.abs(ratio - 1.0) > FILTER_REGION
    return float(tau[moved].max()) if moved.any() else 0.0


def _peak_tau(term) -> float:
    if isinstance(term, theory.Sinusoid):
        return SIN_PEAK_F0TAU / float(term.f0)
    return GM_PEAK_TC * float(term.Tc)


def shape_terms(terms, dt: float, tau_max: float) -> tuple[float, tuple]:
    """(the filter's longest tau in s, the Sinusoid and GaussMarkov terms of `terms` whose
    AVAR peaks at or below it, and any GaussMarkov peaking within the first FIRST_TAUS
    samples, which extends it to those); (0, ()) where there is neither."""
    filt = _filter_term(terms)
    edge = filter_taus(filt, dt, tau_max) if filt is not None else 0.0
    first = FIRST_TAUS * dt
    if any(isinstance(t, theory.GaussMarkov) and _peak_tau(t) <= first for t in terms):
        edge = max(edge, first)
    if edge == 0.0:
        return 0.0, ()
    inside = tuple(t for t in terms if isinstance(t, (theory.Sinusoid, theory.GaussMarkov))
                   and _peak_tau(t) <= edge)
    return edge, inside


def _describe(t) -> str:
    if isinstance(t, theory.Sinusoid):
        return f"Sinusoid (f0 {float(t.f0):.3g} Hz)"
    if isinstance(t, theory.GaussMarkov):
        return f"GaussMarkov (Tc {float(t.Tc):.3g} s)"
    if isinstance(t, theory.LowPass):
        return f"LowPass (a {float(t.a):.3g})"
    return f"MovingAverage(L={int(t.L)})"


def _filter_term(terms):
    return next((t for t in terms if isinstance(t, (theory.MovingAverage, theory.LowPass))), None)


def _reasons(post, terms, names_in, edge: float, inside: tuple) -> dict:
    """name -> reason for the parameters of the module docstring's rule."""
    from noisefit.avar_model_select import informing_taus

    filt = _filter_term(terms)
    filt = None if filt is None else _describe(filt)
    what = ", ".join(_describe(t) for t in inside)
    base = (f"the model fits the filter's taus (<= {edge:.3g} s) with {what}"
            + (f" beside {filt}" if filt else " (white noise behind a low-pass)")
            + ": a filter of another kind than the documented families")
    out = {}
    for name in names_in:
        inf = informing_taus(post, name)
        if inf.size and np.all(inf <= edge):
            out[name] = f"{name} is decided at those taus only; {base}"
    gms = [t for t in inside if isinstance(t, theory.GaussMarkov)]
    if gms and "N" in names_in:   # the white level with the GaussMarkov's share says more
        n_med = float(post.median().N)
        white = math.sqrt(n_med**2 + sum(2.0 * float(t.sigma) ** 2 * float(t.Tc) for t in gms))
        out["N"] = (f"N is split with a GaussMarkov that is white noise above {edge:.3g} s "
                    f"(N {n_med:.4g}, with its share {white:.4g}); {base}")
    return out


def limit_filter_shapes(av, post):
    """`post` (a posterior of a model with extra terms on `av`) with the parameters of the
    module docstring's rule not assessable, their reasons added to ``fit.stand_ins`` and a
    note to ``fit.criterion``; unchanged where the model has no filter or no shape term in
    its taus."""
    terms = tuple(theory.term_from_dict(d) for d in post.fit.terms)
    edge, inside = shape_terms(terms, float(av.dt), float(av.tau[-1]))
    if not inside:
        return post
    found = _reasons(post, terms, [n for n in "QN" if n in post.names], edge, inside)
    if not found:
        return post
    note = ("; filter shapes: " + ", ".join(found) + " not assessable (shape terms inside the "
            "filter's taus; fit.stand_ins)")
    fit = post.fit._replace(stand_ins=tuple(post.fit.stand_ins) + tuple(found.items()),
                            criterion=post.fit.criterion + note)
    return dataclasses.replace(post, fit=fit)
