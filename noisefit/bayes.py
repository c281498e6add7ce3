"""Posteriors of the noise parameters: priors, the emcee driver and the Posterior result.

Three layers (see shared/style.md):

* likelihoods know nothing of the sampler: :mod:`noisefit.avar_likelihood` (this path) and
  :mod:`noisefit.statespace` (the Kalman path) build a vectorised ``log_likelihood(x)`` over
  log10 parameters;
* :func:`sample_posterior` runs emcee's ensemble sampler on ``prior + likelihood`` until the
  chain is at least 50 integrated autocorrelation times long, and returns a :class:`Posterior`;
* :func:`avar_posterior` is the convenience wrapper for an :class:`~noisefit.avar.AllanVariance`.

Parameters are sampled as log10 values (rate units ``u`` and seconds, see
:mod:`noisefit.params`); every public output is in linear rate units again.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from noisefit._rng import as_generator
from noisefit.params import NAMES, NoiseParams, parse_components

# A term is an upper limit when at least UPPER_LIMIT_QUANTILE of its posterior draws give it
# less than UPPER_LIMIT_SHARE of the AVAR at every tau (Posterior.upper_limits, _upper_limits).
UPPER_LIMIT_SHARE = 0.05
UPPER_LIMIT_QUANTILE = 0.05
# The chain must be this many integrated autocorrelation times long (emcee's guideline).
N_TAU = 50
BURN_TAU = 3.0  # burn-in discarded: BURN_TAU autocorrelation times
THIN_TAU = 0.5  # thinning: every THIN_TAU * tau steps
TAU_STABLE = 0.1  # ... and the tau estimate changed by less than 10% since the last check


class ConvergenceWarning(UserWarning):
    """The sampler stopped before the chain was N_TAU autocorrelation times long."""


# --------------------------------------------------------------------------------------------
# Priors
# --------------------------------------------------------------------------------------------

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
    """

    bounds: Mapping[str, tuple[float, float]]
    knee: Mapping[str, float] | None = None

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
                               {n: self.knee[n] for n in names if n in self.knee})

    @functools.cached_property
    def _terms(self):
        """Computed once per prior (logpdf runs at every sampler step): log10 bounds (d, 2),
        knee^2 (d,) (0 without one), lo^2 (d,), the log CDF span ln((hi^2 + k^2) / (lo^2 +
        k^2)) (d,) and the log normaliser of each density (d,)."""
        lb = self.log10_bounds
        k2 = np.array([self.knee.get(n, 0.0) ** 2 for n in self.names])
        lo2, hi2 = 10.0 ** (2 * lb[:, 0]), 10.0 ** (2 * lb[:, 1])
        span = np.log1p((hi2 - lo2) / (lo2 + k2))
        norm = np.where(k2 > 0, np.log(span / (2 * np.log(10))), np.log(lb[:, 1] - lb[:, 0]))
        return lb, k2, lo2, span, norm

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        """Log density of log10 parameters `x` (shape (..., d), order :attr:`names`)."""
        x = np.asarray(x, dtype=float)
        lb, k2, _, _, norm = self._terms
        if x.shape[-1] != len(lb):
            raise ValueError(f"x has {x.shape[-1]} columns; the prior has {len(lb)} ({self.names})")
        inside = np.all((x >= lb[:, 0]) & (x <= lb[:, 1]), axis=-1)
        xc = np.clip(x, lb[:, 0], lb[:, 1])
        # log(theta^2 / (theta^2 + k^2)) = -log1p(k^2 / theta^2)
        shape = -np.log1p(k2 * 10.0 ** (-2 * xc))
        return np.where(inside, np.sum(shape - norm, axis=-1), -np.inf)

    def sample(self, n: int, seed=None) -> np.ndarray:
        """`n` draws of the log10 parameters, shape (n, d) (inverse CDF, exact)."""
        rng = as_generator(seed)
        lb, k2, lo2, span, _ = self._terms
        u = rng.uniform(size=(int(n), len(lb)))
        # CDF of the knee shape is proportional to ln(theta^2 + k^2): invert it
        t2 = (lo2 + k2) * np.exp(u * span) - k2
        knee_draw = 0.5 * np.log10(np.maximum(t2, lo2))
        flat_draw = lb[:, 0] + u * (lb[:, 1] - lb[:, 0])
        return np.where(k2 > 0, knee_draw, flat_draw)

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
# The knee (LogUniformPrior.knee) sits KNEE times below det_c, the value at which the term
# adds one standard error of the AVAR estimate at its most sensitive tau.
KNEE = 0.1


