"""Hierarchical pooling of many units: datasheet claims about a population, not one recording.

The model
---------
For each pooled parameter p (N, B, K, ...) and unit i, ``x_i = log10(theta_i)`` is drawn from
the population ``Normal(mu, sigma)`` (mu, sigma in decades). Parameters are pooled one at a time:
unit i's evidence about ``x_i`` is its posterior draws of that parameter, and the other
parameters keep the unit's own prior (the unit posteriors are marginalised over them).

Fitting without re-running the units (importance reweighting)
-------------------------------------------------------------
Unit i's posterior draws ``x_is`` (s = 1..S) came from ``p(y_i | x) pi_i(x)``, with ``pi_i`` the
prior the unit was fitted with (``Posterior.prior``, a product over parameters, so its
marginal for p is exact). Then

    p(y_i | mu, sigma) / p(y_i) ~= (1/S) sum_s Normal(x_is | mu, sigma) / pi_i(x_is)

and the hyperposterior is ``p(mu, sigma | Y) ∝ h(mu, sigma) prod_i p(y_i | mu, sigma)``. It is
evaluated on a grid of (mu, log10 sigma) (a coarse pass over the whole range, then a fine pass
over the cells within e^-25 of the maximum) and sampled from it; no MCMC, nothing to tune, the
same answer for the same draws. Shrunken per-unit draws are the unit's draws reweighted by
``Normal(x | mu, sigma) / pi_i(x)``, mixed over the hyperposterior.

The per-unit ``ess`` (effective number of draws behind the estimate at the posterior mode,
``(sum w)^2 / sum w^2``) says when the reweighting is thin: below ~20 the population is much
narrower than that unit's posterior, and the unit needs more draws.

Terms no unit resolves
----------------------
Where a unit's posterior of a parameter is an upper limit (``Posterior.upper_limits``: its
lower tail reaches the prior's knee), its likelihood is flat below the bound, and it says
nothing about how low the population lies. One unit that resolves the term bounds the
population from below; where **no unit** does, the hyperposterior's lower side is set by how
far the units' draws happen to reach, not by the data. Such a parameter's population answers
are upper limits (``ParamFit.upper_limit``): ``summary()`` gives them as (0, upper bound),
and ``check()`` calls a lower-bound claim about it ("rrw:typ>=...") "undecided" whatever
the draws say, with the reason in its ``note``. An upper-bound claim keeps its verdict: the
upper side is the data's.

Hyperpriors (documented, and the calibration in benchmarks/README.md is for these)
---------------------------------------------------------------------------------
- ``mu``: uniform on the union of the units' prior ranges of that parameter (log10 of the
  bounds of ``Posterior.prior``): no value the units could report is favoured.
- ``sigma``: half-Cauchy with scale ``sigma_scale = 0.5`` decades (Gelman 2006, a weakly
  informative prior for a group-level spread: nearly flat below 0.5 decade, heavy tail above);
  the grid covers ``1e-3 .. 5`` decades.

Population quantities and claims
--------------------------------
The population median of a parameter is ``10^mu`` and its q-quantile ``10^(mu + z_q sigma)``;
in datasheet units they are multiplied by the quantity's factor
(:func:`noisefit.datasheet.datasheet_factor`, i.e. ``NoiseParams.to_datasheet``; the bias
instability is read as the ADEV floor 0.664 B unless ``bias_convention="coefficient"``).

Claims (``"arw:typ<=0.3 deg/sqrt(h)"``, ...) are read by :mod:`noisefit.population_claims`
and judged by :meth:`PopulationFit.check`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from scipy import special, stats

from noisefit.population_claims import (  # noqa: F401  (public names kept at their old path)
    CLAIM_OPS,
    PopulationClaim,
    claim_quantile,
    parse_population_claim,
)

__all__ = ["UnitDraws", "unit_draws", "from_fleet", "fit", "PopulationFit", "ParamFit",
           "PopulationClaim", "parse_population_claim", "SIGMA_SCALE"]

SIGMA_SCALE = 0.5  # half-Cauchy scale of sigma, decades
LOG_SIGMA_RANGE = (-3.0, math.log10(5.0))
_COARSE = (61, 41)
_FINE = (101, 61)
_LN10 = math.log(10.0)


class UnitDraws(NamedTuple):
    """One unit's posterior draws as the population fit reads them.

    log10 : (S, d) log10 parameters (rate units); logprior : (S, d) the unit prior's marginal
    log density of each parameter at the draws (density of log10 values); names : the d names;
    bounds : (d, 2) the prior's log10 bounds; units : the data's rate units; upper_limit : the
    names whose posterior is an upper limit (module docs, "Terms no unit resolves").
    """

    unit: str
    channel: str
    names: tuple
    log10: np.ndarray
    logprior: np.ndarray
    bounds: np.ndarray
    units: str
    upper_limit: tuple = ()


def unit_draws(post, unit: str = "", channel: str = "") -> UnitDraws:
    """UnitDraws from a :class:`noisefit.Posterior` (``chains`` and ``prior``)."""
    from noisefit.fleet import draws_of

    d = draws_of(post)
    names = tuple(str(n) for n in d["names"])
    ul = post.upper_limits or {}
    return UnitDraws(unit, channel, names, d["log10"], d["logprior"], np.log10(d["prior_bounds"]),
                     post.units or "", tuple(n for n in names if ul.get(n, False)))


def from_fleet(result, method: str = "avar") -> list[UnitDraws]:
    """UnitDraws of every successful task of `method` in a FleetResult (or a store folder)."""
    from noisefit import fleet

    if not isinstance(result, fleet.FleetResult):
        result = fleet.load_store(result)
    t = result.table
    t = t[(t["status"] == "ok") & (t["method"] == method)]
    out = []
    for _, r in t.iterrows():
        d = result.draws(r["key"])
        names = tuple(str(n) for n in d["names"])
        out.append(UnitDraws(str(r["unit"]), str(r["channel"]), names, d["log10"], d["logprior"],
                             np.log10(d["prior_bounds"]), str(d["units"]) or str(r.get("units", "")),
                             tuple(n for n in names if bool(r.get(f"{n}_upper_limit", False)))))
    return out


# ---------------------------------------------------------------------------- one parameter

def _log_hyperprior_sigma(ls: np.ndarray, scale: float) -> np.ndarray:
    """log density of log10(sigma) for sigma ~ half-Cauchy(scale) (Jacobian sigma ln10)."""
    s = 10.0 ** ls
    return np.log(2 / (math.pi * scale)) - np.log1p((s / scale) ** 2) + np.log(s * _LN10)


def _pad(x: list[np.ndarray], lq: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Units' draws as (U, S_max) arrays; padding has log weight -inf; and log S per unit."""
    S = max(v.size for v in x)
    X = np.zeros((len(x), S))
    L = np.full((len(x), S), -np.inf)
    for i, (xi, lqi) in enumerate(zip(x, lq)):
        X[i, :xi.size] = xi
        L[i, :xi.size] = -lqi
    return X, L, np.log([v.size for v in x])


