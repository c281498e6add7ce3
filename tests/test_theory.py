"""Tests of noisefit.theory against independent oracles: hand-written eq. (14), brute-force
double sums, spectral integrals (scipy.integrate.quad), finite differences, and the design.md
AR(1) formula. Monte Carlo checks against the simulator are in test_simulate.py."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate

from noisefit import theory
from noisefit.params import NoiseParams

LN2 = math.log(2.0)
P = NoiseParams(Q=2e-3, N=3e-2, B=5e-3, K=4e-4, R=6e-6)
TAU = np.array([0.01, 0.05, 0.3, 1.0, 7.0, 60.0, 1000.0])


def _eq14_terms(p, tau):
    """Eq. (14) of Siraya 2020 written out by hand, term by term."""
    return {
        "Q": 3 * p.Q**2 / tau**2,
        "N": p.N**2 / tau,
        "B": 2 * math.log(2) / math.pi * p.B**2 * np.ones_like(tau),
        "K": p.K**2 * tau / 3,
        "R": p.R**2 * tau**2 / 2,
    }


def _flicker_brute(m):
    """The design.md double sum over the Kasdin increments' autocovariance, per q = B^2."""
    i = np.arange(-(m - 1), m)
    w = (m - np.abs(i)).astype(float)
    lag = np.abs(i[:, None] - i[None, :]).astype(float)
    s = -4.0 / (np.pi * (4.0 * lag**2 - 1.0))
    return float(w @ s @ w) / (2.0 * m * m)


# ------------------------------------------------------------------- eq. (14), no dt


def test_constant():
    assert theory.FLICKER_COEF == pytest.approx(2 * LN2 / math.pi, rel=1e-15)


def test_eq14_term_by_term():
    got = theory.component_avar(P, TAU)
    want = _eq14_terms(P, TAU)
    assert set(got) == set("QNBKR")
    for name in "QNBKR":
        np.testing.assert_allclose(np.asarray(got[name]), want[name], rtol=1e-14, err_msg=name)
    np.testing.assert_allclose(np.asarray(theory.avar(P, TAU)), sum(want.values()), rtol=1e-14)


def test_none_means_zero_and_dtype():
    p = NoiseParams(Q=None, N=1.0, B=None, K=0.0, R=None)
    terms = theory.component_avar(p, TAU)
    for name in "QBKR":
        np.testing.assert_array_equal(np.asarray(terms[name]), 0.0)
    out = theory.avar(p, TAU)
    assert out.dtype == jnp.float64 and out.shape == TAU.shape
    np.testing.assert_allclose(np.asarray(out), 1.0 / TAU, rtol=1e-15)


def test_batched_fields_broadcast():
    b = np.array([1e-3, 2e-3, 3e-3])
    out = theory.avar(NoiseParams(N=b, K=1e-4), TAU)
    assert out.shape == (3, TAU.size)
    for j in range(3):
        np.testing.assert_allclose(np.asarray(out[j]), np.asarray(theory.avar(NoiseParams(N=b[j], K=1e-4), TAU)),
                                   rtol=1e-15)


# ------------------------------------------------------------------- with dt


def test_dt_white_quantization_wiener_ramp_are_eq14_exactly():
    dt = 0.01
    tau = dt * np.array([1, 2, 3, 4, 16, 100, 4096])
    got = theory.component_avar(P, tau, dt=dt)
    want = _eq14_terms(P, tau)
    for name in "QNKR":
        np.testing.assert_allclose(np.asarray(got[name]), want[name], rtol=1e-13, err_msg=name)