def default_prior(av, components="QNBKR") -> LogUniformPrior:
    """Data-derived prior for the AVAR curve `av` (an AllanVariance, one channel).

    For each component ``c`` the unit curve ``unit_c(tau)`` is its exact discrete-time AVAR
    for theta_c = 1 (:func:`noisefit.theory.component_avar` with ``dt``), and

        base_c = min over tau of sqrt(avar_hat(tau) / unit_c(tau))
        det_c  = min over tau of sqrt(avar_hat(tau) sqrt(2 / edf(tau)) / unit_c(tau))

    base_c is the value at which that term alone would explain the whole AVAR at its most
    constraining tau; det_c the value at which it adds one standard error of the AVAR
    estimate (relative sd sqrt(2 / edf), Greenhall's edf) at its most sensitive tau, i.e.
    the smallest value the curve could detect. The bounds are ``(PRIOR_LO base_c, PRIOR_HI
    base_c) = (1e-2 base_c, 10 base_c)``, and the density is log-uniform above the knee
    ``KNEE det_c = 0.1 det_c`` and uniform in theta_c^2 below it
    (:class:`LogUniformPrior`). So every value the data could tell apart gets the same prior
    weight per decade, with a decade of margin, and no posterior of in-range data piles up
    at either bound.

    Why the knee: with a log-uniform density down to an arbitrary floor, a term that the
    data only bound from above gets as much prior mass per decade below its detection level
    as above it; its posterior then spreads over those decades, and its upper quantile
    depends on how many there are. Over 200 simulated one-hour sensors
    (benchmarks/calibration_avar.py) a plain log-uniform box of the same bounds covered the
    truth of K and R in 79% and 77% of the 90% intervals; with the knee the floor no longer
    matters. A term that the data do not support is reported as an upper limit
    (:attr:`Posterior.upper_limits`). This is not a population prior: pass a ``prior`` that
    says what is known about the sensor when coverage over a population matters.
    """
    names = parse_components(components)
    tau, avar = _one_channel(av, "default_prior")
    units = _unit_curves(tau, av.dt)
    edf = np.asarray(av.edf, dtype=float)
    # a tau without a usable edf counts as a chi-square with 1 degree of freedom
    rel_sd = np.sqrt(2.0 / np.where(np.isfinite(edf) & (edf > 0), np.maximum(edf, 1.0), 1.0))
    bounds, knee = {}, {}
    for n in names:
        base = float(np.min(np.sqrt(avar / units[n])))
        det = float(np.min(np.sqrt(avar * rel_sd / units[n])))
        bounds[n] = (base * PRIOR_LO, base * PRIOR_HI)
        knee[n] = KNEE * det
    return LogUniformPrior(bounds, knee)


def _one_channel(av, who: str) -> tuple[np.ndarray, np.ndarray]:
    avar = np.asarray(av.avar, dtype=float)
    if avar.ndim != 1:
        raise ValueError(f"{who}: av has {avar.shape[1]} channels; the posterior is per channel: "
                         f"pass av.channel(i) for each channel i")
    if not np.all(np.isfinite(avar)) or np.any(avar <= 0):
        raise ValueError(f"{who}: av.avar must be finite and positive (got {avar})")
    return np.asarray(av.tau, dtype=float), avar


def _unit_curves(tau: np.ndarray, dt: float | None) -> dict[str, np.ndarray]:
    """Exact discrete AVAR of each component for theta_c = 1 (u^2 per unit^2)."""
    from noisefit import theory

    comp = theory.component_avar(NoiseParams(1.0, 1.0, 1.0, 1.0, 1.0), tau, dt=dt)
    return {n: np.asarray(comp[n], dtype=float) for n in NAMES}


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------

class PredictiveAVAR(NamedTuple):
    """Posterior predictive bands of the AVAR.

    ``tau`` (n_tau,) s; ``levels`` the quantile levels; ``model`` (len(levels), n_tau): quantiles
    of the model AVAR curve theory.avar(theta, tau, dt) over posterior draws, u^2;
    ``replicated`` (len(levels), n_tau): quantiles of a replicated empirical AVAR (model draw,
    then a draw of the estimator from the likelihood's gamma-copula), u^2.
    """

    tau: np.ndarray
    levels: tuple[float, ...]
    model: np.ndarray
    replicated: np.ndarray


