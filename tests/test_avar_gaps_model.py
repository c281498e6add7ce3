"""The AVAR covariance of a model with extra terms on a gapped record (model_tensor with the gap
mask) and the auto path on gapped curves.

Oracles: the Toeplitz form 2 tr(A_i S A_j S) with A_i averaging only the windows that survive
the gaps (toeplitz_covariance(present=...), S from theory.extra_autocovariance: not the lag
columns under test), the five-term gapped tensor and likelihood of avar_gaps /
avar_likelihood (eq. (14) alone must give them exactly), and Monte Carlo of gapped AVAR
estimates."""

import warnings

import numpy as np
import pytest

import noisefit as nf
from noisefit import avar_gaps as ag
from noisefit import avar_likelihood as al
from noisefit import avar_model as am
from noisefit import theory
from noisefit.avar_path import avar_posterior
from noisefit.sampler import ConvergenceWarning

DT = 0.01


def _mask(n):
    """One long gap (a tenth of the record) and three short ones."""
    p = np.ones(n, dtype=bool)
    p[n // 4:n // 4 + n // 10] = False
    p[[n // 50, 3 * n // 4, 3 * n // 4 + 1, 9 * n // 10]] = False
    return p


def _amplitudes(T, p, extra):
    v = np.zeros(T.shape[2])
    v[0], v[1] = p.Q**2, p.N**2
    for k, t in enumerate(t for t in extra if isinstance(t, theory.GaussMarkov)):
        v[5 + k] = t.sigma**2
    for t in extra:
        if isinstance(t, theory.FlickerPM):   # its column is per unit h1 (a variance), last
            v[-1] = t.h1
    return v


@pytest.mark.parametrize("extra,p,tol", [
    ((theory.GaussMarkov(1.0, 0.5),), nf.NoiseParams(N=0.05), 1e-10),
    ((theory.LowPass(0.6),), nf.NoiseParams(N=0.3, Q=0.002), 1e-10),
    ((theory.MovingAverage(7),), nf.NoiseParams(N=0.3), 1e-10),
    ((theory.MovingAverage(5), theory.GaussMarkov(0.5, 0.3), theory.GaussMarkov(0.2, 0.04)),
     nf.NoiseParams(N=0.3, Q=0.001), 1e-10),
    # flicker PM's column leaves out its Nyquist alternation (< 1e-5, avar_flicker_pm)
    ((theory.FlickerPM(2e-3, 50.0),), nf.NoiseParams(N=0.03), 1e-5),
], ids=["GM", "LP+Q", "MA", "MA+GM+GM+Q", "FPM"])
def test_gapped_model_tensor_equals_toeplitz_trace(extra, p, tol):
    # n = 400, m up to 64: lags beyond 64 of every breakpoint go through the bin rule, and a
    # GM with Tc = 50 samples still carries weight there; exact in both (~1e-15 seen; flicker
    # PM 2e-6, as without gaps)
    m = np.array([1, 2, 3, 5, 8, 13, 20, 33, 64])
    n = 400
    present = _mask(n)
    model = am.AvarModel.make("QN", extra, DT)
    T = am.model_tensor(m, n, DT, model, present=present)
    v = _amplitudes(T, p, extra)
    V = np.einsum("ijcd,c,d->ij", T, v, v)
    B = am.toeplitz_covariance(m, n, DT, p, extra, present=present)
    scale = np.sqrt(np.outer(np.diag(B), np.diag(B)))
    assert np.max(np.abs(V - B) / scale) < tol
    # the gap-free tensor of the same span is far off (the oracle sees the gaps)
    B0 = am.toeplitz_covariance(m, n, DT, p, extra)
    assert np.max(np.abs(B0 - B) / scale) > 0.1


def test_eq14_model_tensor_is_the_gapped_tensor():
    n = 3000
    present = _mask(n)
    m = np.array([1, 2, 4, 8, 16, 32, 64, 128, 256])
    T = am.model_tensor(m, n, DT, am.AvarModel.make("QNBKR", (), DT), present=present)
    np.testing.assert_array_equal(T, ag.covariance_tensor_gapped(m, present, DT))
    full = np.ones(n, dtype=bool)   # nothing missing: the gap-free quadrature itself
    model = am.AvarModel.make("QN", (theory.GaussMarkov(1.0, 0.2),), DT)
    np.testing.assert_array_equal(am.model_tensor(m, n, DT, model, present=full),
                                  am.model_tensor(m, n, DT, model))
    with pytest.raises(ValueError, match="present"):
        am.model_tensor(m, n, DT, model, present=present[:-1])


def test_gap_weights_cache_gives_the_fresh_tensor():
    # the pair weights are kept per gap pattern; a later build (other columns, a subset of
    # the taus, a tau order reversed) must equal one built from an empty cache
    n = 5000
    present = _mask(n)
    m = np.array([1, 3, 9, 27, 81, 243])
    model = am.AvarModel.make("QNBK", (theory.GaussMarkov(1.0, 0.3),), DT)
    ag._CACHE.clear()
    first = am.model_tensor(m, n, DT, model, present=present)
    five = ag.covariance_tensor_gapped(m, present, DT)
    rev = ag.covariance_tensor_gapped(m[::-1], present, DT)
    ag._CACHE.clear()
    sub = ag.covariance_tensor_gapped(m[2:], present, DT)
    ag._CACHE.clear()
    np.testing.assert_array_equal(am.model_tensor(m, n, DT, model, present=present), first)
    np.testing.assert_array_equal(ag.covariance_tensor_gapped(m, present, DT), five)
    # the mirrored lags of a reversed pair change only the rounding of flicker's cancelling
    # tail sum in the ramp cross term (~1e-8 of that entry)
    np.testing.assert_allclose(rev, five[::-1, ::-1], rtol=1e-7, atol=0)
    np.testing.assert_array_equal(sub, five[2:, 2:])


def _gapped_avar(y, present, m):
    """(n_m, channels) overlapping AVAR of the (n, channels) records `y` averaged over the
    windows without a missing sample (NIST SP 1065 eq. (11) restricted to them), by its
    definition: ``mean_k (x[k + 2m] - 2 x[k + m] + x[k])^2 / (2 m^2)``, x the cumulative sum."""
    x = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0)])
    out = []
    for k in m:
        z = x[2 * k:] - 2 * x[k:-k] + x[:-2 * k]
        valid = ag.window_mask(present, int(k))
        out.append(np.mean(z[valid] ** 2, axis=0) / (2.0 * k * k))
    return np.array(out)


