"""kalman_posterior and the maximum-likelihood start, on short simulated records.

Tolerances come from the Cramer-Rao bound in design.md: for white plus rate random walk the
relative sd of N is about 1/sqrt(2n) and of K about 1.075 sqrt(tau_c/T), tau_c = sqrt(3) N/K.
"""

import math
import warnings

import numpy as np
import pytest

import noisefit as nf
from noisefit import kalman
from noisefit import statespace as ss
from noisefit.params import NoiseParams
from noisefit.priors import LogUniformPrior
from noisefit.sampler import ConvergenceWarning

DT = 0.01
TRUTH = NoiseParams(N=3e-3, K=1e-3, R=2e-4)


@pytest.fixture(scope="module")
def record():
    return nf.simulate(TRUTH, 20000, DT, seed=21)


def test_maximum_likelihood_near_truth(record):
    lik = ss.build_loglik(record, DT, components="NK")
    bounds = np.log10([[1e-4, 1e-1], [1e-6, 1e-2]])
    ml = kalman.maximum_likelihood(lik.log10(("N", "K")), bounds, np.log10([[1e-3, 1e-4]]))
    n = len(record)
    T = n * DT
    tau_c = math.sqrt(3) * TRUTH.N / TRUTH.K
    sd_n = 1 / math.sqrt(2 * n)                     # relative, CRLB
    sd_k = 1.075 * math.sqrt(tau_c / T)
    assert ml.success
    assert abs(ml.params.N / TRUTH.N - 1) < 4 * sd_n
    assert abs(math.log(ml.params.K / TRUTH.K)) < 4 * sd_k
    # the optimum: the gradient-based point beats nearby points
    for dx in ([0.01, 0], [-0.01, 0], [0, 0.01], [0, -0.01]):
        x = ml.x + np.array(dx)
        assert float(lik(NoiseParams(N=10 ** x[0], K=10 ** x[1]))) <= ml.loglik + 1e-6


def test_kalman_posterior_short_record(record):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        post = nf.kalman_posterior(record, DT, components="NKR", walkers=16, steps=400, seed=3, block=1,
                                   units="deg/s")
    assert post.method == "kalman"
    assert post.names == ("N", "K", "R")
    assert post.chains.shape[2] == 3
    assert set(post.samples) >= set(NoiseParams.NAMES)
    assert np.all(post.samples["Q"] == 0) and np.all(post.samples["B"] == 0)
    fit = post.fit
    assert fit.block == 1 and fit.likelihood_method == "fast"
    iv = post.interval(0.99)
    # N is pinned to ~0.5% (CRLB 1/sqrt(2n)); the 99% intervals hold the truth (a 90% one
    # misses 10% of seeds by design)
    assert iv["N"][0] < TRUTH.N < iv["N"][1]
    assert iv["K"][0] < TRUTH.K < iv["K"][1]
    # R: GLS drift at the ML point, |drift + sd z|; truth within 4 sd of the estimate
    tr = fit.ml.trend
    assert abs(tr.drift - TRUTH.R) < 4 * tr.drift_sd
    assert post.samples["R"].shape == post.samples["N"].shape
    # the chains carry R as their last column, log10 of the same draws in the same order
    np.testing.assert_allclose(post.chains[:, :, -1].ravel(), np.log10(post.samples["R"]),
                               rtol=0, atol=1e-12)
    # each R draw comes from the drift slope and its sd at its own draw theta_j: the batched
    # drift of the log10 likelihood equals statespace's KalmanLikelihood.trend evaluated
    # one draw at a time
    lik = ss.build_loglik(record, DT, components="NKR")
    xs = post.chains[:, :, :2].reshape(-1, 2)
    drift, sd = lik.log10(("N", "K"), batch=8).drift(xs)
    for j in (0, 7, len(xs) - 1):
        t = lik.trend(NoiseParams(N=10 ** xs[j, 0], K=10 ** xs[j, 1]))
        assert drift[j] == pytest.approx(t.drift, rel=1e-9)
        assert sd[j] == pytest.approx(t.drift_sd, rel=1e-9)


def test_block_size_rule():
    # "auto": every sample up to max_samples, then ceil(n / max_samples) samples per block
    assert kalman.block_length("auto", 8192, 8192) == 1
    assert kalman.block_length("auto", 360_000, 32768) == 11
    assert kalman.block_length(5, 100, 8192) == 5
    y = np.arange(10.0)
    y[4] = np.nan
    np.testing.assert_array_equal(ss.block_means(y, 3), [1.0, np.nan, 7.0])


def test_prior_and_argument_checks(record):
    with pytest.raises(ValueError, match="no bounds"):
        nf.kalman_posterior(record, DT, components="NK", prior=LogUniformPrior({"N": (1e-4, 1e-2)}))
    with pytest.raises(TypeError, match="LogUniformPrior"):
        nf.kalman_posterior(record, DT, components="NK", prior={"N": (1e-4, 1e-2)})
    with pytest.raises(ValueError, match="block"):
        nf.kalman_posterior(record, DT, components="NK", block=0)
    with pytest.raises(ValueError, match="R alone"):
        nf.kalman_posterior(record, DT, components="R")
    with pytest.raises(ValueError, match="max_samples"):
        nf.kalman_posterior(record, DT, components="NK", max_samples=10)
    with pytest.raises(ValueError, match="at least 16"):
        nf.kalman_posterior(record[:40], DT, components="NK", block=4)


