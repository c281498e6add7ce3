"""Tests of the terms beyond eq. (14) (noisefit.theory.GaussMarkov, Sinusoid, MovingAverage,
LowPass; simulate's extra=, lsb=, outliers=).

Oracles, none of them the code under test checking itself:
* IEEE Std 952-1997 Annex C closed forms written out here by hand (C.1.6 sinusoid, C.1.7
  Gauss-Markov) and their asymptotes;
* the structure function of design.md, AVAR(m) = (4 D(m) - D(2m)) / (2 m^2) with
  D(m) = sum_{|h|<m} (m - |h|) r_h, summed here from the autocovariances (written out here
  independently of theory.extra_autocovariance, which is then checked against them);
* Monte Carlo means of noisefit.allan_variance on simulate's output at m = 1..512.

Monte Carlo tolerance: replicates are independent channels, so the standard error of the
mean AVAR at each tau is the replicates' sample sd / sqrt(reps); each tau must agree within
3.5 standard errors (10 taus per test, ~10 tests: a correct simulator fails one comparison
by chance with probability ~0.05 for an arbitrary seed; the seeds are fixed). The errors
these tests catch (point-sampled instead of interval-mean GM: x1.6 at m = 1 for Tc = 3 dt; a
filter applied with the wrong length or started cold; the sinc factor of the sinusoid's
interval means missing) are tens of standard errors.
"""

import math

import jax
import jax.numpy as jnp
import mpmath  # the high-precision oracle; in the test extra (a missing one fails, not skips)
import numpy as np
import pytest

from noisefit import theory
from noisefit.avar import allan_variance
from noisefit.params import NoiseParams
from noisefit.simulation import simulate

GM, SIN, MA, LP = theory.GaussMarkov, theory.Sinusoid, theory.MovingAverage, theory.LowPass
DT = 0.1
M = np.array([1, 2, 3, 4, 5, 7, 8, 13, 16, 31, 64, 100, 257])
N_SAMPLES, REPS = 2048, 400


# ------------------------------------------------------------------- independent oracles


@mpmath.workdps(40)
def _autocov_oracle(term, h, dt):
    """Autocovariance of the interval-mean samples at lags h (written out from the definitions,
    per unit N^2 for the filters)."""
    h = np.abs(np.asarray(h, dtype=float))
    if isinstance(term, GM):
        # Cov of the means over [0, dt] and [h dt, (h+1) dt] of sigma^2 e^{-|t-s|/Tc}, the
        # double integrals done by hand: h = 0: 2 sigma^2 (Tc/dt)^2 (a - 1 + e^-a), h >= 1:
        # sigma^2 (Tc/dt)^2 e^{-h a} (1 - e^-a)(e^a - 1), a = dt/Tc (expm1: no cancellation
        # in 40-digit mpmath: the structure function below cancels r0 - r1 ~ r0 a/3 when
        # Tc >> dt, so the oracle must be far more exact than float64)
        s2, Tc = mpmath.mpf(term.sigma) ** 2, mpmath.mpf(term.Tc)
        a = mpmath.mpf(dt) / Tc
        r0 = 2 * s2 * (a - 1 + mpmath.exp(-a)) / a**2
        return [r0 if k == 0 else s2 / a**2 * (1 - mpmath.exp(-a)) * (mpmath.exp(a) - 1)
                * mpmath.exp(-int(k) * a) for k in h]
    if isinstance(term, SIN):
        w = 2 * math.pi * term.f0
        # mean of A sin(w t + p) over an interval: amplitude A sin(w dt/2)/(w dt/2)
        amp = term.A * math.sin(w * dt / 2) / (w * dt / 2)
        return 0.5 * amp**2 * np.cos(w * h * dt)
    if isinstance(term, MA):
        L = term.L
        return np.where(h < L, (L - h) / L**2, 0.0) / dt
    a = term.a
    return (1 - a) / (1 + a) * a**h / dt


