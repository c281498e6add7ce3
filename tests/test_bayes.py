"""Priors, the emcee driver, Posterior and avar_posterior (priors, sampler, posterior,
avar_posterior).

Oracles: the simulation truth (fixed seeds), the scaling of the AVAR information with the
record length (x4 samples -> x2 narrower interval for N), a white-noise line fitted by
weighted least squares on a real recording, arviz's own netCDF writer/reader.
"""

import warnings

import numpy as np
import pandas as pd
import pytest

import noisefit as nf
from noisefit import posterior as nfpost
from noisefit import priors as nfpriors
from noisefit.avar_path import default_tau_range
from noisefit.params import NAMES
from noisefit.sampler import ConvergenceWarning

DT = 0.01
TAUS = DT * 2.0 ** np.arange(15)  # one octave grid for the N-only posteriors: one jit compile


@pytest.fixture(scope="module")
def white_posteriors():
    """N-only posteriors of white noise of n and 4n samples (same N)."""
    out = {}
    for n in (2**16, 2**18):
        y = nf.simulate(nf.NoiseParams(N=0.01), n, DT, seed=7)
        out[n] = nf.avar_posterior(nf.allan_variance(y, DT, taus=TAUS, units="deg/s"),
                                   components="N", seed=1)
    return out


@pytest.fixture(scope="module")
def multi_posterior():
    # Q 12% of the AVAR at m = 1, B and K crossing over at ~10-100 s. One fixed dataset:
    # each 90% interval misses its truth with probability 0.1 (so a seed fails the test
    # below with probability 1 - 0.9^4 = 0.34); posterior PITs over 12 seeds were
    # uniform-looking (N: 0.14 ... 0.95), this seed's are Q .53 N .78 B .47 K .62.
    truth = nf.NoiseParams(Q=2e-4, N=0.01, B=2e-3, K=2e-4)
    y = nf.simulate(truth, 2**18, DT, seed=101)
    av = nf.allan_variance(y, DT, units="deg/s")
    return truth, nf.avar_posterior(av, components="QNBK", seed=3)


def test_single_component_posterior_covers_truth(white_posteriors):
    post = white_posteriors[2**18]
    lo, hi = post.interval(0.9)["N"]
    assert lo < 0.01 < hi
    assert post.diagnostics.converged
    assert set(post.samples) >= set(NAMES)
    assert np.all(post.samples["K"] == 0.0)          # fixed component
    assert post.median().K == 0.0


def test_interval_narrows_with_record_length(white_posteriors):
    # Width of the 90% interval of N scales as 1/sqrt(n): ratio 2 for 4x the samples. The
    # tolerance: each width is estimated from the draws with relative sd ~2.4% (sd of a 5%
    # quantile with ESS ~1500 is 0.055 sigma, width 3.29 sigma), the ratio's ~3.4%, the
    # chi-square spread of N_hat (which scales the width) <0.5% here: 4 sd -> [1.72, 2.28].
    w = {n: np.subtract(*post.interval(0.9)["N"][::-1]) for n, post in white_posteriors.items()}
    ratio = w[2**16] / w[2**18]
    assert abs(ratio - 2.0) < 0.28, ratio


def test_multi_component_posterior_covers_truth(multi_posterior):
    truth, post = multi_posterior
    iv = post.interval(0.9)
    for name in "QNBK":
        lo, hi = iv[name]
        assert lo <= getattr(truth, name) <= hi, (name, lo, hi, getattr(truth, name))
    assert iv["R"] is None
    # the posterior median also lies in its interval, with N pinned to ~1%
    assert abs(post.median().N / truth.N - 1) < 0.02
    # compare() reads the shared result interface: the 90% intervals and their level
    row = nf.compare(post, truth=truth).loc[("N", post.method)]
    assert row["level"] == 0.9 and (row["lo"], row["hi"]) == pytest.approx(iv["N"])


