"""The joint AVAR/MVAR covariance tensor (noisefit.mvar_tensor) against the brute-force
``2 tr(A S B S)`` of the two quadratic forms on small records, and against Monte Carlo."""

import numpy as np
import pytest

from noisefit import theory
from noisefit.avar_tensor import covariance_bruteforce, covariance_tensor
from noisefit.mvar_tensor import joint_tensor, smoothed_lag_covariance
from noisefit.params import NoiseParams
from noisefit.theory_flicker_pm import flicker_pm_autocov


def _toeplitz(r):
    n = r.size
    return r[np.abs(np.subtract.outer(np.arange(n), np.arange(n)))]


def _phase_covariances(n, dt):
    """(n+1, n+1) covariances of x = cumsum(y) (x_0 = 0) per unit squared parameter, built
    from each term's own definition (not from the generalised covariances of the code):
    Q white phase; N white rate; B and K from their stationary rate increments (Kasdin
    flicker: s_k = -4/(pi (4k^2 - 1)); interval means of a Wiener rate: (2/3, 1/6) dt), the
    initial rate a linear phase that every second difference annihilates; flicker PM from
    its stationary rate autocovariance. Also the ramp's mean phase (per unit R)."""
    L1 = np.tril(np.ones((n + 1, n)), -1)                      # x_k = sum_{i<k} y_i
    k = np.arange(n + 1)[:, None]
    j = np.arange(n - 1)[None, :]
    L2 = np.maximum(k - 1 - j, 0).astype(float)                # x_k from increments dy_j
    h = np.arange(n - 1)
    s_b = -4.0 / (np.pi * (4.0 * h**2 - 1.0))
    s_k = np.select([h == 0, h == 1], [2.0 / 3.0, 1.0 / 6.0], 0.0) * dt
    out = {
        "Q": np.eye(n + 1) / dt**2,
        "N": L1 @ L1.T / dt,
        "B": L2 @ _toeplitz(s_b) @ L2.T,
        "K": L2 @ _toeplitz(s_k) @ L2.T,
        "F": L1 @ _toeplitz(flicker_pm_autocov(np.arange(n), 0.5 / dt, dt)) @ L1.T,
    }
    mean_r = dt * np.arange(n + 1) ** 2 / 2.0                   # y_k = R dt (k + 1/2)
    return out, mean_r


def _weights(kind, m, n):
    """(M, n+1) window weights on x: second differences (AVAR), their m-average (MVAR), or
    third differences (HVAR), scaled so that A = W^T W is the estimator's matrix."""
    if kind == "hvar":
        M = n - 3 * m + 1
        W = np.zeros((M, n + 1))
        for k in range(M):
            W[k, [k, k + m, k + 2 * m, k + 3 * m]] = [-1.0, 3.0, -3.0, 1.0]
        return W / np.sqrt(6.0 * m * m * M)
    M = n - 2 * m + 1 if kind == "avar" else n - 3 * m + 2
    W = np.zeros((M, n + 1))
    for k in range(M):
        for a in range(1 if kind == "avar" else m):
            W[k, [k + a, k + a + m, k + a + 2 * m]] += np.array([1.0, -2.0, 1.0]) / (
                1 if kind == "avar" else m)
    return W / np.sqrt(2.0 * m * m * M)


def bruteforce(m_avar, m_mvar, n, dt, m_hvar=()):
    """T[i, j, c, d] = 2 tr(A_i S_c A_j S_d) with A = W^T W, and the ramp's cross terms
    2 mu^T A_i S_c A_j mu (W mu first: the second differences of the ramp are exact)."""
    S, mu = _phase_covariances(n, dt)
    order = ["Q", "N", "B", "K", None, "F"]
    W = [_weights("avar", m, n) for m in m_avar] + [_weights("mvar", m, n) for m in m_mvar]
    W += [_weights("hvar", m, n) for m in m_hvar]
    k = len(W)
    T = np.zeros((k, k, 6, 6))
    for i in range(k):
        for j in range(k):
            X = {c: W[i] @ S[c] @ W[j].T for c in order if c is not None}
            for c, sc in enumerate(order):
                if sc is None:
                    continue
                T[i, j, c, 4] = T[i, j, 4, c] = 2.0 * (W[i] @ mu) @ X[sc] @ (W[j] @ mu)
                for d, sd in enumerate(order):
                    if sd is not None:
                        T[i, j, c, d] = 2.0 * np.sum(X[sc] * X[sd])
    return T