@functools.lru_cache(maxsize=1)
def _loglik_kernel():
    import jax
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    @jax.jit
    def kernel(X, L, logS, mu, ls):
        def one_sigma(l):
            s = 10.0 ** l
            a = -0.5 * ((X[:, None, :] - mu[None, :, None]) / s) ** 2 + L[:, None, :]  # (U, G1, S)
            return logsumexp(a, axis=-1) - jnp.log(s) - 0.5 * jnp.log(2 * jnp.pi) - logS[:, None]
        return jnp.moveaxis(jax.lax.map(one_sigma, ls), 0, -1)  # (U, G1, G2)
    return kernel


def _unit_loglik(x: list[np.ndarray], lq: list[np.ndarray], mu: np.ndarray, ls: np.ndarray) -> np.ndarray:
    """(n_units, len(mu), len(ls)) log of (1/S) sum_s N(x_s | mu, sigma) / pi(x_s) (float64 JAX,
    one compilation per grid and draw-array shape)."""
    import noisefit  # noqa: F401  (float64 mode)

    X, L, logS = _pad(x, lq)
    return np.asarray(_loglik_kernel()(X, L, logS, np.asarray(mu, float), np.asarray(ls, float)))


@dataclasses.dataclass
class ParamFit:
    """Hyperposterior of one parameter's population (log10 values, rate units).

    mu, log_sigma : the fine grid (decades); logpost : (len(mu), len(log_sigma)) normalised log
    cell masses; mu_draws, sigma_draws : draws from it; unit_loglik : (units, grid) the
    reweighted unit evidences; ess : per unit, effective draws at the posterior mode;
    n_upper_limit : how many of the units give only an upper limit of this parameter.
    """

    name: str
    mu: np.ndarray
    log_sigma: np.ndarray
    logpost: np.ndarray
    mu_draws: np.ndarray
    sigma_draws: np.ndarray
    unit_loglik: np.ndarray
    ess: np.ndarray
    x: list
    lq: list
    n_upper_limit: int = 0

    @property
    def upper_limit(self) -> bool:
        """True where no unit resolves the parameter: the population answers are upper limits
        (module docs, "Terms no unit resolves")."""
        return self.n_upper_limit == len(self.x)

    def quantile_draws(self, q: float) -> np.ndarray:
        """Draws of the population's q-quantile of log10(theta)."""
        return self.mu_draws + stats.norm.ppf(q) * self.sigma_draws

    def _cells(self, mass: float = 1 - 1e-6, max_cells: int = 400):
        w = np.exp(self.logpost.ravel())
        order = np.argsort(w)[::-1]
        k = int(min(np.searchsorted(np.cumsum(w[order]), mass) + 1, max_cells, w.size))
        idx = order[:k]
        return idx, w[idx] / w[idx].sum()

    def unit_weights(self) -> tuple[np.ndarray, list[np.ndarray]]:
        """Per selected grid cell, per unit, the normalised weights of its draws:
        returns (cell probabilities (C,), [ (C, S_i) weights per unit ])."""
        idx, pc = self._cells()
        im, js = np.unravel_index(idx, self.logpost.shape)
        mu, sig = self.mu[im], 10.0 ** self.log_sigma[js]
        ws = []
        for xi, lqi in zip(self.x, self.lq):
            a = -0.5 * ((xi[None, :] - mu[:, None]) / sig[:, None]) ** 2 - np.log(sig)[:, None] - lqi[None, :]
            a -= special.logsumexp(a, axis=1, keepdims=True)
            ws.append(np.exp(a))
        return pc, ws