def test_to_arviz_round_trips(multi_posterior, tmp_path):
    import arviz as az

    _, post = multi_posterior
    idata = post.to_arviz()
    np.testing.assert_array_equal(idata.posterior["log10_N"].values, post.chains[:, :, 1])
    np.testing.assert_allclose(idata.posterior["N"].values.ravel(), post.samples["N"])
    assert idata.posterior.sizes["chain"] == post.chains.shape[0]
    np.testing.assert_array_equal(idata.observed_data["avar"].values, post.av.avar)
    np.testing.assert_array_equal(idata.observed_data["tau"].values, post.av.tau)
    assert idata.sample_stats["lp"].shape == post.chains.shape[:2]
    path = tmp_path / "post.nc"
    idata.to_netcdf(str(path))  # arviz's own writer (h5netcdf comes with arviz)
    back = az.from_netcdf(str(path))
    np.testing.assert_array_equal(back.posterior["N"].values, idata.posterior["N"].values)
    np.testing.assert_array_equal(back.observed_data["avar"].values, post.av.avar)


def test_summary_has_units_datasheet_and_predictive_rows(multi_posterior):
    _, post = multi_posterior
    df = post.summary()
    assert list(df.index[:4]) == ["Q", "N", "B", "K"]
    assert df.loc["N", "datasheet"] == "arw"
    assert df.loc["N", "ds_median"] == pytest.approx(60 * df.loc["N", "median"])
    assert "predictive_check" in df.index
    assert {"ess_bulk", "r_hat", "upper_limit"} <= set(df.columns)
    chk = post.predictive_check()
    assert list(chk.columns[:3]) == ["tau", "avar", "lo"]
    assert not chk["misfit"].any()            # simulated from the model: nothing to flag
    band = post.predictive_avar(levels=(0.05, 0.5, 0.95))
    assert band.model.shape == band.replicated.shape == (3, post.av.tau.size)
    assert np.all(band.replicated[0] <= band.replicated[2])
    assert "Posterior (avar" in str(post)


def test_short_chain_warns_with_the_numbers():
    y = nf.simulate(nf.NoiseParams(N=0.01), 2**16, DT, seed=4)
    with pytest.warns(ConvergenceWarning, match=r"autocorrelation times .*tau = N"):
        post = nf.avar_posterior(nf.allan_variance(y, DT, taus=TAUS), components="N", steps=20)
    assert not post.diagnostics.converged
    assert post.diagnostics.n_steps == 20


def test_driver_on_a_known_gaussian():
    # sample_posterior alone (the Kalman path uses it): a Gaussian in log10 space with
    # known mean and sd; the posterior mean within 5 MC standard errors (ESS from the
    # autocorrelation time) and the sd within 10%.
    prior = nfpriors.LogUniformPrior({"N": (1e-4, 1.0), "K": (1e-7, 1e-1)})
    mu, sd = np.array([-2.0, -4.0]), np.array([0.01, 0.2])
    post = nfpost.sample_posterior(lambda x: -0.5 * np.sum(((x - mu) / sd) ** 2, axis=1),
                                  ("N", "K"), prior, mu + 0.05, seed=2, method="test")
    flat = post.chains.reshape(-1, 2)
    ess = min(post.diagnostics.ess.values())
    assert np.all(np.abs(flat.mean(0) - mu) < 5 * sd / np.sqrt(ess))
    np.testing.assert_allclose(flat.std(0), sd, rtol=0.1)
    assert post.method == "test" and post.diagnostics.converged