def test_flicker_ratios_match_design_values_and_brute_force():
    m = np.array([1, 2, 4, 8, 16])
    ratio = theory.flicker_unit(m) / theory.FLICKER_COEF
    # design.md prints 1/ln2 = 1.4427, 1.1542, 1.0500, 1.0154, 1.0046 (4 decimals)
    np.testing.assert_allclose(ratio, [1 / LN2, 1.1542, 1.0500, 1.0154, 1.0046], atol=5e-5)
    assert ratio[0] == pytest.approx(1 / LN2, rel=1e-14)
    # through the public function: the B term is B^2 F(m), the rest eq. (14)
    dt = 0.5
    got = np.asarray(theory.component_avar(NoiseParams(B=0.3), m * dt, dt=dt)["B"])
    np.testing.assert_allclose(got, 0.09 * theory.FLICKER_COEF * ratio, rtol=1e-14)


@pytest.mark.parametrize("m", [*range(1, 41), 47, 64])
def test_flicker_closed_form_equals_double_sum(m):
    # both branches (exact sums for m <= 32, digamma series above); the brute force sums
    # (2m-1)^2 float terms of size ~1 whose total is ~m^2: rounding ~1e-15 relative
    assert theory.flicker_unit(m) == pytest.approx(_flicker_brute(m), rel=1e-12)


@pytest.mark.parametrize("m", [100, 333])
def test_flicker_closed_form_equals_spectral_integral(m):
    # Independent route: the increments have spectral density 2 q |sin(w/2)| (fractional
    # differencing of order -1/2), the triangle weights |W|^2 = (sin(m w/2)/sin(w/2))^4, so
    # F(m) = 1/(pi m^2) * int_0^pi sin^4(m w/2) / sin^3(w/2) dw. quad on each period, fsum.
    f = lambda w: math.sin(m * w / 2) ** 4 / math.sin(w / 2) ** 3 if w > 0 else 0.0
    edges = np.linspace(0.0, math.pi, m + 1)
    parts = [scipy.integrate.quad(f, a, b, epsabs=0, epsrel=1e-13)[0] for a, b in zip(edges[:-1], edges[1:])]
    assert theory.flicker_unit(m) == pytest.approx(math.fsum(parts) / (math.pi * m * m), rel=1e-10)


def test_flicker_large_m_tends_to_asymptote():
    m = np.array([10, 100, 10**3, 10**4, 10**6, 10**9, 10**12])
    excess = theory.flicker_unit(m) / theory.FLICKER_COEF - 1
    assert np.all(np.diff(excess[:5]) < 0) and np.all(excess[:5] > 0)
    assert np.all(np.abs(excess[5:]) < 1e-15)      # below float64 resolution of the ratio
    # leading excess (3/8) O_m / (m^2 ln2) with O_m ~ ln(4m)/2 + gamma/2 (from the closed
    # form); at m = 1e6 it is 4.16e-12
    assert excess[4] == pytest.approx(4.1607e-12, rel=1e-3)


def test_flicker_unit_high_precision():
    import mpmath  # the oracle; in the test extra, so a missing one fails instead of skipping

    mpmath.mp.dps = 40

    def ref(m):
        m = mpmath.mpf(m)
        o = lambda h: (mpmath.digamma(h + mpmath.mpf(1) / 2) + mpmath.euler + 2 * mpmath.log(2)) / 2
        om, d = o(m), o(2 * m - 1) - o(m)
        return 2 / (mpmath.pi * m * m) * ((2 * m * m - mpmath.mpf(1) / 8) * d + 3 * om / 8 + m / 2 + mpmath.mpf(1) / 8)

    ms = [1, 5, 32, 33, 34, 50, 777, 10**5, 10**8, 10**12]
    got = theory.flicker_unit(ms)
    for m, g in zip(ms, got):
        assert g == pytest.approx(float(ref(m)), rel=2e-15)


# ------------------------------------------------------------------- spectral integrals


