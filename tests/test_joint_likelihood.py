"""The joint ADEV + MDEV likelihood (noisefit.joint_likelihood) and posterior
(noisefit.joint_posterior)."""

import numpy as np
import pytest
from test_mvar_tensor import bruteforce

from noisefit import allan_variance, clock, simulate, theory
from noisefit.deviations import deviation
from noisefit.gamma_copula import copula_loglik
from noisefit.joint_likelihood import JointLikelihood
from noisefit.params import NoiseParams


@pytest.mark.slow
def test_loglik_is_the_copula_of_the_bruteforce_moments():   # ~25 s: two JAX compilations
    # mean from the exact curves (theory.avar, clock.mvar, clock.hvar), covariance from the
    # brute-force 2 tr(A S B S); the likelihood's value must be that gamma copula's
    n, dt = 60, 0.5
    ta, tm = np.array([1, 2, 4, 8]) * dt, np.array([2, 4, 8, 16]) * dt
    th = np.array([1, 5]) * dt
    p = NoiseParams(Q=0.2, N=0.7, B=0.3)
    h1 = 0.5
    extra = (theory.FlickerPM(h1, f_h=0.5 / dt),)
    mean = np.concatenate([theory.avar(p, ta, dt=dt, extra=extra),
                           clock.mvar(p, tm, dt=dt, extra=extra),
                           clock.hvar(p, th, dt=dt, extra=extra)])
    v = np.array([p.Q**2, p.N**2, p.B**2, 0.0, 0.0, h1])
    T = bruteforce([1, 2, 4, 8], [2, 4, 8, 16], n, dt, m_hvar=[1, 5])
    V = np.einsum("ijcd,c,d->ij", T, v, v)
    obs = mean * np.exp(np.random.default_rng(2).normal(0, 0.2, mean.size))
    ref = float(copula_loglik(mean, V, obs, np.arange(mean.size)))
    names = ("Q", "N", "B", "FlickerPM.h1")
    lik = JointLikelihood.build(ta, tm, n, dt, tau_h=th, avar=obs[:4], mvar=obs[4:8],
                                hvar=obs[8:], names=names)
    x = np.log10([p.Q, p.N, p.B, h1])
    assert lik(x) == pytest.approx(ref, abs=1e-8)
    mu, VV = lik.moments(10.0 ** x[None])
    np.testing.assert_allclose(mu[0], mean, rtol=1e-10)
    np.testing.assert_allclose(VV[0], V, rtol=1e-8, atol=1e-10 * np.max(np.abs(V)))


def _record(n=2048, seed=4):
    params, extra = clock.h_to_model({"h2": 1e-22, "h1": 3e-23, "h0": 1e-24}, f_h=0.5)
    y = simulate(params, n, 1.0, seed=seed, extra=extra)
    x = np.concatenate([[0.0], np.cumsum(y)])
    return (allan_variance(x, 1.0, data_type="phase"),
            deviation(x, 1.0, kind="mdev", data_type="phase", alpha=0), params, extra)


def test_from_curves_drops_the_duplicate_m1_and_checks_the_record():
    av, md, _, _ = _record()
    lik = JointLikelihood.from_curves(av, md)
    assert lik.tau_m[0] == 2.0 and lik.tau_a[0] == 1.0      # MDEV(m=1) is ADEV(m=1)
    np.testing.assert_allclose(lik.obs, np.concatenate([av.avar, md.var[1:]]))
    x = np.concatenate([[0.0], np.cumsum(np.random.default_rng(0).standard_normal(2048))])
    hd = deviation(x, 1.0, kind="hdev", data_type="phase", alpha=0)
    both = JointLikelihood.from_curves(av, md, hd=hd)
    np.testing.assert_allclose(both.obs[-hd.tau.size:], hd.var)
    np.testing.assert_allclose(both.tau_h, hd.tau)
    short = deviation(np.arange(1000.0) ** 1.5 * 1e-9, 1.0, kind="mdev", alpha=0)
    with pytest.raises(ValueError, match="not of av's record"):
        JointLikelihood.from_curves(av, short)
    with pytest.raises(ValueError, match="MDEV curve"):
        JointLikelihood.from_curves(av, deviation(np.arange(2049.0), 1.0, kind="hdev", alpha=0))
    with pytest.raises(ValueError, match="names"):
        JointLikelihood.build([1.0], [2.0], 100, 1.0, names=("Q", "h2"))


@pytest.mark.slow
def test_posterior_holds_the_truth_and_maps_to_h():
    from noisefit.joint_posterior import adev_mdev_posterior

    av, md, params, extra = _record(n=8192, seed=7)
    post = adev_mdev_posterior(av, md, seed=1, max_steps=3000)
    assert post.method == "avar+mdev" and post.fit.tau_mdev[0] == 2.0
    # the 99.9% intervals hold the truth (a fixed seed; a wrong likelihood at n = 8192 misses
    # by many posterior widths)
    iv = post.interval(0.999)
    for name, true in (("Q", params.Q), ("N", params.N), ("FlickerPM.h1", extra[0].h1)):
        assert iv[name][0] < true < iv[name][1], (name, iv[name], true)
    # every term is many standard errors above its detection level: none an upper limit
    assert post.upper_limits == {"Q": False, "N": False, "FlickerPM.h1": False}
    # the check judges both curves; a true model flags a row with probability 0.01, so of
    # these 23 rows at most one (P(>= 2) = 0.02 under the truth; fixed seed)
    chk = post.predictive_check()
    assert set(chk["curve"]) == {"adev", "mdev"} and len(chk) == av.tau.size + md.tau.size - 1
    assert int(chk["misfit"].sum()) <= 1
    # the ADEV rows are the ADEV-alone check at the same draws: the gamma marginals need the
    # variances of the ADEV estimates, built twice (the joint tensor sums flicker PM over every
    # integer lag; the AVAR tensor's quadrature of its far field is good to 1e-5 relative,
    # noisefit.avar_flicker_pm), so they agree to that
    from noisefit.avar_model import ModelPredictive

    alone = ModelPredictive.check(post.predictive)
    np.testing.assert_allclose(chk["p_lower"][: av.tau.size], alone["p_lower"], rtol=1e-5)
    fr = clock.h_frame(post)          # h2 = 4 pi^2 Q^2 / f_h, f_h = 1/(2 tau0)
    assert fr.loc["h1", "imu_parameter"] == "FlickerPM.h1"
    q_hi = post.interval()["Q"][1]
    assert fr.loc["h2", "hi"] == pytest.approx(4 * np.pi**2 * q_hi**2 / 0.5, rel=1e-12)