def test_driver_keeps_a_skewed_target():
    # x = log10 g with g ~ Gamma(2), four independent coordinates: mean psi(2) / ln 10 and
    # variance psi'(2) / ln(10)^2 in closed form (scipy.special). emcee 3.1.6's DESnookerMove
    # gave a variance 12% low in the 80/20 mix the driver uses (38% low alone); the
    # tolerance is 4 standard errors of the sample variance, Var(s^2) = sigma^4 (2 + excess
    # kurtosis) / ESS with the excess kurtosis psi'''(2) / psi'(2)^2 of log-gamma, and of
    # the mean, with the ESS from the autocorrelation time.
    import scipy.special as sp

    names = ("N", "B", "K", "R")
    prior = nfpriors.LogUniformPrior({n: (1e-4, 1e3) for n in names})
    g = lambda x: 10.0 ** x  # noqa: E731
    post = nfpost.sample_posterior(lambda x: np.sum(2 * np.log(g(x)) - g(x), axis=1), names,
                                  prior, np.zeros(4), steps=12000, seed=5, method="test")
    flat = post.chains.reshape(-1, 4)
    ln10 = np.log(10.0)
    mean, var = sp.digamma(2) / ln10, sp.polygamma(1, 2) / ln10**2
    excess = sp.polygamma(3, 2) / sp.polygamma(1, 2) ** 2
    ess = np.array([post.diagnostics.ess[n] for n in names])
    assert np.all(np.abs(flat.mean(0) - mean) < 4 * np.sqrt(var / ess))
    assert np.all(np.abs(flat.var(0) - var) < 4 * var * np.sqrt((2 + excess) / ess))


def test_snooker_move_alone_keeps_the_target():
    # the same closed form, SnookerMove as emcee's only move (emcee's own DESnookerMove gives
    # a variance of 0.40 here against 0.645); 4 standard errors as above
    import emcee
    import scipy.special as sp

    from noisefit._snooker import SnookerMove

    def log_prob(x):
        return np.sum(2 * x - np.exp(x), axis=1)   # x = ln g, g ~ Gamma(2)

    sampler = emcee.EnsembleSampler(32, 4, log_prob, vectorize=True, moves=[SnookerMove()])
    sampler.random_state = np.random.RandomState(3).get_state()  # noqa: NPY002
    x0 = np.random.default_rng(0).normal(0.5, 0.5, (32, 4))
    sampler.run_mcmc(x0, 8000, progress=False)
    flat = sampler.get_chain(discard=1000, flat=True)
    ess = 32 * 7000 / sampler.get_autocorr_time(tol=0)
    var, excess = sp.polygamma(1, 2), sp.polygamma(3, 2) / sp.polygamma(1, 2) ** 2
    assert np.all(np.abs(flat.mean(0) - sp.digamma(2)) < 4 * np.sqrt(var / ess))
    assert np.all(np.abs(flat.var(0) - var) < 4 * var * np.sqrt((2 + excess) / ess))


def test_prior_and_driver_validation():
    with pytest.raises(ValueError, match="0 < lo < hi"):
        nfpriors.LogUniformPrior({"N": (1.0, 0.5)})
    with pytest.raises(TypeError, match="dict"):
        nfpriors.LogUniformPrior([(1, 2)])
    prior = nfpriors.LogUniformPrior({"N": (1e-3, 1e-1)})
    x = prior.sample(100, seed=0)
    assert x.shape == (100, 1) and np.all(np.isfinite(prior.logpdf(x)))
    assert prior.logpdf(np.array([[0.5]]))[0] == -np.inf
    with pytest.raises(ValueError, match="walkers"):
        nfpost.sample_posterior(lambda x: np.zeros(len(x)), ("N",), prior, [-2.0], walkers=1)
    y = nf.simulate(nf.NoiseParams(N=0.01), 4096, DT, seed=0, channels=2)
    with pytest.raises(ValueError, match=r"channel\(i\)"):
        nf.avar_posterior(nf.allan_variance(y, DT))
    av = nf.allan_variance(y[:, 0], DT)
    with pytest.raises(ValueError, match="no bounds"):
        nf.avar_posterior(av, components="NK", prior=prior)