@pytest.mark.parametrize("kind, seed", [("GaussMarkov", 31), ("MovingAverage", 32)])
def test_gapped_model_covariance_matches_monte_carlo(kind, seed):
    # 2000 records with one gap mask (a long gap and 12 short ones); the sample covariance of
    # their AVAR at octave taus against the model tensor: each entry's standard error is
    # sqrt((V_ii V_jj + V_ij^2) / reps) (Gaussian approximation of the AVAR estimates), 5 SE
    # for the largest of the ~45 entries; the mean within 5 SE of the exact curve
    n, reps = 1024, 2000
    rng = np.random.default_rng(seed)
    present = np.ones(n, dtype=bool)
    present[400:560] = False
    for s in rng.choice(n - 3, 12, replace=False):
        present[s:s + 3] = False
    p = nf.NoiseParams(N=0.05)
    extra = ((theory.GaussMarkov(0.3, 0.1),) if kind == "GaussMarkov"
             else (theory.MovingAverage(6),))
    y = nf.simulate(p, n, DT, seed=seed, channels=reps, extra=extra)
    m = 2 ** np.arange(7)      # m = 64 still has windows clear of every gap
    A = _gapped_avar(y, present, m)
    model = am.AvarModel.make("N", extra, DT)
    T = am.model_tensor(m, n, DT, model, present=present)
    v = _amplitudes(T, p, extra)
    V = np.einsum("ijcd,c,d->ij", T, v, v)
    mu = np.asarray(theory.avar(p, m * DT, dt=DT, extra=extra))
    assert np.all(np.abs(A.mean(axis=1) - mu) < 5 * np.sqrt(np.diag(V) / reps))
    C = np.cov(A)
    se = np.sqrt((np.outer(np.diag(V), np.diag(V)) + V**2) / reps)
    assert np.abs((C - V) / se).max() < 5.0, np.abs((C - V) / se).max()
    # the gap-free tensor of the same span is measurably wrong here
    T0 = am.model_tensor(m, n, DT, model)
    V0 = np.einsum("ijcd,c,d->ij", T0, v, v)
    assert np.abs((np.diag(C) - np.diag(V0)) / np.diag(se)).max() > 5.0


