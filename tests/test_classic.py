"""Tests of noisefit.classic: slope_fit (IEEE 952 Annex C), lsq_fit (NNLS of eq. (14)), Estimate.

Oracles: the truth of simulations (noisefit.simulate), with the tolerance taken from the
interval the estimator reports or from its standard error; the allan-variance package
(``estimate_parameters``) for the relative-weight fit; eq. (14) itself for noiseless curves.
"""

import dataclasses
import math

import allan_variance as peer
import numpy as np
import pytest

from noisefit.avar import AllanVariance, allan_variance
from noisefit.classic import Estimate, lsq_fit, slope_fit
from noisefit.params import BI_FACTOR, NAMES, NoiseParams
from noisefit.simulation import simulate
from noisefit.theory import avar as theory_avar

DT = 0.1


def _single(name, value):
    return NoiseParams(**{n: (value if n == name else 0.0) for n in NAMES})


# ----------------------------------------------------------------------------- slope_fit


@pytest.mark.parametrize("name, value", [("Q", 1e-3), ("N", 1e-2), ("B", 1e-3), ("K", 1e-3),
                                         ("R", 1e-4)])
def test_slope_fit_single_component_within_its_interval(name, value):
    # 2^18 samples of one component: the whole curve is that term's region. Tolerance: the
    # 90% interval slope_fit reports (from the chi-square intervals over the region).
    truth = _single(name, value)
    av = allan_variance(simulate(truth, 2**18, DT, seed=11), DT)
    if name == "B":
        # the simulator's discrete flicker (Kasdin d = 1/2) exceeds eq. (14) by 44%, 15%, 5%
        # and 1.5% at m = 1, 2, 4, 8 (design.md), which no flicker line can follow: read from m = 16
        av = av.select(tau_min=16 * DT)
    est = slope_fit(av)
    lo, hi = est.intervals[name]
    assert lo <= value <= hi
    assert lo <= getattr(est.params, name) <= hi
    assert est.diagnostics.regions[name].size >= 5  # a line over many taus, not one point


def test_slope_fit_five_well_separated_terms():
    # Crossovers (AVAR of neighbours equal) at tau = 2^3, 2^7, 2^11.5, 2^14.5 s with dt = 1 s
    # and 2^22 samples: every term has a region. Tolerance 20% (the figure); over
    # seeds 0-7 of this set-up 7 pass, the eighth misses R (the last octaves have edf < 10).
    n = 2**22
    t_qn, t_nb, t_bk, t_kr = 2**3, 2**7, 2**11.5, 2**14.5
    N = 1.0
    Q = N * math.sqrt(t_qn / 3)
    B = N / math.sqrt(2 * math.log(2) / math.pi * t_nb)
    K = B * math.sqrt(3 * 2 * math.log(2) / math.pi / t_bk)
    R = K * math.sqrt(2 / (3 * t_kr))
    truth = NoiseParams(Q=Q, N=N, B=B, K=K, R=R)
    av = allan_variance(simulate(truth, n, 1.0, seed=0), 1.0)
    est = slope_fit(av)
    for name in NAMES:
        value = getattr(est.params, name)
        assert value is not None, (name, est.diagnostics.reasons.get(name))
        assert abs(value / getattr(truth, name) - 1) < 0.2, name
    # the regions come in the order of the terms and do not overlap
    ends = [(est.diagnostics.regions[n].min(), est.diagnostics.regions[n].max()) for n in NAMES]
    assert all(a[1] < b[0] for a, b in zip(ends, ends[1:]))
    # the slope lines are there for plotting and read off at the IEEE taus
    assert est.diagnostics.lines["N"]["read_tau"] == 1.0
    assert est.diagnostics.lines["K"]["read_tau"] == 3.0
    assert est.diagnostics.lines["Q"]["read_tau"] == pytest.approx(math.sqrt(3))
    assert est.diagnostics.lines["R"]["read_tau"] == pytest.approx(math.sqrt(2))


