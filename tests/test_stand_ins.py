"""A Gauss-Markov bump that auto does not add must not leave a confident, wrong B (issue 11;
noisefit.avar_model_select.stand_in_limits). Judged against the simulation's truth."""

import warnings

import noisefit as nf
from noisefit import theory
from noisefit.sampler import ConvergenceWarning

DT = 0.01
N_SAMPLES = 60_000
# the study's MEMS-like base (benchmarks/study_real_sensors.py BASE)
BASE = nf.NoiseParams(Q=2e-4, N=0.01, B=2e-3, K=2e-4, R=0.0)


def _auto(p, extra, seed):
    y = nf.simulate(p, N_SAMPLES, DT, seed=seed, extra=extra)
    av = nf.allan_variance(y, DT, units="deg/s")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return av, nf.avar_posterior(av, components="auto", seed=seed, max_steps=2000)


def test_a_gauss_markov_bump_not_chosen_leaves_b_an_upper_limit_that_holds():
    # GM with Tc = 6.3 s carrying about half the AVAR at its peak (12 s), the study's "gm +
    # five" dataset of seed 4041: the data cannot tell the bump from a higher flicker floor
    gm = theory.GaussMarkov(5.2e-3, 6.3)
    av, post = _auto(BASE, (gm,), 4041)
    assert post.fit.chosen == ()           # auto does not add the GM here (BIC gain < 10)
    # eq. (14) alone puts the bump into B: its 90% interval lies above the true B
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        eq14 = nf.avar_posterior(av, seed=4041, max_steps=2000)
    assert not eq14.upper_limits["B"] and eq14.interval(0.9)["B"][0] > BASE.B
    lo, hi = post.interval(0.9)["B"]
    # reported B: covers the truth, or is an upper limit that the truth does not exceed
    assert hi >= BASE.B
    assert post.upper_limits["B"] or lo <= BASE.B
    if post.upper_limits["B"]:   # and no confident verdict on it
        assert post.fit.stand_ins and post.fit.stand_ins[0][0] == "B"
        v = nf.check_datasheet(post, bias_instability=f"<= {1.4 * 0.664 * BASE.B * 3600:.4g} deg/h")
        assert v["verdict"].iloc[0] != "inconsistent"   # the truth satisfies the claim


def test_a_long_flicker_floor_is_still_reported():
    # pure eq. (14) with the flicker plateau over about 2.8 decades (1-600 s): no GM bump can
    # imitate it, so B stays a two-sided interval and covers the truth
    p = BASE.replace(B=2e-2)
    _av, post = _auto(p, (), 1234)
    assert post.fit.chosen == ()
    assert post.fit.stand_ins == ()
    assert not post.upper_limits["B"]
    lo, hi = post.interval(0.9)["B"]
    assert lo <= p.B <= hi
