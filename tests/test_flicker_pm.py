"""Flicker PM (the clock's h1 term, noisefit.theory.FlickerPM): theory, generator, MVAR/HVAR,
the covariance tensor's column, the Kalman refusal, and the 5071A posterior.

Oracles, none of them the code under test checking itself:
* numerical quadrature (scipy.integrate.quad) of the definitions: Cin(x) = int_0^x (1 - cos
  t)/t dt, the AVAR as the spectral integral (1/(2 tau^2)) int_0^f_h S_x(f) 16 sin^4(pi f
  tau) df with S_x = h1/(4 pi^2 f), and the rate autocovariance as int S_y(f) cos(2 pi f h
  dt) df;
* NIST SP 1065 Table 5's asymptote (1.038 + 3 ln(2 pi f_h tau)) h1 / (4 pi^2 tau^2);
* Monte Carlo means (and covariances) of the overlapping AVAR, MVAR and HVAR (SP 1065 eqs.
  (11), (14), (18), written out here on the phase, vectorised over the replicates;
  allan_variance and deviations are checked against allantools and Stable32 elsewhere) of
  simulate's output;
* the Toeplitz form 2 tr(A_i S A_j S) (S from the autocovariance) and the exact sum of the
  pair-weighted squared lag covariances over every integer lag (written out here).

Monte Carlo tolerance: the replicates are independent channels, so the standard error of a
mean is the replicates' sd / sqrt(reps), and of a covariance the sd of the centred products
/ sqrt(reps); each comparison must agree within 3.5 standard errors (10 taus: a correct
generator fails one by chance with probability ~0.005 per test; the seeds are fixed).
"""

import math

import numpy as np
import pytest
import scipy.integrate

import noisefit as nf
from noisefit import clock, theory
from noisefit.avar_model_tensor import model_tensor, toeplitz_covariance
from noisefit.avar_model_terms import AvarModel
from noisefit.theory_flicker_pm import cin

FPM = theory.FlickerPM
DT = 1.0
M = 2 ** np.arange(10)                  # m = 1 .. 512
N_SAMPLES, REPS = 2048, 1000
H1 = 3.0


def _quad_cin(x):
    return scipy.integrate.quad(lambda t: (1 - math.cos(t)) / t if t else 0.0, 0, x,
                                limit=2000)[0]


def _quad_avar(tau, f_h, h1=1.0):
    """(1/(2 tau^2)) int_0^f_h h1/(4 pi^2 f) 16 sin^4(pi f tau) df (SP 1065 eq. (9) form)."""
    f = lambda v: h1 / (4 * math.pi**2 * v) * 16 * math.sin(math.pi * v * tau) ** 4  # noqa: E731
    return scipy.integrate.quad(f, 0, f_h, limit=4000)[0] / (2 * tau**2)


def _second(x, m, order):
    """Overlapping differences of the phase x (n + 1, reps) at stride m: order 2
    ``x[i+2m] - 2 x[i+m] + x[i]``, order 3 ``x[i+3m] - 3 x[i+2m] + 3 x[i+m] - x[i]``."""
    if order == 2:
        return x[2 * m:] - 2 * x[m:-m] + x[:-2 * m]
    return x[3 * m:] - 3 * x[2 * m:-m] + 3 * x[m:-2 * m] - x[:-3 * m]


def _avar(x, m):
    return np.mean(_second(x, m, 2) ** 2, axis=0) / (2 * (m * DT) ** 2)


def _mvar(x, m):
    """SP 1065 eq. (14): the m-sums of the second differences, squared, / (2 m^2 tau^2)."""
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(_second(x, m, 2), axis=0)])
    s = c[m:] - c[:-m]
    return np.mean(s**2, axis=0) / (2 * m**2 * (m * DT) ** 2)


def _hvar(x, m):
    return np.mean(_second(x, m, 3) ** 2, axis=0) / (6 * (m * DT) ** 2)


