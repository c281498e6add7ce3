"""noisefit.clock: the power-law h-coefficients and their map to Q, N, B, K, R; the exact MVAR.

Oracles: NIST SP 1065 Table 5's AVAR of each power law (the printed formulas); the spectral
integral AVAR = 2 int S_y(f) sin^4(pi f tau) / (pi f tau)^2 df of the one-sided S_y; Welch
periodograms (scipy.signal) of simulated white phase and white frequency noise; Monte Carlo of
the MVAR estimator (a NumPy implementation of SP 1065 eq. (14), checked equal to
deviations.deviation(kind="mdev") on the same series; the slow test uses deviation itself)."""

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

import noisefit as nf
from noisefit import clock
from noisefit.avar_path import avar_posterior
from noisefit.deviations import deviation
from noisefit.params import NoiseParams

H = {"h2": 3e-20, "h0": 2e-21, "h-1": 4e-25, "h-2": 5e-30, "D": 1e-16}


def test_map_reproduces_sp1065_avar_formulas():
    tau0 = 1.0
    f_h = clock.nyquist_fh(tau0)
    p = clock.h_to_params(H, f_h=f_h)
    tau = np.array([1.0, 4.0, 64.0, 1024.0])
    comp = {k: np.asarray(v) for k, v in nf.theory.component_avar(p, tau).items()}
    np.testing.assert_allclose(comp["N"], H["h0"] / (2 * tau), rtol=1e-13)
    np.testing.assert_allclose(comp["B"], 2 * math.log(2) * H["h-1"], rtol=1e-13)
    np.testing.assert_allclose(comp["K"], 2 * math.pi**2 / 3 * H["h-2"] * tau, rtol=1e-13)
    np.testing.assert_allclose(comp["R"], H["D"] ** 2 * tau**2 / 2, rtol=1e-13)
    np.testing.assert_allclose(comp["Q"], 3 * f_h * H["h2"] / (4 * math.pi**2 * tau**2), rtol=1e-13)
    # the sampled model: white phase of sd Q gives 3 Q^2 / tau^2 exactly (theory with dt)
    exact = np.asarray(nf.theory.component_avar(p, tau, dt=tau0)["Q"])
    np.testing.assert_allclose(exact, 3 * p.Q**2 / tau**2, rtol=1e-13)
    back = clock.params_to_h(p, f_h=f_h)
    for k, v in H.items():
        assert back[k] == pytest.approx(v, rel=1e-12)
    assert back["h1"] == 0.0
    with pytest.raises(ValueError, match="flicker PM"):
        clock.h_to_params({"h1": 1e-22}, f_h=f_h)
    with pytest.raises(ValueError, match="unknown"):
        clock.h_to_params({"h3": 1.0}, f_h=f_h)


def _spectral_avar(S, tau, f_max=np.inf):
    """2 int_0^f_max S(f) sin^4(pi f tau) / (pi f tau)^2 df, in pieces of one period."""
    g = lambda f: 2 * S(f) * np.sin(np.pi * f * tau) ** 4 / (np.pi * f * tau) ** 2  # noqa: E731
    edges = np.concatenate([[0.0], np.arange(1, 4001) / tau])
    if np.isfinite(f_max):
        edges = np.linspace(0.0, f_max, int(f_max * tau) * 2 + 1)
    total = sum(scipy.integrate.quad(g, a, b, limit=200)[0] for a, b in zip(edges[:-1], edges[1:]))
    if not np.isfinite(f_max):  # tail beyond 4000 periods: sin^4 averages 3/8
        total += scipy.integrate.quad(lambda f: 2 * S(f) * 0.375 / (np.pi * f * tau) ** 2,
                                      edges[-1], np.inf)[0]
    return total


@pytest.mark.parametrize("name, S", [("h0", lambda f: H["h0"]), ("h-1", lambda f: H["h-1"] / f),
                                     ("h-2", lambda f: H["h-2"] / f**2)])
def test_map_against_the_spectral_integral(name, S):
    p = clock.h_to_params({name: H[name]}, f_h=0.5)
    for tau in (1.0, 10.0):
        want = _spectral_avar(S, tau)
        got = float(np.asarray(nf.theory.avar(p, np.array([tau])))[0])
        assert got == pytest.approx(want, rel=2e-4), (name, tau)


def test_white_pm_map_against_the_spectral_integral_with_cutoff():
    # the white PM AVAR is the asymptote for 2 pi f_h tau >> 1: f_h tau = 200 -> 1e-3
    f_h, tau = 50.0, 4.0
    want = _spectral_avar(lambda f: H["h2"] * f**2, tau, f_max=f_h)
    p = clock.h_to_params({"h2": H["h2"]}, f_h=f_h)
    got = float(np.asarray(nf.theory.avar(p, np.array([tau])))[0])
    assert got == pytest.approx(want, rel=2e-3)