@dataclasses.dataclass(frozen=True)
class Posterior:
    """Posterior draws of the noise parameters (rate units ``u`` and seconds).

    Fields
    ------
    samples : dict name -> (n_draws,) array, all five of NAMES (a component that was not
        sampled is fixed at zero and its draws are zeros), plus any extra sampled names.
    chains : (walkers, draws, d) array of log10 parameters after burn-in and thinning.
    names : the d sampled names, in the order of ``chains``' last axis.
    method : "avar", "kalman", ...
    diagnostics : dict: acceptance_fraction, autocorr_time (name -> steps), n_steps, burn,
        thin, ess (name -> effective draws), converged, walkers, seconds, and the likelihood's
        own entries.
    upper_limits : dict name -> bool; True where the data do not support the term: in at
        least 5% of the draws its share of the AVAR stays below UPPER_LIMIT_SHARE (5%) at
        every observed tau, so the lower end of its 90% interval is the prior's, not the
        data's. Its interval is then reported as (0, quantile(level)).
    av : the AllanVariance the posterior explains (None if unknown: no predictive checks).
    units : rate units of the data (e.g. "deg/s") or None.
    lp : (walkers, draws) log posterior of the kept draws.
    prior : the LogUniformPrior used.
    extra : dict of method-specific things (e.g. the likelihood object: predictive draws use
        ``extra["likelihood"]`` when it has ``replicate``).
    """

    samples: dict
    chains: np.ndarray
    names: tuple
    method: str
    diagnostics: dict
    upper_limits: dict
    av: Any = None
    units: str | None = None
    lp: np.ndarray | None = None
    prior: LogUniformPrior | None = None
    extra: dict = dataclasses.field(default_factory=dict)

    # ---- point summaries -------------------------------------------------------------------
    def median(self) -> NoiseParams:
        """Posterior median of each parameter (zero for fixed components), as NoiseParams."""
        return NoiseParams(**{n: float(np.median(self.samples[n])) for n in NAMES})

    @property
    def params(self) -> NoiseParams:
        """Same as :meth:`median` (shared result interface with Estimate)."""
        return self.median()

    def interval(self, level: float = 0.9) -> dict[str, tuple[float, float] | None]:
        """Equal-tailed credible intervals ``{name: (lo, hi)}`` in rate units.

        For an upper-limit term (:attr:`upper_limits`) the interval is ``(0, q_level)``, the
        one-sided bound. Components that were not sampled give None.
        """
        level = _check_level(level)
        out: dict[str, tuple[float, float] | None] = {}
        for n in (*NAMES, *[m for m in self.names if m not in NAMES]):
            if n not in self.names:
                out[n] = None
                continue
            s = self.samples[n]
            if self.upper_limits.get(n, False):
                out[n] = (0.0, float(np.quantile(s, level)))
            else:
                lo, hi = np.quantile(s, [(1 - level) / 2, (1 + level) / 2])
                out[n] = (float(lo), float(hi))
        return out

    @property
    def level(self) -> float:
        """Credible level of :attr:`intervals` (shared result interface with Estimate)."""
        return 0.9

    @property
    def intervals(self) -> dict[str, tuple[float, float] | None]:
        """Same as ``interval(self.level)``, the 90% credible intervals."""
        return self.interval(self.level)

    @property
    def n_draws(self) -> int:
        return int(self.chains.shape[0] * self.chains.shape[1])

    # ---- arviz -----------------------------------------------------------------------------
    def to_arviz(self):
        """arviz.InferenceData: ``posterior`` (chain = walker, draw) with each sampled
        parameter in rate units (``N``) and as log10 (``log10_N``); ``sample_stats`` with
        ``lp``; ``observed_data`` with ``avar`` (u^2) on the coordinate ``tau`` (s)."""
        import arviz as az

        post = {}
        for k, n in enumerate(self.names):
            post[n] = 10.0 ** self.chains[:, :, k]
            post[f"log10_{n}"] = self.chains[:, :, k]
        kw: dict[str, Any] = {"posterior": post}
        if self.lp is not None:
            kw["sample_stats"] = {"lp": np.asarray(self.lp)}
        if self.av is not None and np.ndim(self.av.avar) == 1:
            kw["observed_data"] = {"avar": np.asarray(self.av.avar, dtype=float)}
            kw["coords"] = {"tau": np.asarray(self.av.tau, dtype=float)}
            kw["dims"] = {"avar": ["tau"]}
        idata = az.from_dict(**kw)
        idata.posterior.attrs.update({"method": self.method, "units": str(self.units)})
        return idata

    def summary(self, level: float = 0.9) -> Any:
        """Table per sampled parameter (pandas DataFrame).

        Columns: unit, median, lo, hi (equal-tailed `level` interval, or (0, q_level) for an
        upper limit; rate units), upper_limit, datasheet quantity / median / lo / hi / unit
        (NoiseParams.to_datasheet, bias instability as the ADEV floor 0.664 B), arviz's
        ess_bulk, ess_tail and r_hat (walkers treated as chains: an ensemble's walkers are
        not independent, so r_hat is indicative only), and a ``note``. When the posterior
        has an AllanVariance, a last row ``predictive_check`` names the taus that the model
        does not explain (:meth:`predictive_check`), so that misfit is visible.
        """
        import arviz as az
        import pandas as pd

        from noisefit import units as _units

        level = _check_level(level)
        iv = self.interval(level)
        med = self.median()
        idata = self.to_arviz()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            stats = az.summary(idata, var_names=[f"log10_{n}" for n in self.names],
                               kind="diagnostics")
        rows = []
        unit_text = self.units or "u"
        ds_med = _datasheet(med, self.units)
        ds_lo = _datasheet(NoiseParams(**{n: (iv[n][0] if iv.get(n) else 0.0) for n in NAMES}),
                           self.units)
        ds_hi = _datasheet(NoiseParams(**{n: (iv[n][1] if iv.get(n) else 0.0) for n in NAMES}),
                           self.units)
        for n in self.names:
            row = {"parameter": n,
                   "unit": _units.param_unit(n, unit_text) if n in NAMES else "",
                   "median": float(np.median(self.samples[n])),
                   "lo": iv[n][0], "hi": iv[n][1],
                   "upper_limit": bool(self.upper_limits.get(n, False))}
            key = _DS_KEY.get(n)
            if key is not None and ds_med is not None and key[0] in ds_med:
                q = key[0]
                row.update({"datasheet": q, "ds_median": ds_med[q][0], "ds_lo": ds_lo[q][0],
                            "ds_hi": ds_hi[q][0], "ds_unit": ds_med[q][1]})
            st = stats.loc[f"log10_{n}"]
            row.update({"ess_bulk": float(st["ess_bulk"]), "ess_tail": float(st["ess_tail"]),
                        "r_hat": float(st["r_hat"])})
            row["note"] = (f"upper limit ({level:g} one-sided)" if row["upper_limit"] else "")
            rows.append(row)
        chk = None
        if self.av is not None and np.ndim(self.av.avar) == 1 and self._can_predict():
            chk = self.predictive_check()
            bad = chk[chk["misfit"]]
            note = (f"model explains every tau (p >= {MISFIT_P:g})" if bad.empty else
                    "misfit at tau = " + ", ".join(f"{t:.4g}" for t in bad["tau"]) + " s "
                    f"(p < {MISFIT_P:g}: see predictive_check())")
            rows.append({"parameter": "predictive_check", "note": note})
        df = pd.DataFrame(rows).set_index("parameter")
        if chk is not None:
            df.attrs["predictive_check"] = chk
        if not self.diagnostics.get("converged", True):
            df.attrs["warning"] = self.diagnostics.get("message", "not converged")
        return df

    # ---- predictive ------------------------------------------------------------------------
    def _can_predict(self) -> bool:
        return (self.av is not None and getattr(self.av, "n_samples", None) is not None
                and np.ndim(self.av.avar) == 1)

    def _likelihood_for(self, tau: np.ndarray):
        """An AVAR likelihood model on `tau` for records like self.av (cached for av's taus)."""
        from noisefit import avar_likelihood as al

        lik = self.extra.get("likelihood")
        if lik is not None and lik.tau.shape == tau.shape and np.allclose(lik.tau, tau):
            return lik
        return al.AvarLikelihood.build(tau, self.av.n_samples, self.av.dt, avar=None)

    def _draw_params(self, n: int, rng) -> np.ndarray:
        """(n, 5) linear parameters (NAMES order) from the posterior draws."""
        total = self.samples[NAMES[0]].shape[0]
        idx = rng.choice(total, size=min(n, total), replace=n > total)
        return np.stack([self.samples[nm][idx] for nm in NAMES], axis=1)

    def predictive_avar(self, tau=None, levels=(0.05, 0.5, 0.95), *, draws: int = 400,
                        seed=0) -> PredictiveAVAR:
        """Posterior predictive bands at `tau` (s; default: the observed taus).

        ``model``: quantiles over `draws` posterior draws of the exact discrete model AVAR;
        ``replicated``: quantiles of a replicated empirical AVAR of a record like the
        observed one (same n_samples, dt): for each draw a joint sample from the
        likelihood's gamma-copula (gamma marginals with the exact variance, Gaussian copula
        on the exact correlation between taus). Arrays (len(levels), len(tau)) in u^2.
        """
        if not self._can_predict():
            raise ValueError("predictive_avar needs the AllanVariance of the data (Posterior.av "
                             "is None); build the posterior with av=...")
        from noisefit import theory

        tau = np.asarray(self.av.tau if tau is None else tau, dtype=float)
        levels = tuple(float(_check_level(q, open_ok=True)) for q in np.atleast_1d(levels))
        rng = as_generator(seed)
        theta = self._draw_params(draws, rng)
        model = np.stack([np.asarray(theory.avar(NoiseParams(*row), tau, dt=self.av.dt))
                          for row in theta])
        lik = self._likelihood_for(tau)
        rep = lik.replicate(theta, rng)
        return PredictiveAVAR(tau=tau, levels=levels,
                              model=np.quantile(model, levels, axis=0),
                              replicated=np.quantile(rep, levels, axis=0))

    def predictive_check(self, *, draws: int = 1000, seed=0):
        """Posterior predictive check per observed tau (pandas DataFrame).

        Columns: tau (s), avar (observed, u^2), lo / hi (5% / 95% quantiles of the
        replicated AVAR), p_lower = P(replicated <= observed) averaged over posterior draws
        (exact gamma marginal cdf per draw), p_value = 2 min(p_lower, 1 - p_lower)
        (two-sided), misfit = p_value < MISFIT_P (0.01), and direction ("low"/"high").
        A misfit says the model cannot explain the AVAR at that tau (e.g. an internal
        low-pass filter at the shortest taus, a periodic disturbance, a term missing).
        """
        import pandas as pd

        if not self._can_predict():
            raise ValueError("predictive_check needs Posterior.av (the AllanVariance of the data)")
        tau = np.asarray(self.av.tau, dtype=float)
        obs = np.asarray(self.av.avar, dtype=float)
        rng = as_generator(seed)
        theta = self._draw_params(draws, rng)
        lik = self._likelihood_for(tau)
        p_lower = lik.marginal_cdf(theta, obs).mean(axis=0)
        rep = lik.replicate(theta[: min(len(theta), 400)], rng)
        lo, hi = np.quantile(rep, [0.05, 0.95], axis=0)
        p = 2 * np.minimum(p_lower, 1 - p_lower)
        fit_range = self.diagnostics.get("tau_range")
        used = (np.ones(tau.shape, bool) if fit_range is None else
                (tau >= fit_range[0] * (1 - 1e-9)) & (tau <= fit_range[1] * (1 + 1e-9)))
        return pd.DataFrame({"tau": tau, "avar": obs, "lo": lo, "hi": hi, "p_lower": p_lower,
                             "p_value": p, "misfit": p < MISFIT_P,
                             "direction": np.where(p_lower < 0.5, "low", "high"),
                             "used_in_fit": used})

    def __str__(self) -> str:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            df = self.summary()
        cols = [c for c in ("unit", "median", "lo", "hi", "upper_limit", "ess_bulk", "note")
                if c in df.columns]
        head = (f"Posterior ({self.method}, {self.n_draws} draws, "
                f"{'converged' if self.diagnostics.get('converged', True) else 'NOT converged'})")
        return head + "\n" + df[cols].to_string()