@pytest.fixture(scope="module")
def mc():
    """REPS channels of N_SAMPLES flicker PM rate samples (h1 = 3, f_h = Nyquist): their
    phase x = dt cumsum(y) with x[0] = 0 (N_SAMPLES + 1, REPS) and AVAR at M (REPS, n_tau)."""
    y = nf.simulate(nf.NoiseParams(), N_SAMPLES, DT, seed=20261217, channels=REPS,
                    extra=(FPM(H1),))
    x = np.concatenate([np.zeros((1, REPS)), DT * np.cumsum(y, axis=0)])
    return x, np.stack([_avar(x, int(m)) for m in M], axis=1)


# ----------------------------------------------------------------------------- theory


def test_cin_against_quadrature():
    x = np.array([1e-3, 0.3, 1.99, 2.01, math.pi, 10.0, 100.0, 3000.0])
    ref = np.array([_quad_cin(v) for v in x])
    np.testing.assert_allclose(cin(x), ref, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("f_h", [0.5, 0.2])
def test_avar_is_the_spectral_integral(f_h):
    tau = np.array([1.0, 2.0, 3.0, 8.0, 50.0])
    ours = np.asarray(theory.extra_avar(FPM(2.0, f_h=f_h), tau, dt=DT))
    ref = np.array([_quad_avar(t, f_h, 2.0) for t in tau])
    np.testing.assert_allclose(ours, ref, rtol=1e-7)


def test_avar_approaches_sp1065_asymptote():
    m = 2.0 ** np.arange(0, 14)
    ours = np.asarray(theory.extra_avar(FPM(1.0), m, dt=DT))
    asym = (1.038 + 3 * np.log(2 * math.pi * 0.5 * m)) / (4 * math.pi**2 * m**2)
    ratio = ours / asym
    # 1.038 is 3 gamma - ln 2 = 1.03850 rounded: the ratio tends to 1 + 0.0005/(3 ln(pi m))
    assert abs(ratio[0] - 0.9292) < 1e-3          # m = 1: 7% below (2 pi f_h tau = pi)
    assert np.all(np.abs(ratio[6:] - 1) < 1e-4)   # m >= 64 (2 pi f_h tau >= 200)
    exact = (3 * 0.5772156649015329 - math.log(2) + 3 * np.log(math.pi * m)) / (4 * math.pi**2 * m**2)
    assert np.all(np.abs(ours[6:] / exact[6:] - 1) < 2e-5)


def test_autocovariance_is_the_spectral_integral_and_gives_the_avar():
    h = np.arange(0, 12)
    ours = np.asarray(theory.extra_autocovariance(FPM(1.0), h, dt=DT))
    # S_y(f) = S_x(f) 4 sin^2(pi f dt) / dt^2 of the differenced phase, one-sided
    ref = [scipy.integrate.quad(lambda v, k=k: 4 * math.sin(math.pi * v) ** 2
                                / (4 * math.pi**2 * v) * math.cos(2 * math.pi * v * k),
                                0, 0.5, limit=400)[0] for k in h]
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-14)
    # design.md's structure function from r_h reproduces the closed form
    r = np.asarray(theory.extra_autocovariance(FPM(1.0), np.arange(64), dt=DT))
    D = lambda k: r[0] * k + 2 * np.sum((k - np.arange(1, k)) * r[1:k])  # noqa: E731
    for m in (1, 2, 5, 16, 31):
        avar = (4 * D(m) - D(2 * m)) / (2 * m * m)
        assert avar == pytest.approx(float(theory.extra_avar(FPM(1.0), [m * DT], dt=DT)[0]),
                                     rel=1e-10)


def test_pytree_gradient_and_validation():
    import jax

    tau = M * DT
    g = jax.grad(lambda h1: theory.avar(nf.NoiseParams(), tau, dt=DT,
                                        extra=(FPM(h1),)).sum())(2.0)
    assert float(g) == pytest.approx(float(np.sum(theory.extra_avar(FPM(1.0), tau, dt=DT))))
    assert jax.tree_util.tree_leaves(FPM(2.0, f_h=0.5)) == [2.0]    # f_h is static
    assert theory.term_from_dict(FPM(2.0).as_dict()) == FPM(2.0)
    with pytest.raises(ValueError, match="h1"):
        FPM(-1.0)
    with pytest.raises(ValueError, match="f_h"):
        FPM(1.0, f_h=0.0)
    with pytest.raises(ValueError, match="Nyquist"):
        theory.extra_avar(FPM(1.0, f_h=0.6), tau, dt=DT)
    with pytest.raises(ValueError, match="pass dt"):
        theory.extra_avar(FPM(1.0), tau)
    with pytest.raises(ValueError, match="f_h = 1/\\(2 dt\\)"):
        nf.simulate(nf.NoiseParams(), 256, DT, seed=0, extra=(FPM(1.0, f_h=0.25),))


