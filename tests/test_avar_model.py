"""The AVAR likelihood beyond eq. (14) (noisefit.avar_model): the covariance tensor of the
extra Gaussian terms against the brute-force 2 tr(A S A S), the means against theory, and the
posterior with extra terms end to end (named parameters, model choice)."""

import numpy as np
import pytest

import noisefit as nf
from noisefit import avar_model as am
from noisefit import theory
from noisefit.avar_path import avar_posterior

DT = 0.01


@pytest.mark.parametrize("extra,p", [
    ((theory.GaussMarkov(1.0, 0.07),), nf.NoiseParams(N=0.05)),
    ((theory.LowPass(0.6),), nf.NoiseParams(N=0.3, Q=0.002)),
    ((theory.MovingAverage(5),), nf.NoiseParams(N=0.3)),
    ((theory.MovingAverage(5), theory.GaussMarkov(0.5, 0.3)), nf.NoiseParams(N=0.3, Q=0.001)),
], ids=["GM", "LP+Q", "MA", "MA+GM+Q"])
def test_tensor_equals_toeplitz_trace(extra, p):
    # oracle: Cov(avar_i, avar_j) = 2 tr(A_i S A_j S) with S the Toeplitz covariance of the
    # samples (theory.extra_autocovariance); the tensor's quadrature is exact to ~1e-8 here
    m = np.array([1, 2, 3, 5, 8, 13, 20])
    n = 120
    model = am.AvarModel.make("QN", extra, DT)
    T = am.model_tensor(m, n, DT, model)
    v = np.zeros(T.shape[2])
    v[0], v[1] = p.Q**2, p.N**2
    gm = [t for t in extra if isinstance(t, theory.GaussMarkov)]
    if gm:
        v[5] = gm[0].sigma**2
    V = np.einsum("ijcd,c,d->ij", T, v, v)
    B = am.toeplitz_covariance(m, n, DT, p, extra)
    assert np.max(np.abs(V - B) / np.sqrt(np.outer(np.diag(B), np.diag(B)))) < 1e-6


def test_moments_mean_is_theory():
    model = am.AvarModel.make("QNBK", (theory.LowPass(0.4), theory.GaussMarkov(0.2, 1.0),
                                       theory.Sinusoid(0.1, 2.0)), DT)
    tau = DT * 2.0 ** np.arange(10)
    lik = am.ModelLikelihood.build(model, tau, 20000, DT, np.ones(tau.size))
    theta = np.array([1e-3, 0.05, 0.01, 1e-3, 0.4, 0.2, 1.0, 0.1, 2.0])
    assert lik.names == ("Q", "N", "B", "K", "LowPass.a", "GaussMarkov.sigma", "GaussMarkov.Tc",
                         "Sinusoid.A", "Sinusoid.f0")
    mu, V = lik.moments(theta[None])
    want = theory.avar(nf.NoiseParams(Q=1e-3, N=0.05, B=0.01, K=1e-3), tau, dt=DT,
                       extra=model.extra)
    np.testing.assert_allclose(mu[0], np.asarray(want), rtol=1e-10)
    assert np.all(np.linalg.eigvalsh(V[0]) > 0)


def test_sinusoid_deterministic_mean_calibration():
    # the sinusoid's treatment (deterministic mean, white-equivalent inflation of the cross
    # term): over 200 records of white noise plus a sinusoid carrying ~40% of the AVAR at
    # its peak, the likelihood's sd of the AVAR estimate at each tau is within 35% of the
    # Monte Carlo sd (the approximation; the Gaussian formula would be several times too big)
    p = nf.NoiseParams(N=0.02)
    s = theory.Sinusoid(0.01, 1.5)
    n = 4000
    y = nf.simulate(p, n, DT, seed=3, channels=200, extra=(s,))
    av = nf.allan_variance(y, DT, taus="octave")
    model = am.AvarModel.make("N", (s,), DT)
    lik = am.ModelLikelihood.build(model, av.tau, n, DT, None)
    mu, V = lik.moments(np.array([[0.02, 0.01, 1.5]]))
    est = np.asarray(av.avar)
    np.testing.assert_allclose(est.mean(axis=1), mu[0], rtol=0.1)
    ratio = np.sqrt(np.diag(V[0])) / est.std(axis=1)
    assert np.all((ratio > 0.65) & (ratio < 1.35)), np.round(ratio, 2)


