"""Tests of noisefit.simulate: exact structure of each component, and Monte Carlo means of the
empirical AVAR against noisefit.theory with dt.

Monte Carlo tolerance: the replicates are independent channels, so the standard error of the
mean AVAR at each tau is the sample std of the replicates / sqrt(reps); every tested tau must
agree within 3 standard errors (fixed seeds). With ~50 comparisons a correct simulator would
fail one by chance with probability ~10% for an arbitrary seed; the seeds are fixed, and the
biases these tests exist to catch (the eq. (14) flicker asymptote at m = 1 is 44% low, a
point-sampled Wiener term adds K^2 dt^2/(6 tau), a wrong dt scaling) are tens to hundreds of
standard errors.
"""

import math

import numpy as np
import pytest
import scipy.signal

from noisefit import theory
from noisefit.avar import allan_variance
from noisefit.params import NoiseParams
from noisefit.simulation import simulate

DT = 0.1
N_SAMPLES = 2048
REPS = 400


def _mc_avar(y, dt, **kw):
    """Mean and standard error over channels of the empirical AVAR (alpha fixed: the edf is
    not used here, only the point estimates). allan_variance refuses more channels than
    samples (a transposed array's sign), so short records go in blocks of n channels."""
    n, reps = y.shape
    blocks = [allan_variance(y[:, j:j + n], dt, taus="octave", alpha=0, **kw)
              for j in range(0, reps, n)]
    avar = np.concatenate([b.avar for b in blocks], axis=1)
    return blocks[0], avar.mean(axis=1), avar.std(axis=1, ddof=1) / math.sqrt(reps)


# ------------------------------------------------------------------- shapes, seeds, structure


def test_shapes_dtype_and_seeds():
    p = NoiseParams(Q=1e-3, N=1e-2, B=1e-3, K=1e-4, R=1e-5)
    y = simulate(p, 100, 0.01, seed=1)
    assert y.shape == (100,) and y.dtype == np.float64
    np.testing.assert_array_equal(y, simulate(p, 100, 0.01, seed=1))
    assert not np.array_equal(y, simulate(p, 100, 0.01, seed=2))
    y3 = simulate(p, 100, 0.01, seed=np.random.default_rng(1), channels=3)
    assert y3.shape == (100, 3) and y3.flags.c_contiguous
    assert simulate(p, 100, 0.01, seed=1, channels=1).shape == (100, 1)
    assert np.all(np.isfinite(y3))


def test_zero_and_none_add_nothing_and_ramp_is_exact():
    np.testing.assert_array_equal(simulate(NoiseParams(), 10, 0.5, seed=0), 0.0)
    np.testing.assert_array_equal(simulate(NoiseParams(Q=None, N=None, B=None, K=None, R=None), 10, 0.5), 0.0)
    y = simulate(NoiseParams(R=2.0), 5, 0.5, seed=0, channels=2)
    want = 2.0 * (np.arange(5) + 0.5) * 0.5          # interval means of R t
    np.testing.assert_allclose(y, np.column_stack([want, want]), rtol=1e-15)


def test_components_have_their_own_streams():
    # switching B and R on leaves the N and K realisations unchanged
    base = simulate(NoiseParams(N=0.1, K=0.01), 500, 0.1, seed=7)
    more = simulate(NoiseParams(N=0.1, K=0.01, B=0.2, R=0.0), 500, 0.1, seed=7)
    flicker = simulate(NoiseParams(B=0.2), 500, 0.1, seed=7)
    np.testing.assert_allclose(more, base + flicker, rtol=1e-12, atol=1e-12)


def test_channels_are_independent():
    y = simulate(NoiseParams(N=1.0, B=1.0, K=0.1), 4096, 1.0, seed=3, channels=4)
    d = np.diff(y, axis=0)
    corr = np.corrcoef(d.T)
    # correlation of 4095 independent-ish pairs: sd ~ 1/sqrt(4095) = 0.016; 5 sd
    assert np.all(np.abs(corr[np.triu_indices(4, 1)]) < 0.08)


def test_flicker_increments_autocovariance():
    # the increments must have the Kasdin d = 1/2 autocovariance -4 B^2 / (pi (4 k^2 - 1))
    B = 0.5
    y = simulate(NoiseParams(B=B), 1024, 1.0, seed=11, channels=2000)
    d = np.diff(y, axis=0)
    for k in range(6):
        c = (d[k:] * d[: d.shape[0] - k]).mean(axis=0)      # one estimate per channel
        want = -4 * B**2 / (math.pi * (4 * k * k - 1))
        se = c.std(ddof=1) / math.sqrt(c.size)
        assert abs(c.mean() - want) < 3 * se, k


def test_wiener_samples_are_interval_means():
    # Var of the mean of a Wiener rate (from 0) over [k dt, (k+1) dt] is K^2 dt (k + 1/3);
    # a point sample at k dt would give K^2 dt k. Sample variance over 20000 channels:
    # relative se sqrt(2/20000) = 1%; 4% tolerance.
    K, dt = 0.3, 0.25
    y = simulate(NoiseParams(K=K), 40, dt, seed=5, channels=20000)
    for k in (0, 1, 39):
        assert y[k].var() == pytest.approx(K**2 * dt * (k + 1 / 3), rel=0.04), k