def test_r_draws_follow_likelihood_times_prior():
    # Oracle: the conditional posterior of R = |g| given a GLS slope estimate d with sd s is
    # (phi((d - R)/s) + phi((d + R)/s)) x prior(R); its CDF on log10 R by numerical
    # integration (scipy.integrate.quad). The grid sampler's draws must pass a KS test
    # against it (n = 20000, fixed seed; the 0.0015-decade grid is far below the KS
    # resolution). Without a prior, R = |d + s z| (folded normal, closed form).
    import scipy.integrate
    import scipy.stats

    prior = LogUniformPrior({"R": (1e-8, 1e-4)}, knee={"R": 1e-7})
    d, s = 3e-6, 2e-6  # weakly identified: the likelihood is flat below ~s
    x0, x1 = np.log10(prior.bounds["R"])

    def dens(x):
        r = 10.0**x
        like = np.exp(-0.5 * ((d - r) / s) ** 2) + np.exp(-0.5 * ((d + r) / s) ** 2)
        return like * np.exp(prior.logpdf(np.array([[x]]))[0])

    total = scipy.integrate.quad(dens, x0, x1, points=[-7.0, np.log10(d)], limit=400)[0]

    def cdf(x):
        x = np.atleast_1d(x)
        return np.array([scipy.integrate.quad(dens, x0, v, points=[p for p in (-7.0, np.log10(d))
                                                                     if p < v], limit=400)[0]
                         for v in x]) / total

    n = 20000
    r = kalman.draw_rate_ramp(np.full(n, d), np.full(n, s), prior, np.random.default_rng(11))
    assert np.all((r >= 1e-8) & (r <= 1e-4))
    xs = np.sort(np.log10(r))
    grid = np.linspace(xs[0], xs[-1], 200)
    ecdf = np.searchsorted(xs, grid, side="right") / n
    assert np.max(np.abs(ecdf - cdf(grid))) < 1.63 / np.sqrt(n)  # KS critical value, p = 0.01
    flat = kalman.draw_rate_ramp(np.full(n, d), np.full(n, s), None, np.random.default_rng(12))
    assert scipy.stats.kstest(flat, scipy.stats.foldnorm(d / s, scale=s).cdf).pvalue > 0.01


def test_unresolved_q_averages_the_fits_with_and_without_it():
    # White noise alone (N, with K and R in the model): Q is an upper limit under the default prior,
    # so the draws average the fit with Q and the fit without it, equal weights, as the AVAR
    # path does (noisefit.avar_term_average). Oracles: the fit with Q is kalman_posterior with
    # the default prior passed explicitly (a caller's prior never averages), draw for draw;
    # the white noise's own level, the exact ML of N for white noise, sqrt(dt var(y)), whose
    # sd is N / sqrt(2n) (the CRLB): the fit without Q centres on it within 3 sd (n = 20000:
    # 0.5% of N), and the average lies nearer to it than the fit with Q, whose Q held near its
    # detection level pulls N down (about 2 sd on 60,000 samples, benchmarks/README.md).
    from noisefit.priors import default_prior
    from noisefit.statespace import longest_run

    n = 20_000
    y = nf.simulate(NoiseParams(N=3e-3), n, DT, seed=31)
    kw = dict(components="QNKR", steps=200, seed=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        post = nf.kalman_posterior(y, DT, **kw)
        given = nf.kalman_posterior(y, DT, prior=default_prior(nf.allan_variance(longest_run(y), DT),
                                                               "QNKR"), **kw)
    assert post.fit.averaged == ("Q",) and post.upper_limits["Q"]
    assert given.fit.averaged == () and post.names == given.names == ("Q", "N", "K", "R")
    w, t = given.chains.shape[0], post.chains.shape[1]
    assert post.chains.shape == (2 * w, t, 4)
    np.testing.assert_array_equal(post.chains[:w], given.chains[:, -t:])
    # the fit without Q: Q at its prior's floor, R drawn there as in every fit
    np.testing.assert_array_equal(post.chains[w:, :, 0], np.log10(post.prior.bounds["Q"][0]))
    assert np.all(np.isfinite(post.chains[w:, :, 3]))
    white = math.sqrt(DT * np.var(y))
    sd = white / math.sqrt(2 * n)
    n_without = 10.0 ** post.chains[w:, :, 1]
    assert abs(np.median(n_without) - white) < 3 * sd

    def offset(p):
        lo, hi = p.interval()["N"]
        return abs(0.5 * (lo + hi) - white)

    assert offset(post) < offset(given)
    assert "Q unresolved (upper limit)" in str(post)
    # components "QN": the fit without Q would be white noise alone, which the Kalman
    # likelihood does not build, so the fit with Q stands; with K beside it, it is averaged
    assert kalman._averaged_terms(("Q", "N"), {"Q": True, "N": False}, ("Q", "N"), ()) == ()
    assert kalman._averaged_terms(("Q", "N", "K"), {"Q": True}, ("Q", "N", "K"), ()) == ("Q",)
    assert kalman._averaged_terms(("Q", "N", "B"), {"Q": True, "B": True},
                                  ("Q", "N", "B"), ()) == ()