def test_slope_fit_no_flat_region_means_b_not_identified():
    # White noise plus random walk crossing at tau_c = sqrt(3) N / K = 2 s, where the 2^20-sample
    # record's intervals are ~1%: the V at the crossing is no floor, so B is None (never 0)
    # with a reason, while N and K are found (truth inside their 90% intervals).
    N = 1e-2
    K = math.sqrt(3) * N / 2.0
    truth = NoiseParams(N=N, K=K)
    av = allan_variance(simulate(truth, 2**20, 0.01, seed=5), 0.01)
    est = slope_fit(av)
    assert est.params.B is None
    assert "slope" in est.diagnostics.reasons["B"]
    # no number, but the bound the curve implies: the upper 90% limit at the minimum / 0.664
    lo, hi = est.intervals["B"]
    assert lo == 0.0 and est.upper_limits["B"]
    assert hi == pytest.approx(np.min(av.ci(0.9)[1]) / BI_FACTOR, rel=1e-12)
    assert est.diagnostics.bounds["B"]["min_adev_reading"] == pytest.approx(
        np.min(av.adev) / BI_FACTOR, rel=1e-12)
    for name in "NK":
        lo, hi = est.intervals[name]
        assert lo <= getattr(truth, name) <= hi, name
    # printed as the bound it is, with the reason that there is no number
    b_line = next(line for line in str(est).splitlines() if line.strip().startswith("B "))
    assert b_line.split()[1] == "<" and float(b_line.split()[2]) == pytest.approx(est.intervals["B"][1], rel=1e-3)


def test_slope_fit_tangent_bound_by_hand():
    # Pure white noise on a noiseless curve: N has a region, every other term gets the highest
    # line of its slope under the 90% upper limits, read at the IEEE tau. Oracle by hand:
    # ADEV_K = K sqrt(tau/3) <= hi(tau) for all tau -> K = min hi sqrt(3/tau); Q: ADEV_Q =
    # sqrt(3) Q / tau -> Q = min hi tau / sqrt 3; R: ADEV_R = R tau / sqrt 2 -> R = min hi
    # sqrt 2 / tau; B = min hi / 0.664.
    tau = 0.01 * 2.0 ** np.arange(18)
    av = AllanVariance.from_curve(tau, 1e-4 / tau, 2**20, 0.01)
    est = slope_fit(av)
    hi = av.ci(0.9)[1]
    expect = {"Q": np.min(hi * tau / math.sqrt(3)), "B": np.min(hi) / BI_FACTOR,
              "K": np.min(hi * np.sqrt(3 / tau)), "R": np.min(hi * math.sqrt(2) / tau)}
    assert est.params.N == pytest.approx(1e-2, rel=1e-6) and not est.upper_limits["N"]
    for name, b in expect.items():
        assert getattr(est.params, name) is None, name
        assert est.upper_limits[name], name
        assert est.intervals[name] == (0.0, pytest.approx(b, rel=1e-9)), name
        assert est.diagnostics.bounds[name]["bound"] == pytest.approx(b, rel=1e-9)
        assert "upper bound" in est.diagnostics.reasons[name]
    # the level is the estimate's: a 0.5 level gives tighter bounds
    assert slope_fit(av, level=0.5).intervals["K"][1] < est.intervals["K"][1]


def test_slope_fit_bounds_cover_simulated_truths():
    # N + B + K sensors where K (and often B) has no region over the last octaves, and Q, R
    # absent: every bound must be at or above the truth (the term's ADEV lies below the total
    # everywhere; each limit is a one-sided 95% bound). 8 seeds, short records.
    n_bounds = 0
    for seed in range(8):
        truth = NoiseParams(N=3e-3, B=4e-4, K=3e-5 * (1 + seed))
        av = allan_variance(simulate(truth, 2**17, 0.01, seed=seed), 0.01)
        est = slope_fit(av)
        for name in NAMES:
            if est.upper_limits[name]:
                assert getattr(est.params, name) is None
                assert getattr(truth, name) <= est.intervals[name][1], (seed, name)
                n_bounds += 1
    assert n_bounds >= 16


def test_slope_fit_bound_in_compare():
    # compare() reads a bound like the posterior's upper limits: no value, lo = 0, covered
    # when truth <= hi
    from noisefit.comparison import compare

    truth = NoiseParams(N=1e-2, K=1e-4)
    av = allan_variance(simulate(truth, 2**16, 0.01, seed=1), 0.01)
    est = slope_fit(av)
    df = compare(est, truth=truth)
    r = df.loc[("R", "slope_fit")]
    assert r["upper_limit"] and not r["identified"] and r["lo"] == 0.0 and r["covered"]
    assert r["hi"] == est.intervals["R"][1]