@mpmath.workdps(40)
def _structure_avar(term, m, dt):
    """design.md's structure function summed from the oracle autocovariance (GM in mpmath)."""
    h = np.arange(0, 2 * m)
    r = _autocov_oracle(term, h, dt)
    if isinstance(term, GM):
        D = lambda k: r[0] * k + 2 * mpmath.fsum((k - j) * r[j] for j in range(1, k))
        return float((4 * D(m) - D(2 * m)) / (2 * m * m))
    D = lambda k: r[0] * k + 2 * math.fsum((k - h[1:k]) * r[1:k])
    return (4 * D(m) - D(2 * m)) / (2 * m * m)


@mpmath.workdps(40)
def _ieee_gm(sigma, Tc, tau):
    """IEEE 952 C.1.7 (design.md): sigma^2 (Tc/tau)^2 (2 tau/Tc - 3 + 4 e^-tau/Tc - e^-2tau/Tc),
    in 40-digit mpmath (the bracket cancels to 2 r^3/3 for r = tau/Tc << 1)."""
    out = []
    for t in np.atleast_1d(tau):
        r = mpmath.mpf(float(t)) / mpmath.mpf(Tc)
        out.append(float(mpmath.mpf(sigma) ** 2 / r**2 * (2 * r - 3 + 4 * mpmath.exp(-r) - mpmath.exp(-2 * r))))
    return np.array(out)


def _ieee_sin(A, f0, tau):
    """IEEE 952 C.1.6: ADEV = A sin^2(pi f0 tau) / (pi f0 tau)."""
    x = np.pi * f0 * tau
    return (A * np.sin(x) ** 2 / x) ** 2


TERMS = [GM(0.5, 2.0), GM(0.5, 0.01), GM(0.5, 30.0), GM(1.0, 1e4), SIN(0.3, 1.7),
         SIN(0.3, 0.05), SIN(2.0, 13.0), MA(1), MA(2), MA(4), MA(13), LP(0.0), LP(0.3),
         LP(0.8), LP(0.99)]


# ------------------------------------------------------------------- theory vs oracles


@pytest.mark.parametrize("term", TERMS, ids=repr)
def test_exact_avar_equals_structure_function(term):
    got = np.asarray(theory.extra_avar(term, M * DT, dt=DT))
    want = np.array([_structure_avar(term, int(m), DT) for m in M])
    # the structure-function sums cancel ~m^2-fold (4 D(m) - D(2m) vs D ~ m r_0): rounding
    # ~1e-16 m^2 relative to r_0 / m; relative to the result it is worse where the result is
    # tiny (the sinusoid's zeros, a GM with Tc >> tau), hence the absolute part
    scale = float(_autocov_oracle(term, [0], DT)[0])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-13 * scale)


@pytest.mark.parametrize("term", TERMS, ids=repr)
def test_autocovariance_matches_oracle(term):
    lags = np.arange(-20, 21)
    got = np.asarray(theory.extra_autocovariance(term, lags, dt=DT))
    want = np.array([float(v) for v in _autocov_oracle(term, lags, DT)])
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-300)


