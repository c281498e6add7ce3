"""State-space forms of the terms beyond eq. (14) (issue 11) against independent oracles.

Oracles: theory.extra_autocovariance / theory.extra_avar (closed forms, not the state-space
matrices) for the autocovariance and AVAR the matrices imply; the dense multivariate normal
density of the contrasts with the covariance built from theory.extra_autocovariance plus
the five terms' closed-form covariance; statsmodels and filterpy on the same model written
without correlated noises (the measurement noise as a state: an independent rewriting, not
the correlated-noise recursion); central finite differences for the gradient; the exact
(time-varying) filter for the fast path.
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
P5 = NoiseParams(Q=0.002, N=0.01, B=0.0, K=0.0005, R=0.0)
GM = theory.GaussMarkov(0.01, 0.5)
SIN = theory.Sinusoid(0.02, 1.3)
LP = theory.LowPass(0.6)
MA = theory.MovingAverage(4)


# ------------------------------------------------------------------ helpers (oracles)


def _implied_autocov(mats, lags):
    """Autocovariance of y implied by stationary state-space matrices with correlated noises:
    H P0 H' + r at lag 0, H A^h P0 H' + H A^(h-1) S at lag h >= 1."""
    A, H, Qs, r, P0, S = (np.asarray(v, dtype=np.float64) for v in mats)
    np.testing.assert_allclose(A @ P0 @ A.T + Qs, P0, atol=1e-14 * max(1.0, np.abs(P0).max()))
    out = []
    Ah = np.eye(A.shape[0])
    for h in range(max(lags) + 1):
        if h == 0:
            out.append(H @ P0 @ H + r)
        else:
            out.append(H @ (A @ Ah) @ P0 @ H + H @ Ah @ S)
            Ah = A @ Ah
    return np.array(out)[np.asarray(lags)]


def _avar_from_autocov(rho, m):
    """AVAR(m) = (4 D(m) - D(2m)) / (2 m^2), D(m) = sum_{|h|<m} (m - |h|) r_h (design.md)."""
    def D(mm):
        h = np.arange(1, mm)
        return mm * rho[0] + 2.0 * np.sum((mm - h) * rho[h])
    return np.array([(4 * D(k) - D(2 * k)) / (2.0 * k * k) for k in m])


def _dense_cov(p, extra, n, comps):
    """Covariance of n interval means: the five terms' closed forms (as in test_statespace)
    and theory.extra_autocovariance of each extra term (a filter replaces the white part)."""
    k = np.arange(n)
    lag = np.abs(np.subtract.outer(k, k))
    S = np.zeros((n, n))
    filt = [t for t in extra if t.IS_FILTER]
    if "N" in comps:
        if filt:
            S += p.N**2 * np.asarray(theory.extra_autocovariance(filt[0], lag, dt=DT))
        else:
            S += np.eye(n) * p.N**2 / DT
    if "Q" in comps:
        S += (2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)) * p.Q**2 / DT**2
    if "K" in comps:
        mn = np.minimum.outer(k, k).astype(float)
        S += p.K**2 * DT * (mn + 0.5) - np.eye(n) * p.K**2 * DT * (0.5 - 1.0 / 3.0)
    for t in extra:
        if not t.IS_FILTER:
            S += np.asarray(theory.extra_autocovariance(t, lag, dt=DT))
    return S


def _dense_reml(p, extra, y, comps):
    n = len(y)
    ok = ~np.isnan(y)
    S = _dense_cov(p, extra, n, comps)[np.ix_(ok, ok)]
    cols = [np.ones(n)] + ([np.arange(n) * DT] if "R" in comps else [])
    X = np.stack(cols, axis=1)[ok]
    A = scipy.linalg.null_space(X.T)
    return multivariate_normal(np.zeros(A.shape[1]), A.T @ S @ A).logpdf(A.T @ y[ok])


def _uncorrelated(mats):
    """The same model with independent noises: the measurement noise v[k] becomes a state nu,
    ``x[k+1] = A x + (S/r) nu + eps``, ``Var eps = Qs - S S'/r``, ``y = H x + nu`` (no
    measurement noise). An independent rewriting for peer filters without cross-covariance."""
    A, H, Qs, r, P0, S = (np.asarray(v, dtype=np.float64) for v in mats)
    r = float(r)
    s = A.shape[0]
    A2 = np.zeros((s + 1, s + 1))
    A2[:s, :s] = A
    A2[:s, s] = S / r
    Q2 = np.zeros((s + 1, s + 1))
    Q2[:s, :s] = Qs - np.outer(S, S) / r
    Q2[s, s] = r
    P2 = np.zeros((s + 1, s + 1))
    P2[:s, :s] = P0
    P2[s, s] = r
    return A2, np.r_[H, 1.0], Q2, P2


# ------------------------------------------------------------------ matrices against theory

TERMS = [
    theory.GaussMarkov(0.3, 0.05 * DT),     # a = 20: nearly white
    theory.GaussMarkov(0.3, DT),            # a = 1: the series / closed-form switch
    theory.GaussMarkov(0.3, 0.999 * DT),
    theory.GaussMarkov(0.3, 3.0),
    theory.GaussMarkov(0.3, 1e5 * DT),      # a = 1e-5: the series
    theory.Sinusoid(0.2, 1.3),
    theory.Sinusoid(0.2, 4.9),              # near Nyquist (5 Hz)
    theory.LowPass(0.0),
    theory.LowPass(0.6),
    theory.LowPass(0.97),
    theory.MovingAverage(1),
    theory.MovingAverage(4),
    theory.MovingAverage(16),
]


@pytest.mark.parametrize("term", TERMS, ids=repr)
def test_implied_autocovariance_and_avar_match_theory(term):
    N = 0.7
    comps = "N" if term.IS_FILTER else "K"
    model = ss.build_model(comps, DT, 256, extra=(term,))
    mats = model.matrices(NoiseParams(N=N, K=0.0), extra=(term,))
    assert isinstance(mats, ss.CorrelatedStateSpaceMatrices)
    scale = N**2 if term.IS_FILTER else 1.0
    lags = np.arange(0, 129)
    got = _implied_autocov(mats, lags)
    want = scale * np.asarray(theory.extra_autocovariance(term, lags, dt=DT))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * abs(want[0]))
    m = np.array([1, 2, 3, 4, 5, 8, 16, 31, 64])
    av = _avar_from_autocov(got, m)
    want_av = scale * np.asarray(theory.extra_avar(term, m * DT, dt=DT))
    np.testing.assert_allclose(av, want_av, rtol=1e-9, atol=1e-13 * abs(want[0]))


def test_model_avar_with_five_terms_matches_theory_avar():
    """All blocks together: the implied AVAR of the extra blocks plus the five terms' exact
    curves equals theory.avar(params, tau, dt=dt, extra=extra)."""
    extra = (GM, SIN, MA)
    p = NoiseParams(N=0.01)
    model = ss.build_model("N", DT, 256, extra=extra)
    rho = _implied_autocov(model.matrices(p, extra=extra), np.arange(0, 129))
    m = np.array([1, 2, 3, 4, 7, 16, 64])
    np.testing.assert_allclose(_avar_from_autocov(rho, m),
                               np.asarray(theory.avar(p, m * DT, dt=DT, extra=extra)), rtol=1e-10)


# ------------------------------------------------------------------ likelihood: dense MVN

CASES = [
    ((GM,), "QNK"),
    ((SIN,), "QNK"),
    ((LP,), "QNK"),
    ((MA,), "QNK"),
    ((GM, SIN, theory.MovingAverage(5)), "QNKR"),
    ((theory.GaussMarkov(0.02, 30.0), theory.LowPass(0.3)), "N"),
    ((GM,), "K"),                           # no white part: the GM's own measurement noise
]


@pytest.mark.parametrize("extra,comps", CASES, ids=lambda v: repr(v)[:60])
def test_reml_equals_dense_mvn_with_extra(extra, comps):
    y = nf.simulate(P5, 160, DT, seed=3, extra=extra)
    lik = ss.build_loglik(y, DT, components=comps, extra=extra, method="exact")
    assert float(lik(P5)) == pytest.approx(_dense_reml(P5, extra, y, comps), rel=1e-9)
    # other values of the extra terms through lik(params, extra=...)
    other = tuple(
        theory.GaussMarkov(0.015, 2.0) if t.KIND == "GaussMarkov" else
        theory.Sinusoid(0.01, 0.7) if t.KIND == "Sinusoid" else
        theory.LowPass(0.8) if t.KIND == "LowPass" else t for t in extra)
    p2 = NoiseParams(Q=0.003, N=0.012, K=0.0003)
    assert float(lik(p2, extra=other)) == pytest.approx(_dense_reml(p2, other, y, comps), rel=1e-9)


@pytest.mark.slow
def test_vanishing_terms_give_the_five_term_likelihood():
    """sigma = 0, A = 0, a = 0 and L = 1 are no terms: the five-term value (rounding only)."""
    y = nf.simulate(P5, 400, DT, seed=4)
    base = float(ss.kalman_loglik(P5, y, DT, components="QNK"))
    for extra in [(theory.GaussMarkov(0.0, 1.0),), (theory.Sinusoid(0.0, 1.0),),
                  (theory.LowPass(0.0),), (theory.MovingAverage(1),)]:
        for method in ("exact", "fast"):
            v = float(ss.kalman_loglik(P5, y, DT, components="QNK", extra=extra, method=method))
            assert v == pytest.approx(base, rel=1e-12), (extra, method)


# ------------------------------------------------------------------ statsmodels and filterpy


def _known_init(extra, comps="QNK", n=300, seed=5):
    y = nf.simulate(P5, n, DT, seed=seed, extra=extra)
    model = ss.build_model(comps, DT, n, extra=extra)
    return y, model, model.matrices(P5, trend_variance=4.0, extra=extra)


@pytest.mark.parametrize("extra", [(GM, SIN), (GM, LP), (MA,)], ids=repr)
def test_filter_matches_statsmodels_and_filterpy(extra):
    y, _, mats = _known_init(extra)
    y = y.copy()
    y[[40, 41, 200]] = np.nan
    A2, H2, Q2, P2 = _uncorrelated(mats)
    mod = statsmodels_model(y, A2, H2, Q2, 0.0, P2)
    ours = float(ss.filter_loglik(mats, y))
    assert ours == pytest.approx(mod.ssm.loglike(), rel=1e-8)
    total = filterpy_loglik(y, A2, H2, Q2, 0.0, P2)
    assert ours == pytest.approx(total, rel=1e-8)


def test_reml_matches_statsmodels_exact_diffuse_with_extra():
    from statsmodels.tsa.statespace.initialization import Initialization

    extra = (GM, SIN, MA)
    p = NoiseParams(Q=0.002, N=0.01, K=0.0005, R=0.0)
    y, model, mats = _known_init(extra, comps="QNKR", seed=6)
    n = len(y)
    A2, H2, Q2, P2 = _uncorrelated(mats)
    s = A2.shape[0]
    s0 = model.n_states                      # then the trend (level, slope), then nu
    mod = statsmodels_model(y, A2, H2, Q2, 0.0)
    # reorder so that the diffuse level and slope come last
    order = np.r_[np.arange(s0), s - 1, s0, s0 + 1]
    Pm = np.eye(s)[order]
    for key, M in (("transition", A2), ("state_cov", Q2)):
        mod.ssm[key] = Pm @ M @ Pm.T
    mod.ssm["design"] = (H2 @ Pm.T)[None, :]
    init = Initialization(s)
    known = (Pm @ P2 @ Pm.T)[: s0 + 1, : s0 + 1]
    init.set((0, s0 + 1), "known", constant=np.zeros(s0 + 1), stationary_cov=known)
    init.set((s0 + 1, s), "diffuse")
    mod.ssm.initialization = init
    X = np.stack([np.ones(n), np.arange(n) * DT], axis=1)
    expected = mod.ssm.loglike() + math.log(2 * math.pi) + 0.5 * np.linalg.slogdet(X.T @ X)[1]
    got = float(ss.kalman_loglik(p, y, DT, components="QNKR", extra=extra))
    assert got == pytest.approx(expected, rel=1e-8)


# ------------------------------------------------------------------ fast path, gaps, gradient

_slow = pytest.mark.slow
FAST_CASES = [
    pytest.param((GM,), "QNK", marks=_slow),
    pytest.param((theory.GaussMarkov(0.01, 1e4),), "NK", marks=_slow),   # Tc >> record
    pytest.param((SIN,), "QNK", marks=_slow),          # undamped: no steady state for it
    pytest.param((LP,), "QNBK", marks=_slow),
    pytest.param((MA,), "N", marks=_slow),             # non-invertible MA: unit-circle zeros
    ((GM, SIN, theory.MovingAverage(8)), "QNBKR"),
]


@pytest.mark.parametrize("extra,comps", FAST_CASES, ids=lambda v: repr(v)[:60])
def test_fast_equals_exact_with_extra(extra, comps):
    p = NoiseParams(Q=0.002, N=0.01, B=0.003, K=0.0005, R=2e-5)
    y = nf.simulate(p, 3000, DT, seed=7, extra=extra)
    y[1000:1013] = np.nan
    exact = float(ss.build_loglik(y, DT, components=comps, extra=extra, method="exact")(p))
    fast_lik = ss.build_loglik(y, DT, components=comps, extra=extra)
    assert fast_lik.method == "fast"
    assert float(fast_lik(p)) == pytest.approx(exact, rel=1e-10)


@pytest.mark.slow
def test_gradient_matches_finite_differences_with_extra():
    extra = (GM, SIN, LP)
    y = nf.simulate(P5, 500, DT, seed=8, extra=extra)
    lik = ss.build_loglik(y, DT, components="QNK", extra=extra)

    def f(x):
        p = NoiseParams(Q=10 ** x[0], N=10 ** x[1], K=10 ** x[2])
        terms = (theory.GaussMarkov(10 ** x[3], 10 ** x[4]), theory.Sinusoid(10 ** x[5], 10 ** x[6]),
                 theory.LowPass(x[7]))
        return lik(p, extra=terms)

    x0 = jnp.array([math.log10(P5.Q), math.log10(P5.N), math.log10(P5.K), math.log10(GM.sigma),
                    math.log10(GM.Tc), math.log10(SIN.A), math.log10(SIN.f0), LP.a])
    g = np.asarray(jax.jit(jax.grad(f))(x0))
    h = 1e-5
    # five-point central differences: the likelihood is sharp in f0 (65 periods in the
    # record), where the 3-point truncation h^2 f'''/6 alone is ~1e-5 relative
    fd = np.array([(float(f(x0.at[i].add(-2 * h))) - 8 * float(f(x0.at[i].add(-h)))
                    + 8 * float(f(x0.at[i].add(h))) - float(f(x0.at[i].add(2 * h)))) / (12 * h)
                   for i in range(len(x0))])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-4)


def test_vmap_jit_no_retrace_with_extra(count_compiles):
    extra = (GM, theory.MovingAverage(3))
    y = nf.simulate(P5, 600, DT, seed=9, extra=extra)
    lik = ss.build_loglik(y, DT, components="NK", extra=extra)

    def f(x):
        return lik(NoiseParams(N=10 ** x[0], K=10 ** x[1]),
                   extra=(theory.GaussMarkov(10 ** x[2], 10 ** x[3]), theory.MovingAverage(3)))

    xs = np.log10([[0.01, 0.0005, 0.01, 0.5], [0.012, 0.0004, 0.02, 0.3]])
    batched = np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(xs)))
    single = np.array([float(f(jnp.asarray(x))) for x in xs])
    np.testing.assert_allclose(batched, single, rtol=1e-12)
    lik(P5)
    with count_compiles() as compiled:
        for x in xs:
            lik(NoiseParams(N=float(10 ** x[0]), K=float(10 ** x[1])),
                extra=(theory.GaussMarkov(float(10 ** x[2]), float(10 ** x[3])),
                       theory.MovingAverage(3)))
    assert [r.getMessage() for r in compiled if "loglik" in r.getMessage()] == []


def test_extra_validation():
    y = nf.simulate(P5, 100, DT, seed=10)
    with pytest.raises(ValueError, match="add N"):
        ss.build_loglik(y, DT, components="QK", extra=(LP,))
    lik = ss.build_loglik(y, DT, components="NK", extra=(GM, theory.MovingAverage(3)))
    with pytest.raises(ValueError, match="do not match"):
        lik(P5, extra=(GM, theory.MovingAverage(4)))
    with pytest.raises(ValueError, match="do not match"):
        lik(P5, extra=(GM,))
    with pytest.raises(ValueError, match="built without"):
        ss.build_loglik(y, DT, components="NK")(P5, extra=(GM,))
    with pytest.raises(TypeError, match="term"):
        ss.kalman_loglik(P5, y, DT, components="NK", extra=({"sigma": 1.0},))
    with pytest.raises(ValueError, match="at most one filter"):
        ss.kalman_loglik(P5, y, DT, components="NK", extra=(LP, MA))


# ------------------------------------------------------------------ log10 likelihood, posterior


@pytest.mark.slow
def test_log10_kalman_with_extra_parameters():
    extra = (GM, LP)
    y = nf.simulate(P5, 300, DT, seed=11, extra=extra)
    lik = ss.build_loglik(y, DT, components="NKR", extra=extra)
    names = ("N", "K", *ss.extra_param_names(extra))
    assert names == ("N", "K", "GaussMarkov.sigma", "GaussMarkov.Tc", "LowPass.a")
    L = lik.log10(names, batch=4)
    x = np.log10([0.012, 0.0004, 0.02, 0.3, 0.4])
    terms = L.extra_terms(x)
    assert terms == (theory.GaussMarkov(10 ** x[2], 10 ** x[3]), theory.LowPass(10 ** x[4]))
    want = float(lik(NoiseParams(N=10 ** x[0], K=10 ** x[1]), extra=terms))
    assert L.batch(x[None, :])[0] == pytest.approx(want, rel=1e-12)
    assert L.value_and_grad(x)[0] == pytest.approx(want, rel=1e-12)
    # a field not sampled keeps the build-time value
    L2 = lik.log10(("N", "K", "GaussMarkov.sigma"), batch=4)
    assert L2.extra_terms(x[:3]) == (theory.GaussMarkov(10 ** x[2], GM.Tc), LP)
    with pytest.raises(ValueError, match="extra parameters"):
        lik.log10(("N", "Sinusoid.A"))
    assert ss.extra_param_names((GM, SIN, theory.GaussMarkov(1.0, 2.0), MA)) == (
        "GaussMarkov.sigma", "GaussMarkov.Tc", "Sinusoid.A", "Sinusoid.f0",
        "GaussMarkov_2.sigma", "GaussMarkov_2.Tc")


def test_kalman_posterior_filter_needs_block_one():
    y = nf.simulate(P5, 400, DT, seed=12)
    with pytest.raises(ValueError, match="block=1"):
        nf.kalman_posterior(y, DT, components="N", extra=(LP,), block=2)


@pytest.mark.slow
def test_kalman_posterior_covers_gauss_markov_truth():
    """White noise plus a Gauss-Markov term (Tc = 5 s in a 400 s record): the extra term's
    parameters are sampled, named, and their 99% intervals (and N's) hold the truth."""
    import warnings

    from noisefit.sampler import ConvergenceWarning

    truth_n, truth = 0.01, theory.GaussMarkov(0.02, 5.0)
    y = nf.simulate(NoiseParams(N=truth_n), 4000, DT, seed=3, extra=(truth,))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        post = nf.kalman_posterior(y, DT, components="N", extra=(theory.GaussMarkov(0.01, 1.0),),
                                   walkers=16, steps=300, seed=1, block=1)
    assert post.names == ("N", "GaussMarkov.sigma", "GaussMarkov.Tc")
    assert post.chains.shape[2] == 3
    assert post.samples["GaussMarkov.Tc"].shape == post.samples["N"].shape
    ml_gm = post.fit.ml.extra[0]
    assert isinstance(ml_gm, theory.GaussMarkov)
    iv = post.interval(0.99)
    assert iv["N"][0] < truth_n < iv["N"][1]
    assert iv["GaussMarkov.sigma"][0] < truth.sigma < iv["GaussMarkov.sigma"][1]
    assert iv["GaussMarkov.Tc"][0] < truth.Tc < iv["GaussMarkov.Tc"][1]
    # the default bounds (kalman.default_extra_bounds): Tc within (dt, record length)
    assert np.all((post.samples["GaussMarkov.Tc"] > DT) & (post.samples["GaussMarkov.Tc"] < 400.0))
