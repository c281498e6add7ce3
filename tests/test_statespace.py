"""Kalman likelihood of the state-space noise model against independent oracles.

Oracles: filterpy's KalmanFilter (per-step log-likelihoods summed) and statsmodels'
state-space loglike on the same matrices and data; the dense multivariate normal density
built from closed-form covariances (not from the state-space matrices); central finite
differences for the gradient; theory.gauss_markov_avar for the flicker basis.
Tolerances: float64 filters of a few hundred steps agree to ~1e-13 relative; 1e-8 (the
issue's figure) leaves five orders of margin for BLAS/LAPACK differences.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from _oracles import filterpy_loglik, statsmodels_model
from scipy.stats import multivariate_normal

import noisefit as nf
from noisefit import statespace as ss
from noisefit import theory
from noisefit.params import NoiseParams

DT = 0.1
P_TRUE = NoiseParams(Q=0.002, N=0.01, B=0.003, K=0.0005, R=2e-5)


def _series(n, seed, params=P_TRUE):
    return nf.simulate(params, n, DT, seed=seed)


# ------------------------------------------------------------------ independent dense oracle


def _dense_cov(p, n, dt, comps, basis=None):
    """Covariance of n interval means from closed forms (independent of the state space):
    white N^2/dt; quantization (e[k+1]-e[k])/dt: 2Q^2/dt^2 on the diagonal, -Q^2/dt^2 at lag 1;
    Wiener rate from w(0) = 0, interval means: Cov(i, j) = K^2 ((min(i,j) + 1/2) dt) for i != j
    and K^2 (i + 1/3) dt on the diagonal; flicker basis: sum of AR(1) autocovariances."""
    k = np.arange(n)
    S = np.zeros((n, n))
    if "N" in comps:
        S += np.eye(n) * p.N**2 / dt
    if "Q" in comps:
        S += (2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)) * p.Q**2 / dt**2
    if "K" in comps:
        mn = np.minimum.outer(k, k).astype(float)
        S += p.K**2 * dt * (mn + 0.5) - np.eye(n) * p.K**2 * dt * (0.5 - 1.0 / 3.0)
    if "B" in comps:
        lag = np.abs(np.subtract.outer(k, k))
        for T, v in zip(basis.T, basis.variance):
            S += p.B**2 * v * np.exp(-lag / T)
    return S


def _dense_reml(p, y, dt, comps, basis=None):
    """Density of A'y for an orthonormal basis A of the contrasts (A'X = 0), X = [1, t]."""
    n = len(y)
    ok = ~np.isnan(y)
    S = _dense_cov(p, n, dt, comps, basis)[np.ix_(ok, ok)]
    cols = [np.ones(n)] + ([np.arange(n) * dt] if "R" in comps else [])
    X = np.stack(cols, axis=1)[ok]
    A = scipy.linalg.null_space(X.T)
    return multivariate_normal(mean=np.zeros(A.shape[1]), cov=A.T @ S @ A).logpdf(A.T @ y[ok])


@pytest.mark.parametrize("comps", ["NK", "QNKR"])
def test_reml_equals_dense_mvn(comps):
    y = _series(300, seed=2)
    lik = ss.build_loglik(y, DT, components=comps)
    other = NoiseParams(Q=0.004, N=0.007, B=0.0, K=0.001, R=0.0)
    a1, a2 = float(lik(P_TRUE)), float(lik(other))
    b1, b2 = _dense_reml(P_TRUE, y, DT, comps), _dense_reml(other, y, DT, comps)
    # the restricted likelihood is the density of the contrasts itself, so values (not only
    # differences) agree; differences are what the issue asks for (rounding ~1e-12 of |l|)
    assert (a1 - a2) == pytest.approx(b1 - b2, rel=1e-8, abs=1e-8 * abs(b1))
    assert a1 == pytest.approx(b1, rel=1e-9)


def test_reml_equals_dense_mvn_with_flicker():
    y = _series(250, seed=3)
    lik = ss.build_loglik(y, DT, components="QNBKR")
    basis = lik.model.flicker
    assert float(lik(P_TRUE)) == pytest.approx(_dense_reml(P_TRUE, y, DT, "QNBKR", basis), rel=1e-9)


# ------------------------------------------------------------------ filterpy and statsmodels


def _known_init_problem(n=400, seed=4):
    y = _series(n, seed)
    model = ss.build_model("QNBKR", DT, n)
    mats = model.matrices(P_TRUE, trend_variance=4.0)
    return y, model, mats


def test_filter_matches_filterpy():
    y, _, mats = _known_init_problem()
    y = y.copy()
    y[[17, 18, 19, 250]] = np.nan        # gaps: filterpy predicts without update there
    total = filterpy_loglik(y, *(np.asarray(v) for v in mats))
    assert float(ss.filter_loglik(mats, y)) == pytest.approx(total, rel=1e-8)


def _statsmodels_model(y, mats):
    return statsmodels_model(y, *(np.asarray(v) for v in mats))


def test_filter_matches_statsmodels():
    y, _, mats = _known_init_problem()
    mod = _statsmodels_model(y, mats)
    assert float(ss.filter_loglik(mats, y)) == pytest.approx(mod.ssm.loglike(), rel=1e-8)


def test_reml_matches_statsmodels_exact_diffuse():
    """Durbin & Koopman's exact diffuse log-likelihood (statsmodels, diffuse level and slope)
    plus (p/2) log 2 pi + (1/2) log|X'X| is the restricted likelihood (module docstring)."""
    from statsmodels.tsa.statespace.initialization import Initialization

    y, model, mats = _known_init_problem()
    n = len(y)
    s = mats.A.shape[0]
    s0 = model.n_states
    mod = _statsmodels_model(y, mats)
    init = Initialization(s)
    init.set((0, s0), "known", constant=np.zeros(s0), stationary_cov=np.asarray(mats.P0)[:s0, :s0])
    init.set((s0, s), "diffuse")
    mod.ssm.initialization = init
    X = np.stack([np.ones(n), np.arange(n) * DT], axis=1)   # loadings of the diffuse (c0, b)
    expected = mod.ssm.loglike() + math.log(2 * math.pi) + 0.5 * np.linalg.slogdet(X.T @ X)[1]
    assert float(ss.kalman_loglik(P_TRUE, y, DT)) == pytest.approx(expected, rel=1e-8)