def test_gauss_markov_is_ieee_c17_with_and_without_dt():
    tau = DT * M
    for sigma, Tc in ((0.7, 0.5), (0.7, 3.0), (2.0, 80.0)):
        t = GM(sigma, Tc)
        want = _ieee_gm(sigma, Tc, tau)
        np.testing.assert_allclose(np.asarray(theory.extra_avar(t, tau)), want, rtol=1e-9)
        # interval means of the continuous process: the same curve, exactly, at tau = m dt
        np.testing.assert_allclose(np.asarray(theory.extra_avar(t, tau, dt=DT)), want, rtol=1e-9)
    # asymptotes: tau << Tc like K^2 tau/3 with K^2 = 2 sigma^2/Tc (slope +1/2); tau >> Tc like
    # N^2/tau with N^2 = 2 sigma^2 Tc (slope -1/2); ADEV peak near 1.89 Tc (IEEE 952 C.1.7)
    t = GM(0.5, 10.0)
    small = np.array([1e-5, 1e-3])
    np.testing.assert_allclose(np.asarray(theory.extra_avar(t, small)),
                               2 * 0.25 / 10 * small / 3, rtol=1e-3)
    big = np.array([1e6, 1e8])
    np.testing.assert_allclose(np.asarray(theory.extra_avar(t, big)), 2 * 0.25 * 10 / big, rtol=1e-4)
    grid = np.linspace(1.0, 40.0, 39001)
    peak = grid[np.argmax(np.asarray(theory.extra_avar(t, grid)))]
    assert peak / 10.0 == pytest.approx(1.89, abs=0.01)
    # and the peak value, against a scalar optimiser on the hand-written formula
    import scipy.optimize
    best = scipy.optimize.minimize_scalar(lambda x: -_ieee_gm(0.5, 10.0, x)[0], bounds=(5, 40),
                                          method="bounded", options={"xatol": 1e-8})
    assert float(theory.extra_avar(t, [peak])[0]) == pytest.approx(-best.fun, rel=1e-8)
    assert best.x / 10.0 == pytest.approx(1.89, abs=0.01)


def test_sinusoid_is_ieee_c16_with_and_without_dt():
    tau = DT * M
    for A, f0 in ((0.4, 0.37), (0.4, 5.0), (1.0, 0.001)):
        t = SIN(A, f0)
        want = _ieee_sin(A, f0, tau)
        np.testing.assert_allclose(np.asarray(theory.extra_avar(t, tau)), want, rtol=1e-12, atol=1e-30)
        np.testing.assert_allclose(np.asarray(theory.extra_avar(t, tau, dt=DT)), want, rtol=1e-12, atol=1e-30)
    # zero at whole periods; envelope peak ADEV 0.7246 A at tau = 0.3710 / f0
    t = SIN(2.0, 0.5)
    assert float(theory.extra_avar(t, [2.0, 4.0, 6.0])[2]) < 1e-30
    grid = np.linspace(0.1, 1.9, 180001)
    adev = np.sqrt(np.asarray(theory.extra_avar(t, grid)))
    assert grid[np.argmax(adev)] * 0.5 == pytest.approx(0.3710, abs=1e-4)
    assert adev.max() / 2.0 == pytest.approx(0.7246, abs=1e-4)


def test_filters_closed_forms_and_asymptote():
    # moving average, m >= L: N^2/tau - N^2 dt (L^2 - 1)/(2 L tau^2); at m = 1 < L:
    # E(x[k+1] - x[k])^2 / 2 = s2 / L^2 (two samples differ by one w in, one w out)
    for L in (2, 4, 16):
        m = np.array([L, L + 1, 2 * L, 100 * L])
        got = np.asarray(theory.extra_avar(MA(L), m * DT, dt=DT))
        np.testing.assert_allclose(got, 1 / (m * DT) - DT * (L * L - 1) / (2 * L * (m * DT) ** 2),
                                   rtol=1e-13)
        assert float(theory.extra_avar(MA(L), [DT], dt=DT)[0]) == pytest.approx(1 / (DT * L * L), rel=1e-13)
    # low pass: AVAR(1) = Var (1 - a) = s2 (1 - a)^2 / (1 + a); a = 0 is white
    for a in (0.2, 0.75, 0.999):
        assert float(theory.extra_avar(LP(a), [DT], dt=DT)[0]) == pytest.approx(
            (1 - a) ** 2 / (1 + a) / DT, rel=1e-12)
    np.testing.assert_allclose(np.asarray(theory.extra_avar(LP(0.0), M * DT, dt=DT)), 1 / (M * DT),
                               rtol=1e-14)
    # long tau: both tend to the white line; without dt both are the white line
    for t in (MA(8), LP(0.9)):
        far = np.array([1e4, 1e6]) * DT
        np.testing.assert_allclose(np.asarray(theory.extra_avar(t, far, dt=DT)), 1 / far, rtol=2e-3)
        np.testing.assert_allclose(np.asarray(theory.extra_avar(t, far)), 1 / far, rtol=1e-15)