@pytest.mark.slow
def test_joint_check_flags_a_missing_term_and_limits_an_absent_one():
    params, extra = clock.h_to_model({"h2": 1e-22, "h1": 3e-23, "h0": 1e-24}, f_h=0.5)
    # flicker FM (B) above white FM from tau ~ 10 s, a term the model QN + FlickerPM lacks:
    # the floor taus of both curves are many standard errors above the fitted curve
    p = NoiseParams(Q=params.Q, N=params.N, B=3e-13)
    x = np.concatenate([[0.0], np.cumsum(simulate(p, 8192, 1.0, seed=8, extra=extra))])
    chk = clock.posterior(x, 1.0, seed=1, steps=400).predictive_check()
    for curve in ("adev", "mdev"):
        rows = chk[chk["curve"] == curve]
        assert rows["misfit"][rows["tau"] >= 256].all(), rows
    # no white FM at all: N is an upper limit (its share is below one standard error at
    # every ADEV and MDEV tau), white PM and flicker PM stay values
    x = np.concatenate([[0.0], np.cumsum(simulate(NoiseParams(Q=params.Q), 8192, 1.0, seed=9,
                                                  extra=extra))])
    post = clock.posterior(x, 1.0, seed=1, steps=400)
    assert post.upper_limits == {"Q": False, "N": True, "FlickerPM.h1": False}
    assert post.interval()["N"][0] == 0.0



@pytest.mark.slow
def test_joint_posterior_starts_on_a_clock_far_from_its_model():
    # flicker FM at B = 3e-12, 10x the white FM, which QN + FlickerPM lacks: the floor taus
    # lie so far above every model curve of the prior box that the exact gamma tails
    # underflowed, the log-likelihood was -inf at the start point and at 25 of 32 start
    # walkers, and the start raised ("-inf around the start point"). With r* in the far
    # tail the posterior runs, flags the floor taus of both curves and does not assess Q, N.
    params, extra = clock.h_to_model({"h2": 1e-22, "h1": 3e-23, "h0": 1e-24}, f_h=0.5)
    p = NoiseParams(Q=params.Q, N=params.N, B=3e-12)
    x = np.concatenate([[0.0], np.cumsum(simulate(p, 8192, 1.0, seed=8, extra=extra))])
    post = clock.posterior(x, 1.0, seed=1, steps=60)
    chk = post.predictive_check()
    for curve in ("adev", "mdev"):
        rows = chk[chk["curve"] == curve]
        assert rows["misfit"][rows["tau"] >= 64].all(), rows
    summ = post.summary()
    assert not summ.loc["Q", "assessable"] and not summ.loc["N", "assessable"]

def test_clock_posterior_refuses_other_deviations():
    with pytest.raises(ValueError, match="deviations"):
        clock.posterior(np.zeros(100), 1.0, deviations=("hdev",))


@pytest.mark.slow
def test_clock_posterior_is_the_two_paths():
    from noisefit import avar_posterior
    from noisefit.joint_posterior import adev_mdev_posterior

    params, extra = clock.h_to_model({"h2": 1e-22, "h1": 3e-23, "h0": 1e-24}, f_h=0.5)
    x = np.concatenate([[0.0], np.cumsum(simulate(params, 2048, 1.0, seed=2, extra=extra))])
    av = allan_variance(x, 1.0, data_type="phase")
    md = deviation(x, 1.0, kind="mdev", data_type="phase", alpha=0)
    kw = dict(seed=3, steps=60)
    a = clock.posterior(x, 1.0, deviations=("adev",), **kw)
    b = avar_posterior(av, components="QN", extra=("FlickerPM",), **kw)
    np.testing.assert_array_equal(a.samples["Q"], b.samples["Q"])
    j = clock.posterior(x, 1.0, **kw)
    k = adev_mdev_posterior(av, md, **kw)
    np.testing.assert_array_equal(j.samples["FlickerPM.h1"], k.samples["FlickerPM.h1"])


@pytest.mark.slow
def test_adev_hdev_posterior_holds_the_truth():
    # white FM + random-walk FM + drift: HDEV sees no drift, ADEV does; the joint posterior's
    # 99.9% intervals hold the truth (fixed seed)
    p = NoiseParams(N=1e-11, K=3e-13, R=2e-15)
    x = np.concatenate([[0.0], np.cumsum(simulate(p, 8192, 1.0, seed=11))])
    post = clock.posterior(x, 1.0, deviations=("adev", "hdev"), components="NKR",
                           flicker_pm=False, seed=2, max_steps=3000)
    assert post.method == "avar+hdev" and post.fit.tau_mdev == () and len(post.fit.tau_hdev) > 5
    iv = post.interval(0.999)
    for name in ("N", "K", "R"):
        assert iv[name][0] < getattr(p, name) < iv[name][1], (name, iv[name])