def _grid_eval(x, lq, mu, ls, mu_range, scale):
    ll = _unit_loglik(x, lq, mu, ls)
    inside = (mu >= mu_range[0]) & (mu <= mu_range[1])
    lp = ll.sum(axis=0) + _log_hyperprior_sigma(ls, scale)[None, :]
    lp = np.where(inside[:, None], lp, -np.inf)
    return ll, lp


def fit_param(name: str, x: Sequence[np.ndarray], lq: Sequence[np.ndarray], mu_range, *,
              sigma_scale: float = SIGMA_SCALE, n_draws: int = 4000, seed=0,
              coarse=_COARSE, fine=_FINE, n_upper_limit: int = 0) -> ParamFit:
    """Hyperposterior of (mu, sigma) for one parameter from the units' draws `x` (log10) and
    their prior log densities `lq` (see the module docs); `n_upper_limit` of the units give
    only an upper limit of it."""
    rng = np.random.default_rng(seed)
    x = [np.asarray(v, dtype=float) for v in x]
    lq = [np.asarray(v, dtype=float) for v in lq]
    lo = max(mu_range[0], min(np.quantile(v, 0.001) for v in x) - 0.5)
    hi = min(mu_range[1], max(np.quantile(v, 0.999) for v in x) + 0.5)
    mu = np.linspace(lo, hi, coarse[0])
    ls = np.linspace(*LOG_SIGMA_RANGE, coarse[1])
    _, lp = _grid_eval(x, lq, mu, ls, mu_range, sigma_scale)
    keep = lp > lp.max() - 25
    im, js = np.nonzero(keep)
    dmu, dls = mu[1] - mu[0], ls[1] - ls[0]
    mu = np.linspace(max(lo, mu[im.min()] - dmu), min(hi, mu[im.max()] + dmu), fine[0])
    ls = np.linspace(max(LOG_SIGMA_RANGE[0], ls[js.min()] - dls),
                     min(LOG_SIGMA_RANGE[1], ls[js.max()] + dls), fine[1])
    ll, lp = _grid_eval(x, lq, mu, ls, mu_range, sigma_scale)
    lp = lp - special.logsumexp(lp)
    # draws: a cell by its mass, then uniform within the cell
    w = np.exp(lp.ravel())
    cell = rng.choice(w.size, size=n_draws, p=w / w.sum())
    i, j = np.unravel_index(cell, lp.shape)
    hm, hs = (mu[1] - mu[0]) / 2, (ls[1] - ls[0]) / 2
    mu_d = mu[i] + rng.uniform(-hm, hm, n_draws)
    sig_d = 10.0 ** (ls[j] + rng.uniform(-hs, hs, n_draws))
    # ESS of each unit's reweighting at the mode
    im, jm = np.unravel_index(np.argmax(lp), lp.shape)
    ess = []
    for xi, lqi in zip(x, lq):
        a = -0.5 * ((xi - mu[im]) / 10.0 ** ls[jm]) ** 2 - lqi
        wi = np.exp(a - a.max())
        ess.append(wi.sum() ** 2 / np.sum(wi ** 2))
    return ParamFit(name, mu, ls, lp, mu_d, sig_d, ll, np.array(ess), x, lq, int(n_upper_limit))