def test_avar_with_extra_adds_terms_and_filters_the_white_part():
    p = NoiseParams(Q=1e-3, N=0.05, B=2e-3, K=1e-4, R=1e-6)
    tau = M * DT
    base = theory.component_avar(p, tau, dt=DT)
    ex = (GM(0.01, 3.0), SIN(0.02, 0.7), MA(4), GM(0.02, 50.0))
    comp = theory.component_avar(p, tau, dt=DT, extra=ex)
    assert list(comp) == ["Q", "N", "B", "K", "R", "GaussMarkov", "Sinusoid", "GaussMarkov_2"]
    assert theory.extra_names(ex) == ("GaussMarkov", "Sinusoid", "GaussMarkov_2")
    for name in "QBKR":
        np.testing.assert_array_equal(np.asarray(comp[name]), np.asarray(base[name]))
    np.testing.assert_allclose(np.asarray(comp["N"]),
                               0.05**2 * np.array([_structure_avar(MA(4), int(m), DT) for m in M]),
                               rtol=1e-10)
    np.testing.assert_allclose(np.asarray(comp["GaussMarkov_2"]), _ieee_gm(0.02, 50.0, tau), rtol=1e-9)
    total = np.asarray(theory.avar(p, tau, dt=DT, extra=ex))
    np.testing.assert_allclose(total, sum(np.asarray(v) for v in comp.values()), rtol=1e-14)
    # old calls unchanged; extra=() is the five-term curve bit for bit
    np.testing.assert_array_equal(np.asarray(theory.avar(p, tau, dt=DT, extra=())),
                                  np.asarray(theory.avar(p, tau, dt=DT)))
    # without dt the filter is its asymptote (the white line) and GM/Sinusoid the IEEE forms
    c0 = theory.component_avar(p, tau, extra=ex)
    np.testing.assert_allclose(np.asarray(c0["N"]), 0.05**2 / tau, rtol=1e-15)
    assert set(c0) == set(comp)


def test_terms_json_round_trip_and_units():
    for t in (GM(0.5, 2.0), SIN(0.3, 1.7), MA(4), LP(0.25)):
        d = t.as_dict()
        assert d["term"] == t.KIND and set(d) - {"term"} == set(t.UNITS)
        assert theory.term_from_dict(d) == t
        import json
        assert theory.term_from_dict(json.loads(json.dumps(d))) == t
    assert GM.UNITS == {"sigma": "u", "Tc": "s"} and SIN.UNITS == {"A": "u", "f0": "Hz"}
    assert set(theory.EXTRA_TERMS) == {GM, SIN, MA, LP, theory.FlickerPM}   # test_flicker_pm.py


# ------------------------------------------------------------------- autodiff, vmap, jit