def _spiky_gaps(y, seed, count):
    """Masked spikes: `count` short gaps of 1-3 samples (as outliers masked by the detector)."""
    rng = np.random.default_rng(seed)
    for k in rng.choice(y.size - 1000, count, replace=False):
        y[k:k + 1 + k % 3] = np.nan
    return y


def test_model_likelihood_on_gaps_equals_the_five_term_likelihood():
    # eq. (14) alone through the model path must be the five-term gapped likelihood: the same
    # tensor and means, so equal at every parameter to rounding (the mean is a sum of the same
    # curves in another order; ~1e-11 seen)
    y = _spiky_gaps(nf.simulate(nf.NoiseParams(Q=2e-4, N=0.01, B=2e-3, K=2e-4), 30_000, DT,
                                seed=7), 7, 150)
    av = nf.allan_variance(y, DT, units="deg/s")
    five = al.AvarLikelihood.from_av(av)
    model = am.ModelLikelihood.from_av(am.AvarModel.make("QNBKR", (), DT), av)
    x = np.log10([[2e-4, 0.01, 2e-3, 2e-4, 1e-6], [1e-4, 0.011, 1e-3, 3e-4, 1e-5],
                  [5e-4, 0.009, 3e-3, 1e-4, 1e-7]])
    np.testing.assert_allclose(model.batch(x), five.batch(x), rtol=0, atol=1e-8)
    gapfree = am.ModelLikelihood.build(model.model, av.tau, av.n_samples, DT, av.avar)
    assert np.abs(gapfree.batch(x) - five.batch(x)).max() > 1.0
    # the predictive at other taus keeps the mask, on both paths
    other = model.at_tau(av.tau[:4])
    np.testing.assert_array_equal(other.present, model.present)
    np.testing.assert_allclose(other.T0[:, :, :5, :5], five.T[:4, :4], rtol=1e-12, atol=0)
    from noisefit.predictive import AvarPredictive

    pred = AvarPredictive(av=av, theta=10.0 ** x, tau_range=(av.tau[2], av.tau[-1]))
    np.testing.assert_allclose(pred._likelihood_for(av.tau[:4]).T, five.T[:4, :4], rtol=1e-12,
                               atol=0)


@pytest.mark.slow
def test_auto_on_a_gapped_curve_with_a_filter_models_it_on_the_gap_mask():
    # a 6-tap moving average on white noise, with 150 masked spikes: auto must run on the
    # gapped likelihood, find the filter, and pass its predictive check on every tau
    y = nf.simulate(nf.NoiseParams(N=0.01), 30_000, DT, seed=41,
                    extra=(theory.MovingAverage(6),))
    av = nf.allan_variance(_spiky_gaps(y, 41, 150), DT, units="deg/s")
    assert av.missing > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        post = avar_posterior(av, components="auto", steps=400, seed=3)
    assert "MovingAverage" in post.fit.chosen
    lik = post.predictive.likelihood
    np.testing.assert_array_equal(lik.present, ag.gap_mask(av))
    T = am.model_tensor(av.m, av.n_samples, DT, lik.model, present=ag.gap_mask(av))
    np.testing.assert_array_equal(lik.T0[:, :, :T.shape[2], :T.shape[3]], T)
    assert post.predictive.check()["misfit"].mean() <= 0.1


