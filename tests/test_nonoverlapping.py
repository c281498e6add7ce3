"""The non-overlapping AVAR: its exact covariance tensor, the posterior on a non-overlapping
curve, and curves read from allan_variance_ros's allan_variance.csv.

Oracles: the literal double sum over every pair of terms (s, t) (covariance_bruteforce with
overlapping=False); Monte Carlo covariances of simulated non-overlapping AVAR estimates
(tolerance from the Monte Carlo standard error); the ROS tool's own averaging rule written out
in numpy below (bins of int(k 0.1 rate) samples, ADEV of the bin means)."""

import math

import numpy as np
import pytest

import noisefit as nf
from noisefit import avar_likelihood as al
from noisefit.avar_path import avar_posterior
from noisefit.avar_tensor_nonoverlapping import pairs_nonoverlapping
from noisefit.io import read_curve
from noisefit.params import NAMES

# the function: nf.avar_posterior is the submodule once anything imports
# noisefit.avar_posterior (test_plot.py does), so the tests import it by name


def _theta(p):
    return np.array([[getattr(p, n) for n in NAMES]], dtype=float)


def test_pair_counts_match_enumeration():
    rng = np.random.default_rng(0)
    for _ in range(30):
        mi, mj = (int(v) for v in rng.integers(1, 40, size=2))
        Mi, Mj = (int(v) for v in rng.integers(1, 60, size=2))
        every = (np.arange(Mj)[None, :] * mj - np.arange(Mi)[:, None] * mi).ravel()
        lag, cnt = np.unique(every, return_counts=True)
        L = np.arange(lag.min() - 3, lag.max() + 4)
        want = np.zeros(L.size, dtype=np.int64)
        want[np.searchsorted(L, lag)] = cnt
        np.testing.assert_array_equal(pairs_nonoverlapping(L, mi, mj, Mi, Mj), want)


def test_nonoverlapping_tensor_matches_bruteforce_sum():
    # Exact (counts in closed form) within the compact support and 16 min(m) beyond it; the
    # flicker tail beyond as an integral (row by row where a tau has few terms, against the
    # pair density otherwise). Measured: 1e-11 of the diagonal scale for Q, N, K and their
    # cross terms, 9e-8 for flicker-flicker, 1e-8 for flicker-ramp.
    n, dt = 1500, 0.01
    m = np.array([1, 2, 3, 7, 16, 64, 100, 256, 499])
    T = al.covariance_tensor_nonoverlapping(m, n, dt)
    Tb = al.covariance_bruteforce(m, n, dt, overlapping=False)
    iB = NAMES.index("B")
    for c in range(5):
        for d in range(5):
            scale = np.sqrt(np.abs(np.outer(np.diag(Tb[:, :, c, c]), np.diag(Tb[:, :, d, d]))))
            if c == 4 or d == 4:
                scale = np.full_like(scale, np.abs(Tb[:, :, c, d]).max() + 1e-300)
            err = np.abs(T[:, :, c, d] - Tb[:, :, c, d]) / np.where(scale > 0, scale, 1.0)
            tol = 1e-6 if iB in (c, d) else 1e-9
            assert err.max() < tol, (NAMES[c], NAMES[d], err.max())
    # at m = 1 both estimators are the same sum
    T1 = al.covariance_tensor_nonoverlapping([1], n, dt)
    T0 = al.covariance_tensor([1], n, dt)  # M = n - 1 terms both
    np.testing.assert_allclose(T1, T0, rtol=1e-7, atol=1e-9 * np.abs(T0).max())