def _central_diff(f, x, rel=1e-5):
    h = rel * x
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("dt", [None, DT])
def test_grad_finite_and_matches_finite_differences(dt):
    tau = DT * np.array([1, 2, 3, 8, 64, 512])
    p = NoiseParams(N=0.05, K=1e-4)
    cases = {
        "GaussMarkov": (lambda s, T: (GM(s, T),), (0.02, 3.0)),
        "Sinusoid": (lambda A, f: (SIN(A, f),), (0.03, 0.37)),
        "LowPass": (lambda a, _: (LP(a),), (0.6, 1.0)),
    }
    for name, (make, x0) in cases.items():
        loss = lambda u, v, make=make: jnp.sum(jnp.log(theory.avar(p, tau, dt=dt, extra=make(u, v))))
        g = jax.grad(loss, argnums=(0, 1))(*x0)
        assert all(np.isfinite(float(gi)) for gi in g), name
        fd0 = _central_diff(lambda u, loss=loss, x0=x0: float(loss(u, x0[1])), x0[0])
        # central difference, relative step 1e-5: truncation ~1e-10, rounding ~1e-16/1e-5
        assert float(g[0]) == pytest.approx(fd0, rel=1e-6, abs=1e-8), name
        if name != "LowPass":
            fd1 = _central_diff(lambda v, loss=loss, x0=x0: float(loss(x0[0], v)), x0[1])
            assert float(g[1]) == pytest.approx(fd1, rel=1e-6, abs=1e-8), name
    # the whole grad of a mixed model, through NoiseParams and the terms together
    g = jax.grad(lambda pp, ex: jnp.sum(theory.avar(pp, tau, dt=dt, extra=ex)), argnums=(0, 1))(
        p, (GM(0.02, 3.0), SIN(0.03, 0.37), LP(0.5)))
    leaves = jax.tree_util.tree_leaves(g)
    assert len(leaves) == 10 and all(np.isfinite(float(v)) for v in leaves)


def test_grad_at_switches_and_extremes():
    # the series branches of the GM/AR(1) helpers switch at tau/Tc = 1 and dt/Tc = 1
    tau = DT * np.array([1, 2, 10, 100])
    for T in (1e-3, 0.099, 0.1, 0.101, 1.0, 10.0, 1e6):
        for dt in (None, DT):
            g = jax.grad(lambda t, dt=dt: jnp.sum(theory.extra_avar(GM(1.0, t), tau, dt=dt)))(T)
            assert np.isfinite(float(g)), (T, dt)
        g = jax.grad(lambda t: jnp.sum(theory.extra_autocovariance(GM(1.0, t), np.arange(5), dt=DT)))(T)
        assert np.isfinite(float(g)), T
    for a in (1e-6, 0.5, 0.999):
        g = jax.grad(lambda x: jnp.sum(theory.extra_avar(LP(x), tau, dt=DT)))(a)
        assert np.isfinite(float(g)), a


def test_vmap_and_jit_over_terms():
    tau = DT * np.array([1, 2, 4, 64])
    sig = jnp.array([0.1, 0.2, 0.3])
    Tc = jnp.array([0.5, 5.0, 50.0])
    f = jax.jit(jax.vmap(lambda s, T: theory.extra_avar(GM(s, T), tau, dt=DT)))
    out = np.asarray(f(sig, Tc))
    assert out.shape == (3, 4)
    for j in range(3):
        np.testing.assert_allclose(out[j], _ieee_gm(float(sig[j]), float(Tc[j]), tau), rtol=1e-9)
    # batched fields broadcast like NoiseParams
    b = np.asarray(theory.extra_avar(SIN(np.array([1.0, 2.0]), 0.3), tau))
    assert b.shape == (2, 4)
    np.testing.assert_allclose(b[1], 4 * b[0], rtol=1e-14)
    # a term is a pytree: MovingAverage's L is static, no leaves
    assert jax.tree_util.tree_leaves(MA(4)) == []
    assert len(jax.tree_util.tree_leaves(GM(1.0, 2.0))) == 2


# ------------------------------------------------------------------- Monte Carlo


def _mc(p, extra, seed, n=N_SAMPLES, reps=REPS, **kw):
    y = simulate(p, n, DT, seed=seed, channels=reps, extra=extra, **kw)
    av = allan_variance(y, DT, taus="octave", alpha=0)
    assert av.m[0] == 1 and av.m[-1] == 512
    mean = av.avar.mean(axis=1)
    se = av.avar.std(axis=1, ddof=1) / math.sqrt(reps)
    return av, mean, se