def _close(T, ref, rtol):
    """Each (c, d) slice within rtol of its largest entry."""
    for c in range(ref.shape[2]):
        for d in range(ref.shape[3]):
            scale = np.max(np.abs(ref[:, :, c, d]))
            if scale == 0:
                assert np.all(T[:, :, c, d] == 0)
                continue
            np.testing.assert_allclose(T[:, :, c, d], ref[:, :, c, d], rtol=0,
                                       atol=rtol * scale, err_msg=f"slice {c}, {d}")


@pytest.mark.parametrize("dt", [1.0, 0.25])
def test_joint_tensor_matches_bruteforce(dt):
    n = 40
    m_a, m_m, m_h = [1, 2, 5, 9], [1, 3, 4, 7], [1, 2, 6]
    T = joint_tensor(m_a, m_m, n, dt, m_hvar=m_h, f_h=0.5 / dt)
    ref = bruteforce(m_a, m_m, n, dt, m_hvar=m_h)
    _close(T, ref, 1e-10)
    assert np.all(T[8:, :, 4, :] == 0)        # no drift in the Hadamard variance


def test_avar_block_is_the_avar_bruteforce():
    # the AVAR-AVAR block from the boxcar path (width 1) against avar_tensor's literal double
    # sum over every lag (its own lag enumeration; flicker FM's tail over 700 samples), and
    # within 5e-8 of avar_tensor's quadrature (which agrees with that sum to ~2e-8 here)
    m = [1, 2, 4, 8, 16, 32, 64]
    T = joint_tensor(m, [], 700, 1.0)
    _close(T, covariance_bruteforce(m, 700, 1.0), 1e-12)
    _close(T, covariance_tensor(m, 700, 1.0), 5e-8)


def test_smoothed_lag_covariance_is_the_double_sum():
    # MVAR x MVAR: two boxcars
    rng = np.random.default_rng(1)
    C = rng.standard_normal((2, 30))
    wi, wj = 4, 3
    D = smoothed_lag_covariance(C, "mvar", wi, "mvar", wj)
    ref = [[sum(C[r, t + (wi - 1) + b - a] for a in range(wi) for b in range(wj)) / (wi * wj)
            for t in range(30 - wi - wj + 2)] for r in range(2)]
    np.testing.assert_allclose(D, ref, rtol=1e-13)
    # HVAR x MVAR: -1 at 0, +1 at m (left) against a boxcar (right)
    D = smoothed_lag_covariance(C, "hvar", 2, "mvar", 3)
    ref = [[sum(al * C[r, t + 2 + b - a] for a, al in ((0, -1.0), (2, 1.0)) for b in range(3)) / 3
            for t in range(30 - 2 - 2)] for r in range(2)]
    np.testing.assert_allclose(D, ref, rtol=1e-12)


def test_means_match_the_mvar_curve():
    # the diagonal's consistency: a ramp's mean squared gives the MVAR curve R^2 tau^2 / 2,
    # and the white FM variance of MVAR(m=1) equals AVAR's (the estimators coincide)
    T = joint_tensor([1], [1], 200, 1.0, components="N")
    np.testing.assert_allclose(T[0, 1], T[0, 0], rtol=1e-12)
    np.testing.assert_allclose(T[1, 1], T[0, 0], rtol=1e-12)


def test_bad_factors_raise():
    with pytest.raises(ValueError, match="mvar factors"):
        joint_tensor([1], [20], 40, 1.0)
    with pytest.raises(ValueError, match="components"):
        joint_tensor([1], [1], 40, 1.0, components="QX")