@pytest.mark.slow
def test_posterior_with_extra_terms_and_auto():
    truth = nf.NoiseParams(N=0.03, B=0.002)
    y = nf.simulate(truth, 100_000, DT, seed=11, extra=(theory.MovingAverage(8),))
    av = nf.allan_variance(y, DT, units="deg/s")
    post = avar_posterior(av, components="QNB", extra=(theory.LowPass(0.5),), seed=1,
                             max_steps=2000)
    assert "LowPass.a" in post.names and "LowPass.a" in post.summary().index
    assert post.summary().loc["LowPass.a", "unit"] == "1"     # the filter's a is a ratio
    assert post.fit.model == "QNB + LowPass"
    post = avar_posterior(av, components="QNB", extra=(theory.MovingAverage(8),), seed=1,
                             max_steps=2000)
    assert post.fit.model == "QNB + MovingAverage(L=8)"
    lo, hi = post.interval()["N"]
    assert lo < 0.03 < hi
    auto = avar_posterior(av, components="auto", seed=1, max_steps=2000)
    assert auto.fit.chosen[:1] in (("MovingAverage",), ("LowPass",))
    assert auto.fit.terms[0] == {"term": "MovingAverage", "L": 8}
    assert auto.fit.selection[0].model == "QNBKR"
    assert auto.predictive.check()["misfit"].mean() <= 0.1


def test_a_strong_filter_does_not_cap_n_below_the_truth():
    # Truth by construction: white noise N = 0.01 through a 13-tap moving average (60,000
    # samples). The filter puts AVAR(1) 169x under the white line, so the default prior's
    # rule on the unfiltered unit curve capped N at 0.0077; the model then chose
    # GaussMarkov + 2 sinusoids, N was pinned at the cap and claims at 0.5x the truth came out
    # "consistent" (benchmarks/study_real_sensors.py, seed 2010). With the filtered unit
    # curve the cap clears the truth, auto chooses the moving average, and N at the maximum
    # lies within 3 standard errors of the truth (se = N / sqrt(2 * edf at the longest
    # white-noise tau) is about 0.6% here; 3 se = 2%).
    y = nf.simulate(nf.NoiseParams(N=0.01), 60_000, DT, seed=2010,
                    extra=(theory.MovingAverage(13),))
    av = nf.allan_variance(y, DT, units="deg/s")
    prior = am.model_prior(av, am.AvarModel.make("QNBKR", (theory.MovingAverage(13),), DT))
    assert prior.bounds["N"][1] > 0.01 * 3
    mm, _ = am.choose_model(av, "QNBKR")
    assert "MovingAverage" in mm.model.label()
    n_hat = 10 ** mm.x[list(mm.likelihood.names).index("N")]
    assert abs(n_hat / 0.01 - 1) < 0.02


def test_auto_on_a_gapped_curve_without_extra_terms_uses_the_gap_mask_covariance():
    # Masked spikes make many short gaps; the gap-free covariance there made N's interval miss
    # the truth in 2 of 6 study datasets (benchmarks/study_real_sensors.py, "outl + five").
    # Where auto adds nothing, its eq. (14) likelihood must be the five-term one on the gap
    # mask (coverage with gaps calibrated in benchmarks/calibration_gaps.py): equal at the
    # posterior's own draws to rounding (the same tensor and means; ~1e-11 seen).
    import warnings

    from noisefit.avar_likelihood import AvarLikelihood
    from noisefit.sampler import ConvergenceWarning

    y = nf.simulate(nf.NoiseParams(N=0.01, B=2e-3, K=2e-4), 30_000, DT, seed=7)
    rng = np.random.default_rng(7)
    for k in rng.choice(29_000, 150, replace=False):
        y[k:k + 1 + k % 3] = np.nan
    av = nf.allan_variance(y, DT, units="deg/s")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        auto = avar_posterior(av, components="auto", steps=600, seed=2)
    assert auto.fit.chosen == () and auto.fit.model == "QNBKR"
    lik = auto.predictive.likelihood
    five = AvarLikelihood.from_av(av)
    x = np.log10(auto.predictive.theta[::97])
    np.testing.assert_allclose(lik.batch(x), five.batch(x), rtol=0, atol=1e-8)