MC_CASES = [
    (NoiseParams(), (GM(0.8, 0.03),)),         # Tc < dt
    (NoiseParams(), (GM(0.8, 1.0),)),
    (NoiseParams(), (GM(0.8, 20.0),)),         # Tc = 200 dt (issue: 1-100 s)
    (NoiseParams(), (SIN(0.5, 0.37),)),
    (NoiseParams(), (SIN(0.5, 3.1),)),         # period 3.2 samples
    (NoiseParams(N=0.3), (MA(8),)),
    (NoiseParams(N=0.3), (MA(16),)),
    (NoiseParams(N=0.3), (LP(0.7),)),
    (NoiseParams(Q=0.01, N=0.05, B=0.02, K=0.003, R=1e-4),
     (GM(0.05, 2.0), SIN(0.04, 1.3), MA(4))),
]


@pytest.mark.parametrize("case", range(len(MC_CASES)))
def test_monte_carlo_avar_matches_theory(case):
    p, extra = MC_CASES[case]
    av, mean, se = _mc(p, extra, seed=1000 + case)
    want = np.asarray(theory.avar(p, av.tau, dt=DT, extra=extra))
    z = (mean - want) / se
    assert np.all(np.abs(z) < 3.5), dict(zip(av.m.tolist(), np.round(z, 2).tolist()))


def test_monte_carlo_rejects_the_point_sampled_gauss_markov():
    # the interval-mean theory is what the simulator draws; the AR(1) of point samples
    # (gauss_markov_avar with dt) is higher at m = 1 (averaging over the interval smooths) and
    # is rejected by far
    t = GM(0.8, 0.3)
    av, mean, se = _mc(NoiseParams(), (t,), seed=77)
    point = np.asarray(theory.gauss_markov_avar(0.8, 0.3, av.tau, dt=DT))
    assert (point[0] - mean[0]) / se[0] > 10


@pytest.mark.parametrize("term", [GM(0.8, 0.5), SIN(0.5, 1.3), MA(5), LP(0.6)], ids=repr)
def test_monte_carlo_autocovariance(term):
    p = NoiseParams(N=1.0) if term.IS_FILTER else NoiseParams()
    y = simulate(p, 256, DT, seed=31, channels=2000, extra=(term,))
    lags = np.arange(0, 8)
    want = np.asarray(theory.extra_autocovariance(term, lags, dt=DT))
    for h in lags:
        # the process has mean zero: mean of products over k, one estimate per channel;
        # se from the channels (sinusoid: products are phase-dependent, still independent
        # over channels)
        c = (y[h:] * y[: y.shape[0] - h]).mean(axis=0)
        se = c.std(ddof=1) / math.sqrt(c.size)
        assert abs(c.mean() - want[h]) < 4 * se + 1e-12, (h, c.mean(), want[h])


def test_simulated_filters_start_stationary():
    # variance of the first and the last samples equals the stationary variance (a cold
    # start would make y[0]'s variance s2/L for the MA, (1-a)^2 s2 for the low pass)
    s2 = 1.0 / DT
    for term, var in ((MA(8), s2 / 8), (LP(0.8), s2 * 0.2 / 1.8)):
        y = simulate(NoiseParams(N=1.0), 20, DT, seed=3, channels=20000, extra=(term,))
        # sample variance of 20000: relative se sqrt(2/20000) = 1%; 4% tolerance
        assert y[0].var() == pytest.approx(var, rel=0.04), term
        assert y[-1].var() == pytest.approx(var, rel=0.04), term


def test_extra_keeps_the_five_term_streams():
    p = NoiseParams(Q=0.01, N=0.1, B=0.02, K=0.01, R=1e-3)
    base = simulate(p, 500, DT, seed=9)
    with_gm = simulate(p, 500, DT, seed=9, extra=(GM(0.3, 2.0),))
    gm_only = simulate(NoiseParams(), 500, DT, seed=9, extra=(GM(0.3, 2.0),))
    np.testing.assert_allclose(with_gm, base + gm_only, rtol=1e-12, atol=1e-12)
    # the white part before filtering is the same realisation: the L-tap mean of the same
    # white samples (with L-1 earlier ones) reproduces the filtered output
    white = simulate(NoiseParams(N=0.1), 500, DT, seed=9)
    filt = simulate(NoiseParams(N=0.1), 500, DT, seed=9, extra=(MA(3),))
    np.testing.assert_allclose(filt[2:], (white[2:] + white[1:-1] + white[:-2]) / 3, rtol=1e-12)