def test_knee_prior_density_and_draws_against_closed_form():
    # Oracle: the density of log10(theta) is c theta^2 / (theta^2 + k^2) on the box, whose CDF
    # is ln((theta^2 + k^2) / (lo^2 + k^2)) / ln((hi^2 + k^2) / (lo^2 + k^2)) (elementary
    # integral). The logpdf must integrate to 1 (scipy.integrate.quad) and equal the CDF's
    # derivative; draws must pass a KS test against the CDF (n = 20000: p > 0.01 fails 1 seed
    # in 100; seed fixed).
    import scipy.integrate
    import scipy.stats

    lo, hi, k = 1e-7, 1e-1, 1e-3
    prior = nfpriors.LogUniformPrior({"N": (1e-4, 1.0), "K": (lo, hi)}, knee={"K": k})

    def cdf(t):
        return np.log((10 ** (2 * t) + k**2) / (lo**2 + k**2)) / np.log((hi**2 + k**2) / (lo**2 + k**2))

    def pdf(t):  # N fixed at -2 contributes 1/4 (log-uniform over 4 decades)
        return np.exp(prior.logpdf(np.array([[-2.0, t]]))[0]) * 4.0

    total, _ = scipy.integrate.quad(pdf, -7, -1, points=[-3.0], limit=200)
    assert total == pytest.approx(1.0, rel=1e-9)
    for t in (-6.0, -3.5, -3.0, -1.5):
        h = 1e-5
        assert pdf(t) == pytest.approx((cdf(t + h) - cdf(t - h)) / (2 * h), rel=1e-6)
    draws = prior.sample(20000, seed=3)
    assert scipy.stats.kstest(draws[:, 1], cdf).pvalue > 0.01
    assert scipy.stats.kstest(draws[:, 0], scipy.stats.uniform(-4, 4).cdf).pvalue > 0.01
    # subset keeps the knee; a knee without bounds is refused with the names
    assert prior.subset(["K"]).knee == {"K": k}
    with pytest.raises(ValueError, match="no bounds"):
        nfpriors.LogUniformPrior({"N": (1e-4, 1.0)}, knee={"K": 1e-3})
    with pytest.raises(ValueError, match="theta_0 > 0"):
        nfpriors.LogUniformPrior({"N": (1e-4, 1.0)}, knee={"N": -1.0})


def test_knee_of_power_one_against_closed_form():
    # A variance coefficient (flicker PM's h1): density of log10(h) is c h / (h + k) on the
    # box, CDF ln((h + k) / (lo + k)) / ln((hi + k) / (lo + k)) (elementary integral); the
    # same oracle checks as the power-2 knee above. The power travels with subset/with_bounds.
    import scipy.integrate
    import scipy.stats

    lo, hi, k = 1e-26, 1e-20, 3e-23
    name = "FlickerPM.h1"
    prior = nfpriors.LogUniformPrior({"N": (1e-4, 1.0), name: (lo, hi)}, knee={name: k},
                                     knee_power={name: 1})

    def cdf(t):
        return np.log((10 ** t + k) / (lo + k)) / np.log((hi + k) / (lo + k))

    def pdf(t):
        return np.exp(prior.logpdf(np.array([[-2.0, t]]))[0]) * 4.0

    total, _ = scipy.integrate.quad(pdf, -26, -20, points=[np.log10(k)], limit=200)
    assert total == pytest.approx(1.0, rel=1e-9)
    for t in (-25.0, -23.0, -22.5, -21.0):
        h = 1e-5
        assert pdf(t) == pytest.approx((cdf(t + h) - cdf(t - h)) / (2 * h), rel=1e-6)
    assert scipy.stats.kstest(prior.sample(20000, seed=3)[:, 1], cdf).pvalue > 0.01
    assert prior.subset([name]).knee_power == {name: 1.0}
    assert prior.with_bounds({name: (lo, 1e-21)}).knee_power == {name: 1.0}
    with pytest.raises(ValueError, match="without a knee"):
        nfpriors.LogUniformPrior({"N": (1e-4, 1.0)}, knee_power={"N": 1})


