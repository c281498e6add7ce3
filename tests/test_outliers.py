"""Tests of noisefit.outliers: the false-alarm formula against Monte Carlo, recall on simulated
spikes (simulate's outliers=) over the issue's feature list, false positives on clean data
against the Gaussian-tail expectation, bursts, gaps, masking.

Expected false positives on clean data are Poisson with the mean the detector reports
(``expected_false``, n p with p the bivariate-Gaussian tail of the module docstring): 2e5
samples of white noise at the default threshold 6 give 0.047; the eq. (14) mixture below (rho
~0.57 through its Q term) 0.09. The tests allow at most 2 (P(>= 3) ~ 1e-4 at mean 0.09).
Recall: a spike of s robust sigma is missed with probability ~2 Phi((6 - s)/sqrt(2)), 0.5% at
s = 10 and nothing above 15; 300 spikes uniform on 10-50 sigma miss ~0.3 on average, so
recall >= 0.95 (15 misses) fails only for a broken detector.
"""

import json
import math

import numpy as np
import pytest
import scipy.stats

from noisefit import theory
from noisefit.avar import allan_variance
from noisefit.outliers import MAD_TO_SIGMA, Outliers, detect_outliers, false_alarm_probability, mask_outliers
from noisefit.params import NoiseParams
from noisefit.simulation import simulate

DT = 0.01
N_LONG = 200_000
EQ14 = NoiseParams(Q=1e-3, N=0.02, B=5e-3, K=2e-4, R=1e-6)


def test_mad_constant():
    assert MAD_TO_SIGMA == pytest.approx(1 / scipy.stats.norm.ppf(0.75), rel=1e-14)


@pytest.mark.parametrize("t,rho", [(2.5, 0.5), (3.0, 0.5), (3.0, 2 / 3), (4.0, 0.2)])
def test_false_alarm_formula_against_scipy(t, rho):
    # P(Z1 > h, Z2 > h) by inclusion-exclusion from scipy's bivariate normal CDF (Genz, abs
    # error ~1e-8 here: the tails are >= 1e-5)
    h = t / math.sqrt(2)
    cdf = scipy.stats.multivariate_normal(mean=[0, 0], cov=[[1, rho], [rho, 1]]).cdf([h, h])
    want = 2 * (1 - 2 * scipy.stats.norm.cdf(h) + cdf)
    assert false_alarm_probability(t, rho) == pytest.approx(want, rel=1e-4)


def test_false_alarm_rate_matches_monte_carlo():
    # at a low threshold the count is large enough to check n p (Poisson sd sqrt(n p)) for the
    # rule itself (same-sign differences to both neighbours over t sigma, counted here
    # directly): white noise (rho = 1/2) and pure quantization noise Q (rho = 2/3)
    t = 3.5
    for p, rho in ((NoiseParams(N=0.02), 0.5), (NoiseParams(Q=1e-3), 2 / 3)):
        y = simulate(p, 1_000_000, DT, seed=8)
        res = detect_outliers(y, DT, threshold=t, max_passes=1, max_run=1, block=None)
        assert res.rho == pytest.approx(rho, abs=0.005)         # sd ~ 1e-3
        sigma1 = math.sqrt(float(theory.avar(p, [DT], dt=DT)[0]))
        assert res.sigma == pytest.approx(sigma1, rel=0.01)
        a, b = y[1:-1] - y[:-2], y[1:-1] - y[2:]
        raw = int(np.sum((np.minimum(a, b) > t * res.sigma) | (np.maximum(a, b) < -t * res.sigma)))
        assert abs(raw - res.expected_false) < 4 * math.sqrt(res.expected_false), (raw, res.expected_false)
        # the detector flags these, less the lower of two adjacent ones (the local-maximum
        # rule; adjacent false alarms are common only in quantization noise)
        assert 0.85 * raw <= res.count <= raw + 2


def test_clean_eq14_data_has_almost_no_false_positives():
    y = simulate(EQ14, N_LONG, DT, seed=21)
    res = detect_outliers(y, DT)
    assert res.expected_false < 0.2
    assert res.count <= 2, res.summary()
    assert res.block_count <= 1, res.summary()
    # the robust sigma is the model ADEV at tau = dt
    assert res.sigma == pytest.approx(math.sqrt(float(theory.avar(EQ14, [DT], dt=DT)[0])), rel=0.02)


FEATURES = {
    "eq14": (EQ14, (), None),
    "moving average 8": (EQ14, (theory.MovingAverage(8),), None),
    "sinusoid 20% of peak": (EQ14, (theory.Sinusoid(0.02, 2.0),), None),
    "Gauss-Markov Tc = 10 s": (EQ14, (theory.GaussMarkov(0.01, 10.0),), None),
    "LSB 0.5 sd": (EQ14, (), 0.5 * 0.02 / math.sqrt(DT)),
    "LSB 1 sd": (NoiseParams(N=0.02), (), 1.0 * 0.02 / math.sqrt(DT)),
}