@pytest.mark.parametrize("params, n, reps, seed", [
    (nf.NoiseParams(Q=0.05, N=1.0, B=0.5, K=0.05, R=0.002), 1024, 1200, 12),
])
def test_nonoverlapping_covariance_matches_monte_carlo(params, n, reps, seed):
    # as test_avar_likelihood's overlapping check: 5 standard errors on the largest |z| of
    # the ~45 entries (measured 2.4 with this seed and 2000 records)
    dt = 0.1
    y = nf.simulate(params, n, dt, seed=seed, channels=reps)
    taus = np.array([1, 2, 3, 4, 8, 13, 32, 64, 100]) * dt
    av = nf.allan_variance(y, dt, alpha=0, overlapping=False, taus=taus)
    A = np.asarray(av.avar)
    lik = al.AvarLikelihood.build(av.tau, n, dt, overlapping=False)
    mu, V = (a[0] for a in lik.moments(_theta(params)))
    assert np.all(np.abs(A.mean(axis=1) - mu) < 5 * np.sqrt(np.diag(V) / reps))
    C = np.cov(A)
    se = np.sqrt((np.outer(np.diag(V), np.diag(V)) + V**2) / reps)
    assert np.abs((C - V) / se).max() < 5.0
    # and it is not the overlapping covariance: about twice its variance at m >= 3
    lo = al.AvarLikelihood.build(av.tau, n, dt)
    ratio = np.diag(V) / np.diag(lo.moments(_theta(params))[1][0])
    assert ratio[0] == pytest.approx(1.0) and np.all(ratio[2:] > 1.5)


def _ros_csv(path, y_gyro_dps, y_acc, rate: int):
    """allan_variance.csv as allan_variance_ros writes it (AllanVarianceComputor.cpp):
    periods k 0.1 s, bins of int(k 0.1 rate) samples, non-overlapping ADEV of the bin means,
    num_averages - 1 terms; accel then gyro (deg/s); NaN where fewer than two bins."""
    data = np.column_stack([y_acc, y_gyro_dps])
    n = data.shape[0]
    rows = []
    for k in range(1, 200):
        period = k * 0.1
        m = max(int(period * rate), 1)
        K = n // m
        if K < 2:
            rows.append([period] + [math.nan] * 6)
            continue
        means = data[: K * m].reshape(K, m, 6).mean(axis=1)
        avar = np.sum(np.diff(means, axis=0) ** 2, axis=0) / (2 * (K - 1))
        rows.append([period, *np.sqrt(avar)])
    with open(path, "w") as f:
        for r in rows:
            f.write(f"{r[0]:.19g} " + " ".join(f"{v:.7g}" for v in r[1:]) + " \n")


def test_read_ros_curve_and_posterior(tmp_path):
    rate, n = 50, 30000
    truth = nf.NoiseParams(N=0.01, K=2e-4)
    gyro = nf.simulate(truth, n, 1 / rate, seed=5, channels=3)
    acc = nf.simulate(nf.NoiseParams(N=0.002), n, 1 / rate, seed=6, channels=3)
    path = tmp_path / "allan_variance.csv"
    _ros_csv(path, gyro, acc, rate)
    curve = read_curve(path, "ros", rate=rate, n_samples=n)
    assert curve.units == "deg/s" and not curve.overlapping and curve.avar.shape[1] == 3
    ours = nf.allan_variance(gyro, 1 / rate, taus=curve.tau, overlapping=False)
    np.testing.assert_allclose(curve.avar, ours.avar, rtol=1.1e-6)   # ADEV to 7 digits, squared
    acc_x = read_curve(path, "ros", rate=rate, n_samples=n, column="accel_x", taus="octave")
    assert acc_x.units == "m/s^2" and acc_x.avar.ndim == 1 and acc_x.tau.size <= 12
    with pytest.raises(ValueError, match="n_samples"):
        read_curve(path, "ros", rate=rate)
    with pytest.raises(ValueError, match="different units"):
        read_curve(path, "ros", rate=rate, n_samples=n, column=["accel_x", "gyro_x"])
    # the posterior on the non-overlapping curve (was refused before issue 15)
    av = read_curve(path, "ros", rate=rate, n_samples=n, column="gyro_x", taus="octave")
    post = avar_posterior(av, components="NK", seed=1, walkers=16, steps=600)
    iv = post.interval(0.99)
    assert iv["N"][0] < truth.N < iv["N"][1]
    assert iv["K"][0] < truth.K < iv["K"][1]