def _white_curve():
    tau = 0.01 * 2.0 ** np.arange(4, 14)
    return nf.AllanVariance.from_curve(tau, 1e-4 / tau, 2**15, 0.01)


def _k_draws(n_draws, frac_low, k_low, k_high):
    samples = {n: np.zeros(n_draws) for n in NAMES}
    samples["N"] = np.full(n_draws, 1e-2)
    samples["K"] = np.where(np.arange(n_draws) < frac_low * n_draws, k_low, k_high)
    return samples


def test_upper_limit_share_rule_on_constructed_draws():
    # The former fixed rule (rule="share"): K is an upper limit exactly when at least 5% of
    # the draws give it under 5% of the AVAR at every tau. Oracle: the share computed by hand
    # from the closed-form AVARs N^2/tau and K^2 tau/3 (asymptotic forms; the exact discrete
    # ones differ by < 1e-3 at these taus).
    av = _white_curve()
    tau = av.tau
    k_share5 = np.sqrt(0.05 / 0.95 * 1e-4 / tau[-1] ** 2 * 3)  # K with 5% share at the top tau
    for frac_low, expect in ((0.10, True), (0.02, False)):
        samples = _k_draws(1000, frac_low, 0.3 * k_share5, 3 * k_share5)
        ul = nfpost.upper_limits_from_avar(samples, ["N", "K"], av, rule="share")
        assert ul["K"] is expect and ul["N"] is False


def test_upper_limit_precision_rule_on_constructed_draws():
    # Default rule: K is an upper limit when the 5% quantile of z = max_tau share / sqrt(2/edf)
    # is below 1. Oracle: z by hand from the closed forms and the curve's edf; draws at a K
    # with z < 0.7 (10% or 2% of them) and the rest at z > 1.5.
    av = _white_curve()
    tau, rel = av.tau, np.sqrt(2.0 / av.edf)

    def z(k):
        share = (k**2 * tau / 3) / (1e-4 / tau + k**2 * tau / 3)
        return np.max(share / rel)

    import scipy.optimize

    k1 = scipy.optimize.brentq(lambda k: z(k) - 1.0, 1e-8, 1.0)  # z(k1) = 1
    assert z(0.6 * k1) < 0.7 and z(3 * k1) > 1.5
    for frac_low, expect in ((0.10, True), (0.02, False)):
        samples = _k_draws(1000, frac_low, 0.6 * k1, 3 * k1)
        ul = nfpost.upper_limits_from_avar(samples, ["N", "K"], av)
        assert ul["K"] is expect and ul["N"] is False
    # the case: one hour at 100 Hz, Q at 3% of AVAR(1). The fixed rule calls it an
    # upper limit (share < 5% everywhere); at m = 1 the AVAR is known to sqrt(2/edf) ~ 0.3%,
    # so Q adds ~10 standard errors: a detection
    tau2 = 0.01 * 2.0 ** np.arange(14)
    av2 = nf.AllanVariance.from_curve(tau2, 1e-4 / tau2, 360_000, 0.01)
    q3 = np.sqrt(0.03 / 0.97 * 1e-4 / 0.01 * 0.01**2 / 3)  # 3 Q^2/tau^2 = 3% of AVAR(0.01)
    share_q = (3 * q3**2 / tau2**2) / (1e-4 / tau2 + 3 * q3**2 / tau2**2)
    assert share_q[0] == pytest.approx(0.03, rel=1e-9) and share_q.max() < 0.05
    assert np.max(share_q * np.sqrt(av2.edf / 2.0)) > 5
    samples = {n: np.zeros(1000) for n in NAMES}
    samples["N"], samples["Q"] = np.full(1000, 1e-2), np.full(1000, q3)
    assert not nfpost.upper_limits_from_avar(samples, ["Q", "N"], av2)["Q"]
    assert nfpost.upper_limits_from_avar(samples, ["Q", "N"], av2, rule="share")["Q"]
    with pytest.raises(ValueError, match="rule"):
        nfpost.upper_limits_from_avar(samples, ["K"], av, rule="fixed")