def test_slope_fit_plain_reading_is_raised_by_neighbours():
    # On the noiseless eq. (14) curve of N + B the plain reading of N is raised by B; refine
    # subtracts B's line. Oracle: eq. (14) itself (the exact curve), tolerance 1e-3.
    truth = NoiseParams(N=1e-2, B=1e-3)
    tau = 0.01 * 2.0 ** np.arange(22)
    av = AllanVariance.from_curve(tau, np.asarray(theory_avar(truth, tau)), 2**26, 0.01)
    plain = slope_fit(av, components="NB", refine=False)
    refined = slope_fit(av, components="NB")
    assert plain.method == "slope_fit[plain]" and refined.method == "slope_fit"
    assert plain.params.N > 1.01 * truth.N
    assert refined.params.N == pytest.approx(truth.N, rel=1e-3)
    assert refined.params.B == pytest.approx(truth.B, rel=1e-3)
    # components left out are fixed at 0, not "not identified"
    assert refined.params.Q == 0.0 and refined.intervals["Q"] is None


# ----------------------------------------------------------------------------- lsq_fit


@pytest.fixture(scope="module")
def av_five():
    truth = NoiseParams(Q=3e-4, N=3e-3, B=1e-3, K=1e-4, R=1e-6)
    return truth, allan_variance(simulate(truth, 2**18, 0.01, seed=3), 0.01, units="deg/s")


@pytest.mark.parametrize("components, effects", [
    ("QNBKR", None),
    ("NBK", ["white", "flicker", "walk"]),
    ("NK", ["white", "walk"]),
])
def test_lsq_relative_equals_allan_variance_package(av_five, components, effects):
    # Oracle: allan_variance.estimate_parameters on the same curve; its parameters are ours
    # (quantization = Q, white = N, flicker = B, walk = K, ramp = R, same eq. (14) coefficients).
    _, av = av_five
    est = lsq_fit(av, components=components, weights="relative")
    ref, _ = peer.estimate_parameters(av.tau, av.avar, effects=effects)
    names = {"quantization": "Q", "white": "N", "flicker": "B", "walk": "K", "ramp": "R"}
    for key, value in ref.items():
        ours = getattr(est.params, names[key])
        if value == 0:
            assert ours == 0
        else:
            assert ours == pytest.approx(float(value), rel=1e-6, abs=0)


def test_lsq_exact_on_noiseless_curve():
    # Oracle: eq. (14); NNLS of the exact curve must return the parameters for both weightings.
    truth = NoiseParams(Q=2e-4, N=3e-3, B=1e-3, K=1e-4, R=2e-6)
    tau = 0.01 * 2.0 ** np.arange(20)
    av = AllanVariance.from_curve(tau, np.asarray(theory_avar(truth, tau)), 2**22, 0.01)
    for weights in ("edf", "relative"):
        est = lsq_fit(av, weights=weights)
        for name in NAMES:
            assert getattr(est.params, name) == pytest.approx(getattr(truth, name), rel=1e-7)


def test_lsq_edf_recovers_truth(av_five):
    # Tolerance: 4 linearised standard errors, inflated by 1.8 for the correlation between
    # taus that the linearisation ignores (design.md); N and B are the well-measured terms.
    truth, av = av_five
    est = lsq_fit(av, weights="edf")
    cov = est.diagnostics.covariance
    comps = est.diagnostics.components
    for name in "NB":
        k = comps.index(name)
        th2 = getattr(truth, name) ** 2
        assert abs(est.diagnostics.theta2[k] - th2) < 4 * 1.8 * math.sqrt(cov[k, k]), name
    assert est.diagnostics.iterations < 50  # the reweighting at the model converged
    lo, hi = est.intervals["N"]
    assert lo < est.params.N < hi
    # a one-sided term is one the NNLS put at its bound, with interval (0, hi), hi > 0; any
    # other term has a positive value inside its interval
    for n in est.diagnostics.components:
        lo, hi = est.intervals[n]
        v = getattr(est.params, n)
        assert hi > 0 and (lo == v == 0.0 if est.upper_limits[n] else lo <= v <= hi and v > 0), n


