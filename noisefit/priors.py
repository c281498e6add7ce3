"""Priors of the noise parameters, and the log10 transform the samplers work in.

Parameters are sampled as log10 values (rate units ``u`` and seconds, see
:mod:`noisefit.params`): :func:`to_params` and :func:`to_log10` are the transform, written
once. :class:`LogUniformPrior` is the prior family of both Bayesian paths, and
:func:`default_prior` its data-derived default for an AVAR curve.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence

import numpy as np

from noisefit.params import NAMES, NoiseParams, parse_components
from noisefit.validation import as_generator, check_one_channel

__all__ = ["LogUniformPrior", "default_prior", "to_params", "to_log10", "unit_curves",
           "PRIOR_LO", "PRIOR_HI", "KNEE"]


def to_params(x, names: Sequence[str]) -> NoiseParams:
    """NoiseParams from log10 values `x` (order `names`; a JAX or NumPy vector); the other
    components are zero. The inverse of :func:`to_log10`."""
    idx = {n: k for k, n in enumerate(names)}
    return NoiseParams(**{n: (10.0 ** x[idx[n]] if n in idx else 0.0) for n in NAMES})


def to_log10(params: NoiseParams, names: Sequence[str]) -> np.ndarray:
    """log10 of the `names` fields of `params` (each must be > 0)."""
    vals = np.array([getattr(params.filled(), n) for n in names], dtype=float)
    if np.any(~(vals > 0)):
        bad = [n for n, v in zip(names, vals) if not v > 0]
        raise ValueError(f"parameters {bad} must be > 0 to take their log10 (the samplers work "
                         "in log10 space); drop them from components to fix them at zero")
    return np.log10(vals)


def unit_curves(tau, dt) -> dict[str, np.ndarray]:
    """Exact discrete AVAR of each component for theta_c = 1 (u^2 per unit^2), name -> (n_tau,)."""
    from noisefit.avar_likelihood import unit_curves as curves

    U = curves(np.asarray(tau, dtype=float), dt)
    return {n: U[:, k] for k, n in enumerate(NAMES)}


@dataclasses.dataclass(frozen=True)
class LogUniformPrior:
    """Independent scale-invariant priors on each parameter, optionally with a knee.

    ``bounds``: ``{name: (lo, hi)}`` in the parameters' rate units (Q u*s, N u*sqrt(s), B u,
    K u/sqrt(s), R u/s), ``0 < lo < hi``. Without a knee the density is uniform in log10 of
    each parameter (Jeffreys' prior of a scale). ``knee``: ``{name: theta_0}`` (same units,
    > 0; names left out have none) makes the density of log10(theta) proportional to

        theta^2 / (theta^2 + theta_0^2)

    log-uniform above theta_0 and uniform in theta^2 (the term's share of the variance)
    below it: Jeffreys' prior of a variance component that is small against the rest of the
    variance, whose information no longer grows as 1 / theta^2 (e.g. Berger & Bernardo
    1992, variance components). Normalised on the box: the integral of the shape over
    log10(theta) is ``ln(theta^2 + theta_0^2) / (2 ln 10)`` between the bounds. Only the
    named parameters are sampled; any other is fixed at zero.

    ``knee_power``: ``{name: p}`` for a parameter whose variance contribution goes as
    theta^p rather than theta^2, so that the shape ``theta^p / (theta^p + theta_0^p)`` is
    still uniform in that contribution below the knee: p = 1 for a coefficient that is
    itself a variance (flicker PM's h1, whose AVAR is linear in it); 2 where not named.
    """

    bounds: Mapping[str, tuple[float, float]]
    knee: Mapping[str, float] | None = None
    knee_power: Mapping[str, float] | None = None

    def __post_init__(self):
        if not isinstance(self.bounds, Mapping) or not self.bounds:
            raise TypeError("LogUniformPrior(bounds=...) needs a dict name -> (lo, hi), "
                            "e.g. {'N': (1e-5, 1e-1)}")
        clean = {}
        for name, b in self.bounds.items():
            try:
                lo, hi = (float(v) for v in b)
            except (TypeError, ValueError):
                raise TypeError(f"bounds[{name!r}] = {b!r}: give a pair (lo, hi) of numbers") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"bounds[{name!r}] = ({lo}, {hi}): need 0 < lo < hi, finite "
                                 "(log-uniform priors live on positive values)")
            clean[name] = (lo, hi)
        order = [n for n in NAMES if n in clean] + [n for n in clean if n not in NAMES]
        object.__setattr__(self, "bounds", {n: clean[n] for n in order})
        knee = {} if self.knee is None else self.knee
        if not isinstance(knee, Mapping):
            raise TypeError(f"knee must be a dict name -> theta_0, not {type(knee).__name__}")
        extra = sorted(set(knee) - set(clean))
        if extra:
            raise ValueError(f"knee names {extra} have no bounds; bounds are for {list(clean)}")
        for name, k in knee.items():
            if not (isinstance(k, (int, float, np.floating)) and math.isfinite(k) and k > 0):
                raise ValueError(f"knee[{name!r}] = {k!r}: give a finite theta_0 > 0 in the "
                                 "parameter's rate units")
        object.__setattr__(self, "knee", {n: float(knee[n]) for n in order if n in knee})
        power = {} if self.knee_power is None else self.knee_power
        if not isinstance(power, Mapping):
            raise TypeError(f"knee_power must be a dict name -> p, not {type(power).__name__}")
        for name, p in power.items():
            if name not in self.knee:
                raise ValueError(f"knee_power[{name!r}] names a parameter without a knee; give "
                                 f"knee[{name!r}] too (knees: {list(self.knee)})")
            if not (isinstance(p, (int, float, np.floating)) and math.isfinite(p) and p > 0):
                raise ValueError(f"knee_power[{name!r}] = {p!r}: give a power > 0 (2 for an "
                                 "amplitude, 1 for a variance coefficient)")
        object.__setattr__(self, "knee_power", {n: float(power[n]) for n in order if n in power})

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in sampling order (NAMES order, then any others)."""
        return tuple(self.bounds)

    @property
    def log10_bounds(self) -> np.ndarray:
        """(d, 2) array of log10(lo), log10(hi)."""
        return np.log10(np.array([self.bounds[n] for n in self.names], dtype=float))

    def subset(self, names: Sequence[str]) -> LogUniformPrior:
        """The prior of `names` only (each must have bounds), in NAMES order."""
        missing = [n for n in names if n not in self.bounds]
        if missing:
            raise ValueError(f"prior has no bounds for {missing}; give bounds for every "
                             f"component in components={''.join(names)!r}")
        return LogUniformPrior({n: self.bounds[n] for n in names},
                               {n: self.knee[n] for n in names if n in self.knee},
                               {n: self.knee_power[n] for n in names if n in self.knee_power})

    def with_bounds(self, bounds: Mapping[str, tuple[float, float]]) -> LogUniformPrior:
        """A prior on `bounds` that keeps this one's knees (and their powers) for the names
        both have."""
        return LogUniformPrior(bounds, {n: k for n, k in self.knee.items() if n in bounds},
                               {n: p for n, p in self.knee_power.items() if n in bounds})

    @functools.cached_property
    def _terms(self):
        """Computed once per prior (logpdf runs at every sampler step): log10 bounds (d, 2),
        the knee powers p (d,), knee^p (d,) (0 without one), lo^p (d,), the log CDF span
        ln((hi^p + k^p) / (lo^p + k^p)) (d,) and the log normaliser of each density (d,)."""
        lb = self.log10_bounds
        p = np.array([self.knee_power.get(n, 2.0) for n in self.names])
        kp = np.array([self.knee.get(n, 0.0) ** self.knee_power.get(n, 2.0) for n in self.names])
        lop, hip = 10.0 ** (p * lb[:, 0]), 10.0 ** (p * lb[:, 1])
        span = np.log1p((hip - lop) / (lop + kp))
        norm = np.where(kp > 0, np.log(span / (p * np.log(10))), np.log(lb[:, 1] - lb[:, 0]))
        return lb, p, kp, lop, span, norm

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        """Log density of log10 parameters `x` (shape (..., d), order :attr:`names`)."""
        x = np.asarray(x, dtype=float)
        lb, p, kp, _, _, norm = self._terms
        if x.shape[-1] != len(lb):
            raise ValueError(f"x has {x.shape[-1]} columns; the prior has {len(lb)} ({self.names})")
        inside = np.all((x >= lb[:, 0]) & (x <= lb[:, 1]), axis=-1)
        xc = np.clip(x, lb[:, 0], lb[:, 1])
        # log(theta^p / (theta^p + k^p)) = -log1p(k^p / theta^p)
        shape = -np.log1p(kp * 10.0 ** (-p * xc))
        return np.where(inside, np.sum(shape - norm, axis=-1), -np.inf)

    def sample(self, n: int, seed=None) -> np.ndarray:
        """`n` draws of the log10 parameters, shape (n, d) (inverse CDF, exact)."""
        rng = as_generator(seed)
        lb, p, kp, lop, span, _ = self._terms
        u = rng.uniform(size=(int(n), len(lb)))
        # CDF of the knee shape is proportional to ln(theta^p + k^p): invert it
        tp = (lop + kp) * np.exp(u * span) - kp
        knee_draw = np.log10(np.maximum(tp, lop)) / p
        flat_draw = lb[:, 0] + u * (lb[:, 1] - lb[:, 0])
        return np.where(kp > 0, knee_draw, flat_draw)

    def clip(self, x: np.ndarray, margin: float = 1e-6) -> np.ndarray:
        """`x` (log10) moved inside the box by at least `margin` decades."""
        lb = self.log10_bounds
        return np.clip(x, lb[:, 0] + margin, lb[:, 1] - margin)


# Default prior: the term alone reaches the observed AVAR at its most constraining tau when
# theta = base_c = min_tau sqrt(avar(tau) / unit_c(tau)). The box is
# [base_c * PRIOR_LO, base_c * PRIOR_HI]: at the top the term would exceed the observed AVAR
# 100x at that tau (impossible for in-range data), at the bottom it is 1e-4 of it there.
PRIOR_LO = 1e-2
PRIOR_HI = 10.0
# The knee (LogUniformPrior.knee) sits at KNEE times base_c: uniform in theta^2 below the
# value at which the term alone explains the AVAR at its most constraining tau.
KNEE = 1.0


def default_prior(av, components="QNBKR") -> LogUniformPrior:
    """Data-derived prior for the AVAR curve `av` (an AllanVariance, one channel).

    For each component ``c`` the unit curve ``unit_c(tau)`` is its exact discrete-time AVAR
    for theta_c = 1 (:func:`noisefit.theory.component_avar` with ``dt``), and

        base_c = min over tau of sqrt(avar_hat(tau) / unit_c(tau))

    the value at which that term alone would explain the whole AVAR at its most
    constraining tau. The bounds are ``(PRIOR_LO base_c, PRIOR_HI base_c) = (1e-2 base_c,
    10 base_c)``; the density is log-uniform above the knee ``KNEE base_c = base_c`` and
    uniform in theta_c^2 below it (:class:`LogUniformPrior`).

    Why there: Jeffreys' prior of a variance component. A term adds theta^2 unit(tau) to a
    rest r(tau) of the AVAR; under the chi-square law of the estimate (edf) the Fisher
    information of theta^2 at one tau is (edf/2) unit^2 / (theta^2 unit + r)^2, so the
    density of log10(theta) is proportional to theta^2 / (theta^2 + r / unit): flat per
    decade where the term dominates, uniform in theta^2 where it is a small share. With the
    rest taken as the observed curve, r / unit = base_c^2 at the most constraining tau. The
    sum of that information over every tau (the density sqrt(sum (edf/2) s_tau^2), s_tau the
    share theta^2 unit / (theta^2 unit + avar_hat)) has the same shape, its knee 1-3 base_c,
    and gave the same coverage (benchmarks/calibration_shares.py, --knee-rule info).

    What it changes: the former knee, 0.1 times the detection level (about 0.005 base_c for
    Q at m = 1 of a one-hour 100 Hz record, below the box), put as much prior mass per
    decade under a weakly measured term as over it, so the posterior of a term a few
    standard errors above zero grew a tail to 0.1x its truth and its interval fell below
    the truth. On 100 paired one-hour sensors (benchmarks/calibration_shares.py) the
    coverage of the 90% intervals went, by the term's share of the AVAR at its most
    sensitive tau: Q 1-5% 0.71 -> 0.88, B 5-25% 0.84 -> 0.90, K > 25% 0.75 -> 0.93; over 279
    sensors every share bin of Q, B 5-25% and > 25%, K and R > 25% are in 0.86-0.94. The
    upper limits of absent terms are 1.4-1.5x higher (median q90 / detection level: Q 1.23
    -> 1.74, R 1.44 -> 2.11). The cost: where Q is absent, its posterior now sits near its
    detection level and the Q-N trade-off at m = 1-2 lowers N (N's coverage there 0.77 of
    85, 0.85 over all 279). A plain log-uniform box (no knee) is worse still for such terms (K 0.79, R 0.77
    over 200 sensors, calibration_avar.py). A term the data do not support is reported as
    an upper limit (:attr:`Posterior.upper_limits`). This is not a population prior: pass a
    ``prior`` that says what is known about the sensor when coverage over a population
    matters.
    """
    names = parse_components(components)
    tau, avar = check_one_channel(av, "default_prior")
    units = unit_curves(tau, av.dt)
    bounds, knee = {}, {}
    for n in names:
        base = float(np.min(np.sqrt(avar / units[n])))
        bounds[n] = (base * PRIOR_LO, base * PRIOR_HI)
        knee[n] = KNEE * base
    return LogUniformPrior(bounds, knee)
