"""The Posterior result: draws of the noise parameters, their summaries, and the AVAR rule for
upper limits that both Bayesian paths apply.

:func:`sample_posterior` runs the driver (:func:`noisefit.sampler.sample`) and wraps its
draws; the path wrappers (:mod:`noisefit.avar_path`, :mod:`noisefit.kalman`) add what
they know: the fit's own diagnostics, the predictive check, the upper limits.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from noisefit.params import NAMES, NoiseParams
from noisefit.priors import LogUniformPrior, default_prior, unit_curves
from noisefit.results import MISFIT_P, PredictiveAVAR, format_value, result_frame
from noisefit.sampler import Draws, SamplerInfo, sample
from noisefit.validation import check_level

__all__ = ["Posterior", "sample_posterior", "posterior_from_draws", "samples_from_chains",
           "upper_limits_from_avar",
           "UPPER_LIMIT_SHARE", "UPPER_LIMIT_QUANTILE", "UPPER_LIMIT_RULES"]

# A term is an upper limit when the UPPER_LIMIT_QUANTILE quantile of its draws adds less than
# one standard error sqrt(2/edf) of the AVAR at every tau (upper_limits_from_avar,
# rule="precision"; "knee": that quantile reaches the prior's knee).
# UPPER_LIMIT_SHARE is the former fixed rule's share (rule="share", for comparisons).
UPPER_LIMIT_QUANTILE = 0.05
UPPER_LIMIT_SHARE = 0.05
UPPER_LIMIT_RULES = ("knee", "precision", "share")


@dataclasses.dataclass(frozen=True, eq=False)
class Posterior:
    """Posterior draws of the noise parameters (rate units ``u`` and seconds); a Result.

    Fields
    ------
    samples : dict name -> (n_draws,) array, all five of NAMES (a component that was not
        sampled is fixed at zero and its draws are zeros), plus any extra sampled names.
    chains : (walkers, draws, d) array of log10 parameters after burn-in and thinning.
    names : the d sampled names, in the order of ``chains``' last axis.
    method : "avar", "kalman", ...
    diagnostics : :class:`~noisefit.sampler.SamplerInfo` (acceptance, autocorrelation
        times, ess, converged, the start and any fallback).
    fit : the path's own NamedTuple (``AvarFit``: tau range; ``KalmanFit``: block, maximum
        likelihood, trend), or None.
    upper_limits : dict name -> bool; True where the data do not support the term (the lower
        end of its interval is the prior's): its interval is reported as (0, q_level).
    units : rate units of the data (e.g. "deg/s") or None.
    lp : (walkers, draws) log posterior of the kept draws.
    prior : the LogUniformPrior used.
    predictive : an :class:`~noisefit.predictive.AvarPredictive` or None.
    level : credible level of :attr:`intervals` (default 0.9).
    av : the AllanVariance the posterior explains (observed data in :meth:`to_arviz`).
    """

    samples: dict
    chains: np.ndarray
    names: tuple
    method: str
    diagnostics: SamplerInfo | None = None
    fit: Any = None
    upper_limits: dict = dataclasses.field(default_factory=dict)
    units: str | None = None
    lp: np.ndarray | None = None
    prior: LogUniformPrior | None = None
    predictive: Any = None
    level: float = 0.9
    av: Any = None

    # ---- point summaries -------------------------------------------------------------------
    def median(self) -> NoiseParams:
        """Posterior median of each parameter (zero for fixed components), as NoiseParams; of
        a term whose draws average the fits with and without it (``fit.averaged``), the median
        where it is present (:meth:`present`), as its upper limit is."""
        return NoiseParams(**{n: float(np.median(self.draws(n))) for n in NAMES})

    def draws(self, name: str) -> np.ndarray:
        """The draws of `name` (rate units) that its summaries and claims read: for a term
        whose draws average the fits with and without it (``fit.averaged``), those where it
        is present (:meth:`present`), else all of them."""
        if name in getattr(self.fit, "averaged", ()):
            return self.present(name)
        return np.asarray(self.samples[name], dtype=float)

    @property
    def params(self) -> NoiseParams:
        """Same as :meth:`median` (the Result protocol)."""
        return self.median()

    def interval(self, level: float | None = None) -> dict[str, tuple[float, float] | None]:
        """Equal-tailed credible intervals ``{name: (lo, hi)}`` in rate units at `level`
        (default :attr:`level`). For an upper-limit term the interval is ``(0, q_level)``, the
        one-sided bound, over the draws where the term is present (:meth:`present`).
        Components that were not sampled give None."""
        level = self.level if level is None else check_level(level)
        out: dict[str, tuple[float, float] | None] = {}
        for n in (*NAMES, *[m for m in self.names if m not in NAMES]):
            if n not in self.names:
                out[n] = None
                continue
            s = self.samples[n]
            if self.upper_limits.get(n, False):
                out[n] = (0.0, float(np.quantile(self.present(n), level)))
            else:
                lo, hi = np.quantile(s, [(1 - level) / 2, (1 + level) / 2])
                out[n] = (float(lo), float(hi))
        return out

    def present(self, name: str) -> np.ndarray:
        """The draws of `name` (rate units) where the term is present (:meth:`where_present`)."""
        return np.asarray(self.samples[name], dtype=float)[self.where_present(name)]

    def where_present(self, name: str) -> np.ndarray:
        """Boolean mask over the draws: `name` above its prior's lower bound. Draws exactly at
        the bound are those of a fit without the term (:mod:`noisefit.avar_term_average` puts
        an unresolved Q or B there), so an upper limit reads the term's draws where it is
        present (a sampler's own draws never sit on the bound), and a datasheet claim counts
        the others as "no term" (:func:`noisefit.check_datasheet`). All True
        where the prior has no bound for `name` or no draw is above it."""
        s = np.asarray(self.samples[name], dtype=float)
        bounds = getattr(self.prior, "bounds", None) or {}
        if name not in bounds:
            return np.ones(s.size, dtype=bool)
        mask = s > bounds[name][0] * (1 + 1e-12)
        return mask if mask.any() else np.ones(s.size, dtype=bool)

    @property
    def intervals(self) -> dict[str, tuple[float, float] | None]:
        """``interval(self.level)`` (the Result protocol)."""
        return self.interval(self.level)

    @property
    def n_draws(self) -> int:
        return int(self.chains.shape[0] * self.chains.shape[1])

    @property
    def converged(self) -> bool:
        return bool(self.diagnostics is None or self.diagnostics.converged)

    def to_frame(self, datasheet: bool = False, *, h: bool = False):
        """One row per parameter: median, interval at :attr:`level`, upper_limit, unit
        (:func:`noisefit.results.result_frame`); ``h=True``: clock data as the power-law
        coefficients (:func:`noisefit.clock.h_frame`, f_h = 1/(2 dt))."""
        return result_frame(self, datasheet, h=h)

    # ---- arviz -----------------------------------------------------------------------------
    def to_arviz(self):
        """arviz.InferenceData: ``posterior`` (chain = walker, draw) with each sampled
        parameter in rate units (``N``) and as log10 (``log10_N``); ``sample_stats`` with
        ``lp``; ``observed_data`` with ``avar`` (u^2) on the coordinate ``tau`` (s). Where the
        draws average fits with and without a term (``fit.averaged``), each walker's ``lp`` is
        the log posterior of its own fit's model (:func:`noisefit.avar_term_average.
        average_fits` stacks the fits' walkers): compare it within a walker, not across the
        fits."""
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
        with warnings.catch_warnings():
            # the walkers are the chains: a short run has more of them than draws, on purpose
            warnings.filterwarnings("ignore", message="More chains", category=UserWarning)
            idata = az.from_dict(**kw)
        idata.posterior.attrs.update({"method": self.method, "units": str(self.units)})
        return idata

    def summary(self, level: float | None = None):
        """Table per sampled parameter (pandas DataFrame).

        Columns: unit, median, lo, hi (the `level` interval, default :attr:`level`),
        upper_limit, datasheet quantity / ds_median / ds_lo / ds_hi / ds_unit (bias
        instability as the ADEV floor 0.664 B), arviz's ess_bulk, ess_tail and r_hat (walkers
        treated as chains: an ensemble's walkers are not independent, so r_hat is indicative
        only), the sampler's own ess and autocorrelation time, and a ``note``. With a
        predictive check, a last row ``predictive_check`` names the taus the model does not
        explain, and ``assessable`` is False for an eq. (14) parameter where that check fails
        at a tau that informs it (:func:`noisefit.avar_model.assessability`); its note then
        begins "not assessable:" and names those taus. Such an interval is not to be trusted.
        """
        import arviz as az
        import pandas as pd

        from noisefit import units as _units
        from noisefit.quantities import datasheet_values, has_datasheet

        level = self.level if level is None else check_level(level)
        iv = self.interval(level)
        stats = az.summary(self.to_arviz(), var_names=[f"log10_{n}" for n in self.names],
                           kind="diagnostics")
        rows = []
        info = self.diagnostics
        for n in self.names:
            med = float(np.median(self.draws(n)))
            row = {"parameter": n,
                   "unit": _units.param_unit(n, self.units or "u"),
                   "median": med, "lo": iv[n][0], "hi": iv[n][1],
                   "upper_limit": bool(self.upper_limits.get(n, False))}
            if has_datasheet(self.units) and n in NAMES:
                q, v, lo, hi, unit = datasheet_values(n, med, iv[n][0], iv[n][1], self.units)
                row.update({"datasheet": q, "ds_median": v, "ds_lo": lo, "ds_hi": hi,
                            "ds_unit": unit})
            st = stats.loc[f"log10_{n}"]
            row.update({"ess_bulk": float(st["ess_bulk"]), "ess_tail": float(st["ess_tail"]),
                        "r_hat": float(st["r_hat"])})
            if info is not None:
                row.update({"ess": info.ess.get(n, np.nan),
                            "autocorr_time": info.autocorr_time.get(n, np.nan)})
            row["note"] = f"upper limit ({level:g} one-sided)" if row["upper_limit"] else ""
            rows.append(row)
        _mark_assessability(self, rows)
        chk = None
        if self.predictive is not None:
            chk = self.predictive.check()
            bad = chk[chk["misfit"]]
            note = (f"model explains every tau (p >= {MISFIT_P:g})" if bad.empty else
                    "MISFIT at tau = " + ", ".join(f"{t:.4g}" for t in bad["tau"]) + " s "
                    f"(p < {MISFIT_P:g}: see predictive_check())")
            rows.append({"parameter": "predictive_check", "note": note})
        df = pd.DataFrame(rows).set_index("parameter")
        if chk is not None:
            df.attrs["predictive_check"] = chk
        if not self.converged:
            df.attrs["warning"] = self.diagnostics.message
        return df

    # ---- predictive ------------------------------------------------------------------------
    def _need_predictive(self, what: str):
        if self.predictive is None:
            raise ValueError(f"{what} needs the posterior's predictive model (made by "
                             "avar_posterior and kalman_posterior); this posterior has none")
        return self.predictive

    def predictive_avar(self, tau=None, levels=(0.05, 0.5, 0.95), *, draws: int = 400,
                        seed=0) -> PredictiveAVAR:
        """Posterior predictive bands at `tau` (s; default: the observed taus):
        :meth:`noisefit.predictive.AvarPredictive.band`."""
        return self._need_predictive("predictive_avar").band(tau, levels, draws=draws, seed=seed)

    def predictive_check(self, *, draws: int = 1000, seed=0):
        """Posterior predictive check per observed tau:
        :meth:`noisefit.predictive.AvarPredictive.check`."""
        return self._need_predictive("predictive_check").check(draws=draws, seed=seed)

    def __str__(self) -> str:
        df = self.summary()
        head = (f"Posterior ({self.method}, {self.n_draws} draws, "
                f"{'converged' if self.converged else 'NOT converged'}, "
                f"{100 * self.level:g}% intervals)")
        lines = [head]
        for n in self.names:
            r = df.loc[n]
            text = f"  {n}  " + format_value(r["median"], r["lo"], r["hi"], r["unit"],
                                               bool(r["upper_limit"]))
            if "ds_unit" in df.columns and isinstance(r.get("ds_unit"), str):
                text += (f"   | {r['datasheet']} " + format_value(
                    r["ds_median"], r["ds_lo"], r["ds_hi"], r["ds_unit"], bool(r["upper_limit"])))
            lines.append(text)
        if getattr(self.fit, "averaged", ()):
            from noisefit.avar_term_average import describe

            lines.append("  " + describe(self.fit.averaged))
        if "predictive_check" in df.index:
            lines.append("  predictive check: " + df.loc["predictive_check", "note"])
        return "\n".join(lines)


def sample_posterior(log_likelihood: Callable[[np.ndarray], np.ndarray], names: Sequence[str],
                     prior: LogUniformPrior, x0, *, walkers: int = 32, steps: int | None = None,
                     max_steps: int = 20000, seed=0, progress: bool = False,
                     method: str = "custom", units: str | None = None, level: float = 0.9,
                     init: str = "laplace", ball: float = 1e-3,
                     proposal: str = "de") -> Posterior:
    """Sample ``prior + log_likelihood`` over log10 parameters (:func:`noisefit.sampler.sample`)
    and return a :class:`Posterior` (no upper limits, no predictive: the path wrappers add
    them). `names` must be the prior's names (a prior with more is cut to them); `proposal`
    picks the moves (:func:`noisefit.sampler.sample`)."""
    names = tuple(names)
    if not isinstance(prior, LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    if tuple(prior.names) != names:
        differ = set(names) - set(prior.names)
        if differ:
            raise ValueError(f"prior has bounds for {prior.names} but names are {names}; "
                             f"no bounds for {sorted(differ)}")
        prior = prior.subset(names)
    level = check_level(level)
    draws = sample(log_likelihood, prior, x0, walkers=walkers, steps=steps, max_steps=max_steps,
                   seed=seed, progress=progress, desc=f"{method} posterior", init=init, ball=ball,
                   proposal=proposal)
    return posterior_from_draws(draws, prior, method=method, units=units, level=level)


def posterior_from_draws(draws: Draws, prior: LogUniformPrior, *, method: str = "custom",
                         units: str | None = None, level: float = 0.9) -> Posterior:
    """The :class:`Posterior` of the driver's :class:`~noisefit.sampler.Draws` (no upper
    limits, no predictive: the path wrappers add them)."""
    level = check_level(level)
    names = tuple(draws.names)
    samples = samples_from_chains(draws.chains, names)
    return Posterior(samples=samples, chains=draws.chains, names=names, method=method,
                     diagnostics=draws.info, upper_limits={n: False for n in names},
                     units=units, lp=draws.lp, prior=prior, level=level)


def samples_from_chains(chains: np.ndarray, names: Sequence[str]) -> dict:
    """:attr:`Posterior.samples` of log10 `chains` (walkers, draws, d) in the order `names`:
    every one of NAMES (zeros where not sampled) and any extra name, in rate units."""
    flat = np.asarray(chains).reshape(-1, len(names))
    samples = {n: np.zeros(flat.shape[0]) for n in NAMES}
    for k, n in enumerate(names):
        samples[n] = 10.0 ** flat[:, k]
    return samples


def upper_limits_from_avar(samples: dict, names: Sequence[str], av, tau_range=None,
                           draws: int = 1000, *, prior: LogUniformPrior | None = None,
                           rule: str = "precision", extra_avar=None) -> dict[str, bool]:
    """Which sampled terms the AVAR curve `av` does not support (reported as ``(0, q)``).

    The rule is tied to the data's precision, not to a fixed share of the AVAR. With
    ``rel_sd(tau) = sqrt(2 / edf(tau))`` the relative standard error of the AVAR estimate
    (Greenhall's edf) and ``unit_c`` the exact unit curve of term c, the term's *detection
    level* is ``det_c = min_tau sqrt(avar_hat rel_sd / unit_c)``: the value at which it adds
    one standard error of the AVAR at its most sensitive tau (the taus of `tau_range`).

    ``rule="precision"`` (default): term c is an upper limit when the UPPER_LIMIT_QUANTILE
    = 5% quantile over the draws of its largest share-to-precision ratio
    ``z_c = max_tau (comp_c / model) / rel_sd`` is below 1: the lower end of its interval does
    not add one standard error of the AVAR estimate at any tau. With 360,000 samples a Q at 3%
    of AVAR(1) is some ten standard errors (rel_sd 0.3% at m = 1), a detection.

    ``rule="knee"``: an upper limit when the 5% quantile of the draws is at or below the
    prior's knee, ``prior.knee[c]`` when `prior` gives one, else the default prior's
    (:func:`noisefit.priors.default_prior` on the same taus, ``KNEE base_c``; with that knee
    nearly every term's 5% quantile lies below it, so the rule is kept for comparisons
    only). Measured with
    the former knee (0.1 det_c) it was weaker: an absent term whose curve happens to sit one
    or two standard errors high (with N free, the Q-N trade-off at m = 1-2) kept its lower
    tail above the knee, and its interval then excluded 0 (benchmarks/calibration_shares.py
    measures every rule).

    ``rule="share"``: the former fixed rule (at least 5% of the draws give the term less
    than UPPER_LIMIT_SHARE = 5% of the model AVAR at every tau), kept for comparisons.

    `samples`: name -> draws (rate units), all of NAMES; `names`: the sampled terms; `av`:
    the AllanVariance (one channel); `tau_range`: (tau_min, tau_max) s the fit used;
    `draws`: at most this many draws for the share computations; `extra_avar`: the AVAR
    (u^2) of the model's terms beyond eq. (14) at av's taus, (n_tau,) at a point value or
    (n_draws, n_tau) per draw, counted in the model AVAR of the shares (without it, a term
    such as a Gauss-Markov bump would leave its AVAR to the eq. (14) terms' shares).
    """
    if rule not in UPPER_LIMIT_RULES:
        raise ValueError(f"rule={rule!r}: use one of {UPPER_LIMIT_RULES}")
    names = [n for n in names if n in NAMES]
    tau = np.asarray(av.tau, dtype=float)
    avar = np.asarray(av.avar, dtype=float)
    edf = np.asarray(av.edf, dtype=float)
    other = None if extra_avar is None else np.atleast_2d(np.asarray(extra_avar, dtype=float))
    if tau_range is not None:
        keep = (tau >= tau_range[0] * (1 - 1e-9)) & (tau <= tau_range[1] * (1 + 1e-9))
        if keep.any():
            tau, avar, edf = tau[keep], avar[keep], edf[keep]
            other = None if other is None else other[:, keep]
    rel_sd = relative_sd(edf)
    units = unit_curves(tau, av.dt)
    out = {}
    if rule == "knee":  # the default prior's knee unless `prior` has one
        knees = {**default_prior(av.select(tau[0], tau[-1]), "".join(names)).knee,
                 **dict(getattr(prior, "knee", None) or {})}
        return {n: bool(np.quantile(np.asarray(samples[n], dtype=float), UPPER_LIMIT_QUANTILE)
                        <= knees[n]) for n in names}
    total = samples[NAMES[0]].shape[0]
    idx = np.linspace(0, total - 1, min(draws, total)).astype(int)
    comp = {n: np.asarray(samples[n], dtype=float)[idx, None] ** 2 * units[n][None, :]
            for n in NAMES}
    tot = sum(comp.values())
    if other is not None:
        tot = tot + (other if other.shape[0] == 1 else other[idx])
    if rule == "precision":
        return precision_upper_limits({n: comp[n] for n in names}, tot, rel_sd)
    for n in names:
        stat = np.max(comp[n] / tot, axis=1)
        out[n] = bool(np.quantile(stat, UPPER_LIMIT_QUANTILE) < UPPER_LIMIT_SHARE)
    return out


def relative_sd(edf) -> np.ndarray:
    """The relative standard error of an AVAR estimate, ``sqrt(2 / edf)`` (chi-square with
    `edf` degrees of freedom), with edf below 1, or not finite, taken as 1: the precision the
    upper-limit rules compare a term's share with."""
    edf = np.asarray(edf, dtype=float)
    return np.sqrt(2.0 / np.where(np.isfinite(edf) & (edf > 0), np.maximum(edf, 1.0), 1.0))


def precision_upper_limits(comp: dict, total: np.ndarray, rel_sd: np.ndarray) -> dict:
    """The precision rule of :func:`upper_limits_from_avar`, name -> bool: `comp` name ->
    (S, k) each term's contribution to k variance estimates at S draws, `total` (S, k) the
    model's, `rel_sd` (k,) each estimate's relative standard error. An upper limit where the
    UPPER_LIMIT_QUANTILE quantile over the draws of ``max_k share / rel_sd`` is below 1."""
    return {n: bool(np.quantile(np.max(c / total / rel_sd, axis=1), UPPER_LIMIT_QUANTILE) < 1.0)
            for n, c in comp.items()}


def _mark_assessability(post, rows: list[dict]) -> None:
    """Add ``assessable`` to the summary rows of the eq. (14) parameters and put the reason
    first in their note where the predictive check fails at the taus that inform them."""
    if post.predictive is None:
        return
    from noisefit.avar_model import assessability

    for row in rows:
        if row["parameter"] not in NAMES:
            continue
        ok, why, _ = assessability(post, row["parameter"])
        row["assessable"] = ok
        if not ok:
            row["note"] = "; ".join(s for s in (f"not assessable: {why}", row["note"]) if s)