@pytest.mark.slow
def test_auto_trial_finds_a_gauss_markov_beside_a_sinusoid():
    # a sinusoid at 0.57 Hz (the ADIS16405 accelerometers' hump) and a Gauss-Markov bump with
    # Tc = 20 s (peak at 1.89 Tc = 38 s, its -1/2 fall over the decade after) on eq. (14);
    # the curve is the model's exact mean AVAR (theory.avar) on the taus and edf of a
    # 2,000 s record. The trial that adds the GaussMarkov to the maximum of QNBKR + Sinusoid
    # must find the bump: BIC down by more than AUTO_DELTA_BIC and Tc within 20% of the truth
    # (the tolerance of the optimiser on a bump that B and K partly mimic).
    import dataclasses

    from noisefit.avar_model_select import _trials

    p = nf.NoiseParams(Q=5.85e-6, N=3.7e-4, B=1e-4, K=1e-5)
    extra = (theory.Sinusoid(5.9e-4, 0.566), theory.GaussMarkov(4.5e-4, 20.0))
    dt = 0.01
    av0 = nf.allan_variance(nf.simulate(p, 200_000, dt, seed=1), dt, units="g")
    av = dataclasses.replace(av0, avar=np.asarray(theory.avar(p, av0.tau, dt=dt, extra=extra)))
    current = am.fit_max(av, am.AvarModel.make("QNBKR", extra[:1], dt))
    (cand, best), = _trials(av, current, ["GaussMarkov"], [])
    assert current.bic - best.bic > am.AUTO_DELTA_BIC
    vals = dict(zip(best.model.names, 10.0 ** best.x))
    assert abs(vals["GaussMarkov.Tc"] / 20.0 - 1) < 0.2, vals["GaussMarkov.Tc"]


def test_grid_start_is_the_exhaustive_scan():
    # oracle: the weighted NNLS of every combination of the grid product (itertools.product,
    # first term outermost), the best residual and its first combination kept; the start
    # searches the product in the order of a lower bound and stops early, so it must return
    # the same combination, residual and x0. Data: one simulated 200 s record with a filter,
    # a sinusoid and a Gauss-Markov bump on white noise and flicker.
    import itertools

    from noisefit import avar_model_fit as fit
    from noisefit.lsq import weighted_nnls

    dt = 0.01
    p = nf.NoiseParams(N=3e-3, B=2e-4, K=2e-5)
    extra = (theory.LowPass(0.7), theory.Sinusoid(1e-3, 0.8), theory.GaussMarkov(1e-3, 3.0))
    y = nf.simulate(p, 20_000, dt, seed=4, extra=extra)
    av = nf.allan_variance(y, dt, units="g")
    model = am.AvarModel.make("QNBKR", extra, dt)
    prior = am.model_prior(av, model)
    sig = fit.start_sd(av)
    best = (np.inf, None)
    for shapes in itertools.product(*fit._shape_grids(av, model, prior, False)):
        X = fit._design(av, model, shapes)
        res = float(np.sum(((X @ weighted_nnls(X, av.avar, sig) - av.avar) / sig) ** 2))
        if res < best[0]:
            best = (res, list(shapes))
    x0, terms, res = fit._grid_start(av, model, prior)
    shape = {"LowPass": "a", "Sinusoid": "f0", "GaussMarkov": "Tc"}
    assert res == best[0]
    assert ([getattr(t, shape[type(t).__name__]) for t in terms]
            == [getattr(t, shape[type(t).__name__]) for t in best[1]])


@pytest.mark.slow
def test_a_failed_nested_start_keeps_the_grid_maximum(monkeypatch):
    # the nested start raising (as a fit can, e.g. on a singular covariance) must not drop
    # the candidate: its trial is the grid start's maximum, the same as fit_max called alone
    from noisefit import avar_model_select as sel

    dt = 0.01
    y = nf.simulate(nf.NoiseParams(N=3e-3), 20_000, dt, seed=5,
                    extra=(theory.Sinusoid(2e-3, 1.3),))
    av = nf.allan_variance(y, dt, units="g")
    current = am.fit_max(av, am.AvarModel.make("QN", (), dt))

    def fail(*args):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(sel, "_nested_start", fail)
    steps = []
    (cand, best), = sel._trials(av, current, ["Sinusoid"], steps)
    alone = am.fit_max(av, am.AvarModel.make("QN", ("Sinusoid",), dt))
    assert cand == "Sinusoid" and not steps
    assert best.loglik == alone.loglik
