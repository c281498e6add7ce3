"""Tests of noisefit.compare: one row per (parameter, method), ratios and coverage vs truth.

Oracle: hand-built results whose values, intervals and truth give the ratios and coverage by
arithmetic; a posterior-like object (duck typing) for upper limits.
"""

import dataclasses
import math

import numpy as np
import pytest

from noisefit.avar import allan_variance
from noisefit.classic import Estimate, ModelRejectedWarning, lsq_fit, slope_fit
from noisefit.comparison import compare
from noisefit.params import BI_FACTOR, NAMES, NoiseParams
from noisefit.simulation import simulate


@dataclasses.dataclass(frozen=True)
class FakePosterior:
    """What compare needs of a Posterior: params, intervals, method, units, upper_limits."""

    params: NoiseParams
    intervals: dict
    upper_limits: dict
    method: str = "avar_posterior"
    units: str | None = "deg/s"
    level: float = 0.9


def _estimate(values, intervals, method, units="deg/s"):
    return Estimate(params=NoiseParams(**values), intervals=intervals, method=method,
                    units=units)


TRUTH = NoiseParams(Q=0.0, N=2e-3, B=1e-3, K=1e-5, R=0.0)


def test_compare_with_truth():
    slope = _estimate({"N": 2.2e-3, "B": None, "K": 2e-5},
                      {"N": (2.1e-3, 2.3e-3), "K": (1.5e-5, 3e-5)}, "slope_fit")
    post = FakePosterior(
        params=NoiseParams(N=1.9e-3, B=9e-4, K=4e-6),
        intervals={"N": (1.8e-3, 2.05e-3), "B": (8e-4, 1.1e-3), "K": (0.0, 1.2e-5)},
        upper_limits={"N": False, "B": False, "K": True})
    df = compare(slope, post, truth=TRUTH)
    assert list(df.index.names) == ["parameter", "method"]
    assert len(df) == 2 * len(NAMES)
    assert list(df.index.get_level_values(0)[::2]) == list(NAMES)
    r = df.loc[("N", "slope_fit")]
    assert r["ratio"] == pytest.approx(1.1)
    assert not r["covered"]  # 2.0e-3 is below 2.1e-3
    assert df.loc[("N", "avar_posterior"), "covered"]
    # B not identified by the slope reading: NaN value, not covered, flagged
    b = df.loc[("B", "slope_fit")]
    assert math.isnan(b["value"]) and not b["identified"] and not b["covered"]
    # K: the posterior's upper limit covers because truth 1e-5 <= 1.2e-5; its lo is 0
    k = df.loc[("K", "avar_posterior")]
    assert k["upper_limit"] and k["covered"] and k["lo"] == 0.0
    assert k["ratio"] == pytest.approx(0.4)
    assert not df.loc[("K", "slope_fit"), "upper_limit"]
    # a zero truth gives no ratio; a term fixed at 0 (no interval) covers a zero truth exactly
    assert math.isnan(df.loc[("Q", "slope_fit"), "ratio"])
    assert df.loc[("Q", "slope_fit"), "covered"] and df.loc[("R", "avar_posterior"), "covered"]
    assert df.loc[("N", "slope_fit"), "unit"] == "(deg/s)*sqrt(s)"
    assert df.loc[("N", "avar_posterior"), "level"] == 0.9


def test_compare_datasheet_units_and_repeated_methods():
    a = _estimate({"N": 2e-3, "B": 1e-3}, {"N": (1e-3, 3e-3), "B": (5e-4, 2e-3)}, "lsq_fit[edf]")
    df = compare(a, a, truth={"N": 2e-3, "B": 1e-3}, datasheet=True)
    assert ("N", "lsq_fit[edf] #2") in df.index
    # closed forms: ARW = 60 N deg/sqrt(h); bias instability (ADEV floor) = 0.664 B * 3600 deg/h
    n = df.loc[("N", "lsq_fit[edf]")]
    assert n["value"] == pytest.approx(0.12) and n["hi"] == pytest.approx(0.18)
    assert n["unit"] == "deg/sqrt(h)" and n["truth"] == pytest.approx(0.12)
    assert df.loc[("B", "lsq_fit[edf]"), "value"] == pytest.approx(3.6 * BI_FACTOR)
    assert df.loc[("B", "lsq_fit[edf]"), "ratio"] == pytest.approx(1.0)


