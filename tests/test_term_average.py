"""The equal-weight average of the fits with and without an unresolved Q or B
(noisefit.avar_term_average, issues 11 and 16.3).

Oracles: the same sampler runs made directly (sample_posterior with the default prior given
explicitly, which never averages): the averaged draws must be exactly those two runs' draws.
Its coverage is measured by benchmarks/calibration_shares.py, not here (one dataset's 90%
interval misses one time in ten).
"""

import numpy as np
import pytest

import noisefit as nf
from noisefit.avar_likelihood import AvarLikelihood
from noisefit.avar_path import _start_point
from noisefit.posterior import sample_posterior
from noisefit.priors import default_prior
from noisefit.validation import as_generator

DT = 0.01


@pytest.fixture(scope="module")
def no_q():
    """A 20-minute sensor without Q (N, B, K): its curve and default posterior."""
    truth = nf.NoiseParams(N=1e-3, B=3e-4, K=1e-5)
    av = nf.allan_variance(nf.simulate(truth, 120_000, DT, seed=3), DT)
    return av, nf.avar_posterior(av, seed=1)


def test_unresolved_q_averages_the_two_fits_draw_for_draw(no_q):
    av, post = no_q
    assert post.fit.averaged == ("Q",) and post.upper_limits["Q"]
    # the same two runs by hand: with Q, then without it, on one generator from the seed
    prior = default_prior(av)
    rng = as_generator(1)
    runs = []
    for names in (("Q", "N", "B", "K", "R"), ("N", "B", "K", "R")):
        p = prior.subset(names)
        x0, _ = _start_point(av, names, p)
        runs.append(sample_posterior(AvarLikelihood.from_av(av, names=names).batch, names, p, x0,
                                     seed=rng, method="avar"))
    t = min(r.chains.shape[1] for r in runs)
    w1, w0 = runs[0].chains.shape[0], runs[1].chains.shape[0]
    assert post.chains.shape == (w1 + w0, t, 5)
    np.testing.assert_array_equal(post.chains[:w1], runs[0].chains[:, -t:])
    np.testing.assert_array_equal(post.chains[w1:, :, 1:], runs[1].chains[:, -t:])
    # Q of the fit without it sits at the prior's floor, 1e-4 of the AVAR's scale
    np.testing.assert_array_equal(post.chains[w1:, :, 0], np.log10(prior.bounds["Q"][0]))
    np.testing.assert_allclose(post.samples["N"], 10.0 ** post.chains[:, :, 1].reshape(-1))
    assert "Q unresolved (upper limit): the draws average the fits with and without it" in str(post)
    # Q's upper limit is the bound of the fit with Q (the draws at the floor stand for none)
    bound = np.quantile(10.0 ** runs[0].chains[:, -t:, 0].reshape(-1), post.level)
    assert post.interval()["Q"] == (0.0, pytest.approx(bound, rel=1e-12))


def test_a_resolved_q_or_a_given_prior_is_not_averaged():
    truth = nf.NoiseParams(Q=3e-5, N=1e-3, B=3e-4, K=1e-5)  # Q ~ 20% of AVAR(dt)
    av = nf.allan_variance(nf.simulate(truth, 120_000, DT, seed=4), DT)
    post = nf.avar_posterior(av, seed=2)
    # Q resolved: not averaged (B, an upper limit on these 20 minutes, is)
    assert not post.upper_limits["Q"] and post.fit.averaged == ("B",)
    # the default prior passed explicitly: the single run with every term, which is the
    # first block of the average, draw for draw
    given = nf.avar_posterior(av, seed=2, prior=default_prior(av))
    assert given.fit.averaged == ()
    w, t = given.chains.shape[0], post.chains.shape[1]
    np.testing.assert_array_equal(post.chains[:w], given.chains[:, -t:])


def test_population_fit_leaves_out_the_q_of_an_averaged_unit(no_q):
    # half the Q draws sit at the prior's floor, an atom the unit prior's density does not
    # describe: the store and the population fit keep N, B, K, R of both fits
    from noisefit.fleet import draws_of
    from noisefit.population import unit_draws

    _, post = no_q
    d = draws_of(post)
    assert tuple(d["names"]) == ("N", "B", "K", "R") and d["log10"].shape[1] == 4
    u = unit_draws(post)
    assert u.names == ("N", "B", "K", "R")
    np.testing.assert_array_equal(u.log10[:, 0], post.chains[:, :, 1].reshape(-1))
    np.testing.assert_array_equal(u.logprior[:, 0],
                                  post.prior.subset(["N"]).logpdf(u.log10[:, [0]]))


@pytest.fixture(scope="module")
def n_only():
    """A ten-minute white-noise sensor (N only): Q and B both unresolved (a seed whose
    first taus do not read as filtered, so eq. (14) alone is fitted)."""
    av = nf.allan_variance(nf.simulate(nf.NoiseParams(N=1e-3), 60_000, DT, seed=8), DT,
                           units="deg/s")
    return av, nf.avar_posterior(av, seed=3, steps=400)