@pytest.mark.slow
def test_a_filtered_start_of_a_gapped_curve_is_modelled_not_cut():
    # the default components on a filtered start: the filter model (on the gap mask) fits
    # every tau. Six masked spikes leave the octave grid long enough (to m = 4096) for the
    # detection's reference white line at m >= 64 (filter_deficit)
    y = nf.simulate(nf.NoiseParams(N=0.01), 60_000, DT, seed=42,
                    extra=(theory.MovingAverage(6),))
    av = nf.allan_variance(_spiky_gaps(y, 42, 6), DT, units="deg/s")
    assert av.missing > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        post = avar_posterior(av, steps=300, seed=3)
    assert post.fit.chosen[0] in ("MovingAverage", "LowPass")
    assert post.fit.tau_range[0] == av.tau[0]
    np.testing.assert_array_equal(post.predictive.likelihood.present, ag.gap_mask(av))


def test_sinusoid_phase_scatter_on_a_gap_mask():
    # A random-phase sinusoid's AVAR at tau_i is mu_i (1 + rho_i cos(2 psi + phi_i)) with
    # rho_i = |sum_k exp(2 i w k)| / M_i over the valid windows k, so Var = mu_i^2 rho_i^2 / 2.
    # Oracles: the direct sum over window_mask's windows (the closed form over runs, exact
    # to rounding), and 2000 records of the sinusoid alone (N 1e-7: its variance is 1e-7 of
    # the phase term) with one gap mask: the sample variance of X = a cos(U) has relative
    # standard error sqrt(1 / (2 reps)) = 1.6% (mu4 = 3 a^4 / 8); 5 SE = 8%.
    import jax.numpy as jnp

    from noisefit.avar_model_likelihood import _phase_ratio2, _phase_runs

    n, reps, f0 = 1024, 2000, 0.3
    present = np.ones(n, dtype=bool)
    present[400:560] = False
    for s in np.random.default_rng(5).choice(n - 3, 12, replace=False):
        present[s:s + 3] = False
    m = 2 ** np.arange(7)
    wdt = 2 * np.pi * f0 * DT
    rho2 = np.asarray(_phase_ratio2(wdt, tuple(jnp.asarray(a) for a in
                                                _phase_runs(m, n, present))))
    direct = []
    for k in m:
        v = np.flatnonzero(ag.window_mask(present, int(k)))
        direct.append(np.abs(np.exp(2j * wdt * v).sum()) ** 2 / v.size**2)
    np.testing.assert_allclose(rho2, direct, rtol=1e-10)
    sin = theory.Sinusoid(0.01, f0)
    y = nf.simulate(nf.NoiseParams(N=1e-7), n, DT, seed=5, channels=reps, extra=(sin,))
    A = _gapped_avar(y, present, m)
    mu = np.asarray(theory.extra_avar(sin, m * DT, dt=DT))
    ratio = A.var(axis=1) / (0.5 * mu**2 * rho2)
    assert np.all(np.abs(ratio - 1) < 5 * np.sqrt(1 / (2 * reps))), ratio
    # the gap-free count's formula is measurably wrong here
    M0 = n - 2 * m + 1
    rho2_0 = (np.sin(M0 * wdt) / (M0 * np.sin(wdt))) ** 2
    assert np.max(np.abs(A.var(axis=1) / (0.5 * mu**2 * rho2_0) - 1)) > 0.5


def test_models_on_one_gap_mask_share_one_compilation(count_compiles):
    # the phase-scatter runs are padded per gap pattern, so every model on one gapped curve
    # (and each sampler step) reuses one trace (blackjax's test_compilation)
    y = _spiky_gaps(nf.simulate(nf.NoiseParams(N=0.01), 20_000, DT, seed=8), 8, 40)
    av = nf.allan_variance(y, DT)
    liks = [am.ModelLikelihood.from_av(am.AvarModel.make("QNBKR", extra, DT), av)
            for extra in ((), (theory.MovingAverage(3),), (theory.Sinusoid(1e-3, 2.0),))]
    xs = [np.tile(np.log10([1e-4, 0.01, 1e-3, 1e-4, 1e-6] + [1e-3, 2.0][:len(lk.names) - 5]),
                  (8, 1)) for lk in liks]
    liks[0].batch(xs[0])
    with count_compiles() as compiled:
        for _ in range(3):
            for lk, x in zip(liks, xs):
                lk.batch(x + 0.001)
    assert [r.getMessage() for r in compiled if "_loglik" in r.getMessage()] == []