# --------------------------------------------------------------------------------------------
# The fit over several parameters
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class PopulationFit:
    """Population of a group of units (one channel across units, or the axes of one unit, ...).

    params : name -> :class:`ParamFit`; units : the UnitDraws pooled; rate_units : their rate
    units; quantiles : the population quantiles reported; max_quantile : what "max" means.
    """

    params: dict
    units: list
    rate_units: str
    quantiles: tuple
    max_quantile: float
    interval: float
    bias_convention: str
    seed: int = 0

    def _datasheet(self, name: str):
        """(datasheet quantity, factor, unit) of parameter `name` for these rate units, from
        ``NoiseParams.to_datasheet`` (datasheet value = factor * parameter)."""
        from noisefit.params import NoiseParams

        sheet = NoiseParams(**{name: 1.0}).to_datasheet(self.rate_units,
                                                         bias_convention=self.bias_convention)
        quantity, (factor, unit) = next((q, v) for q, v in sheet.items()
                                        if v[0] and q != "noise_density")
        return quantity, float(factor), unit

    def summary(self):
        """One row per parameter and statistic (median, each quantile, sigma): the posterior
        median and `interval` credible bounds, in rate units and datasheet units;
        ``units_upper_limit`` counts the units that give only an upper limit of the parameter,
        and where that is all of them (``upper_limit``) the quantiles are given as (0, upper
        bound) (module docs, "Terms no unit resolves")."""
        import pandas as pd

        a = (1 - self.interval) / 2
        rows = []
        for name, pf in self.params.items():
            quantity, factor, dunit = self._datasheet(name)
            for q in self.quantiles:
                v = 10.0 ** pf.quantile_draws(q)
                lo, med, hi = np.quantile(v, [a, 0.5, 1 - a])
                if pf.upper_limit:
                    lo, hi = 0.0, float(np.quantile(v, self.interval))
                stat = "median (typ)" if q == 0.5 else f"q{100 * q:g}"
                rows.append(dict(param=name, statistic=stat, value=med, lo=lo, hi=hi,
                                 quantity=quantity, datasheet=med * factor, datasheet_lo=lo * factor,
                                 datasheet_hi=hi * factor, datasheet_unit=dunit, n_units=len(self.units),
                                 units_upper_limit=pf.n_upper_limit, upper_limit=pf.upper_limit))
            lo, med, hi = np.quantile(pf.sigma_draws, [a, 0.5, 1 - a])
            rows.append(dict(param=name, statistic="sigma (decades)", value=med, lo=lo, hi=hi,
                             quantity=quantity, datasheet=np.nan, datasheet_lo=np.nan,
                             datasheet_hi=np.nan, datasheet_unit="", n_units=len(self.units),
                             units_upper_limit=pf.n_upper_limit, upper_limit=pf.upper_limit,
                             min_ess=float(pf.ess.min())))
        return pd.DataFrame(rows)

    def shrunken(self):
        """Per unit and parameter: the unpooled and the pooled (shrunken) median and `interval`
        bounds, in rate units."""
        import pandas as pd

        a = (1 - self.interval) / 2
        rows = []
        for name, pf in self.params.items():
            pc, ws = pf.unit_weights()
            for u, xi, w, e in zip(self.units, pf.x, ws, pf.ess):
                wm = pc @ w
                o = np.argsort(xi)
                cdf = np.cumsum(wm[o])
                lo, med, hi = (10.0 ** xi[o][np.searchsorted(cdf, c * cdf[-1])] for c in (a, 0.5, 1 - a))
                rlo, rmed, rhi = 10.0 ** np.quantile(xi, [a, 0.5, 1 - a])
                rows.append(dict(unit=u.unit, channel=u.channel, param=name, median=rmed, lo=rlo, hi=rhi,
                                 pooled_median=med, pooled_lo=lo, pooled_hi=hi, ess=e))
        return pd.DataFrame(rows)

    def check(self, claims, *, level: float = 0.95):
        """Verdicts of population claims (strings or :class:`PopulationClaim`); one row each."""
        import pandas as pd

        from noisefit.datasheet import datasheet_factor, parse_claim

        if isinstance(claims, (str, PopulationClaim)):
            claims = [claims]
        if not 0.5 < level < 1:
            raise ValueError(f"level={level!r} must be in (0.5, 1), e.g. 0.95")
        rng = np.random.default_rng(self.seed)
        a = (1 - self.interval) / 2
        rows = []
        for raw in claims:
            pc_ = parse_population_claim(raw)
            c = parse_claim(pc_.quantity, pc_.text, self.rate_units)
            name, factor = datasheet_factor(c.quantity, self.rate_units, c.unit,
                                            bias_convention=self.bias_convention)
            if name not in self.params:
                raise ValueError(f"claim {raw!r} is about {name}, which was not pooled "
                                 f"(pooled: {', '.join(self.params)})")
            pf = self.params[name]
            holds = CLAIM_OPS[c.op]
            bound = math.log10(c.value / factor) if c.value > 0 else -np.inf  # log10 in rate units
            upper = c.op in ("<=", "<")
            z = (bound - pf.mu_draws) / pf.sigma_draws
            p_new = float(np.mean(stats.norm.cdf(z) if upper else stats.norm.sf(z)))
            # per unit probability of meeting the bound, per hyperposterior cell
            cellp, ws = pf.unit_weights()
            meets = np.stack([w @ holds(xi, bound).astype(float)  # (C, U)
                              for xi, w in zip(pf.x, ws)], axis=1)
            cells = rng.choice(cellp.size, size=2000, p=cellp)
            frac = (rng.uniform(size=(cells.size, meets.shape[1])) < meets[cells]).mean(axis=1)
            q = claim_quantile(pc_.stat, self.max_quantile)
            row = dict(claim=str(pc_), quantity=c.quantity, statistic=pc_.stat, quantile=q, unit=c.unit,
                       estimate=np.nan, lo=np.nan, hi=np.nan)
            if q is not None:
                v = 10.0 ** pf.quantile_draws(q) * factor
                p = float(np.mean(holds(v, c.value)))
                row.update(estimate=float(np.median(v)), lo=float(np.quantile(v, a)),
                           hi=float(np.quantile(v, 1 - a)))
            elif pc_.stat == "all":
                p = float(cellp @ np.prod(meets, axis=1))
            else:  # new
                p = p_new
            verdict = "consistent" if p >= level else "inconsistent" if p <= 1 - level else "undecided"
            note = ""
            if pf.upper_limit:
                note = f"no unit resolves {name}: the population is an upper limit"
                if not upper:  # a lower bound is about the side the data do not see
                    verdict = "undecided"
            row.update(p_holds=p, verdict=verdict, note=note, level=level, p_new_unit=p_new,
                       fraction_units=float(frac.mean()), fraction_lo=float(np.quantile(frac, a)),
                       fraction_hi=float(np.quantile(frac, 1 - a)), n_units=len(self.units))
            rows.append(row)
        return pd.DataFrame(rows)


