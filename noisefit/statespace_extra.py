"""The terms beyond eq. (14) as state-space blocks of the Kalman model.

Issue 11; the ``extra=`` terms of :mod:`noisefit.theory`, their parameters traced, a
MovingAverage's L static, in the model of :mod:`noisefit.statespace`. Some of them need a
measurement noise correlated with the process noise of the same step,
``Cov(w[k], v[k]) = S`` (:class:`noisefit.statespace_model.CorrelatedStateSpaceMatrices`;
the filter's gain is then ``(A P H' + S) / F``, the DARE that of
``(A - S H'/r, Qs - S S'/r)``); the five-term model has no S and its numbers are bit for
bit what they were:

* **GaussMarkov(sigma, Tc)**, exact for interval means of the OU rate: one state, the point
  value ``x[k]`` at the interval start, ``a = dt/Tc``, ``phi = e^-a``: ``x[k+1] = phi x[k] +
  e1``, ``y[k] = c x[k] + e2`` with ``c = (1 - phi)/a``, ``Var e1 = sigma^2 (1 - phi^2)``,
  ``Cov(e1, e2) = sigma^2 (1 - phi)^2 / a``, ``Var e2 = 2 sigma^2 g(a) / a^2``,
  ``g(a) = a - 2 (1 - e^-a) + (1 - e^-2a)/2`` (a series below a = 1: no cancellation
  for Tc up to 1e5 dt and beyond), start ``N(0, sigma^2)``. Its autocovariance is the
  ARMA(1,1) of ``theory.extra_autocovariance`` exactly (tests, 1e-10).
* **Sinusoid(A, f0)**, random phase: two states rotating by ``w = 2 pi f0 dt`` per sample,
  ``(A', 0)`` read out, ``A' = A sinc(f0 dt)``, no process noise, start ``N(0, A'^2/2 I)``
  (the random phase's covariance: the Gaussian with the sinusoid's second moments, so the
  likelihood is Gaussian in the amplitude where the simulated sinusoid has fixed A).
* **LowPass(a)** on the white part ``w[k]`` (variance N^2/dt): ``x[k] = a x[k-1] + (1-a) w[k]``,
  one state ``x[k-1]``, ``y[k] = a x[k-1] + v[k]``, ``v[k] = (1-a) w[k]`` both the
  measurement noise and the state's innovation (S = r_LP), stationary start.
* **MovingAverage(L)** on the white part: L - 1 lag states ``(w[k-1], ..., w[k-L+1])``,
  ``y[k] = (w[k] + sum of the states)/L``, measurement noise ``w[k]/L``, S = ``(N^2/dt)/L``
  on the first lag state. With N alone the MA has zeros on the unit circle (no stabilising
  DARE solution): the steady state is then P = 0 on those modes, an exact fixed point, and
  the fast path's start correction stays exact (tests).

A filter replaces N's white measurement noise; GaussMarkov adds its own ``Var e2`` to r.
The extra states follow the five terms' (before the trend states of ``trend_variance``).

Here: the static description of the terms (:func:`extra_spec`, :func:`extra_states`), the
check of their values against it (:func:`check_extra_values`), each term's block of the
model (:func:`extra_block`), and the names of their parameters as the samplers see them
(:func:`extra_param_names`, :func:`terms_from_log10`).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from noisefit import theory
from noisefit.theory_kernels import horner

__all__ = ["EXTRA_STATES", "check_extra_values", "extra_block", "extra_param_names",
           "extra_spec", "extra_states", "is_filter", "terms_from_log10"]


EXTRA_STATES = {"GaussMarkov": 1, "Sinusoid": 2, "LowPass": 1, "MovingAverage": None}
"""States per extra term (MovingAverage: L - 1 lag states, one placeholder state for L = 1)."""


def extra_states(kind: str, L) -> int:
    """Number of states of one extra term of kind `kind` (MovingAverage: ``max(L - 1, 1)``,
    its lag states, one placeholder state for L = 1; the others :data:`EXTRA_STATES`)."""
    if kind == "MovingAverage":
        return max(int(L) - 1, 1)
    return EXTRA_STATES[kind]


def is_filter(kind: str) -> bool:
    """Whether a term of kind `kind` is a filter on the white part (MovingAverage, LowPass)."""
    return kind in ("MovingAverage", "LowPass")


def extra_spec(extra) -> tuple:
    """The static (hashable) description of extra terms: ``((KIND, L or None), ...)`` (L the
    MovingAverage length). Accepts noisefit.theory terms or an existing spec."""
    if isinstance(extra, tuple) and all(isinstance(t, tuple) and len(t) == 2
                                        and isinstance(t[0], str) for t in extra):
        return extra
    terms = theory.check_extra(extra)
    if any(t.KIND == "FlickerPM" for t in terms):
        raise ValueError("extra holds a FlickerPM term: flicker PM (S_x ~ 1/f) has no finite "
                         "state-space form, so the Kalman path cannot take it; use the AVAR path, "
                         "nf.avar_posterior(av, extra=(theory.FlickerPM(h1),))")
    return tuple((t.KIND, int(t.L) if t.KIND == "MovingAverage" else None) for t in terms)


def check_extra_values(extra, spec: tuple) -> tuple:
    """`extra` (noisefit.theory terms) checked against the model's static `spec`
    (:func:`extra_spec`: same kinds, order and MovingAverage L), scalar fields only; returns
    the terms with their float leaves as float64 JAX scalars (tracers pass through)."""
    if extra is None:
        raise ValueError(f"this model has extra terms {[k for k, _ in spec]}: pass their values "
                         "(extra=(theory.GaussMarkov(sigma, Tc), ...))")
    terms = theory.check_extra(extra)
    got = tuple((t.KIND, int(t.L) if t.KIND == "MovingAverage" else None) for t in terms)
    if got != spec:
        raise ValueError(f"extra terms {got} do not match the model's {spec} (same kinds, order "
                         "and MovingAverage L; build a new likelihood for other terms)")
    out = []
    for t in terms:
        leaves, tree = jax.tree_util.tree_flatten(t)
        vals = []
        for v in leaves:
            if not isinstance(v, jax.core.Tracer) and np.ndim(v) != 0:
                raise ValueError(f"{t.KIND} has a field of shape {np.shape(v)}: the Kalman path "
                                 "takes scalar parameters; use jax.vmap over a batch")
            vals.append(jnp.asarray(v, dtype=jnp.float64))
        out.append(jax.tree_util.tree_unflatten(tree, vals))
    return tuple(out)


# g(a)/a^3 with g(a) = a - 2 (1 - e^-a) + (1 - e^-2a)/2 = sum_{k>=3} (-1)^(k+1) (2^(k-1) - 2) a^k / k!
_GMU_SERIES = tuple((-1) ** (k + 1) * (2 ** (k - 1) - 2) / math.factorial(k) for k in range(3, 30))


def _gm_noise(a):
    """For interval means of an OU process with a = dt/Tc, per unit sigma^2: (c, Var e1,
    Cov(e1, e2), Var e2) of the exact form ``x[k+1] = phi x[k] + e1``, ``y[k] = c x[k] + e2``
    (x the point value at the interval start, e1 and e2 the same interval's noise):
    c = (1 - phi)/a, Var e1 = 1 - phi^2, Cov = (1 - phi)^2 / a, Var e2 = 2 g(a)/a^2, all
    without cancellation (series below a = 1)."""
    small = a < 1.0
    a_s = jnp.where(small, a, 0.5)
    a_l = jnp.where(small, 2.0, a)
    e1 = -jnp.expm1(-a)                       # 1 - phi
    c = e1 / a
    var_e1 = -jnp.expm1(-2.0 * a)
    cov = e1 * c
    g_l = (a_l + 2.0 * jnp.expm1(-a_l) - 0.5 * jnp.expm1(-2.0 * a_l)) / a_l**2
    var_e2 = 2.0 * jnp.where(small, a_s * horner(_GMU_SERIES, a_s), g_l)
    return c, var_e1, cov, var_e2


def extra_block(term, dt: float, nvar):
    """(A, Qs, H, P0, r, S) of one extra term (sample interval `dt` in s); `nvar` = N^2/dt
    (u^2), the white variance a filter acts on. The exact interval-mean forms (module
    docstring). A (s, s), Qs (s, s) and P0 (s, s) in u^2, H (s,), r (u^2) the term's own
    measurement-noise variance, S (s,) its cross-covariance with the process noise."""
    f64 = jnp.float64
    if term.KIND == "GaussMarkov":
        s2 = term.sigma**2
        a = dt / term.Tc
        c, var_e1, cov, var_e2 = _gm_noise(a)
        phi = jnp.exp(-a)
        return (phi.reshape(1, 1), (s2 * var_e1).reshape(1, 1), c.reshape(1),
                s2.reshape(1, 1), s2 * var_e2, (s2 * cov).reshape(1))
    if term.KIND == "Sinusoid":
        w = 2.0 * math.pi * term.f0 * dt
        cw, sw = jnp.cos(w), jnp.sin(w)
        amp2 = (term.A * jnp.sinc(term.f0 * dt)) ** 2
        A = jnp.stack([jnp.stack([cw, sw]), jnp.stack([-sw, cw])])
        return (A, jnp.zeros((2, 2), f64), jnp.array([1.0, 0.0]), 0.5 * amp2 * jnp.eye(2),
                jnp.zeros((), f64), jnp.zeros(2, f64))
    if term.KIND == "LowPass":
        a = term.a
        v = (1.0 - a) ** 2 * nvar
        return (a.reshape(1, 1), v.reshape(1, 1), a.reshape(1),
                (nvar * (1.0 - a) / (1.0 + a)).reshape(1, 1), v, v.reshape(1))
    # MovingAverage: states (w[k-1], ..., w[k-L+1]), y[k] = (w[k] + sum of the states) / L
    L = int(term.L)
    if L == 1:
        z = jnp.zeros((1, 1), f64)
        return z, z, jnp.zeros(1, f64), z, nvar, jnp.zeros(1, f64)
    s = L - 1
    A = jnp.asarray(np.eye(s, k=-1))
    e0 = np.zeros((s, s))
    e0[0, 0] = 1.0
    return (A, jnp.asarray(e0) * nvar, jnp.full(s, 1.0 / L), jnp.eye(s) * nvar,
            nvar / L**2, jnp.asarray(np.eye(s)[0]) * (nvar / L))


def extra_param_names(extra) -> tuple[str, ...]:
    """Names of the extra terms' float parameters as the samplers and results use them:
    ``"<key>.<field>"`` with ``key`` the term's :func:`noisefit.theory.extra_names` key
    (``"GaussMarkov"``, ``"GaussMarkov_2"``, ``"Sinusoid"``) or, for the filter, its KIND
    (``"LowPass"``): e.g. ``("GaussMarkov.sigma", "GaussMarkov.Tc", "LowPass.a")``. A
    MovingAverage has none (its L is static). Units: ``theory.<Term>.UNITS[field]``."""
    terms = theory.check_extra(extra)
    keys = iter(theory.extra_names(terms))
    out = []
    for t in terms:
        key = t.KIND if t.IS_FILTER else next(keys)
        out.extend(f"{key}.{f.name}" for f in dataclasses.fields(t) if f.name != "L")
    return tuple(out)


def terms_from_log10(x, names, base) -> tuple:
    """`base` terms with every field named in `names` (:func:`extra_param_names`) set to
    10^x[k] (`x` log10 values in the fields' units); the others keep their values. No
    validation (values may be tracers)."""
    idx = {n: k for k, n in enumerate(names)}
    pnames = iter(extra_param_names(base))
    out = []
    for t in base:
        leaves, tree = jax.tree_util.tree_flatten(t)
        new = []
        for v in leaves:                 # the leaves are the float fields, in field order
            key = next(pnames)
            new.append(10.0 ** x[idx[key]] if key in idx else v)
        out.append(jax.tree_util.tree_unflatten(tree, new))
    return tuple(out)