MISFIT_P = 0.01
_DS_KEY = {"Q": ("quantization",), "N": ("arw",), "B": ("bias_instability",),
           "K": ("rrw",), "R": ("rate_ramp",)}


def _datasheet(p: NoiseParams, units: str | None):
    if units is None:
        return None
    try:
        ds = p.to_datasheet(units)
    except (ValueError, KeyError):
        return None
    if "arw" not in ds and "vrw" in ds:
        ds["arw"] = ds["vrw"]
    return ds


def _check_level(level, open_ok=False) -> float:
    try:
        level = float(level)
    except (TypeError, ValueError):
        raise TypeError(f"level must be a number in (0, 1), not {level!r}") from None
    if not (0 < level < 1) and not (open_ok and 0 <= level <= 1):
        raise ValueError(f"level={level}: give a probability in (0, 1), e.g. 0.9")
    return level


# --------------------------------------------------------------------------------------------
# The emcee driver
# --------------------------------------------------------------------------------------------

def sample_posterior(log_likelihood: Callable[[np.ndarray], np.ndarray], names: Sequence[str],
                     prior: LogUniformPrior, x0, *, walkers: int = 32, steps: int | None = None,
                     max_steps: int = 20000, seed=0, progress: bool = False,
                     method: str = "custom", av=None, extra: dict | None = None,
                     units: str | None = None, ball: float = 1e-3,
                     init: str = "laplace") -> Posterior:
    """Sample ``prior + log_likelihood`` over log10 parameters with emcee and return a Posterior.

    `log_likelihood`: vectorised callable, (W, d) array of log10 parameters (column order
    `names`) -> (W,) array; it must return -inf (not NaN) where it cannot be evaluated.
    It is always called with W = `walkers` rows (emcee's half-ensemble batches are padded),
    so a jitted JAX function compiles once; rows outside the prior box are clipped into it
    before the call and get -inf afterwards. `prior`: LogUniformPrior over the same names.
    `x0`: (d,) log10 start. ``init="laplace"`` (default): the posterior mode is found from
    x0 (L-BFGS-B inside the prior box, gradients by central differences evaluated as one
    batch), the walkers are drawn from the Laplace approximation there (Gaussian with the
    inverse of the finite-difference Hessian; redrawn inside the prior box, uniform in a
    direction the data leave flat), so the ensemble starts at the posterior's scale: an
    ensemble started in a tiny ball expands slowly along weakly identified directions while
    its autocorrelation time looks short, and stops too early. ``init="ball"``: a ball of
    `ball` decades around x0.

    Moves: differential evolution (ter Braak 2006; 80%, emcee's DEMove) and its snooker
    variant (ter Braak & Vrugt 2008; 20%, :class:`noisefit._snooker.SnookerMove`, because
    emcee's DESnookerMove does not keep its target): on the AVAR posteriors (degenerate
    pairs such as K-R and B-K in log space) they give autocorrelation times 2-3x shorter than
    the default stretch move.

    Stopping (emcee's guideline, Goodman & Weare 2010; Foreman-Mackey et al. 2013): with
    ``steps=None`` the chain is extended in chunks until it is at least 50 integrated
    autocorrelation times long (``get_autocorr_time(tol=0)``, largest over parameters), or
    `max_steps`; with an int `steps` exactly that many steps run. Either way a
    ConvergenceWarning (a UserWarning) with the numbers is issued when the chain is shorter
    than 50 tau. Burn-in of 3 tau is discarded and the chain thinned by tau/2.

    `av` (AllanVariance) enables predictive checks and the upper-limit rule; `extra` is
    stored on the Posterior (its entry "diagnostics", a dict, is merged into diagnostics;
    "likelihood" is used for predictive draws). `units`: rate units (default av.units).
    """
    import emcee

    names = tuple(names)
    d = len(names)
    if not isinstance(prior, LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    if tuple(prior.names) != names:
        missing = set(names) ^ set(prior.names)
        if missing:
            raise ValueError(f"prior has bounds for {prior.names} but names are {names}; "
                             f"they differ in {sorted(missing)}")
        prior = prior.subset(names)
    walkers = int(walkers)
    if walkers < 2 * d:
        raise ValueError(f"walkers={walkers}: emcee needs at least 2 * d = {2 * d} walkers "
                         f"for {d} parameters (32 is a good default)")
    if walkers % 2:
        raise ValueError(f"walkers={walkers}: use an even number (emcee splits the ensemble)")
    if steps is not None and int(steps) < 1:
        raise ValueError(f"steps={steps}: give a positive number of steps, or None to run until "
                         "50 autocorrelation times")
    max_steps = int(max_steps)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.shape != (d,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be {d} finite log10 values (order {names}), got {x0}")
    rng = as_generator(seed)
    lb = prior.log10_bounds

    lo_b, hi_b = lb[:, 0], lb[:, 1]

    def log_prob(x):
        # emcee asks for half ensembles; padding every call to `walkers` rows keeps one
        # input shape, so a jitted likelihood compiles exactly once
        k = x.shape[0]
        inside = np.all((x >= lo_b) & (x <= hi_b), axis=1)
        xc = np.clip(x, lo_b, hi_b)
        if k < walkers:
            xc = np.concatenate([xc, np.repeat(xc[:1], walkers - k, axis=0)])
        ll = np.asarray(log_likelihood(xc), dtype=float)[:k]
        return np.where(inside & ~np.isnan(ll), ll + prior.logpdf(xc[:k]), -np.inf)

    if init not in ("laplace", "ball"):
        raise ValueError(f"init={init!r}: use 'laplace' (default) or 'ball'")
    x0 = prior.clip(x0, margin=ball)
    if init == "laplace":
        start, lp_start, laplace = _laplace_start(log_prob, x0, prior, walkers, rng)
    else:
        laplace = {}
        start = prior.clip(x0 + ball * rng.standard_normal((walkers, d)), margin=ball)
        lp_start = log_prob(start)
    # walkers with -inf probability are moved to random draws near x0 (larger balls)
    for k in range(10):
        bad = ~np.isfinite(lp_start)
        if not bad.any():
            break
        wide = ball * 10.0 ** (k + 1)
        start[bad] = prior.clip(x0 + wide * rng.standard_normal((bad.sum(), d)), margin=ball)
        lp_start = log_prob(start)
    if not np.all(np.isfinite(lp_start)):
        raise ValueError(f"the log-likelihood is -inf around the start point x0 = {x0} "
                         f"({names}, log10) for {np.sum(~np.isfinite(lp_start))} of {walkers} "
                         "walkers: check the data and the prior bounds")

    np_seed = int(rng.integers(2**31 - 1))
    from noisefit._snooker import SnookerMove

    moves = [(emcee.moves.DEMove(), 0.8), (SnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(walkers, d, log_prob, vectorize=True, moves=moves)
    # emcee draws its moves from a legacy RandomState; seed it from `seed` for reproducibility
    sampler.random_state = np.random.RandomState(np_seed).get_state()  # noqa: NPY002

    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=int(steps) if steps is not None else max_steps,
                   desc=f"{method} posterior", unit="step")
    state = emcee.State(start, log_prob=lp_start)
    target = int(steps) if steps is not None else max_steps
    chunk = min(target, 500)
    tau = np.full(d, np.inf)
    n_done = 0
    while n_done < target:
        n = min(chunk, target - n_done)
        for new_state in sampler.sample(state, iterations=n):
            state = new_state
            if bar is not None:
                bar.update(1)
        n_done += n
        tau_prev, tau = tau, _autocorr(sampler)
        if steps is None:
            need = N_TAU * np.max(tau)
            stable = np.all(np.abs(tau - tau_prev) <= TAU_STABLE * tau)
            if n_done >= need and stable:
                break
            # next chunk: what the current estimate says is missing, at least 20% more
            chunk = int(min(max(need - n_done, 0.2 * n_done, 200), target - n_done) + 1)
    if bar is not None:
        bar.close()
    seconds = time.perf_counter() - t0

    tau_max = float(np.max(tau))
    converged = bool(n_done >= N_TAU * tau_max)
    message = ""
    if not converged:
        message = (f"{method} posterior: the chain ran {n_done} steps, which is "
                   f"{n_done / tau_max:.1f} integrated autocorrelation times (tau = "
                   + ", ".join(f"{n}: {t:.0f}" for n, t in zip(names, tau))
                   + f" steps); at least {N_TAU} are needed ({int(np.ceil(N_TAU * tau_max))} steps)."
                   " Intervals may be unreliable: raise max_steps (or steps).")
        warnings.warn(message, ConvergenceWarning, stacklevel=2)

    burn = int(min(np.ceil(BURN_TAU * tau_max), n_done // 2)) if np.isfinite(tau_max) else n_done // 2
    thin = max(1, int(THIN_TAU * tau_max)) if np.isfinite(tau_max) else 1
    chain = sampler.get_chain(discard=burn, thin=thin)  # (draws, walkers, d)
    lp = sampler.get_log_prob(discard=burn, thin=thin)
    chains = np.ascontiguousarray(np.swapaxes(chain, 0, 1))
    lp = np.ascontiguousarray(lp.T)
    flat = chains.reshape(-1, d)

    samples = {n: np.zeros(flat.shape[0]) for n in NAMES}
    for k, n in enumerate(names):
        samples[n] = 10.0 ** flat[:, k]

    extra = dict(extra or {})
    diag = {
        "acceptance_fraction": float(np.mean(sampler.acceptance_fraction)),
        "autocorr_time": {n: float(t) for n, t in zip(names, tau)},
        "n_steps": int(n_done), "burn": int(burn), "thin": int(thin),
        "ess": {n: float(walkers * (n_done - burn) / t) if np.isfinite(t) and t > 0 else 0.0
                for n, t in zip(names, tau)},
        "converged": converged, "message": message, "walkers": walkers,
        "seconds": seconds, "n_draws": int(flat.shape[0]),
    }
    diag.update(laplace)
    diag.update(extra.pop("diagnostics", {}) or {})
    upper = (_upper_limits(samples, names, av, diag.get("tau_range")) if av is not None
             else {n: False for n in names})
    return Posterior(samples=samples, chains=chains, names=names, method=method,
                     diagnostics=diag, upper_limits=upper, av=av,
                     units=units if units is not None else getattr(av, "units", None),
                     lp=lp, prior=prior, extra=extra)


def _in_batches(fn, X, batch: int) -> list[np.ndarray]:
    """Apply a vectorised `fn` (rows -> an array or a tuple of arrays, one value per row) to
    the rows of `X` in chunks of exactly `batch` rows (the last padded by repeating its last
    row): a jitted `fn` then compiles for one shape whatever len(X) is."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    outs = None
    for s in range(0, X.shape[0], batch):
        chunk = X[s:s + batch]
        k = chunk.shape[0]
        if k < batch:
            chunk = np.concatenate([chunk, np.repeat(chunk[-1:], batch - k, axis=0)])
        res = fn(chunk)
        res = res if isinstance(res, tuple) else (res,)
        if outs is None:
            outs = [np.empty(X.shape[0]) for _ in res]
        for o, r in zip(outs, res):
            o[s:s + k] = np.asarray(r)[:k]
    return outs


def _laplace_start(log_prob, x0, prior, walkers, rng, h: float = 1e-3):
    """Mode (L-BFGS-B in the prior box) and Laplace draws for the initial ensemble."""
    import scipy.optimize

    def f(x):
        return _in_batches(log_prob, x, walkers)[0]

    lb = prior.log10_bounds
    d = x0.size
    eye = np.eye(d) * h
    bounds = [(lo + 2 * h, hi - 2 * h) for lo, hi in lb]

    def fun(x):
        pts = np.concatenate([x[None], x + eye, x - eye])
        v = f(pts)
        if not np.all(np.isfinite(v)):
            return 1e300, np.zeros(d)
        return -v[0], -(v[1:d + 1] - v[d + 1:]) / (2 * h)

    n_eval = 0
    try:
        res = scipy.optimize.minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                                      options={"maxiter": 200})
        x_map = res.x if np.isfinite(res.fun) and res.fun < -f(x0[None])[0] + 1e-9 else x0
        n_eval = int(res.nfev)
    except (ValueError, np.linalg.LinAlgError):
        x_map = x0
    x_map = np.clip(x_map, lb[:, 0] + 2 * h, lb[:, 1] - 2 * h)
    # Hessian by central differences, all points in one batch
    pts = [x_map]
    pairs = [(a, b) for a in range(d) for b in range(a, d)]
    for a, b in pairs:
        for sa, sb in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            pts.append(x_map + sa * eye[a] + sb * eye[b])
    v = f(np.array(pts))
    H = np.zeros((d, d))
    for k, (a, b) in enumerate(pairs):
        pp, pm, mp, mm = v[1 + 4 * k: 5 + 4 * k]
        H[a, b] = H[b, a] = (pp - pm - mp + mm) / (4 * h * h)
    width = lb[:, 1] - lb[:, 0]
    cov = None
    if np.all(np.isfinite(H)):
        try:
            cov = np.linalg.inv(-H)
            np.linalg.cholesky(cov)
            if not np.all(np.isfinite(cov)):
                cov = None
        except np.linalg.LinAlgError:
            cov = None
    if cov is None:  # not negative definite: independent widths from the diagonal
        hd = np.diag(H)
        good = np.isfinite(hd) & (hd < 0)
        var = np.where(good, -1.0 / np.where(good, hd, -1.0), width**2)
        cov = np.diag(np.clip(var, 1e-12, width**2))
    try:
        L = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        L = np.diag(width / 10)
    start = np.empty((walkers, d))
    filled = np.zeros(walkers, bool)
    for _ in range(20):
        need = ~filled
        if not need.any():
            break
        cand = x_map + rng.standard_normal((need.sum(), d)) @ L.T
        ok = np.all((cand > lb[:, 0]) & (cand < lb[:, 1]), axis=1)
        idx = np.flatnonzero(need)[ok]
        start[idx] = cand[ok]
        filled[idx] = True
    if not filled.all():  # a direction the data leave flat: uniform inside the box there
        k = (~filled).sum()
        start[~filled] = prior.clip(x_map + rng.uniform(-0.5, 0.5, (k, d)) * width)
    lp = log_prob(start)
    sd = np.sqrt(np.diag(cov))
    return start, lp, {"map": x_map, "laplace_sd": sd, "optimizer_evaluations": n_eval}


def _autocorr(sampler) -> np.ndarray:
    import emcee

    chain = sampler.get_chain()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            tau = emcee.autocorr.integrated_time(chain, tol=0)
        except Exception:  # emcee raises on degenerate chains (e.g. all walkers stuck)
            return np.full(chain.shape[2], np.inf)
    tau = np.where(np.isfinite(tau) & (tau > 0), tau, np.inf)
    return tau


def _upper_limits(samples: dict, names: Sequence[str], av, tau_range=None,
                  draws: int = 1000) -> dict[str, bool]:
    """Which sampled terms the data do not support.

    A term is an upper limit when the lower end of its 90% interval is compatible with the
    term being negligible: at least UPPER_LIMIT_QUANTILE = 5% of the posterior draws give it
    a share of the model AVAR, component_avar_c / avar, below UPPER_LIMIT_SHARE = 5% at every
    observed tau (in the fitted `tau_range`). The lower quantile is then set by the prior,
    not the data, so the interval is reported as (0, q).
    """
    names = [n for n in names if n in NAMES]
    tau = np.asarray(av.tau, dtype=float)
    if tau_range is not None:
        keep = (tau >= tau_range[0] * (1 - 1e-9)) & (tau <= tau_range[1] * (1 + 1e-9))
        tau = tau[keep] if keep.any() else tau
    units = _unit_curves(tau, av.dt)
    total = samples[NAMES[0]].shape[0]
    idx = np.linspace(0, total - 1, min(draws, total)).astype(int)
    comp = {n: samples[n][idx, None] ** 2 * units[n][None, :] for n in NAMES}
    tot = sum(comp.values())
    out = {}
    for n in names:
        share = np.max(comp[n] / tot, axis=1)
        out[n] = bool(np.quantile(share, UPPER_LIMIT_QUANTILE) < UPPER_LIMIT_SHARE)
    return out


# --------------------------------------------------------------------------------------------
# The AVAR posterior
# --------------------------------------------------------------------------------------------

FILTER_REF_M = 64     # the reference white line is fitted at m >= 64 (or the last 8 taus)
FILTER_MIN_DEFICIT = 0.03  # a filtered start: AVAR this far (and 4 sigma) below at m = 1
FILTER_RESIDUAL = 0.01     # tau_min: where the fitted deficit falls below 1%


def default_tau_range(av) -> tuple[float, float]:
    """Default (tau_min, tau_max) in s for :func:`avar_posterior` on the curve `av`.

    Real sensors are not eq. (14) at the shortest taus: an internal low-pass (anti-alias,
    decimation) filter removes white noise there, so the AVAR falls below the white-noise
    line (ADIS16405 x gyro: ADEV 0.78 of the line at m = 1, recovering by m = 64). With
    10^5 - 10^6 samples those points have the tightest intervals and an exact likelihood
    would let them drag N down.

    Detection: B, K and R are taken from a least-squares fit (lsq_fit, edf weights, N B K R)
    at ``m >= 64`` (or the last 8 taus if fewer) and subtracted at the shorter taus, where
    the rest is fitted (weighted by sqrt(2/edf)) as ``a/tau + b/tau^2``: the white line
    plus a quantization term ``b = 3 Q^2 >= 0``. A filter shows up as b < 0, a relative
    deficit ``-b/(a tau)`` that halves every octave. If the deficit at the shortest tau
    exceeds max(3%, 4 sigma) (sigma = sqrt(2/edf)), the start is filtered and ``tau_min`` is
    the first tau where the fitted deficit is below 1%; otherwise the shortest tau. A mere
    error of the extrapolated white level cannot trigger it (a is free).

    ``tau_max`` is the longest tau: the likelihood models the few degrees of freedom of the
    longest taus exactly (gamma marginals), so none is dropped. Skipped taus still appear
    in :meth:`Posterior.predictive_check`.
    """
    from noisefit import theory
    from noisefit.classic import lsq_fit

    tau, avar = _one_channel(av, "default_tau_range")
    m = np.asarray(av.m)
    n_tau = tau.size
    if n_tau < 10:
        return float(tau[0]), float(tau[-1])
    ref = min(FILTER_REF_M, int(m[n_tau - 8]))
    short = np.flatnonzero(m < ref)
    if short.size < 3:
        return float(tau[0]), float(tau[-1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = lsq_fit(av.select(tau_min=float(tau[short[-1] + 1])), components="NBKR")
    slow = est.params.filled().replace(Q=0.0, N=0.0)
    ts = tau[short]
    rest = avar[short] - np.asarray(theory.avar(slow, ts, dt=av.dt))
    sig = avar[short] * np.sqrt(2.0 / np.asarray(av.edf, dtype=float)[short])
    A = np.stack([1.0 / ts, 1.0 / ts**2], axis=1) / sig[:, None]
    (a, b), *_ = np.linalg.lstsq(A, rest / sig, rcond=None)
    if not (a > 0 and b < 0):
        return float(tau[0]), float(tau[-1])
    deficit = -b / (a * tau)
    if deficit[0] < max(FILTER_MIN_DEFICIT, 4.0 * sig[0] / avar[short[0]]):
        return float(tau[0]), float(tau[-1])
    ok = np.flatnonzero(deficit <= FILTER_RESIDUAL)
    first = int(ok[0]) if ok.size else n_tau - 1
    first = min(first, n_tau - 3)
    return float(tau[first]), float(tau[-1])


def _start_point(av, names, prior) -> np.ndarray:
    """log10 start: lsq_fit (edf weights) on the fitted taus; a term it puts at zero starts
    where it would contribute 1% of the AVAR at its most constraining tau."""
    from noisefit.classic import lsq_fit

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            est = lsq_fit(av, components="".join(names))
            vals = est.params.filled().as_dict()
        except ValueError:
            vals = {n: 0.0 for n in names}
    tau, avar = np.asarray(av.tau, float), np.asarray(av.avar, float)
    units = _unit_curves(tau, av.dt)
    x0 = []
    for n in names:
        v = float(vals.get(n) or 0.0)
        if not v > 0:
            v = 0.1 * float(np.min(np.sqrt(avar / units[n])))
        x0.append(math.log10(v))
    return prior.clip(np.array(x0), margin=0.01)


def avar_posterior(av, *, components="QNBKR", prior: LogUniformPrior | None = None,
                   walkers: int = 32, steps: int | None = None, seed=0, progress: bool = False,
                   tau_min: float | None = None, tau_max: float | None = None,
                   max_steps: int = 20000) -> Posterior:
    """Posterior of the noise parameters from an Allan variance curve (issue 4).

    Parameters
    ----------
    av : AllanVariance
        One channel of an overlapping AVAR (``allan_variance(y, dt)``), AVAR in u^2. For
        several channels call it per channel: ``avar_posterior(av.channel(i))``.
    components : str
        Terms to estimate (letters of "QNBKR"); the others are fixed at zero.
    prior : LogUniformPrior or None
        Bounds per component in rate units; None: :func:`default_prior` of the fitted taus.
    walkers, steps, seed, progress, max_steps
        emcee ensemble size; a fixed number of steps or None (run until 50 autocorrelation
        times, at most `max_steps`); seed of the start ball and the moves; tqdm bar.
    tau_min, tau_max : float or None, s
        The taus used by the likelihood. None: :func:`default_tau_range` (skips a filtered
        start of the curve, keeps the long end). The skipped taus remain in
        ``Posterior.av`` and are judged by :meth:`Posterior.predictive_check`.

    Returns
    -------
    Posterior (method "avar"). The likelihood is the gamma copula on the exact covariance of
    the AVAR estimates at each parameter value (:mod:`noisefit.avar_likelihood`), with
    parameters sampled as log10 values.
    """
    from noisefit import avar_likelihood as al

    names = parse_components(components)
    _one_channel(av, "avar_posterior")
    if not getattr(av, "overlapping", True):
        raise ValueError("avar_posterior needs the overlapping AVAR (allan_variance(..., "
                         "overlapping=True)): the exact covariance is derived for it")
    d_min, d_max = default_tau_range(av) if (tau_min is None or tau_max is None) else (None, None)
    t_lo = d_min if tau_min is None else float(tau_min)
    t_hi = d_max if tau_max is None else float(tau_max)
    fit_av = av.select(tau_min=t_lo, tau_max=t_hi)
    if fit_av.tau.size < len(names) + 1:
        raise ValueError(f"tau_min/tau_max = {t_lo}, {t_hi} s leave {fit_av.tau.size} taus for "
                         f"{len(names)} components; widen the range (the curve spans "
                         f"{av.tau[0]:g} .. {av.tau[-1]:g} s)")
    if prior is None:
        prior = default_prior(fit_av, names)
    else:
        if not isinstance(prior, LogUniformPrior):
            raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
        prior = prior.subset(names)
    t0 = time.perf_counter()
    lik = al.AvarLikelihood.from_av(fit_av, names=names)
    t_build = time.perf_counter() - t0
    x0 = _start_point(fit_av, names, prior)
    diag = {"tau_range": (float(fit_av.tau[0]), float(fit_av.tau[-1])),
            "n_tau_fit": int(fit_av.tau.size), "likelihood_build_seconds": t_build}
    return sample_posterior(lik.batch_function(), names, prior, x0, walkers=walkers, steps=steps,
                            max_steps=max_steps, seed=seed, progress=progress, method="avar",
                            av=av, extra={"likelihood": lik, "diagnostics": diag},
                            units=av.units)