# ------------------------------------------------------------------------ Monte Carlo


def test_monte_carlo_avar_matches_theory(mc):
    _, avar = mc
    mean, se = avar.mean(axis=0), avar.std(axis=0, ddof=1) / math.sqrt(REPS)
    th = np.asarray(theory.extra_avar(FPM(H1), M * DT, dt=DT))
    z = (mean - th) / se
    assert np.all(np.abs(z) < 3.5), z


def test_monte_carlo_mvar_and_hvar_match_theory(mc):
    x, _ = mc
    ms = np.array([1, 2, 3, 4, 8, 16, 64, 256])
    for est, fn in ((_mvar, clock.mvar), (_hvar, clock.hvar)):
        var = np.stack([est(x, int(m)) for m in ms], axis=1)
        mean, se = var.mean(axis=0), var.std(axis=0, ddof=1) / math.sqrt(REPS)
        th = fn(nf.NoiseParams(), ms * DT, dt=DT, extra=(FPM(H1),))
        z = (mean - th) / se
        assert np.all(np.abs(z) < 3.5), (fn.__name__, z)


def test_monte_carlo_covariance_matches_the_tensor(mc):
    _, avar = mc
    sel = [0, 2, 4, 6]                              # m = 1, 4, 16, 64
    a = avar[:, sel]
    d = a - a.mean(axis=0)
    prod = d[:, :, None] * d[:, None, :]
    cov, se = prod.mean(axis=0), prod.std(axis=0, ddof=1) / math.sqrt(REPS)
    T = model_tensor(M[sel], N_SAMPLES, DT, AvarModel.make("QNBKR", (FPM(1.0),), DT))
    V = T[:, :, -1, -1] * H1**2
    z = (cov - V) / se
    assert np.all(np.abs(z) < 3.5), z


# ----------------------------------------------------------------- covariance tensor


@pytest.mark.parametrize("params, extra", [
    (nf.NoiseParams(), (FPM(1.0),)),
    (nf.NoiseParams(Q=0.3, N=0.5), (FPM(2.0), theory.GaussMarkov(0.7, 5.0))),
])
def test_tensor_matches_toeplitz(params, extra):
    """2 tr(A S A S) on n = 300 samples: the gaps between the exactly summed lags are there
    for m = 1, 2, 3 (lags up to 298), so the smooth part of the column is exercised."""
    m = np.array([1, 2, 3, 8, 20, 50])
    model = AvarModel.make("QN", extra, DT)
    T = model_tensor(m, 300, DT, model)
    p = params.filled()
    v = [p.Q**2, p.N**2, 0.0, 0.0, 0.0] + \
        [t.sigma**2 for t in extra if isinstance(t, theory.GaussMarkov)] + [extra[0].h1]
    V = np.einsum("ijcd,c,d->ij", T, v, v)
    Vt = toeplitz_covariance(m, 300, DT, params, extra=extra)
    rel = np.abs(V - Vt) / np.sqrt(np.outer(np.diag(Vt), np.diag(Vt)))
    assert rel.max() < 1e-5, rel.max()