def _group_key(u: UnitDraws, group_by) -> str:
    if group_by is None:
        return "all"
    if callable(group_by):
        return str(group_by(u))
    if group_by in ("channel", "unit"):
        return getattr(u, group_by)
    raise ValueError(f"group_by={group_by!r}: None, 'channel', 'unit' or a function of a UnitDraws")


def fit(units, *, params: str | Sequence[str] | None = None, group_by: str | Callable | None = None,
        quantiles: Sequence[float] = (0.5, 0.95, 0.99), max_quantile: float = 0.95,
        interval: float = 0.9, sigma_scale: float = SIGMA_SCALE, max_draws: int = 400,
        bias_convention: str = "adev_floor", method: str = "avar", seed=0):
    """Fit the population model (module docs) to many units' posteriors.

    Args:
        units: a FleetResult, a store folder, a list of Posterior, or a list of UnitDraws.
        params: the parameters to pool (letters, e.g. "NBK"); None: every one sampled in all units.
        group_by: None (pool all the units given: e.g. the three gyro axes of one IMU, or a lot),
            "channel" (one population per axis across units), "unit" (the axes of each unit),
            or a function UnitDraws -> group name. With a group_by, a dict group -> PopulationFit.
        quantiles: population quantiles reported by ``summary()``; max_quantile: the quantile
            a "max" claim is about (default 0.95).
        interval: credible level of the reported intervals.
        sigma_scale: half-Cauchy scale of sigma, decades.
        max_draws: each unit's draws are thinned to at most this many (evenly, in chain order).
        method: which method's tasks of a FleetResult to pool.

    Returns:
        :class:`PopulationFit` (or a dict of them, see `group_by`).
    """
    from noisefit.params import parse_components

    if hasattr(units, "table") or isinstance(units, (str,)) or hasattr(units, "__fspath__"):
        units = from_fleet(units, method=method)
    units = [u if isinstance(u, UnitDraws) else unit_draws(u, unit=f"unit{i}") for i, u in enumerate(units)]
    if not units:
        raise ValueError("no units to pool (every task failed, or none of this method)")
    if group_by is not None:
        groups: dict[str, list] = {}
        for u in units:
            groups.setdefault(_group_key(u, group_by), []).append(u)
        return {g: fit(us, params=params, quantiles=quantiles, max_quantile=max_quantile,
                       interval=interval, sigma_scale=sigma_scale, max_draws=max_draws,
                       bias_convention=bias_convention, seed=seed) for g, us in groups.items()}
    rate_units = {u.units for u in units}
    if len(rate_units) != 1:
        raise ValueError(f"units with different rate units {sorted(rate_units)} in one group: "
                         "group them apart (group_by='channel')")
    common = [n for n in units[0].names if all(n in u.names for u in units)]
    names = common if params is None else list(parse_components(params))
    missing = [n for n in names if n not in common]
    if missing:
        raise ValueError(f"{missing} not sampled in every unit (common: {common})")
    if not 0 < max_quantile < 1:
        raise ValueError(f"max_quantile={max_quantile!r}: a quantile in (0, 1), e.g. 0.95")
    fits = {}
    for k, name in enumerate(names):
        xs, lqs, lo, hi = [], [], np.inf, -np.inf
        n_ul = sum(name in u.upper_limit for u in units)
        for u in units:
            j = u.names.index(name)
            S = u.log10.shape[0]
            take = np.linspace(0, S - 1, min(S, int(max_draws))).round().astype(int)
            xs.append(u.log10[take, j])
            lqs.append(u.logprior[take, j])
            lo, hi = min(lo, u.bounds[j, 0]), max(hi, u.bounds[j, 1])
        fits[name] = fit_param(name, xs, lqs, (lo, hi), sigma_scale=sigma_scale,
                               seed=np.random.SeedSequence([int(seed), k]).generate_state(1)[0],
                               n_upper_limit=n_ul)
    return PopulationFit(fits, units, rate_units.pop(), tuple(quantiles), float(max_quantile),
                         float(interval), bias_convention, int(seed))
