"""Tests of noisefit.plot under the Agg backend (tests/conftest.py): the figures draw, carry the
expected labels and put the data where they belong. Oracles: the AllanVariance's own values
and intervals, and eq. (14) for the model curves."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

from noisefit import plot
from noisefit.avar import allan_variance
from noisefit.avar_path import avar_posterior
from noisefit.classic import lsq_fit, slope_fit
from noisefit.params import NoiseParams
from noisefit.simulation import simulate
from noisefit.theory import avar as theory_avar

TRUTH = NoiseParams(N=3e-3, B=1e-3, K=1e-4)


@pytest.fixture(scope="module")
def filtered():
    """A real posterior whose predictive check fails at the first taus: white noise through a
    4-sample moving average (a sensor filter eq. (14) lacks), plus flicker; K is absent, so
    the posterior gives it as an upper limit."""
    y = simulate(NoiseParams(N=3e-3, B=1e-3), 2**16 + 3, 0.01, seed=8)
    y = np.convolve(y, np.ones(4) / 4, mode="valid")
    av = allan_variance(y, 0.01, units="deg/s")
    post = avar_posterior(av, components="NBK", seed=0, tau_min=0.01)
    return av, post


@pytest.fixture(scope="module")
def av():
    return allan_variance(simulate(TRUTH, 2**16, 0.01, seed=8), 0.01, units="deg/s")


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _labels(ax):
    return {h.get_label() for h in ax.get_lines() + ax.collections + ax.containers}


def test_adev_classic_results(av):
    slope = slope_fit(av, components="NBK")
    lsq = lsq_fit(av, components="NBK")
    ax = plot.adev(av, slope, lsq)
    labels = _labels(ax)
    assert "ADEV (68.3% CI)" in labels
    assert {"lsq_fit[edf] model", "lsq_fit[edf] N", "lsq_fit[edf] B", "lsq_fit[edf] K"} <= labels
    assert "N" in slope.diagnostics.lines
    for name in slope.diagnostics.lines:
        assert f"slope_fit slope {name}" in labels and f"slope_fit read {name}" in labels
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "deg/s" in ax.get_ylabel() and "[s]" in ax.get_xlabel()
    # the error bars are the AllanVariance's own 68.3% intervals at its taus
    bars = next(c for c in ax.containers if c.get_label() == "ADEV (68.3% CI)")
    np.testing.assert_allclose(bars.lines[0].get_xdata(), av.tau)
    np.testing.assert_allclose(bars.lines[0].get_ydata(), av.adev)
    segs = bars.lines[2][0].get_segments()
    lo, hi = av.ci()
    np.testing.assert_allclose([s[0][1] for s in segs], lo, rtol=1e-12)
    np.testing.assert_allclose([s[1][1] for s in segs], hi, rtol=1e-12)
    # the model line is eq. (14) at the fitted parameters
    model = next(ln for ln in ax.get_lines() if ln.get_label() == "lsq_fit[edf] model")
    expect = np.sqrt(np.asarray(theory_avar(lsq.params, model.get_xdata())))
    np.testing.assert_allclose(model.get_ydata(), expect, rtol=1e-12)


def test_adev_without_components_into_given_axes(av):
    _, ax0 = plt.subplots()
    ax = plot.adev(av, lsq_fit(av, components="NBK"), ax=ax0, components=False)
    assert ax is ax0
    labels = _labels(ax)
    assert "lsq_fit[edf] model" in labels and "lsq_fit[edf] N" not in labels


def test_adev_posterior_band_and_misfit(filtered):
    av, post = filtered
    ax = plot.adev(av, post)
    labels = _labels(ax)
    assert {"avar 90% band", "avar median", "avar replicated 90%", "avar misfit"} <= labels
    # the crosses sit on the observed ADEV at exactly the taus the predictive check flags
    chk = post.predictive_check()
    flagged = chk["tau"][chk["misfit"]].to_numpy()
    assert flagged.size and flagged[0] == av.tau[0]
    miss = next(ln for ln in ax.get_lines() if ln.get_label() == "avar misfit")
    np.testing.assert_allclose(miss.get_xdata(), flagged)
    np.testing.assert_allclose(miss.get_ydata(), av.adev[np.isin(av.tau, flagged)], rtol=1e-12)
    # the band is the posterior's own predictive band at the observed taus
    band = post.predictive_avar(av.tau, levels=(0.05, 0.5, 0.95))
    med = next(ln for ln in ax.get_lines() if ln.get_label() == "avar median")
    np.testing.assert_allclose(med.get_ydata(), np.sqrt(band.model[1]), rtol=1e-12)


def test_each_method_flags_misfit_with_its_own_colour_and_marker(filtered):
    av, post = filtered
    lsq = lsq_fit(av)
    ax = plot.adev(av, lsq, post)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    a, b = lines["lsq_fit[edf] misfit"], lines["avar misfit"]
    assert a.get_marker() != b.get_marker()
    assert a.get_color() == lines["lsq_fit[edf] model"].get_color()
    assert b.get_color() == lines["avar median"].get_color() != a.get_color()


def test_corner_marks_points(filtered):
    _, post = filtered
    assert post.upper_limits["K"]
    slope = NoiseParams(N=10**-2.5, B=None, K=1e-4)
    fig = plot.corner(post, slope, {"N": 10**-2.49, "B": 1e-3, "K": 0.0})
    assert len(fig.axes) == 9  # N, B, K: the fixed Q and R (all draws 0) are left out
    labels = [ax.get_xlabel() for ax in fig.axes if ax.get_xlabel()]
    assert any(lbl.startswith("log10 K") and "upper limit" in lbl for lbl in labels)
    diag = fig.axes[0]  # log10 N histogram with both points' N marked
    marks = [ln for ln in diag.get_lines() if ln.get_label() in ("point 1", "point 2")]
    assert sorted(ln.get_xdata()[0] for ln in marks) == pytest.approx([-2.5, -2.49])
    legend_texts = {t.get_text() for leg in fig.legends for t in leg.get_texts()}
    assert {"point 1", "point 2"} <= legend_texts
    # a point without N (absent from the first panel) is still in the legend; labels name points
    fig = plot.corner(post, {"B": 1e-3}, slope, labels=["lsq", "truth"])
    legend_texts = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert sorted(legend_texts) == ["lsq", "truth"]
    with pytest.raises(ValueError, match="one label per point"):
        plot.corner(post, slope, labels=["a", "b"])


def test_plot_bad_input(av, filtered):
    with pytest.raises(TypeError, match="AllanVariance"):
        plot.adev(av.avar)
    y2 = simulate(TRUTH, 4096, 0.01, seed=1, channels=2)
    with pytest.raises(ValueError, match="channel"):
        plot.adev(allan_variance(y2, 0.01))
    with pytest.raises(TypeError, match="not a noisefit result"):
        plot.adev(av, object())
    with pytest.raises(TypeError, match="samples"):
        plot.corner(TRUTH)
    with pytest.raises(ValueError, match="not in the posterior"):
        plot.corner(filtered[1], names=["X"])