def _exact_lag_sum(m, n):
    """Cov(avar_i, avar_j) per h1^2 of flicker PM alone by the exact double sum over every
    integer lag: 2 sum_lag npairs(lag) C_ij(lag)^2 / (norm_i norm_j), C from the exact G at
    the integers, G(h) = -(gamma + ln(pi h) - Ci(pi h)) / (4 pi^2), G(0) = 0 (scipy sici)."""
    import scipy.special

    def G(h):
        h = np.abs(h).astype(float)
        hs = np.where(h > 0, h, 1.0)
        val = 0.5772156649015329 + np.log(math.pi * hs) - scipy.special.sici(math.pi * hs)[1]
        return np.where(h > 0, -val / (4 * math.pi**2), 0.0)

    Mv = n - 2 * m + 1
    V = np.zeros((m.size, m.size))
    for i, mi in enumerate(m):
        for j, mj in enumerate(m):
            lag = np.arange(-(Mv[i] - 1), Mv[j])
            npairs = np.minimum(Mv[i] - 1, Mv[j] - 1 - lag) - np.maximum(0, -lag) + 1
            C = sum(a * b * G(lag + q * mj - p * mi) for p, a in enumerate((1, -2, 1))
                    for q, b in enumerate((1, -2, 1)))
            V[i, j] = 2 * np.sum(npairs * C * C) / (4.0 * mi**2 * mj**2 * Mv[i] * Mv[j])
    return V


def test_tensor_matches_the_exact_lag_sum_far_out():
    """n = 20000 and m up to 4096: the quadrature's gaps and the multipole far field."""
    m = np.array([1, 3, 16, 100, 1024, 4096])
    T = model_tensor(m, 20000, DT, AvarModel.make("QNBKR", (FPM(1.0),), DT))
    V, Ve = T[:, :, -1, -1], _exact_lag_sum(m, 20000)
    rel = np.abs(V - Ve) / np.sqrt(np.outer(np.diag(Ve), np.diag(Ve)))
    assert rel.max() < 1e-5, rel.max()


def test_upper_limit_rule_is_one_standard_error():
    """h1 u / AVAR_model over rel_sd = sqrt(2/edf): a share of 0.5 standard errors at the
    5% quantile is an upper limit, 2 standard errors is not (numbers chosen by hand)."""
    from noisefit.avar_flicker_pm import flicker_pm_upper_limit

    unit, model, edf = np.array([1.0, 0.5]), np.array([100.0, 100.0]), np.array([200.0, 50.0])
    rel_sd = math.sqrt(2 / 200)                         # 0.1 at the first tau (the larger share)
    draws = np.full(100, 0.5 * rel_sd * 100.0)
    assert flicker_pm_upper_limit(draws, unit, model, edf)
    assert not flicker_pm_upper_limit(4 * draws, unit, model, edf)


def test_likelihood_refuses_other_bandwidths():
    with pytest.raises(ValueError, match="f_h = 1/\\(2 dt\\)"):
        AvarModel.make("QN", (FPM(1.0, f_h=0.25),), DT)
    with pytest.raises(ValueError, match="more than one FlickerPM"):
        AvarModel.make("QN", (FPM(1.0), FPM(2.0)), DT)


# ------------------------------------------------------------------- clock and Kalman


def test_h_coefficients_report_h1():
    params, extra = clock.h_to_model({"h2": 1e-20, "h1": 4e-22, "h0": 2e-22}, f_h=0.5)
    assert extra == (FPM(4e-22, f_h=0.5),)
    h = clock.params_to_h(params, f_h=0.5, extra=extra)
    assert h["h1"] == pytest.approx(4e-22) and h["h2"] == pytest.approx(1e-20)
    assert clock.params_to_h({"FlickerPM.h1": 5.0}, f_h=0.5)["h1"] == 5.0
    assert clock.H_TABLE["h1"][0] == "FlickerPM.h1"
    with pytest.raises(ValueError, match="h_to_model"):
        clock.h_to_params({"h1": 1e-22}, f_h=0.5)
    with pytest.raises(ValueError, match="FlickerPM terms only"):
        clock.mvar(nf.NoiseParams(), [1.0], dt=DT, extra=(theory.GaussMarkov(1.0, 2.0),))


def test_kalman_path_refuses_flicker_pm():
    y = nf.simulate(nf.NoiseParams(N=1.0), 512, DT, seed=0)
    for call in (lambda: nf.kalman_loglik(nf.NoiseParams(N=1.0), y, DT, extra=(FPM(1.0),)),
                 lambda: nf.kalman_posterior(y, DT, extra=(FPM(1.0),), steps=10)):
        with pytest.raises(ValueError, match=r"extra.*FlickerPM.*AVAR path"):
            call()