def test_upper_limit_knee_rule_on_constructed_draws():
    # rule="knee": an upper limit when the 5% quantile of the draws is at or below the knee,
    # the prior's when given, else the default prior's (KNEE x base_K = min_tau sqrt(avar /
    # unit), by hand from the closed form K^2 tau/3; its discrete correction is < 1e-3 at the
    # last tau, m = 8192, where the minimum lies).
    av = _white_curve()
    tau = av.tau
    knee = nfpriors.KNEE * np.min(np.sqrt(1e-4 / tau / (tau / 3)))
    assert nfpriors.default_prior(av, "NK").knee["K"] == pytest.approx(knee, rel=1e-3)
    for frac_low, expect in ((0.10, True), (0.02, False)):
        samples = _k_draws(1000, frac_low, 0.5 * knee, 5 * knee)
        assert nfpost.upper_limits_from_avar(samples, ["N", "K"], av, rule="knee")["K"] is expect
    # the prior's own knee takes over
    samples = _k_draws(1000, 0.10, 0.5 * knee, 5 * knee)
    prior = nfpriors.LogUniformPrior({"N": (1e-4, 1.0), "K": (1e-9, 1.0)}, knee={"K": 0.1 * knee})
    assert not nfpost.upper_limits_from_avar(samples, ["N", "K"], av, rule="knee", prior=prior)["K"]