def _estimates(y, m_a, m_m, m_h=()):
    """(reps, k) overlapping AVAR (SP 1065 eq. (11)), MVAR (eq. (14)) and HVAR (eq. (18)) of
    rate records `y` (n, reps), straight from the definitions (x = cumsum(y), x_0 = 0)."""
    n = y.shape[0]
    x = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0)])
    out = []
    for m in m_a:
        z = x[2 * m:] - 2 * x[m:-m] + x[: n + 1 - 2 * m]
        out.append(np.mean(z**2, axis=0) / (2 * m * m))
    for m in m_m:
        z = x[2 * m:] - 2 * x[m:-m] + x[: n + 1 - 2 * m]
        c = np.concatenate([np.zeros((1, z.shape[1])), np.cumsum(z, axis=0)])
        u = (c[m:] - c[:-m]) / m
        out.append(np.mean(u**2, axis=0) / (2 * m * m))
    for m in m_h:
        u = x[3 * m:] - 3 * x[2 * m: n + 1 - m] + 3 * x[m: n + 1 - 2 * m] - x[: n + 1 - 3 * m]
        out.append(np.mean(u**2, axis=0) / (6 * m * m))
    return np.stack(out, axis=1)


def test_estimators_are_the_librarys():
    from noisefit import allan_variance
    from noisefit.deviations import deviation

    y = np.random.default_rng(5).standard_normal((300, 1))
    est = _estimates(y, [1, 4, 16], [1, 4, 16], [1, 4, 16])[0]
    taus = np.array([1.0, 4.0, 16.0])
    np.testing.assert_allclose(est[:3], allan_variance(y[:, 0], 1.0, taus=taus).avar,
                               rtol=1e-12)
    md = deviation(y[:, 0], 1.0, kind="mdev", data_type="freq", taus=taus, alpha=0)
    np.testing.assert_allclose(est[3:6], md.var, rtol=1e-12)
    hd = deviation(y[:, 0], 1.0, kind="hdev", data_type="freq", taus=taus, alpha=0)
    np.testing.assert_allclose(est[6:], hd.var, rtol=1e-12)


@pytest.mark.slow
def test_joint_covariance_monte_carlo():
    from noisefit import simulate

    # every term at once, drift included, on 4000 records of 256 samples (fixed seed):
    # the 9 x 9 covariance of AVAR, MVAR and HVAR at m = 1, 4, 16
    p = NoiseParams(Q=0.3, N=1.0, B=0.5, K=0.05, R=0.01)
    h1 = 2.0
    m_a = m_m = m_h = [1, 4, 16]
    y = simulate(p, 256, 1.0, seed=3, channels=4000, extra=(theory.FlickerPM(h1),))
    est = _estimates(y, m_a, m_m, m_h)
    T = joint_tensor(m_a, m_m, 256, 1.0, m_hvar=m_h, f_h=0.5)
    v = np.array([p.Q**2, p.N**2, p.B**2, p.K**2, p.R**2, h1])
    V = np.einsum("ijcd,c,d->ij", T, v, v)
    d = est - est.mean(axis=0)
    prod = d[:, :, None] * d[:, None, :]
    emp = prod.mean(axis=0) * 4000 / 3999
    se = prod.std(axis=0) / np.sqrt(4000)     # Monte Carlo standard error of each entry
    z = (emp - V) / se
    assert np.max(np.abs(z)) < 4.5, np.round(z, 2)
    # and the means: the exact AVAR and MVAR curves
    from noisefit import clock

    extra = (theory.FlickerPM(h1, f_h=0.5),)
    mean = np.concatenate([theory.avar(p, np.array(m_a, float), dt=1.0, extra=extra),
                           clock.mvar(p, np.array(m_m, float), dt=1.0, extra=extra),
                           clock.hvar(p, np.array(m_h, float), dt=1.0, extra=extra)])
    zm = (est.mean(axis=0) - mean) / (est.std(axis=0) / np.sqrt(4000))
    assert np.max(np.abs(zm)) < 4.5, np.round(zm, 2)