def test_auto_candidates_add_flicker_pm_for_clock_data_only():
    from noisefit.avar_model import AUTO_CANDIDATES
    from noisefit.avar_path import _auto_candidates

    y = nf.simulate(nf.NoiseParams(N=1.0), 4096, DT, seed=1)
    imu = nf.allan_variance(y, DT, units="deg/s")
    assert _auto_candidates(imu) == tuple(AUTO_CANDIDATES)
    x = np.concatenate([[0.0], DT * np.cumsum(y)]) * 1e-9
    clk = nf.allan_variance(x, DT, data_type="phase")
    assert _auto_candidates(clk) == tuple(AUTO_CANDIDATES) + ("FlickerPM",)


# ------------------------------------------------------------------------- posteriors


@pytest.mark.slow
def test_posterior_recovers_flicker_pm_on_a_simulated_clock():
    """White PM + flicker PM + white FM (2^17 phase points at 1 s): eq. (14) alone fails its
    predictive check at most taus; with FlickerPM (given, and chosen by auto) every tau
    passes and the 90% interval of h1 covers the truth (one dataset: a 10% chance of a miss
    for a calibrated interval; the seed is fixed)."""
    h = {"h2": 4 * math.pi**2 * 1e-20 / 0.5, "h1": 1e-19, "h0": 2e-22}
    params, extra = clock.h_to_model(h, f_h=0.5)
    y = nf.simulate(params, 2**17, DT, seed=5, extra=extra)
    av = nf.allan_variance(np.concatenate([[0.0], DT * np.cumsum(y)]), DT, data_type="phase")
    eq14 = nf.avar_posterior(av, seed=0).predictive.check()
    assert eq14["misfit"].sum() >= 10
    post = nf.avar_posterior(av, seed=0, extra=(FPM(1e-20),))
    assert not post.predictive.check()["misfit"].any()
    lo, hi = post.intervals["FlickerPM.h1"]
    assert lo < 1e-19 < hi and not post.upper_limits["FlickerPM.h1"]
    assert clock.h_frame(post).loc["h1", "imu_parameter"] == "FlickerPM.h1"
    auto = nf.avar_posterior(av, seed=0, components="auto")
    assert auto.fit.chosen == ("FlickerPM",)


@pytest.mark.slow
def test_cs5071a_misfit_at_short_taus_is_not_flicker_pm(shared_data):
    """The 5071A phase (tau0 = 1 s): eq. (14) misfits at 1-16 s (p < 0.01 each). Flicker PM
    does not explain it: with FlickerPM given the check still fails there (its tau^2 AVAR
    rises with tau, while the data's falls from tau = 1 to 2 s by 7%), and auto keeps
    FlickerPM out (BIC). What fits is a Sinusoid at the Nyquist frequency (a period-2 s
    alternation of the phase), which auto chooses, and then every tau passes."""
    rec = nf.load(shared_data / "stable32" / "cs5071a" / "5071A_phase.txt.gz", dt=1.0,
                  data_type="phase")
    av = nf.allan_variance(rec.y, rec.dt, data_type=rec.data_type)
    short = np.asarray(av.tau) <= 16
    p_eq14 = nf.avar_posterior(av, seed=0).predictive.check()["p_value"][short]
    fpm = nf.avar_posterior(av, seed=0, extra=(FPM(1e-22),))
    p_fpm = fpm.predictive.check()["p_value"]
    assert np.all(np.asarray(p_eq14) < 0.01)
    assert np.asarray(p_fpm)[0] < 1e-6
    # h1 piles up at its prior floor: an upper limit (0, q90), not a detection
    assert fpm.upper_limits["FlickerPM.h1"] and fpm.intervals["FlickerPM.h1"][0] == 0.0
    assert clock.h_frame(fpm).loc["h1", "upper_limit"]
    auto = nf.avar_posterior(av, seed=0, components="auto")
    assert "FlickerPM" not in auto.fit.chosen and "Sinusoid" in auto.fit.chosen
    assert abs(float(np.median(auto.samples["Sinusoid.f0"])) - 0.5) < 1e-3
    assert np.all(np.asarray(auto.predictive.check()["p_value"])[short] > 0.01)
    tried = [s for s in auto.fit.selection if "FlickerPM" in s.model]
    assert tried and not any(s.accepted for s in tried)
