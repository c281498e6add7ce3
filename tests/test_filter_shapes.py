"""Shape terms inside the filter's taus (noisefit.avar_filter_shapes): a sensor whose filter is
not a documented family must not get confident Q or N from the terms that imitate it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

import noisefit as nf
from noisefit import theory
from noisefit.avar_filter_shapes import FILTER_REGION, filter_taus, shape_terms
from noisefit.avar_model import assessability

DT = 0.01


def _ma_white_avar_ratio(L: int, m: int) -> float:
    """AVAR of MovingAverage(L)-filtered white noise over that of the white noise, from the
    filter's output autocovariance r(h) = (L - |h|) / L^2 (|h| < L) and the quadratic form
    of the difference of two adjacent m-sample means (numpy, no noisefit code)."""
    c = np.concatenate([-np.ones(m), np.ones(m)]) / m
    h = np.abs(np.subtract.outer(np.arange(2 * m), np.arange(2 * m)))
    r = np.where(h < L, (L - h) / L**2, 0.0)
    return float(c @ r @ c) / (2.0 / m)          # white: r = delta, AVAR = 1/m


@pytest.mark.parametrize("L", [2, 4, 11])
def test_filter_taus_is_where_the_filter_moves_the_white_line(L):
    # the edge is the longest grid tau where the oracle's ratio is off 1 by more than 5%
    edge = filter_taus(theory.MovingAverage(L), DT, 100.0)
    m_edge = round(edge / DT)
    assert abs(_ma_white_avar_ratio(L, m_edge) - 1.0) > FILTER_REGION
    m_next = int(np.ceil(m_edge * 1.03))       # the grid's next point is within 3%
    assert abs(_ma_white_avar_ratio(L, m_next) - 1.0) <= FILTER_REGION
    # and it sits near the asymptote (L^2 - 1) / (2 L m) = 5% of the module docstring
    assert edge / DT == pytest.approx((L * L - 1) / (2 * L * FILTER_REGION), rel=0.15)


def test_shape_terms_are_the_peaks_inside_the_filter_taus():
    ma = theory.MovingAverage(4)
    inside_sin = theory.Sinusoid(0.01, 6.5)      # AVAR peak 0.371 / 6.5 = 0.057 s
    inside_gm = theory.GaussMarkov(0.02, 0.08)   # peak 1.89 * 0.08 = 0.15 s
    outside_sin = theory.Sinusoid(0.01, 0.5)     # peak 0.74 s
    outside_gm = theory.GaussMarkov(0.02, 50.0)  # peak 95 s
    edge, inside = shape_terms((ma, inside_sin, inside_gm, outside_sin, outside_gm), DT, 600.0)
    assert 0.15 < edge < 0.74
    assert inside == (inside_sin, inside_gm)
    # no filter term: a Sinusoid and a GaussMarkov peaking above the first 16 samples are
    # not shape terms; a GaussMarkov of Tc = dt (a low-pass of white noise, peak 1.89 dt) is,
    # and a Sinusoid under its 16 samples with it
    later_gm = theory.GaussMarkov(0.02, 0.2)      # peak 0.38 s
    assert shape_terms((inside_sin, later_gm), DT, 600.0) == (0.0, ())
    lowpass_gm = theory.GaussMarkov(0.07, DT)
    fast_sin = theory.Sinusoid(0.03, 12.0)        # peak 0.031 s, under 16 dt = 0.16 s
    edge, inside = shape_terms((lowpass_gm, fast_sin, later_gm), DT, 600.0)
    assert edge == pytest.approx(16 * DT) and inside == (lowpass_gm, fast_sin)


def _butterworth_gyro(seed: int, n: int = 180_000):
    """A 100 Hz gyro: Q, B, K of a MEMS part plus white noise N = 0.01 deg/s/sqrt(Hz) behind a
    second-order Butterworth low-pass at 10 Hz (not a documented filter family)."""
    truth = nf.NoiseParams(Q=2e-4, N=0.01, B=2e-3, K=2e-4)
    base = nf.simulate(nf.NoiseParams(Q=truth.Q, B=truth.B, K=truth.K), n, DT, seed=seed)
    w = np.random.default_rng(seed + 1).standard_normal(n) * truth.N / np.sqrt(DT)
    b, a = scipy.signal.butter(2, 0.2)
    return base + scipy.signal.lfilter(b, a, w), truth


@pytest.mark.slow
@pytest.mark.parametrize("seed", [100, 200])
def test_a_filter_of_another_kind_gives_no_confident_wrong_q_or_n(seed):
    # The oracle is the simulation's truth: wherever the reported 90% interval of Q or N
    # misses it (the shape terms pull both by 10-20%, far beyond their few-% intervals),
    # that parameter must be not assessable, and an ARW claim on it gets no verdict.
    y, truth = _butterworth_gyro(seed)
    av = nf.allan_variance(y, DT, units="deg/s")
    post = nf.avar_posterior(av, components="auto", seed=0, max_steps=3000)
    _edge, inside = shape_terms(tuple(theory.term_from_dict(d) for d in post.fit.terms), DT,
                                float(av.tau[-1]))
    assert inside, f"the Butterworth's shape was fitted without shape terms: {post.fit.model}"
    iv = post.interval(0.9)
    missed = [n for n in "QN" if not (iv[n][0] <= getattr(truth, n) <= iv[n][1])]
    assert missed, "no parameter missed: the case does not exercise the rule"
    for name in missed:
        ok, why, _ = assessability(post, name)
        assert not ok and "filter" in why, (name, iv[name], why)
    if "N" in missed:
        claim = nf.check_datasheet(post, arw=("<=", 0.6 * 0.8, "deg/sqrt(h)"))
        assert claim["verdict"].iloc[0] == "not assessable"


def test_the_cli_notes_say_why_a_parameter_is_not_assessable():
    # the (!) mark of a stand-in or filter shape has its reason printed beside the tables
    from types import SimpleNamespace

    from noisefit.avar_model import AvarModelFit
    from noisefit.cli_analyze import model_notes

    why = "Q is decided at those taus only; the model fits the filter's taus (<= 0.32 s) ..."
    fit = AvarModelFit(tau_range=(0.01, 300.0), n_tau_fit=15, likelihood_build_seconds=0.0,
                       start="grid", model="QNBKR + MovingAverage(L=4) + Sinusoid", terms=(),
                       chosen=("MovingAverage", "Sinusoid"), selection=(), criterion="auto",
                       stand_ins=(("Q", why),))
    notes = model_notes([SimpleNamespace(method="avar", fit=fit, predictive=None)])
    assert f"avar: Q not assessable: {why}" in notes