def test_lsb_quantization():
    # white noise of sd = 1 LSB: the output is on the LSB grid, and its AVAR is the
    # Widrow approximation (s2 + lsb^2/12)/m (error term ~ exp(-2 pi^2) ~ 3e-9 relative)
    lsb, N = 0.05, 0.05 * math.sqrt(DT)
    p = NoiseParams(N=N)
    y = simulate(p, N_SAMPLES, DT, seed=12, channels=REPS, lsb=lsb)
    k = y / lsb
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    av = allan_variance(y, DT, taus="octave", alpha=0)
    mean, se = av.avar.mean(axis=1), av.avar.std(axis=1, ddof=1) / math.sqrt(REPS)
    want = (N**2 / DT + lsb**2 / 12) / av.m
    z = (mean - want) / se
    assert np.all(np.abs(z) < 3.5), np.round(z, 2)
    # unquantized theory is 1/12 low at m = 1: far outside the Monte Carlo error
    assert (mean[0] - N**2 / DT) / se[0] > 10


def test_simulated_outliers():
    p = NoiseParams(N=0.2, K=1e-3)
    clean = simulate(p, 10000, DT, seed=4, channels=3)
    dirty = simulate(p, 10000, DT, seed=4, channels=3, outliers=(250, (10, 50)))
    sigma1 = math.sqrt(float(theory.avar(p, [DT], dt=DT)[0]))
    for j in range(3):
        diff = dirty[:, j] - clean[:, j]
        idx = np.flatnonzero(diff)
        assert idx.size == 250
        size = np.abs(diff[idx]) / sigma1
        assert size.min() >= 10 - 1e-9 and size.max() <= 50 + 1e-9
        assert 0.3 < np.mean(diff[idx] > 0) < 0.7          # random signs (250 draws: sd 0.03)
    fixed = simulate(p, 1000, DT, seed=4, outliers=(5, 20.0)) - simulate(p, 1000, DT, seed=4)
    np.testing.assert_allclose(np.sort(np.abs(fixed[fixed != 0])), 20 * sigma1, rtol=1e-10)


# ------------------------------------------------------------------- bad input