def _spectral_avar(S, tau):
    """IEEE 952 / design.md: AVAR = 4 int_0^inf S(f) sin^4(pi f tau)/(pi f tau)^2 df with S the
    two-sided rate PSD. With x = pi f tau: (4/(pi tau)) int_0^inf h(x) sin^4 x / x^2 dx,
    h(x) = S(x/(pi tau)). [0, X] by quad per half period; beyond X, sin^4 x =
    (3 - 4 cos 2x + cos 4x)/8 and the cosine parts by QAWF (quad weight='cos', b=inf)."""
    h = lambda x: S(x / (math.pi * tau))
    X = 40 * math.pi
    edges = np.arange(0.0, X + 1e-9, math.pi / 2)
    g = lambda x: h(x) * math.sin(x) ** 4 / x**2 if x > 0 else 0.0
    near = [scipy.integrate.quad(g, a, b, epsabs=0, epsrel=1e-12, limit=200)[0]
            for a, b in zip(edges[:-1], edges[1:])]
    r = lambda x: h(x) / x**2
    far = 3 / 8 * scipy.integrate.quad(r, X, np.inf, epsabs=0, epsrel=1e-12, limit=200)[0]
    scale = r(X)   # QAWF honours only an absolute tolerance
    far -= 0.5 * scipy.integrate.quad(r, X, np.inf, weight="cos", wvar=2.0, epsabs=1e-13 * scale)[0]
    far += 0.125 * scipy.integrate.quad(r, X, np.inf, weight="cos", wvar=4.0, epsabs=1e-13 * scale)[0]
    return 4 / (math.pi * tau) * (math.fsum(near) + far)


@pytest.mark.parametrize("tau", [0.02, 1.0, 30.0])
def test_spectral_integral_white_flicker_random_walk(tau):
    N, B, K = 0.03, 0.005, 4e-4
    # white rate: S = N^2; flicker: S = B^2 / (2 pi f); Wiener rate: S = K^2 / (2 pi f)^2
    cases = {
        "N": (lambda f: N**2, NoiseParams(N=N)),
        "B": (lambda f: B**2 / (2 * math.pi * f), NoiseParams(B=B)),
        "K": (lambda f: K**2 / (2 * math.pi * f) ** 2, NoiseParams(K=K)),
    }
    for name, (S, p) in cases.items():
        want = _spectral_avar(S, tau)
        got = float(theory.avar(p, np.array([tau]))[0])
        assert got == pytest.approx(want, rel=1e-8), name


@pytest.mark.parametrize("T", [0.05, 2.0, 300.0])
def test_spectral_integral_gauss_markov(T):
    sigma = 0.7
    S = lambda f: 2 * sigma**2 * T / (1 + (2 * math.pi * f * T) ** 2)   # FT of sigma^2 e^{-|t|/T}
    for tau in (0.01, 1.0, 50.0):
        want = _spectral_avar(S, tau)
        got = float(theory.gauss_markov_avar(sigma, T, np.array([tau]))[0])
        assert got == pytest.approx(want, rel=1e-8), (T, tau)


# ------------------------------------------------------------------- Gauss-Markov numerics


def _ar1_variogram_oracle(sigma, a, m):
    """AVAR of m-sample means of a stationary AR(1), phi = e^-a, from its variogram
    V(h) = 2 sigma^2 (1 - phi^h): AVAR = -(1/(2 m^2)) sum_h A(h) V(h) with A the
    autocorrelation of the (-1 x m, +1 x m) weights; exact summation (fsum), no cancellation
    at small a because V is evaluated with expm1."""
    h = np.arange(1, 2 * m)
    A = np.where(h <= m, 2 * m - 3 * h, -(2 * m - h)).astype(float)
    V = -2 * sigma**2 * np.expm1(-h * a)
    return -math.fsum(A * V) / (2 * m * m)