# ------------------------------------------------------------------ fast path, gaps, gradient


@pytest.mark.parametrize("comps", ["QNBKR", "NB"])
def test_fast_equals_exact(comps):
    y = _series(3000, seed=5)           # 3000 = 46 blocks of 64 plus a remainder
    exact = float(ss.build_loglik(y, DT, components=comps, method="exact")(P_TRUE))
    fast = float(ss.build_loglik(y, DT, components=comps, method="fast")(P_TRUE))
    # the fast path is exact, not an approximation: rounding only (observed ~1e-14)
    assert fast == pytest.approx(exact, rel=1e-10)


def test_fast_equals_exact_long_transient():
    """Tiny K: the Riccati transient lasts longer than the record (the case where switching to
    the steady-state gain early would be wrong); the Woodbury start correction handles it."""
    p = NoiseParams(Q=0.0, N=0.01, B=0.0, K=1e-7, R=0.0)
    y = nf.simulate(p, 2000, DT, seed=6)
    exact = float(ss.build_loglik(y, DT, components="NK", method="exact")(p))
    fast = float(ss.build_loglik(y, DT, components="NK", method="fast")(p))
    assert fast == pytest.approx(exact, rel=1e-10)


def test_gaps_equal_removed_samples():
    y = _series(300, seed=7)
    y[:3] = np.nan
    y[50:61] = np.nan
    y[200] = np.nan
    lik = ss.build_loglik(y, DT, components="QNKR")
    assert lik.method == "fast"
    exact = float(ss.build_loglik(y, DT, components="QNKR", method="exact")(P_TRUE))
    dense = _dense_reml(P_TRUE, y, DT, "QNKR")      # the observed samples alone
    assert float(lik(P_TRUE)) == pytest.approx(dense, rel=1e-9)
    assert exact == pytest.approx(dense, rel=1e-9)


def test_many_gaps_use_exact_filter():
    y = _series(400, seed=8)
    y[5::5] = np.nan                     # 80 gaps > MAX_SEGMENTS runs
    lik = ss.build_loglik(y, DT, components="NK")
    assert lik.method == "exact"
    assert float(lik(P_TRUE)) == pytest.approx(_dense_reml(P_TRUE, y, DT, "NK"), rel=1e-9)