def test_bad_input():
    with pytest.raises(ValueError, match="GaussMarkov.Tc"):
        GM(1.0, 0.0)
    with pytest.raises(ValueError, match="GaussMarkov.sigma"):
        GM(-1.0, 1.0)
    with pytest.raises(ValueError, match="Sinusoid.f0"):
        SIN(1.0, -2.0)
    with pytest.raises(TypeError, match="Sinusoid.A"):
        SIN("1", 2.0)
    with pytest.raises(TypeError, match="MovingAverage.L"):
        MA(4.0)
    with pytest.raises(ValueError, match="MovingAverage.L"):
        MA(0)
    with pytest.raises(ValueError, match=r"LowPass.a.*\[0, 1\)"):
        LP(1.0)
    with pytest.raises(ValueError, match="at most one filter"):
        theory.avar(NoiseParams(N=1.0), [DT], dt=DT, extra=(MA(2), LP(0.5)))
    with pytest.raises(TypeError, match=r"extra\[1\]"):
        theory.avar(NoiseParams(N=1.0), [DT], dt=DT, extra=(MA(2), {"term": "LowPass"}))
    with pytest.raises(TypeError, match="extra must be a tuple"):
        theory.avar(NoiseParams(N=1.0), [DT], dt=DT, extra="GaussMarkov")
    with pytest.raises(ValueError, match="tau"):
        theory.extra_avar(GM(1.0, 1.0), [0.15], dt=DT)
    with pytest.raises(ValueError, match="lags must be integers"):
        theory.extra_autocovariance(GM(1.0, 1.0), [0.5], dt=DT)
    with pytest.raises(ValueError, match="dt"):
        theory.extra_autocovariance(GM(1.0, 1.0), [1], dt=0.0)
    with pytest.raises(ValueError, match="unknown term"):
        theory.term_from_dict({"term": "Flicker"})
    with pytest.raises(ValueError, match="exactly the fields"):
        theory.term_from_dict({"term": "GaussMarkov", "sigma": 1.0})
    p = NoiseParams(N=1.0)
    with pytest.raises(TypeError, match="outliers must be a pair"):
        simulate(p, 100, DT, outliers=5)
    with pytest.raises(ValueError, match="exceeds"):
        simulate(p, 100, DT, outliers=(101, 10.0))
    with pytest.raises(ValueError, match="lo <= hi"):
        simulate(p, 100, DT, outliers=(3, (50, 10)))
    with pytest.raises(ValueError, match="ADEV at tau = dt"):
        simulate(NoiseParams(), 100, DT, outliers=(3, 10.0))
    with pytest.raises(ValueError, match="lsb"):
        simulate(p, 100, DT, lsb=0.0)
    with pytest.raises(TypeError, match="scalar"):
        simulate(p, 100, DT, extra=(GM(np.array([1.0, 2.0]), 1.0),))


@pytest.mark.parametrize("p,term", [(NoiseParams(), GM(0.8, 0.5)), (NoiseParams(N=0.3), MA(4)),
                                    (NoiseParams(N=0.3), LP(0.7))], ids=["GM", "MA", "LP"])
def test_autocovariance_gives_the_avar_covariance(p, term):
    # what the AVAR likelihood needs: for Gaussian samples with covariance S (Toeplitz from
    # extra_autocovariance, x N^2 for a filter), the overlapping AVAR at m is y^T A_m y and
    # Cov(avar_i, avar_j) = 2 tr(A_i S A_j S) (design.md). Checked against the Monte Carlo
    # covariance over 20000 records of 48 samples (relative se of a variance sqrt(2/20000)
    # times a kurtosis factor, ~1.5%: tolerance 6% plus 2% of the largest variance for the
    # small off-diagonal terms). Not for the Sinusoid: a random-phase sinusoid
    # is not Gaussian, and this formula overstates its AVAR scatter.
    n, reps, ms = 48, 20000, (1, 2, 4, 8)
    r = np.asarray(theory.extra_autocovariance(term, np.arange(n), dt=DT)) * (p.N**2 if term.IS_FILTER else 1.0)
    S = r[np.abs(np.subtract.outer(np.arange(n), np.arange(n)))]
    A = []
    for m in ms:
        w = np.zeros((n - 2 * m + 1, n))
        for k in range(n - 2 * m + 1):
            w[k, k:k + m] = -1.0 / m
            w[k, k + m:k + 2 * m] = 1.0 / m
        A.append(w.T @ w / (2 * w.shape[0]))
    cov = np.array([[2 * np.trace(Ai @ S @ Aj @ S) for Aj in A] for Ai in A])
    y = simulate(p, n, DT, seed=55, channels=reps, extra=(term,))
    est = np.stack([np.einsum("kc,kl,lc->c", y, Ai, y) for Ai in A])
    mean = np.array([float(theory.extra_avar(term, [m * DT], dt=DT)[0]) for m in ms]) * (
        p.N**2 if term.IS_FILTER else 1.0)
    np.testing.assert_allclose(est.mean(axis=1), mean, rtol=0.03)
    err = np.abs(np.cov(est) - cov)
    assert np.all(err <= 0.06 * np.abs(cov) + 0.02 * np.diag(cov).max()), np.round(np.cov(est) / cov, 3)