def test_ar1_matches_design_formula_and_variogram():
    sigma, dt = 1.3, 0.1
    m = np.array([1, 2, 3, 10, 64, 500])
    for T in (1e-3 * dt, 0.3 * dt, dt, 7 * dt, 1e3 * dt, 1e8 * dt):
        got = np.asarray(theory.gauss_markov_avar(sigma, T, m * dt, dt=dt))
        a = dt / T
        want = np.array([_ar1_variogram_oracle(sigma, a, int(k)) for k in m])
        # the variogram sum has a cancellation factor of a few (|A| V summed vs the result)
        np.testing.assert_allclose(got, want, rtol=1e-12, err_msg=f"T={T}")
        if 0.1 <= a <= 10:   # design.md's formula, fine where nothing cancels
            phi = math.exp(-a)
            s2 = sigma**2 * (1 - phi**2)
            design = s2 * (m * (1 - phi**2) - 3 * phi + 4 * phi ** (m + 1) - phi ** (2 * m + 1)) / (
                m**2 * (1 - phi) ** 2 * (1 - phi**2))
            np.testing.assert_allclose(got, design, rtol=1e-12)


def test_gauss_markov_limits():
    sigma, T = 0.5, 100.0
    # tau << T: like a rate random walk with K^2 = 2 sigma^2 / T (AVAR ~ K^2 tau / 3)
    tau = np.array([1e-6, 1e-4])
    np.testing.assert_allclose(np.asarray(theory.gauss_markov_avar(sigma, T, tau)),
                               2 * sigma**2 / T * tau / 3, rtol=1e-5)
    # tau >> T: like white noise with N^2 = 2 sigma^2 T (AVAR ~ N^2 / tau - 3 sigma^2 T^2/tau^2)
    tau = np.array([1e6, 1e9])
    np.testing.assert_allclose(np.asarray(theory.gauss_markov_avar(sigma, T, tau)),
                               2 * sigma**2 * T / tau - 3 * sigma**2 * T**2 / tau**2, rtol=1e-12)
    # AR(1) with T >> dt at m = 1: sigma^2 (1 - e^{-dt/T}); T << dt: white, sigma^2 / m
    dt = 1.0
    assert float(theory.gauss_markov_avar(sigma, 1e8, [dt], dt=dt)[0]) == pytest.approx(
        sigma**2 * -math.expm1(-1e-8), rel=1e-13)
    np.testing.assert_allclose(np.asarray(theory.gauss_markov_avar(sigma, 1e-3, [1.0, 8.0], dt=dt)),
                               sigma**2 / np.array([1.0, 8.0]), rtol=1e-13)


# ------------------------------------------------------------------- autodiff, vmap, jit


def _central_diff(f, x, rel=1e-4):
    h = rel * x
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("dt", [None, 0.01])
def test_grad_matches_finite_differences(dt):
    tau = 0.01 * np.array([1, 2, 4, 16, 256, 4096])
    loss = lambda p: jnp.sum(jnp.log(theory.avar(p, tau, dt=dt)))
    grad = jax.grad(loss)(P)
    assert isinstance(grad, NoiseParams)
    for name in "QNBKR":
        x0 = getattr(P, name)
        fd = _central_diff(lambda x, name=name: float(loss(P.replace(**{name: x}))), x0)
        # central difference, relative step 1e-4: truncation ~ h^2 f'''/6 ~ 1e-9 relative;
        # rounding ~ 1e-16 |loss| / h, below 1e-7 of these gradients
        assert float(getattr(grad, name)) == pytest.approx(fd, rel=1e-6), name


@pytest.mark.parametrize("dt", [None, 0.5])
def test_gauss_markov_grad(dt):
    tau = 0.5 * np.array([1, 2, 8, 64, 1024])
    loss = lambda s, t: jnp.sum(jnp.log(theory.gauss_markov_avar(s, t, tau, dt=dt)))
    for T in (1e-3, 0.45, 0.5, 0.55, 3.0, 5e2, 5e6):   # both sides of the series switches
        gs, gT = jax.grad(loss, argnums=(0, 1))(0.8, T)
        assert np.isfinite(gs) and np.isfinite(gT)
        fd_T = _central_diff(lambda t: float(loss(0.8, t)), T)
        fd_s = _central_diff(lambda s, T=T: float(loss(s, T)), 0.8)
        # same step and tolerance reasoning as above
        assert float(gT) == pytest.approx(fd_T, rel=1e-6, abs=1e-9 / T), T
        assert float(gs) == pytest.approx(fd_s, rel=1e-6), T