def test_lsq_bootstrap_reproducible():
    truth = NoiseParams(N=3e-3, K=1e-4)
    av = allan_variance(simulate(truth, 2**13, 0.01, seed=2), 0.01)
    a = lsq_fit(av, components="NK", bootstrap=12, seed=7)
    b = lsq_fit(av, components="NK", bootstrap=12, seed=7)
    assert a.method == "lsq_fit[edf]+bootstrap"
    assert a.diagnostics.bootstrap.shape == (12, 2)
    np.testing.assert_array_equal(a.diagnostics.bootstrap, b.diagnostics.bootstrap)
    # percentile interval of refits simulated from the fit: brackets the fitted N
    lo, hi = a.intervals["N"]
    assert lo < a.params.N < hi
    assert a.intervals["Q"] is None and a.params.Q == 0.0


# ----------------------------------------------------------------------------- Estimate


def test_estimate_table_and_datasheet_units(av_five):
    _, av = av_five
    est = lsq_fit(av)
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.method = "x"
    assert isinstance(est, Estimate)
    sheet = est.to_frame(datasheet=True)
    # closed forms (design.md table): ARW = 60 N deg/sqrt(h); BI (ADEV floor) = 0.664 B deg/h
    assert sheet.loc["N", "quantity"] == "arw"
    assert sheet.loc["N", "value"] == pytest.approx(60 * est.params.N, rel=1e-12)
    assert sheet.loc["N", "unit"] == "deg/sqrt(h)"
    assert sheet.loc["B", "value"] == pytest.approx(3600 * BI_FACTOR * est.params.B, rel=1e-12)
    assert sheet.loc["K", "value"] == pytest.approx(216000 * est.params.K, rel=1e-12)
    rate = est.to_frame()
    assert rate.loc["N", "unit"] == "(deg/s)*sqrt(s)"
    text = str(est)
    assert "lsq_fit[edf]" in text and "deg/sqrt(h)" in text and "bias_instability" in text


# ----------------------------------------------------------------------------- bad input


def test_bad_input():
    truth = NoiseParams(N=1e-2)
    av = allan_variance(simulate(truth, 4096, 0.1, seed=1), 0.1)
    with pytest.raises(TypeError, match="AllanVariance"):
        slope_fit(av.avar)
    with pytest.raises(TypeError, match="AllanVariance"):
        lsq_fit({"tau": av.tau, "avar": av.avar})
    with pytest.raises(ValueError, match="unknown component"):
        slope_fit(av, components="QNX")
    with pytest.raises(ValueError, match="unknown component"):
        lsq_fit(av, components="NZ")
    short = AllanVariance.from_curve([0.1, 0.2], [1e-3, 5e-4], 1000, 0.1)
    with pytest.raises(ValueError, match="at least 3"):
        slope_fit(short)
    with pytest.raises(ValueError, match="at least 6"):
        lsq_fit(av.select(tau_max=0.8))
    y2 = simulate(truth, 4096, 0.1, seed=1, channels=2)
    with pytest.raises(ValueError, match="channel"):
        lsq_fit(allan_variance(y2, 0.1))
    with pytest.raises(ValueError, match="weights"):
        lsq_fit(av, weights="chi2")
    with pytest.raises(ValueError, match="bootstrap"):
        lsq_fit(av, bootstrap=-1)
    with pytest.raises(ValueError, match="level"):
        slope_fit(av, level=1.5)
    with pytest.raises(TypeError, match="refine"):
        slope_fit(av, refine="yes")


def test_weighted_nnls_falls_back_when_lawson_hanson_gives_up(monkeypatch):
    # Oracle: scipy's Lawson-Hanson NNLS on a well-posed problem. Where it raises its
    # "Maximum number of iterations reached" (it did on a real ADIS16405 curve in the model
    # start), the bounded-variable least squares must give the same non-negative solution.
    import scipy.optimize

    from noisefit.lsq import weighted_nnls

    rng = np.random.default_rng(5)
    A = np.abs(rng.normal(size=(20, 5))) * np.logspace(-6, 2, 5)
    b = A @ np.array([1.0, 0.0, 2.0, 0.5, 0.0]) + 0.01 * rng.normal(size=20) * A.sum(axis=1)
    sigma = 0.1 * np.abs(b) + 1e-12
    want = weighted_nnls(A, b, sigma)

    def gives_up(*a, **k):
        raise RuntimeError("Maximum number of iterations reached.")

    monkeypatch.setattr(scipy.optimize, "nnls", gives_up)
    got = weighted_nnls(A, b, sigma)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-12 * np.max(want))
    assert np.all(got >= 0)