@pytest.mark.parametrize("name", list(FEATURES))
def test_recall_on_simulated_spikes(name):
    p, extra, lsb = FEATURES[name]
    kw = dict(extra=extra, lsb=lsb)
    clean = simulate(p, N_LONG, DT, seed=5, **kw)
    dirty = simulate(p, N_LONG, DT, seed=5, outliers=(300, (10, 50)), **kw)
    truth = np.flatnonzero(dirty != clean)
    assert truth.size == 300
    res = detect_outliers(dirty, DT)
    recall = np.isin(truth, res.indices).mean()
    false = np.setdiff1d(res.indices, truth).size
    assert recall >= 0.95, (name, recall, res.summary())
    assert false <= 3, (name, false, res.summary())
    # a clean run of the same model: near zero
    assert detect_outliers(clean, DT).count <= 3, name


def test_scores_times_and_json():
    y = simulate(NoiseParams(N=0.02), 10_000, DT, seed=3)
    sigma = 0.02 / math.sqrt(DT)
    y = y.copy()
    y[[100, 5000, 9998]] += np.array([20.0, -30.0, 40.0]) * sigma
    res = detect_outliers(y, DT)
    np.testing.assert_array_equal(res.indices, [100, 5000, 9998])
    np.testing.assert_allclose(res.times, np.array([100, 5000, 9998]) * DT)
    # scores: spike size minus the noise of the smaller difference (sd sqrt(2) sigma): 5 sd
    np.testing.assert_allclose(res.scores, [20, -30, 40], atol=5 * math.sqrt(2))
    assert res.count == 3 and res.fraction == pytest.approx(3e-4)
    assert res.beyond(25) == 2
    d = json.loads(json.dumps(res.as_dict()))
    assert d["count"] == 3 and d["indices"] == [100, 5000, 9998] and d["threshold"] == 6.0
    assert "3 outlier sample(s) beyond 6 robust sigma" in res.summary()


def test_edges_adjacent_spikes_and_steps():
    rng = np.random.default_rng(4)
    y = rng.standard_normal(5000)
    y[0] += 15.0                      # edge: one-sided
    y[-1] -= 15.0
    y[1000] += 40.0                   # a small spike next to a large one, same sign: the
    y[1001] += 12.0                   # second pass finds it after the first is replaced
    y[2000] += 20.0                   # opposite-sign neighbours
    y[2001] -= 20.0
    y[3000:] += 50.0                  # a step of the rate is not a spike
    res = detect_outliers(y, 1.0)
    assert {0, 4999, 1000, 1001, 2000, 2001} == set(res.indices.tolist()), res.indices
    assert res.passes >= 2


def test_slow_terms_do_not_trigger():
    # a strong random walk, a large ramp and a big slow sinusoid on small white noise
    p = NoiseParams(N=0.01, K=0.05, R=1.0)
    y = simulate(p, 50_000, DT, seed=6, extra=(theory.Sinusoid(50.0, 0.2), theory.GaussMarkov(5.0, 3.0)))
    res = detect_outliers(y, DT)
    assert res.count <= 2 and res.block_count <= 1, res.summary()


def test_burst_found_by_the_block_test():
    y = simulate(NoiseParams(N=0.02), 20_000, DT, seed=7)
    sigma = 0.02 / math.sqrt(DT)
    y = y.copy()
    # ten samples of 5 sigma: below the sample threshold (inside the run the neighbours are
    # as high), the block mean 50/16 sigma above its neighbours' (sd sigma/4): z ~ 12.5
    y[6400:6410] += 5.0 * sigma
    res = detect_outliers(y, DT, block=16)
    assert res.count == 0
    assert res.block_starts.tolist() == [6400]
    assert res.block_scores[0] > 6
    masked = mask_outliers(y, res, blocks=True)
    assert np.isnan(masked[6400:6416]).all() and np.isfinite(masked[:6400]).all()
    assert np.isfinite(masked[6416:]).all()
    # block test off
    assert detect_outliers(y, DT, block=None).block is None


def test_gaps_are_tolerated():
    rng = np.random.default_rng(9)
    y = rng.standard_normal(4000)
    y[500:510] = np.nan
    y[1500] += 25.0
    y[510] += 25.0                    # right after the gap: tested on its one side
    y[3000] += 30.0
    y[2999] = np.nan                  # the same, before a one-sample gap
    res = detect_outliers(y, 1.0)
    assert res.indices.tolist() == [510, 1500, 3000]
    masked = mask_outliers(y, res)
    assert np.isnan(masked).sum() == 10 + 1 + 3