def test_small_q_share_is_a_detection():
    # One hour at 100 Hz, white noise with Q at 4% of AVAR(1): the AVAR at m = 1 is known to
    # ~0.3%, so Q is some 13 standard errors, a detection with a two-sided interval (the
    # fixed 5%-share rule called it an upper limit). Oracle: the truth, inside the interval.
    N = 5e-3
    Q = N * np.sqrt(0.04 / 0.96 * DT / 3)
    truth = nf.NoiseParams(Q=Q, N=N, B=2e-4, K=2e-6)
    av = nf.allan_variance(nf.simulate(truth, 360_000, DT, seed=3), DT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        post = nf.avar_posterior(av, components="QNBK", seed=2, max_steps=4000)
    assert not post.upper_limits["Q"]
    lo, hi = post.intervals["Q"]
    assert 0 < lo <= Q <= hi
    assert nfpost.upper_limits_from_avar(post.samples, post.names, av, post.fit.tau_range,
                                         rule="share")["Q"]


def test_default_prior_brackets_the_lsq_fit():
    y = nf.simulate(nf.NoiseParams(N=0.01, K=1e-4, B=1e-3), 2**16, DT, seed=9)
    av = nf.allan_variance(y, DT)
    prior = nfpriors.default_prior(av, "QNBKR")
    fit = nf.lsq_fit(av, components="NBK").params
    for name in [n for n in "NBK" if getattr(fit, n) > 0]:
        lo, hi = prior.bounds[name]
        assert lo < getattr(fit, name) < hi
        assert hi / lo == pytest.approx(nfpriors.PRIOR_HI / nfpriors.PRIOR_LO)
    # the knee is KNEE x the value at which the term alone reaches the observed AVAR at its
    # most constraining tau, by hand from the closed forms N^2/tau (exact for white rate
    # noise) and K^2 tau/3 (discrete correction < 1e-3 where avar * 3/tau is least, the long
    # taus): the term at its knee touches the curve from below
    tau, avar = av.tau, av.avar
    for name, unit in (("N", 1.0 / tau), ("K", tau / 3.0)):
        base = np.min(np.sqrt(avar / unit))
        assert prior.knee[name] == pytest.approx(nfpriors.KNEE * base, rel=1e-3)
        assert prior.bounds[name][0] == pytest.approx(nfpriors.PRIOR_LO * base, rel=1e-3)


@pytest.mark.slow
def test_adis16405_gyro_x(shared_data):
    # Real recording (100 Hz, 1e6 samples): the internal filter makes the ADEV at m = 1
    # about 0.78 of the white-noise line. Oracle: that line, N^2/tau fitted over
    # 0.5-4 s by weighted least squares (weights edf, the chi-square precision). The default
    # five-term call must keep the first taus and model the filter (issue 11: never cut a
    # region that identifies a term), so that N agrees with the line within 5% and the
    # predictive check passes at the short taus; the cut rule still detects the start.
    df = pd.read_csv(shared_data / "imu" / "adis16405_imu1.csv.gz", usecols=["gyro_x_dps"])
    av = nf.allan_variance(df["gyro_x_dps"].to_numpy(), DT, units="deg/s")
    sel = (av.tau >= 0.5) & (av.tau <= 4.0)
    n_line = np.sqrt(np.sum(av.avar[sel] * av.tau[sel] * av.edf[sel]) / np.sum(av.edf[sel]))
    assert default_tau_range(av)[0] >= 0.16
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        post = nf.avar_posterior(av, seed=0, max_steps=6000)
    assert post.fit.tau_range[0] == pytest.approx(av.tau[0])
    assert set(post.fit.chosen) & {"LowPass", "MovingAverage"}
    assert "filtered start" in post.fit.criterion
    assert abs(post.median().N / n_line - 1) < 0.05
    chk = post.predictive_check()
    assert not chk[chk["tau"] <= 0.04]["misfit"].any()
    assert post.summary().loc["N", "assessable"]


def test_summary_says_not_assessable_where_the_curve_contradicts_the_model():
    # Truth by construction: white noise through an 8-tap moving average has an AVAR far
    # below N^2/tau at m = 1..8. Fitting eq. (14) on every tau (tau_min given, so the filter
    # is not modelled) must misfit there, and summary() must say N is not assessable, naming
    # the first tau; giving the filter term (extra=) makes N assessable again.
    from noisefit import theory

    y = nf.simulate(nf.NoiseParams(N=1e-2), 2**15, DT, seed=4, extra=(theory.MovingAverage(8),))
    av = nf.allan_variance(y, DT, units="deg/s")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        bad = nf.avar_posterior(av, components="N", tau_min=av.tau[0], steps=1500, seed=1)
        good = nf.avar_posterior(av, components="N", extra=(theory.MovingAverage(8),),
                                 steps=1500, seed=1)
    row = bad.summary().loc["N"]
    assert not row["assessable"]
    assert row["note"].startswith("not assessable: the model fails its predictive check")
    assert "tau = 0.01" in row["note"]
    assert good.summary().loc["N", "assessable"]


def _log_gamma_moments():
    """Mean, variance and excess kurtosis of ln g, g ~ Gamma(2) (closed forms, scipy.special)."""
    import scipy.special as sp

    var = sp.polygamma(1, 2)
    return sp.digamma(2), var, sp.polygamma(3, 2) / var**2


def test_independence_move_alone_keeps_the_target():
    # the independence MH move with a deliberately misplaced and too narrow mixture proposal
    # (it only changes how fast the chain mixes, not its target): x = ln g, g ~ Gamma(2) in
    # four coordinates; mean and variance within 4 standard errors (as above)
    import emcee

    from noisefit._independence import IndependenceMove, Mixture

    def log_prob(x):
        return np.sum(2 * x - np.exp(x), axis=1)

    mix = Mixture(np.array([0.7, 0.3]), np.array([[0.8] * 4, [-0.5] * 4]),
                  np.stack([0.5 * np.eye(4), 0.7 * np.eye(4)]))
    sampler = emcee.EnsembleSampler(16, 4, log_prob, vectorize=True, moves=[IndependenceMove(mix)])
    sampler.random_state = np.random.RandomState(4).get_state()  # noqa: NPY002
    sampler.run_mcmc(np.random.default_rng(1).normal(0.5, 0.5, (16, 4)), 6000, progress=False)
    flat = sampler.get_chain(discard=500, flat=True)
    ess = 16 * 5500 / sampler.get_autocorr_time(tol=0)
    mean, var, excess = _log_gamma_moments()
    assert np.all(np.abs(flat.mean(0) - mean) < 4 * np.sqrt(var / ess))
    assert np.all(np.abs(flat.var(0) - var) < 4 * var * np.sqrt((2 + excess) / ess))


def test_driver_with_independence_proposal_keeps_a_skewed_target():
    # the driver's proposal="independence" (pilot-fitted mixture + DE + snooker, its own
    # stopping rule) on the skewed log-gamma target of test_driver_keeps_a_skewed_target,
    # in log10; 4 standard errors with the ESS from the autocorrelation time
    names = ("N", "B", "K", "R")
    prior = nfpriors.LogUniformPrior({n: (1e-4, 1e3) for n in names})
    g = lambda x: 10.0 ** x  # noqa: E731
    post = nfpost.sample_posterior(lambda x: np.sum(2 * np.log(g(x)) - g(x), axis=1), names,
                                  prior, np.zeros(4), seed=6, method="test",
                                  proposal="independence")
    info = post.diagnostics
    assert info.converged and info.start.pilot_steps > 0
    assert max(info.autocorr_time.values()) < 10   # DE alone: about 15 steps here
    flat = post.chains.reshape(-1, 4)
    mean, var, excess = (m / np.log(10.0) ** p for m, p in zip(_log_gamma_moments(), (1, 2, 0)))
    ess = np.array([info.ess[n] for n in names])
    assert np.all(np.abs(flat.mean(0) - mean) < 4 * np.sqrt(var / ess))
    assert np.all(np.abs(flat.var(0) - var) < 4 * var * np.sqrt((2 + excess) / ess))


def test_blobs_are_kept_with_their_draws():
    # a likelihood that returns (value, blob) columns: every kept draw carries the blob of
    # its own position (here sum(x) and x[0]^2, computed independently from the chain)
    from noisefit.sampler import sample

    prior = nfpriors.LogUniformPrior({"N": (1e-4, 1.0), "K": (1e-7, 1e-1)})
    mu = np.array([-2.0, -4.0])

    def loglik(x):
        return np.column_stack([-0.5 * np.sum(((x - mu) / 0.1) ** 2, axis=1), x.sum(1), x[:, 0] ** 2])

    for proposal in ("de", "independence"):
        draws = sample(loglik, prior, mu, walkers=8, steps=300, seed=3, proposal=proposal, pad=False)
        assert draws.blobs.shape == (*draws.chains.shape[:2], 2)
        np.testing.assert_array_equal(draws.blobs[..., 0], draws.chains.sum(-1))
        np.testing.assert_array_equal(draws.blobs[..., 1], draws.chains[..., 0] ** 2)


def test_fit_mixture_recovers_a_two_component_mixture():
    # 4000 draws of 0.3 N((-1, 0), 0.2^2 I) + 0.7 N((1, 1), 0.4^2 I): the EM weights within 4
    # binomial standard errors, the means within 4 standard errors sd / sqrt(n_k)
    from noisefit._independence import fit_mixture

    rng = np.random.default_rng(7)
    n = 4000
    first = rng.uniform(size=n) < 0.3
    x = np.where(first[:, None], rng.normal([-1, 0], 0.2, (n, 2)), rng.normal([1, 1], 0.4, (n, 2)))
    mix = fit_mixture(x, 2, np.random.default_rng(0))
    k = np.argsort(mix.means[:, 0])
    w, m = mix.weights[k], mix.means[k]
    assert abs(w[0] - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)
    np.testing.assert_allclose(m[0], [-1, 0], atol=4 * 0.2 / np.sqrt(0.3 * n))
    np.testing.assert_allclose(m[1], [1, 1], atol=4 * 0.4 / np.sqrt(0.7 * n))