def test_unresolved_q_and_b_average_four_fits_draw_for_draw(n_only):
    # oracle: the four runs by hand on one generator from the seed (with every term, without
    # Q, without B, without both), each model's default prior and start
    av, post = n_only
    assert post.fit.averaged == ("Q", "B")
    prior = default_prior(av)
    rng = as_generator(3)
    full = ("Q", "N", "B", "K", "R")
    models = [full, ("N", "B", "K", "R"), ("Q", "N", "K", "R"), ("N", "K", "R")]
    runs = []
    for names in models:
        p = prior.subset(names)
        x0, _ = _start_point(av, names, p)
        runs.append(sample_posterior(AvarLikelihood.from_av(av, names=names).batch, names, p, x0,
                                     seed=rng, steps=400, method="avar"))
    t = min(r.chains.shape[1] for r in runs)
    w = runs[0].chains.shape[0]
    assert post.chains.shape == (4 * w, t, 5)
    for i, (names, r) in enumerate(zip(models, runs)):
        block = post.chains[i * w:(i + 1) * w]
        for j, n in enumerate(full):
            want = (r.chains[:, -t:, names.index(n)] if n in names
                    else np.full((w, t), np.log10(prior.bounds[n][0])))
            np.testing.assert_array_equal(block[:, :, j], want)
    assert "Q and B unresolved (upper limits)" in str(post)
    # four fits' walkers are the chains (128 of them, more than the draws): no arviz warning
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        post.summary()
    # B's upper limit reads the two fits with B (full, without Q) only: the draws at the floor
    # would put the mixture's quantile at "no B"
    with_b = np.concatenate([10.0 ** runs[k].chains[:, -t:, models[k].index("B")].reshape(-1)
                             for k in (0, 1)])
    assert post.interval()["B"] == (0.0, pytest.approx(np.quantile(with_b, post.level), rel=1e-12))
    # its median likewise (the mixture's would sit near the floor, 1e-2 base_c)
    assert post.median().B == pytest.approx(float(np.median(with_b)), rel=1e-12)
    bound = 3600.0 * float(np.quantile(with_b, 0.5))        # deg/h, B itself
    chk = nf.check_datasheet(post, bias_convention="coefficient",
                             bias_instability=("<=", bound, "deg/h"))
    # a claim's p is the whole average's, B = 0 in the two fits without it (the data cannot
    # say whether the sensor has B): half the draws hold, plus the fits with B below the bound.
    # One draw on the boundary moves p by 1/size: the tolerance of the unit conversion
    assert chk["p_holds"].iloc[0] == pytest.approx(0.5 + 0.5 * np.mean(3600.0 * with_b <= bound),
                                                   abs=2.0 / with_b.size)
    assert chk["verdict"].iloc[0] == "undecided"
    # at the reported upper limit (the fits with B's 90% quantile) the claim is consistent at
    # 0.95 = (1 + 0.90) / 2, and a claim far under it is undecided, never inconsistent
    ul = 3600.0 * post.interval()["B"][1]
    at_ul = nf.check_datasheet(post, bias_convention="coefficient", level=0.95,
                               bias_instability=("<=", ul * 1.001, "deg/h"))
    assert at_ul["verdict"].iloc[0] == "consistent"
    low = nf.check_datasheet(post, bias_convention="coefficient",
                             bias_instability=("<=", ul * 1e-3, "deg/h"))
    assert low["p_holds"].iloc[0] >= 0.5 and low["verdict"].iloc[0] == "undecided"
    # the fleet store: B's draws where it is present (the first two runs), Q left out
    from noisefit.fleet import draws_of

    d = draws_of(post)
    assert tuple(d["names"]) == ("N", "B", "K", "R")
    np.testing.assert_array_equal(d["log10"], post.chains[:2 * w, :, 1:].reshape(-1, 4))
    assert "B unresolved" in chk["note"].iloc[0]


def test_auto_averages_too_draw_for_draw(no_q):
    # components="auto" (the CLI's default) goes through the model path; before it averaged,
    # its N missed the truth below in 6 of 20 N-only study datasets
    # (benchmarks/study_real_sensors.py). Oracle: the two runs by hand, the model auto chose
    # with Q and without it (the same prior less Q, from the maximum without Q).
    from noisefit import avar_model as am

    av, _ = no_q
    post = nf.avar_posterior(av, components="auto", seed=5, steps=300)
    assert post.fit.averaged == ("Q",) and post.upper_limits["Q"]
    mm, _ = am.choose_model(av, "QNBKR", am.AUTO_CANDIDATES)
    rng = as_generator(5)
    lik = mm.likelihood
    first = sample_posterior(lik.batch, lik.names, mm.prior, mm.x, seed=rng, steps=300, method="avar")
    model0 = am.AvarModel(tuple(c for c in mm.model.components if c != "Q"), mm.model.extra)
    prior0 = mm.prior.subset(model0.names)
    mm0 = am.fit_max(av, model0, prior0, x0=np.delete(mm.x, 0), fixed_l=True)
    second = sample_posterior(mm0.likelihood.batch, model0.names, prior0, mm0.x, seed=rng,
                              steps=300, method="avar")
    t, w1 = min(first.chains.shape[1], second.chains.shape[1]), first.chains.shape[0]
    np.testing.assert_array_equal(post.chains[:w1], first.chains[:, -t:])
    np.testing.assert_array_equal(post.chains[w1:, :, 1:], second.chains[:, -t:])
    np.testing.assert_array_equal(post.chains[w1:, :, 0], np.log10(mm.prior.bounds["Q"][0]))


def test_auto_samples_a_given_prior_and_does_not_average_it(no_q):
    # a prior of the caller's was dropped by components="auto" (the model chosen at the
    # likelihood maximum was sampled under the default prior): its bounds must now be the
    # posterior's, and it is not averaged
    from noisefit.priors import LogUniformPrior

    av, _ = no_q
    bounds = {"Q": (1e-7, 1e-4), "N": (1e-4, 1e-2), "B": (1e-5, 1e-2), "K": (1e-7, 1e-3),
              "R": (1e-9, 1e-5)}
    post = nf.avar_posterior(av, components="auto", seed=5, steps=300,
                             prior=LogUniformPrior(bounds))
    assert post.fit.averaged == ()
    assert {n: post.prior.bounds[n] for n in bounds} == bounds
