"""noisefit.population against the exact hierarchical answer on a conjugate case.

Unit i has a Gaussian likelihood of x_i = log10(theta_i): y_i ~ N(x_i, s_i), and a Gaussian
unit prior N(0, 2) on x_i (not flat, so the division by the unit prior is tested). Its posterior
draws are exact normal draws. With x_i ~ N(mu, sigma) the marginal likelihood of (mu, sigma) is
prod_i N(y_i | mu, sqrt(sigma^2 + s_i^2)) in closed form; with the module's hyperpriors (mu flat
on the prior range, sigma half-Cauchy(0.5)) the exact hyperposterior is a 2-D integral done on
a fine grid (801 x 601). Tolerances: 4 Monte Carlo standard errors of the fit's 4,000
hyperposterior draws plus the importance-reweighting error, estimated from 3 independent sets
of unit draws.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from noisefit import population as pop

PRIOR_SD = 2.0
BOUNDS = np.array([[-8.0, 4.0]])


def _units(y, s, S, rng):
    out = []
    for i, (yi, si) in enumerate(zip(y, s)):
        # posterior of x under prior N(0, PRIOR_SD) and likelihood N(yi | x, si)
        v = 1 / (1 / si**2 + 1 / PRIOR_SD**2)
        m = v * yi / si**2
        d = m + math.sqrt(v) * rng.standard_normal(S)
        lq = stats.norm.logpdf(d, 0, PRIOR_SD)
        out.append(pop.UnitDraws(f"u{i}", "gx", ("N",), d[:, None], lq[:, None], BOUNDS, "deg/s"))
    return out


def _exact(y, s):
    mu = np.linspace(-6, 2, 801)
    ls = np.linspace(-3, math.log10(5), 601)
    sig = 10**ls
    # the unit's evidence about x is its likelihood, N(y | x, s): the unit prior cancels
    lp = np.sum(stats.norm.logpdf(y[:, None, None], mu[None, :, None],
                                  np.sqrt(sig[None, None, :]**2 + s[:, None, None]**2)), axis=0)
    lp = lp + pop._log_hyperprior_sigma(ls, pop.SIGMA_SCALE)[None, :]
    w = np.exp(lp - lp.max())
    return mu, sig, w / w.sum()


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(3)
    J = 10
    s = rng.uniform(0.1, 0.4, J)
    x = -2.0 + 0.3 * rng.standard_normal(J)
    y = x + s * rng.standard_normal(J)
    fits = [pop.fit(_units(y, s, 2000, np.random.default_rng(100 + r)), max_draws=2000, seed=r)
            for r in range(3)]
    return y, s, _exact(y, s), fits


def _check(values, exact, sd_exact, n_draws=4000):
    values = np.asarray(values)
    se = math.sqrt(sd_exact**2 / n_draws / len(values) + values.var(ddof=1) / len(values))
    assert abs(values.mean() - exact) < 4 * se + 2e-3, (values, exact, se)


def test_hyperposterior_equals_exact_conjugate_answer(case):
    y, s, (mu, sig, w), fits = case
    wm, ws = w.sum(1), w.sum(0)
    e_mu = wm @ mu
    sd_mu = math.sqrt(wm @ (mu - e_mu) ** 2)
    _check([f.params["N"].mu_draws.mean() for f in fits], e_mu, sd_mu)
    _check([f.params["N"].mu_draws.std() for f in fits], sd_mu, sd_mu / math.sqrt(2))
    e_ls = ws @ np.log10(sig)
    sd_ls = math.sqrt(ws @ (np.log10(sig) - e_ls) ** 2)
    _check([np.log10(f.params["N"].sigma_draws).mean() for f in fits], e_ls, sd_ls)
    q95 = mu[:, None] + stats.norm.ppf(0.95) * sig[None, :]
    e_q = float(np.sum(w * q95))
    sd_q = math.sqrt(np.sum(w * (q95 - e_q) ** 2))
    _check([f.params["N"].quantile_draws(0.95).mean() for f in fits], e_q, sd_q)


def test_new_unit_probability_and_shrinkage(case):
    y, s, (mu, sig, w), fits = case
    # claim on the parameter itself: arw = 60 N for deg/s, so N <= 10^-1.9 is arw <= 60 * 10^-1.9
    bound = -1.9
    p_exact = float(np.sum(w * stats.norm.cdf((bound - mu[:, None]) / sig[None, :])))
    rows = [f.check(f"arw:new<={60 * 10**bound} deg/sqrt(h)").iloc[0] for f in fits]
    got = np.array([r["p_holds"] for r in rows])
    assert abs(got.mean() - p_exact) < 0.02, (got, p_exact)
    # shrunken unit posteriors: exact mixture over the hyperposterior of normal conditionals
    sh = fits[0].shrunken()
    keep = w > 1e-10 * w.max()
    im, js = np.nonzero(keep)
    wk = w[keep] / w[keep].sum()
    for i, row in sh.iloc[:3].iterrows():
        v = 1 / (1 / s[i]**2 + 1 / sig[js]**2)
        m = v * (y[i] / s[i]**2 + mu[im] / sig[js]**2)
        grid = np.linspace(m.min() - 0.5, m.max() + 0.5, 1001)
        cdf = np.array([wk @ stats.norm.cdf((g - m) / np.sqrt(v)) for g in grid[::10]])
        med = np.interp(0.5, cdf, grid[::10])
        assert abs(math.log10(row["pooled_median"]) - med) < 0.02, (i, row["pooled_median"], 10**med)
        assert row["pooled_hi"] / row["pooled_lo"] < row["hi"] / row["lo"]  # pooling narrows


def test_claims_verdicts_and_groups():
    rng = np.random.default_rng(0)
    J = 12
    s = np.full(J, 0.05)
    y = math.log10(0.3 / 60) + 0.05 * rng.standard_normal(J)  # arw about 0.3 deg/sqrt(h)
    units = _units(y, s, 1000, rng) + [u._replace(channel="gy") for u in _units(y + 0.5, s, 1000, rng)]
    fits = pop.fit(units, group_by="channel")
    assert set(fits) == {"gx", "gy"}
    c = fits["gx"].check(["arw:typ<=0.5 deg/sqrt(h)", "arw:typ<=0.2 deg/sqrt(h)",
                          "arw:max<=1 deg/sqrt(h)", "arw:all<=1 deg/sqrt(h)", "arw:q99<=0.32"],
                         level=0.95).set_index("claim")
    assert list(c["verdict"][:4]) == ["consistent", "inconsistent", "consistent", "consistent"]
    assert c["quantile"].iloc[2] == 0.95 and c["quantile"].iloc[4] == 0.99
    assert c["fraction_units"].iloc[0] > 0.95
    summ = fits["gx"].summary()
    med = summ[summ["statistic"] == "median (typ)"].iloc[0]
    assert med["quantity"] == "arw" and med["datasheet_unit"] == "deg/sqrt(h)"
    assert med["datasheet_lo"] < 0.3 * 1.1 and med["datasheet_hi"] > 0.3 / 1.1
    with pytest.raises(ValueError, match="quantity:stat"):
        pop.parse_population_claim("arw<=0.3")
    with pytest.raises(ValueError, match="not pooled"):
        fits["gx"].check("bias_instability:typ<=5 deg/h")
    with pytest.raises(ValueError, match="different rate units"):
        pop.fit([units[0], units[1]._replace(units="g")])


def test_a_term_no_unit_resolves_is_an_upper_limit_of_the_population(case):
    # Units flagged as upper limits (their likelihood flat below a bound, as a posterior's
    # upper_limits says): with every unit flagged the population's lower side is not the data's,
    # so its quantiles are (0, the 90% quantile) and a lower-bound claim cannot be decided;
    # one resolved unit makes it a two-sided answer again (module docs).
    y, s, _, _ = case
    units = _units(y, s, 400, np.random.default_rng(5))
    flagged = [u._replace(upper_limit=("N",)) for u in units]
    f_all = pop.fit(flagged, seed=0)
    f_one = pop.fit([units[0]] + flagged[1:], seed=0)
    assert f_all.params["N"].upper_limit and not f_one.params["N"].upper_limit
    assert f_one.params["N"].n_upper_limit == len(units) - 1
    s_all, s_one = f_all.summary(), f_one.summary()
    med_all = s_all[s_all["statistic"] == "median (typ)"].iloc[0]
    med_one = s_one[s_one["statistic"] == "median (typ)"].iloc[0]
    q90 = np.quantile(10.0 ** f_all.params["N"].quantile_draws(0.5), 0.9)
    assert med_all["lo"] == 0.0 and med_all["hi"] == pytest.approx(q90, rel=1e-12)
    assert med_one["lo"] > 0 and not med_one["upper_limit"]
    # far below every draw a ">=" claim would be "consistent"; with no unit resolving N it is not
    low = 10.0 ** (y.min() - 3) * 60  # deg/sqrt(h) per deg/s/sqrt(s) unit of N
    claims = [f"arw:typ>={low:.3g} deg/sqrt(h)", f"arw:typ<={low:.3g} deg/sqrt(h)"]
    c_all, c_one = f_all.check(claims), f_one.check(claims)
    assert list(c_one["verdict"]) == ["consistent", "inconsistent"]
    assert list(c_all["verdict"]) == ["undecided", "inconsistent"]
    assert "no unit resolves N" in c_all["note"].iloc[0] and c_one["note"].iloc[0] == ""