def test_map_against_welch_periodograms():
    rng = np.random.default_rng(4)
    tau0, sigma_x, n = 0.5, 3e-11, 2**18
    x = sigma_x * rng.standard_normal(n)                    # white PM, s
    f, Sx = scipy.signal.welch(x, fs=1 / tau0, nperseg=4096)
    h2 = np.mean((2 * np.pi) ** 2 * Sx[1:-1])               # S_y = (2 pi f)^2 S_x = h2 f^2
    q = clock.h_to_params({"h2": h2}, f_h=clock.nyquist_fh(tau0)).Q
    assert q == pytest.approx(sigma_x, rel=0.01)
    N = 2e-11
    y = nf.simulate(NoiseParams(N=N), n, tau0, seed=3)        # white FM, fractional
    f, Sy = scipy.signal.welch(y, fs=1 / tau0, nperseg=4096)
    h0 = np.mean(Sy[1:-1])
    assert clock.h_to_params({"h0": h0}, f_h=1.0).N == pytest.approx(N, rel=0.01)


# ------------------------------------------------------------------------------------------
# MVAR


def _mvar_numpy(y, tau0, ms):
    """MVAR (SP 1065 eq. (14)) of frequency data y (n, reps) at factors ms: the phase
    x = tau0 cumsum(y), the inner sums from the running sum of x."""
    y = y - y.mean(axis=0)
    x = np.vstack([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0) * tau0])
    X = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    N = x.shape[0]
    out = []
    for m in ms:
        k = np.arange(N - 3 * m + 1)
        S = (X[k + 3 * m] - 3 * X[k + 2 * m] + 3 * X[k + m] - X[k])
        out.append(np.sum(S**2, axis=0) / (2 * m**2 * (m * tau0) ** 2 * k.size))
    return np.array(out)


def test_numpy_mvar_equals_deviations_mdev():
    y = np.random.default_rng(0).standard_normal(600)
    ms = np.array([1, 2, 5, 16, 50])
    d = deviation(y, 0.5, kind="mdev", data_type="freq", taus=ms * 0.5, alpha=0)
    np.testing.assert_allclose(_mvar_numpy(y[:, None], 0.5, ms)[:, 0], d.dev**2, rtol=1e-10)


def test_mvar_exact_relations():
    dt = 0.25
    m = np.array([1, 2, 3, 10, 256])
    tau = m * dt
    one = NoiseParams(Q=1.0, N=1.0, B=1.0, K=1.0, R=1.0)
    mv = clock.component_mvar(one, tau, dt=dt)
    av = {k: np.asarray(v) for k, v in nf.theory.component_avar(one, tau, dt=dt).items()}
    np.testing.assert_allclose(mv["Q"], av["Q"] / m, rtol=1e-13)       # white PM: exactly 1/m
    np.testing.assert_allclose(mv["R"], av["R"], rtol=1e-13)           # drift: equal
    for name in "NBK":
        assert mv[name][0] == pytest.approx(av[name][0], rel=1e-12)    # m = 1: the same sum
    # SP 1065's asymptotic MVAR/AVAR ratios (m = 256)
    assert mv["N"][-1] / av["N"][-1] == pytest.approx(0.5, rel=1e-4)
    assert mv["B"][-1] / av["B"][-1] == pytest.approx(0.674, rel=2e-3)
    assert mv["K"][-1] / av["K"][-1] == pytest.approx(0.825, rel=1e-3)
    total = clock.mvar(NoiseParams(N=2.0, K=0.1), tau, dt=dt)
    np.testing.assert_allclose(total, 4 * mv["N"] + 0.01 * mv["K"], rtol=1e-13)


@pytest.mark.parametrize("name, seed", [("Q", 1), ("N", 2), ("B", 3), ("K", 4)])
def test_mvar_matches_monte_carlo(name, seed):
    # 1000 records of 1024 samples; the mean MVAR at each m within 4 standard errors
    z = _monte_carlo_z(name, seed, _mvar_numpy, clock.mvar)
    assert np.abs(z).max() < 4.0, z


def _monte_carlo_z(name, seed, estimate, exact):
    """z-scores of the mean of `estimate` over 1000 records of 1024 samples of term `name` = 1
    against `exact`, at m = 1..32 (dt = 1 s)."""
    n, dt, reps = 1024, 1.0, 1000
    ms = np.array([1, 2, 4, 8, 16, 32])
    p = NoiseParams(**{name: 1.0})
    y = nf.simulate(p, n, dt, seed=seed, channels=reps)
    v = estimate(y, dt, ms)
    th = exact(p, ms * dt, dt=dt)
    return (v.mean(axis=1) - th) / (v.std(axis=1) / math.sqrt(reps))