def test_compare_real_estimates():
    truth = NoiseParams(N=3e-3, K=2e-4)
    av = allan_variance(simulate(truth, 2**16, 0.01, seed=4), 0.01, units="deg/s")
    df = compare(slope_fit(av, components="NK"), lsq_fit(av, components="NK"), truth=truth)
    methods = set(df.index.get_level_values("method"))
    assert methods == {"slope_fit", "lsq_fit[edf]"}
    # N from 65536 samples: relative sd about 1/sqrt(2 n) = 0.3% (design.md); 5% is generous
    for m in methods:
        assert df.loc[("N", m), "ratio"] == pytest.approx(1.0, abs=0.05)
    assert np.all(df.loc["Q", "value"] == 0.0)


def test_compare_bad_input():
    a = _estimate({"N": 1e-3}, {"N": (1e-4, 1e-2)}, "a")
    b = _estimate({"N": 1e-3}, {"N": (1e-4, 1e-2)}, "b", units="m/s^2")
    with pytest.raises(ValueError, match="at least one"):
        compare()
    with pytest.raises(TypeError, match="params"):
        compare(a, NoiseParams(N=1.0))
    with pytest.raises(ValueError, match="different units"):
        compare(a, b)
    with pytest.raises(ValueError, match="unknown parameter"):
        compare(a, truth={"X": 1.0})
    with pytest.raises(TypeError, match="truth"):
        compare(a, truth=[1.0])
    with pytest.raises(ValueError, match="units"):
        compare(_estimate({"N": 1e-3}, {}, "c", units=None), datasheet=True)


def test_compare_marks_a_parameter_the_curve_contradicts_not_assessable():
    # Truth by construction: white noise through an 8-tap moving average (theory.MovingAverage)
    # has an AVAR well below N^2/tau at m = 1..8, so an N-only least-squares fit over every
    # tau misfits exactly where N is decided; the same fit on unfiltered white noise does not.
    from noisefit import theory

    dt, n = 0.01, 2**16
    white = simulate(NoiseParams(N=1e-2), n, dt, seed=3)
    filt = simulate(NoiseParams(N=1e-2), n, dt, seed=3, extra=(theory.MovingAverage(8),))
    ok = compare(lsq_fit(allan_variance(white, dt, units="deg/s"), components="N"))
    with pytest.warns(ModelRejectedWarning):
        bad = compare(lsq_fit(allan_variance(filt, dt, units="deg/s"), components="N"))
    assert ok.loc[("N", "lsq_fit[edf]"), "assessable"] and ok.loc[("N", "lsq_fit[edf]"), "reason"] == ""
    row = bad.loc[("N", "lsq_fit[edf]")]
    assert not row["assessable"]
    assert row["reason"].startswith("not assessable: the model fails its predictive check")
    assert "0.01" in row["reason"]  # the first tau, where the filter acts, is named


def test_tables_mark_a_cell_the_curve_contradicts():
    # The same construction as above (an 8-tap moving average misfits an N-only fit exactly
    # where N is decided; unfiltered white noise does not): the CLI/report tables must mark
    # the filtered fit's ARW and noise-density cells, and only those, and give the footnote.
    from noisefit import theory
    from noisefit.report import NOT_ASSESSABLE_MARK, datasheet_table, rate_table, table_footnote

    dt, n = 0.01, 2**16
    white = simulate(NoiseParams(N=1e-2), n, dt, seed=3)
    filt = simulate(NoiseParams(N=1e-2), n, dt, seed=3, extra=(theory.MovingAverage(8),))
    ok = lsq_fit(allan_variance(white, dt, units="deg/s"), components="N")
    with pytest.warns(ModelRejectedWarning):
        bad = lsq_fit(allan_variance(filt, dt, units="deg/s"), components="N")
    good = datasheet_table([ok])
    assert table_footnote(good) is None and table_footnote(rate_table([ok])) is None
    table = datasheet_table([bad])
    marked = {q for q, cell in table[bad.method].items() if cell.endswith(NOT_ASSESSABLE_MARK)}
    assert marked == {"arw", "noise_density"}
    assert table_footnote(table).startswith("(!) not assessable")
    rates = rate_table([bad])[bad.method]
    assert [p for p, cell in rates.items() if cell.endswith(NOT_ASSESSABLE_MARK)] == ["N (angle random walk)"]