def test_quantization_integrates_to_white_angle():
    # dt * cumsum(y) = Q (e[k+1] - e[0]): variance 2 Q^2 at every k, independent of k
    Q, dt = 0.2, 0.01
    y = simulate(NoiseParams(Q=Q), 50, dt, seed=2, channels=20000)
    theta = dt * np.cumsum(y, axis=0)
    for k in (0, 10, 49):
        assert theta[k].var() == pytest.approx(2 * Q**2, rel=0.04), k   # 1% relative se


# ------------------------------------------------------------------- Monte Carlo vs theory


@pytest.mark.parametrize("name,value", [("Q", 0.3), ("N", 0.5), ("B", 0.7), ("K", 0.2)])
def test_monte_carlo_avar_per_component(name, value):
    p = NoiseParams(**{name: value})
    y = simulate(p, N_SAMPLES, DT, seed=101, channels=REPS)
    av, mean, se = _mc_avar(y, DT)
    assert av.m[0] == 1 and av.m[-1] == 512            # m = 1, 2, 4, ..., 512
    want = np.asarray(theory.avar(p, av.tau, dt=DT))
    z = (mean - want) / se
    assert np.all(np.abs(z) < 3), dict(zip(av.m.tolist(), np.round(z, 2).tolist()))


def test_monte_carlo_flicker_excess_at_small_m():
    # the discrete theory at m = 1, 2, 4 (x1.44, x1.15, x1.05 over eq. (14)) and the
    # non-overlapping estimator, with more replicates at short taus
    p = NoiseParams(B=0.7)
    y = simulate(p, 256, DT, seed=202, channels=4000)
    for overlapping in (True, False):
        av, mean, se = _mc_avar(y, DT, overlapping=overlapping)
        exact = np.asarray(theory.avar(p, av.tau, dt=DT))
        z = (mean - exact) / se
        assert np.all(np.abs(z) < 3), (overlapping, np.round(z, 2))
    # the same data reject the eq. (14) asymptote at m = 1, 2, 4 by far
    asymptote = np.asarray(theory.avar(p, av.tau))
    z14 = (mean - asymptote) / se
    assert np.all(z14[:3] > 10), np.round(z14[:3], 1)


def test_monte_carlo_all_components_together():
    p = NoiseParams(Q=0.02, N=0.05, B=0.03, K=0.004, R=1e-4)
    y = simulate(p, N_SAMPLES, DT, seed=303, channels=REPS)
    av, mean, se = _mc_avar(y, DT)
    want = np.asarray(theory.avar(p, av.tau, dt=DT))
    z = (mean - want) / se
    assert np.all(np.abs(z) < 3), np.round(z, 2)


def test_ramp_avar_is_exact():
    p = NoiseParams(R=0.05)
    y = simulate(p, N_SAMPLES, DT, seed=0)
    av = allan_variance(y, DT, taus="octave", alpha=0)
    # deterministic: no MC error, only rounding (the cumulative sum of ~1e3 terms)
    np.testing.assert_allclose(av.avar, np.asarray(theory.avar(p, av.tau, dt=DT)), rtol=1e-10)


@pytest.mark.parametrize("T_over_dt", [0.5, 8.0, 200.0])
def test_monte_carlo_ar1_gauss_markov(T_over_dt):
    # stationary AR(1) drawn here (x[0] ~ N(0, sigma^2), then x[k] = phi x[k-1] + w[k]) as an
    # independent generator; its AVAR must be theory.gauss_markov_avar(..., dt=dt)
    sigma, dt = 0.8, DT
    T = T_over_dt * dt
    phi = math.exp(-dt / T)
    rng = np.random.default_rng(404)
    w = rng.standard_normal((N_SAMPLES, REPS))
    w[1:] *= sigma * math.sqrt(1 - phi**2)
    w[0] *= sigma
    x = scipy.signal.lfilter([1.0], [1.0, -phi], w, axis=0)
    av, mean, se = _mc_avar(x, dt)
    want = np.asarray(theory.gauss_markov_avar(sigma, T, av.tau, dt=dt))
    z = (mean - want) / se
    assert np.all(np.abs(z) < 3), np.round(z, 2)


# ------------------------------------------------------------------- bad input


def test_bad_input():
    p = NoiseParams(N=1.0)
    with pytest.raises(ValueError, match="n = 1"):
        simulate(p, 1, 0.1)
    with pytest.raises(TypeError, match="n must be an integer"):
        simulate(p, 100.0, 0.1)
    with pytest.raises(TypeError, match="n must be an integer"):
        simulate(p, True, 0.1)
    for dt in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt"):
            simulate(p, 10, dt)
    with pytest.raises(TypeError, match="dt"):
        simulate(p, 10, "0.1")
    with pytest.raises(ValueError, match="channels"):
        simulate(p, 10, 0.1, channels=0)
    with pytest.raises(TypeError, match="params"):
        simulate({"N": 1.0}, 10, 0.1)
    with pytest.raises(ValueError, match="negative"):
        simulate(NoiseParams(B=-1.0), 10, 0.1)
    with pytest.raises(TypeError, match="params.N"):
        simulate(NoiseParams(N=np.array([1.0, 2.0])), 10, 0.1)
    with pytest.raises(TypeError, match="seed"):
        simulate(p, 10, 0.1, seed="abc")
