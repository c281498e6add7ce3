"""The equal-weight average of the fits with Q and without it where Q is unresolved
(noisefit.avar_q_average, issue 16.3).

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
    assert post.fit.q_average and post.upper_limits["Q"]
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
    assert "average the fits with Q and without it" in str(post)
    # Q's upper limit is the bound of the fit with Q (the draws at the floor stand for none)
    bound = np.quantile(10.0 ** runs[0].chains[:, -t:, 0].reshape(-1), post.level)
    assert post.interval()["Q"] == (0.0, pytest.approx(bound, rel=1e-12))


def test_a_resolved_q_or_a_given_prior_is_not_averaged():
    truth = nf.NoiseParams(Q=3e-5, N=1e-3, B=3e-4, K=1e-5)  # Q ~ 20% of AVAR(dt)
    av = nf.allan_variance(nf.simulate(truth, 120_000, DT, seed=4), DT)
    post = nf.avar_posterior(av, seed=2)
    assert not post.upper_limits["Q"] and not post.fit.q_average
    # the default prior passed explicitly: the same single run, draw for draw
    given = nf.avar_posterior(av, seed=2, prior=default_prior(av))
    np.testing.assert_array_equal(post.chains, given.chains)


def test_population_fit_leaves_out_the_q_of_an_averaged_unit(no_q):
    # half the Q draws sit at the prior's floor, an atom the unit prior's density does not
    # describe: the store and the population fit keep N, B, K, R only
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