def test_gradient_matches_finite_differences():
    y = _series(500, seed=9)
    lik = ss.build_loglik(y, DT, components="QNBKR")

    def f(x):
        return lik(NoiseParams(Q=10 ** x[0], N=10 ** x[1], B=10 ** x[2], K=10 ** x[3], R=0.0))

    x0 = jnp.log10(jnp.array([P_TRUE.Q, P_TRUE.N, P_TRUE.B, P_TRUE.K]))
    g = np.asarray(jax.grad(f)(x0))
    h = 1e-5
    fd = np.array([(float(f(x0.at[i].add(h))) - float(f(x0.at[i].add(-h)))) / (2 * h)
                   for i in range(4)])
    # central differences: truncation ~h^2 f''' and rounding ~1e-16 |l| / h ~ 1e-8 absolute
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-4)


def test_vmap_jit_and_no_retrace(count_compiles):
    y = _series(800, seed=10)
    lik = ss.build_loglik(y, DT, components="NBK")
    xs = np.log10([[0.01, 0.003, 0.0005], [0.012, 0.002, 0.0004], [0.009, 0.004, 0.0007]])

    def f(x):
        return lik(NoiseParams(N=10 ** x[0], B=10 ** x[1], K=10 ** x[2]))

    batched = np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(xs)))
    single = np.array([float(f(jnp.asarray(x))) for x in xs])
    np.testing.assert_allclose(batched, single, rtol=1e-12)
    lik(P_TRUE)                          # compiled once for this structure
    with count_compiles() as compiled:
        for x in xs:                     # new parameter values: no new compilation
            lik(NoiseParams(N=float(10 ** x[0]), B=float(10 ** x[1]), K=float(10 ** x[2])))
        ss.build_loglik(y + 1.0, DT, components="NBK")(P_TRUE)   # same structure, new data
    assert [r.getMessage() for r in compiled if "loglik" in r.getMessage()] == []


def test_minus_inf_not_nan():
    y = _series(200, seed=11)
    v = ss.kalman_loglik(NoiseParams(N=0.0, K=0.0), y, DT, components="NK")
    assert not np.isnan(float(v))


# ------------------------------------------------------------------ flicker basis