@pytest.mark.slow
def test_mvar_matches_monte_carlo_of_deviations_mdev():
    # the same with deviations.deviation itself as the estimator (slower: one call a record)
    n, dt, reps = 1024, 1.0, 300
    ms = np.array([1, 2, 4, 8, 16, 32])
    for name in "QNBK":
        p = NoiseParams(**{name: 1.0})
        y = nf.simulate(p, n, dt, seed=7, channels=reps)
        v = np.array([deviation(y[:, j], dt, kind="mdev", data_type="freq", taus=ms * dt,
                                alpha=0).dev ** 2 for j in range(reps)])
        th = clock.mvar(p, ms * dt, dt=dt)
        z = (v.mean(axis=0) - th) / (v.std(axis=0) / math.sqrt(reps))
        assert np.abs(z).max() < 4.0, (name, z)


# ------------------------------------------------------------------------------------------
# results in h units


def test_results_in_h_coefficients():
    tau0 = 1.0
    truth_h = {"h0": 2e-22, "h-2": 2e-30}
    truth = clock.h_to_params(truth_h, f_h=clock.nyquist_fh(tau0))
    y = nf.simulate(truth, 40000, tau0, seed=2)
    av = nf.allan_variance(y, tau0, data_type="freq")
    est = nf.lsq_fit(av, components="NK")
    frame = est.to_frame(h=True)
    assert list(frame.index) == list(clock.H_NAMES)
    assert frame.loc["h0", "value"] == pytest.approx(2 * est.params.N ** 2)
    assert frame.loc["h-2", "unit"] == "s^-1" and frame.loc["h1", "imu_parameter"] == "not in model"
    post = avar_posterior(av, components="NK", seed=0, walkers=16, steps=500)
    hf = post.to_frame(h=True)
    for k, v in truth_h.items():
        lo, hi = hf.loc[k, "lo"], hf.loc[k, "hi"]
        assert lo < hf.loc[k, "value"] < hi
        assert lo / 3 < v < hi * 3          # a 90% interval of one record: a loose check
    with pytest.raises(ValueError, match="not both"):
        est.to_frame(datasheet=True, h=True)


# ------------------------------------------------------------------------------------------
# HVAR


def _hvar_numpy(y, tau0, ms):
    """Overlapping HVAR (SP 1065 eq. (18)) of frequency data y (n, reps) at factors ms."""
    y = y - y.mean(axis=0)
    x = np.vstack([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0) * tau0])
    N = x.shape[0]
    out = []
    for m in ms:
        k = np.arange(N - 3 * m)
        z = x[k + 3 * m] - 3 * x[k + 2 * m] + 3 * x[k + m] - x[k]
        out.append(np.sum(z**2, axis=0) / (6 * (m * tau0) ** 2 * k.size))
    return np.array(out)


def test_hvar_exact_relations_and_deviations():
    y = np.random.default_rng(1).standard_normal(700)
    ms = np.array([1, 3, 20, 100])
    d = deviation(y, 2.0, kind="hdev", data_type="freq", taus=ms * 2.0, alpha=0)
    np.testing.assert_allclose(_hvar_numpy(y[:, None], 2.0, ms)[:, 0], d.dev**2, rtol=1e-10)
    dt = 0.5
    m = np.array([1, 2, 9, 300])
    one = NoiseParams(Q=1.0, N=1.0, B=1.0, K=1.0, R=1.0)
    hv = clock.component_hvar(one, m * dt, dt=dt)
    av = {k: np.asarray(v) for k, v in nf.theory.component_avar(one, m * dt, dt=dt).items()}
    # SP 1065 Table 6 against the AVAR: white PM 10/9, white FM 1, RW FM 1/2, drift removed
    np.testing.assert_allclose(hv["Q"], av["Q"] * 10 / 9, rtol=1e-13)
    np.testing.assert_allclose(hv["N"], av["N"], rtol=1e-12)
    np.testing.assert_allclose(hv["K"], av["K"] / 2, rtol=1e-12)
    assert np.all(hv["R"] == 0.0)


@pytest.mark.parametrize("name, seed", [("Q", 5), ("N", 6), ("B", 7), ("K", 8)])
def test_hvar_matches_monte_carlo(name, seed):
    z = _monte_carlo_z(name, seed, _hvar_numpy, clock.hvar)
    assert np.abs(z).max() < 4.0, z