def test_vmap_and_jit_over_params():
    dt = 0.01
    tau = dt * np.array([1, 2, 4, 64])
    rng = np.random.default_rng(0)
    batch = NoiseParams(*(rng.uniform(0.1, 1.0, 6) * s for s in (1e-3, 1e-2, 1e-3, 1e-4, 1e-6)))
    f = jax.jit(jax.vmap(lambda p: theory.avar(p, tau, dt=dt)))
    out = np.asarray(f(batch))
    assert out.shape == (6, tau.size)
    for j in range(6):
        pj = NoiseParams(*(float(getattr(batch, n)[j]) for n in "QNBKR"))
        np.testing.assert_allclose(out[j], np.asarray(theory.avar(pj, tau, dt=dt)), rtol=1e-14)
    g = jax.vmap(lambda s, T: theory.gauss_markov_avar(s, T, tau, dt=dt))(jnp.ones(3), jnp.array([0.1, 1.0, 10.0]))
    assert g.shape == (3, tau.size)
    # without dt, tau itself may be traced
    h = jax.jit(lambda t: theory.avar(P, t))(jnp.asarray(TAU))
    np.testing.assert_allclose(np.asarray(h), np.asarray(theory.avar(P, TAU)), rtol=1e-14)


# ------------------------------------------------------------------- bad input


def _bypass(**fields):
    """A NoiseParams that skipped __post_init__ (which already rejects negatives), to reach
    theory's own guard."""
    p = object.__new__(NoiseParams)
    for f in dataclasses.fields(NoiseParams):
        object.__setattr__(p, f.name, fields.get(f.name, 0.0))
    return p


def test_bad_input():
    with pytest.raises(ValueError, match="tau"):
        theory.avar(P, [1.0, 0.0])
    with pytest.raises(ValueError, match="tau"):
        theory.avar(P, [1.0, np.nan])
    with pytest.raises(ValueError, match="tau"):
        theory.avar(P, [-1.0])
    with pytest.raises(ValueError, match=r"tau.*multiples of dt"):
        theory.avar(P, [0.01, 0.015], dt=0.01)
    with pytest.raises(ValueError, match="tau"):
        theory.avar(P, [0.001], dt=0.01)          # m = 0.1 rounds to 0
    with pytest.raises(ValueError, match="dt"):
        theory.avar(P, [1.0], dt=0.0)
    with pytest.raises(ValueError, match="dt"):
        theory.avar(P, [1.0], dt=float("inf"))
    with pytest.raises(TypeError, match="params"):
        theory.avar({"N": 1.0}, [1.0])
    with pytest.raises(ValueError, match="N = -1"):
        theory.avar(_bypass(N=-1.0), [1.0])
    with pytest.raises(ValueError, match="K = nan"):
        theory.component_avar(_bypass(K=np.nan), [1.0])
    with pytest.raises(TypeError, match="tau must be concrete"):
        jax.jit(lambda t: theory.avar(P, t, dt=0.01))(jnp.array([0.01]))
    with pytest.raises(ValueError, match="sigma"):
        theory.gauss_markov_avar(-1.0, 1.0, [1.0])
    with pytest.raises(ValueError, match="T"):
        theory.gauss_markov_avar(1.0, 0.0, [1.0])
    with pytest.raises(ValueError, match="tau"):
        theory.gauss_markov_avar(1.0, 1.0, [1.5], dt=1.0)
    with pytest.raises(ValueError, match="m must be positive"):
        theory.flicker_unit([0, 1])