def test_mask_returns_a_copy_and_masked_avar_recovers_the_clean_one():
    p = NoiseParams(N=0.02, K=2e-4)
    clean = simulate(p, N_LONG, DT, seed=13)
    dirty = simulate(p, N_LONG, DT, seed=13, outliers=(300, (10, 50)))
    keep = dirty.copy()
    res = detect_outliers(dirty, DT)
    masked = mask_outliers(dirty, res)
    np.testing.assert_array_equal(dirty, keep)                 # the input is not changed
    assert np.isnan(masked).sum() == res.count
    np.testing.assert_array_equal(masked[~np.isnan(masked)], dirty[~np.isnan(masked)])
    taus = DT * np.array([1, 4, 16])
    a_clean = allan_variance(clean, DT, taus=taus, alpha=0).avar
    a_dirty = allan_variance(dirty, DT, taus=taus, alpha=0).avar
    a_mask = allan_variance(masked, DT, taus=taus, alpha=0).avar
    assert np.all(a_dirty > 2 * a_clean)                          # the spikes dominate
    np.testing.assert_allclose(a_mask, a_clean, rtol=0.03)       # ~1% of windows removed


def test_bad_input():
    y = np.random.default_rng(0).standard_normal(100)
    res = detect_outliers(y, 1.0)
    assert isinstance(res, Outliers)
    with pytest.raises(ValueError, match="threshold"):
        detect_outliers(y, 1.0, threshold=0)
    with pytest.raises(TypeError, match="threshold"):
        detect_outliers(y, 1.0, threshold="6")
    with pytest.raises(ValueError, match="dt"):
        detect_outliers(y, 0.0)
    with pytest.raises(ValueError, match="block"):
        detect_outliers(y, 1.0, block=1)
    with pytest.raises(ValueError, match="constant"):
        detect_outliers(np.ones(100), 1.0)
    with pytest.raises(ValueError, match="at least 3"):
        detect_outliers([1.0, 2.0], 1.0)
    with pytest.raises(ValueError, match="per channel"):
        detect_outliers(np.zeros((10, 2)), 1.0)
    with pytest.raises(ValueError, match="infinite"):
        detect_outliers(np.r_[y, np.inf], 1.0)
    with pytest.raises(ValueError, match="same series"):
        mask_outliers(y[:50], res)
    with pytest.raises(TypeError, match="detect_outliers"):
        mask_outliers(y, {"indices": []})
    with pytest.raises(ValueError, match="rho"):
        false_alarm_probability(6.0, 1.0)


def _octave_reach(masked: np.ndarray, dt: float) -> float:
    """The longest octave tau (s) before the first with fewer than two overlapping windows of
    2m samples free of NaN, counted directly (cumulative sum of the NaN indicator)."""
    bad = np.concatenate([[0], np.cumsum(np.isnan(masked))])
    m, last = 1, None
    while masked.size >= 2 * m + 1:
        free = np.count_nonzero(bad[2 * m:] - bad[:-2 * m] == 0)
        if free < 2:
            break
        last, m = m * dt, 2 * m
    return last


def test_analyze_says_where_masked_spikes_end_the_curve():
    """`noisefit analyze --outliers mask`: 120 spikes scattered over 40,000 samples leave no
    NaN-free window beyond a few seconds; the channel's notes give that tau (counted here
    from the mask) against the 163.84 s of the record, and say nothing of it when the spikes
    are only reported or too few to shorten the curve."""
    from noisefit.cli_analyze import fit_channel

    n, dt = 40_000, 0.01
    y = simulate(NoiseParams(N=0.01), n, dt, seed=11, outliers=(120, 30.0))
    kw = dict(components="QNBKR", seed=0, quick=True, progress=False, log=lambda s: None,
              claims=[])
    ch = fit_channel("g", y, dt, "deg/s", ("slope",), outliers="mask", **kw)
    masked = y.copy()
    masked[detect_outliers(y, dt).indices] = np.nan
    reach = _octave_reach(masked, dt)
    full = dt * 2 ** 14          # floor(log2((40000 - 1) / 2)) = 14
    assert reach < full / 8
    note = [t for t in ch.notes if "end the Allan variance" in t]
    assert len(note) == 1 and f"tau = {reach:.4g} s" in note[0] and f"{full:.4g} s" in note[0]
    assert ch.av.tau[-1] == pytest.approx(reach)
    reported = fit_channel("g", y, dt, "deg/s", ("slope",), outliers="report", **kw)
    assert not any("end the Allan variance" in t for t in reported.notes)
    few = simulate(NoiseParams(N=0.01), n, dt, seed=11, outliers=(2, 30.0))
    ch2 = fit_channel("g", few, dt, "deg/s", ("slope",), outliers="mask", **kw)
    assert not any("end the Allan variance" in t for t in ch2.notes)