@pytest.mark.parametrize("n_span", [2**10, 2**16])
def test_flicker_basis_avar_matches_eq14(n_span):
    basis = ss.flicker_basis(n_span)
    m = np.arange(1, n_span // 2 + 1) if n_span <= 2**10 else np.unique(
        np.round(np.logspace(0, math.log10(n_span // 2), 2000)).astype(int))
    tau = m * DT
    total = sum(np.asarray(theory.gauss_markov_avar(math.sqrt(v), T * DT, tau, dt=DT))
                for T, v in zip(basis.T, basis.variance))
    # against the exact discrete flicker AVAR (closed form, tests/test_theory.py checks it
    # against the double sum): what noisefit.simulate draws and the AVAR path assumes
    rel = np.abs(total / theory.flicker_unit(m) - 1.0)
    assert rel.max() < ss.FLICKER_TOLERANCE            # the issue: within 1% at every tau
    assert rel.max() == pytest.approx(basis.max_error, abs=2e-4)   # documented error is the real one
    assert len(basis.T) <= 2 * math.log10(n_span) + 6


def test_model_flicker_avar_against_theory_eq14():
    """The B block of the model's matrices: AVAR of the AR(1) states (phi, innovation
    variance from the matrices) against the exact discrete flicker AVAR B^2 flicker_unit(m)
    (which tends to (2 ln2/pi) B^2), via the AR(1) formula of design.md."""
    model = ss.build_model("B", DT, 4096)
    B = 0.003
    mats = model.matrices(NoiseParams(B=B))
    phi = np.diag(np.asarray(mats.A))
    var = np.diag(np.asarray(mats.P0))
    np.testing.assert_allclose(np.diag(np.asarray(mats.Qs)), var * (1 - phi**2), rtol=1e-12)
    m = np.array([1, 2, 3, 5, 10, 100, 1000, 2048])
    T = -DT / np.log(phi)
    total = sum(np.asarray(theory.gauss_markov_avar(math.sqrt(v), t, m * DT, dt=DT))
                for t, v in zip(T, var))
    np.testing.assert_allclose(total, theory.flicker_unit(m) * B**2, rtol=ss.FLICKER_TOLERANCE)


# ------------------------------------------------------------------ trend and validation


def test_trend_recovers_drift():
    p = NoiseParams(N=0.01, K=0.0002, R=3e-4)
    y = nf.simulate(p, 2000, DT, seed=12) + 0.5
    tr = ss.build_loglik(y, DT, components="NKR").trend(p)
    assert abs(tr.drift - 3e-4) < 4 * tr.drift_sd
    assert abs(tr.bias - (0.5 + 3e-4 * 100.0)) < 4 * tr.bias_sd + 0.05   # mid-record level


def test_block_means_model_is_exact():
    """Block means of m samples are interval means over m dt: the dense covariance M S M' of the
    averaged series equals the model at dt' = m dt (Q, N, K exactly)."""
    n, m = 240, 4
    y = _series(n, seed=13)
    yb = ss.block_means(y, m)
    M = np.kron(np.eye(n // m), np.full((1, m), 1.0 / m))
    S = M @ _dense_cov(P_TRUE, n, DT, "QNK") @ M.T
    X = np.stack([np.ones(n // m), np.arange(n // m)], axis=1)
    A = scipy.linalg.null_space(X.T)
    dense = multivariate_normal(np.zeros(A.shape[1]), A.T @ S @ A).logpdf(A.T @ yb)
    ours = float(ss.kalman_loglik(P_TRUE, yb, m * DT, components="QNKR"))
    assert ours == pytest.approx(dense, rel=1e-9)


def test_validation_messages():
    y = _series(100, seed=14)
    with pytest.raises(ValueError, match="dt"):
        ss.kalman_loglik(P_TRUE, y, -1.0)
    with pytest.raises(ValueError, match="infinite"):
        ss.kalman_loglik(P_TRUE, np.r_[y, np.inf], DT)
    with pytest.raises(ValueError, match="unknown component"):
        ss.kalman_loglik(P_TRUE, y, DT, components="NX")
    with pytest.raises(ValueError, match="1-D"):
        ss.kalman_loglik(P_TRUE, np.stack([y, y, y], 1), DT)
    with pytest.raises(ValueError, match="is None"):
        ss.kalman_loglik(NoiseParams(N=0.01, K=None), y, DT, components="NK")
    with pytest.raises(ValueError, match="at least"):
        ss.kalman_loglik(P_TRUE, np.r_[1.0, np.nan, 2.0], DT)
    with pytest.raises(ValueError, match="needs N"):
        ss.build_loglik(y, DT, components="QK", method="fast")
    with pytest.raises(ValueError, match="stochastic"):
        ss.build_loglik(y, DT, components="R")
    with pytest.raises(TypeError, match="NoiseParams"):
        ss.kalman_loglik({"N": 0.01}, y, DT)
    with pytest.raises(TypeError, match="concrete"):
        jax.jit(lambda yy: ss.kalman_loglik(P_TRUE, yy, DT))(jnp.asarray(y))


def test_scale_outside_float64_range_is_named():
    # the filter squares data and parameters: 1e200-scaled data would give -inf silently
    y = nf.simulate(NoiseParams(N=0.01, K=1e-4), 2000, DT, seed=3)
    for s in (1e200, 1e-200):
        with pytest.raises(ValueError, match="other units"):
            ss.kalman_loglik(NoiseParams(N=0.01 * s, K=1e-4 * s), y * s, DT, components="NK")
    with pytest.raises(ValueError, match="constant"):
        ss.build_loglik(np.full(100, 3.0), DT, components="N")
    with pytest.raises(TypeError, match="complex"):
        ss.build_loglik(y + 1j, DT, components="NK")


@pytest.mark.parametrize("averaged", [4, 11])
def test_flicker_basis_of_block_means(averaged):
    """Block means of `averaged` samples: their AVAR at k blocks is the process's at
    k * averaged samples (averaging nests), so the basis, sampled at the block spacing, must
    follow flicker_unit(k * averaged) (1.05 and 1.02 (2 ln2/pi) at k = 1), not the flicker of
    samples at that spacing (1.44 at k = 1). The oracle is the closed form of flicker_unit
    (tests/test_theory.py checks it against the double sum)."""
    n_span = 2**12
    basis = ss.flicker_basis(n_span, averaged=averaged)
    k = np.arange(1, n_span // 2 + 1)
    total = sum(np.asarray(theory.gauss_markov_avar(math.sqrt(v), T * DT, k * DT, dt=DT))
                for T, v in zip(basis.T, basis.variance))
    rel = np.abs(total / theory.flicker_unit(k * averaged) - 1.0)
    assert rel.max() < ss.FLICKER_TOLERANCE
    assert rel.max() == pytest.approx(basis.max_error, abs=2e-4)
    # and the block model's B block carries it (the matrices, not only the basis)
    model = ss.build_model("B", averaged * DT, n_span, averaged=averaged)
    assert model.flicker == basis
    with pytest.raises(ValueError, match="averaged"):
        ss.flicker_basis(n_span, averaged=0)
