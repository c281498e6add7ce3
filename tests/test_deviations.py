"""noisefit.deviations: the Stable32 family (ADEV, MDEV, TDEV, HDEV, TOTDEV) from phase data.

Oracles: allantools (oadev, mdev, tdev, ohdev, totdev, edf_greenhall, edf_totdev) on the same
random data to 1e-10 relative, and the Stable32 tables in ../shared/data/stable32 (from the
allantools test suite; see that folder's README) to their printed digits.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import allantools  # noqa: E402  (the oracle, a test extra: missing means the test fails)
import numpy as np
import pytest

import noisefit.deviations as D

KINDS = D.KINDS
AT_FUNCS = {"adev": "oadev", "mdev": "mdev", "tdev": "tdev", "hdev": "ohdev", "totdev": "totdev"}
S32_NAMES = {"adev": "oadev", "mdev": "mdev", "tdev": "tdev", "hdev": "ohdev", "totdev": "totdev"}


# --------------------------------------------------------------------------------------------
# converters, units, validation
# --------------------------------------------------------------------------------------------


def test_phase_freq_round_trip():
    rng = np.random.default_rng(0)
    y = rng.standard_normal(101) * 1e-9
    x = D.freq_to_phase(y, 0.5)
    assert x.shape == (102,) and x[0] == 0.0
    np.testing.assert_allclose(D.phase_to_freq(x, 0.5), y, rtol=1e-12, atol=1e-24)
    np.testing.assert_allclose(x[1:], 0.5 * np.cumsum(y), rtol=1e-12)


def test_units_scale_the_data():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.standard_normal(2000)) * 1e-9
    ref = D.deviation(x, 1.0, alpha=0)
    assert np.allclose(D.deviation(x * 1e9, 1.0, units="ns", alpha=0).dev, ref.dev, rtol=1e-12)
    assert np.allclose(D.deviation(x * 1e12, 1.0, units="ps", alpha=0).dev, ref.dev, rtol=1e-12)
    y = D.phase_to_freq(x, 1.0)
    fy = D.deviation(y, 1.0, data_type="freq", alpha=0)
    assert np.allclose(fy.dev, ref.dev, rtol=1e-9)
    assert np.allclose(D.deviation(y * 1e9, 1.0, data_type="freq", units="ppb", alpha=0).dev,
                       fy.dev, rtol=1e-9)
    assert np.allclose(D.deviation(y * 1e6, 1.0, data_type="freq", units="ppm", alpha=0).dev,
                       fy.dev, rtol=1e-9)
    f0 = 10e6
    hz = D.deviation(f0 * (1 + y), 1.0, data_type="freq", units="Hz", nominal_hz=f0, alpha=0)
    assert np.allclose(hz.dev, fy.dev, rtol=1e-6)  # f0 (1 + y) keeps ~9 digits of y at 1e-9


@pytest.mark.parametrize("kwargs, exc, words", [
    (dict(kind="allan"), ValueError, "kind"),
    (dict(data_type="phase_ns"), ValueError, "data_type"),
    (dict(units="ppb"), ValueError, "data_type='freq'"),
    (dict(data_type="freq", units="ns"), ValueError, "data_type='phase'"),
    (dict(data_type="freq", units="Hz"), ValueError, "nominal_hz"),
    (dict(units="ns", nominal_hz=1e7), ValueError, "nominal_hz"),
    (dict(units=3), TypeError, "units"),
    (dict(taus=np.array([1.5])), ValueError, "multiple of tau0"),
    (dict(taus=np.array([1.0, 1.0])), ValueError, "increasing"),
    (dict(taus=np.array([1e6])), ValueError, "longest"),
    (dict(taus="dense"), ValueError, "grid name"),
    (dict(alpha=5), ValueError, "alpha"),
    (dict(bias_correction=1), TypeError, "bias_correction"),
])
def test_bad_arguments_name_the_argument(kwargs, exc, words):
    x = np.cumsum(np.random.default_rng(2).standard_normal(200))
    with pytest.raises(exc, match=words):
        D.deviation(x, 1.0, **kwargs)


def test_bad_data_and_tau0():
    with pytest.raises(ValueError, match="tau0"):
        D.deviation(np.zeros(10), 0.0)
    with pytest.raises(TypeError, match="tau0"):
        D.deviation(np.zeros(10), "1")
    with pytest.raises(ValueError, match="NaN"):
        D.deviation(np.array([0.0, 1.0, np.nan, 2.0, 3.0]), 1.0)
    with pytest.raises(TypeError, match="real numbers"):
        D.deviation(np.zeros(10, dtype=complex), 1.0)
    with pytest.raises(ValueError, match="1-D"):
        D.deviation(np.zeros((10, 2)), 1.0)


def test_grids_follow_stable32_stop_ratios():
    x = np.cumsum(np.random.default_rng(3).standard_normal(1001))
    assert list(D.deviation(x, 1.0, alpha=0).m) == [1, 2, 4, 8, 16, 32, 64, 128]
    assert D.deviation(x, 1.0, kind="totdev", alpha=0).m[-1] == 256  # m <= N/2
    assert list(D.deviation(x, 1.0, taus="decade", alpha=0).m) == [1, 2, 4, 10, 20, 40, 100, 200]
    assert D.deviation(x, 1.0, taus="all", kind="mdev", alpha=0).m.size == 250
    d = D.deviation(x, 2.0, taus=np.array([2.0, 6.0]), alpha=0)
    assert list(d.m) == [1, 3] and list(d.tau) == [2.0, 6.0]


# --------------------------------------------------------------------------------------------
# allantools, same data: 1e-10 relative
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("data_type", ["phase", "freq"])
def test_matches_allantools(kind, data_type):
    rng = np.random.default_rng(4)
    n = 4096
    if data_type == "phase":  # white FM plus white PM, with a frequency offset
        data = np.cumsum(rng.standard_normal(n)) * 1e-9 + 1e-10 * rng.standard_normal(n) \
            + 3e-9 * np.arange(n)
    else:  # flicker-ish: white plus random-walk FM, zero-mean
        data = 1e-11 * (rng.standard_normal(n) + 0.05 * np.cumsum(rng.standard_normal(n)))
        data -= data.mean()
    tau0 = 0.5
    ours = D.deviation(data, tau0, kind=kind, data_type=data_type, taus="octave", alpha=0,
                       bias_correction=False)
    taus, devs, _, ns = getattr(allantools, AT_FUNCS[kind])(
        data, rate=1 / tau0, data_type=data_type, taus=ours.tau)
    np.testing.assert_array_equal(taus, ours.tau)
    np.testing.assert_allclose(ours.dev, devs, rtol=1e-10)
    np.testing.assert_array_equal(ours.n, ns)


def test_allantools_long_taus_and_all_grid():
    x = np.cumsum(np.random.default_rng(5).standard_normal(600))
    for kind in KINDS:
        ours = D.deviation(x, 1.0, kind=kind, taus="all", alpha=0, bias_correction=False)
        _, devs, _, _ = getattr(allantools, AT_FUNCS[kind])(x, rate=1.0, taus=ours.tau)
        np.testing.assert_allclose(ours.dev, devs, rtol=1e-10, err_msg=kind)


# --------------------------------------------------------------------------------------------
# edf, intervals, noise identification
# --------------------------------------------------------------------------------------------


def test_greenhall_edf_matches_allantools():
    cases = itertools.product([2, 1, 0, -1, -2, -3, -4], [2, 3], [1, 2, 5, 33, 34, 100, 1000],
                              [1001, 100000], [False, True])
    count = 0
    for alpha, d, m, N, modified in cases:
        if alpha + 2 * d <= 1 or N < m * (d + 1) + 1:
            continue
        try:
            ref = allantools.edf_greenhall(alpha, d, m, N, overlapping=True, modified=modified)
        except (NotImplementedError, AssertionError):  # allantools lacks these (alpha=-4, ...)
            continue
        ours = D.greenhall_edf(alpha, m, N, d=d, modified=modified)
        assert ours == pytest.approx(ref, rel=1e-10), (alpha, d, m, N, modified)
        count += 1
    assert count > 250


def test_greenhall_edf_matches_avar_module():
    from noisefit.avar import greenhall_edf as avar_edf

    for alpha, m in itertools.product([2, 1, 0, -1, -2], [1, 3, 40, 500]):
        assert D.greenhall_edf(alpha, m, 5001) == pytest.approx(avar_edf(alpha, m, 5000), rel=1e-10)


def test_totdev_edf_matches_allantools():
    for alpha, m in itertools.product([0, -1, -2], [1, 7, 300]):
        assert D.totdev_edf(alpha, m, 5000) == pytest.approx(allantools.edf_totdev(5000, m, alpha))


def test_ci_is_the_chi_square_interval():
    import scipy.stats

    x = np.cumsum(np.random.default_rng(6).standard_normal(3000))
    d = D.deviation(x, 1.0, kind="mdev", alpha=0)
    lo, hi = d.ci(0.9)
    np.testing.assert_allclose(lo**2, d.var * d.edf / scipy.stats.chi2.ppf(0.95, d.edf))
    np.testing.assert_allclose(hi**2, d.var * d.edf / scipy.stats.chi2.ppf(0.05, d.edf))
    assert np.all(lo < d.dev) and np.all(d.dev < hi)
    with pytest.raises(ValueError, match="level"):
        d.ci(1.5)


@pytest.mark.parametrize("alpha, make", [
    (2, lambda r, n: r.standard_normal(n)),  # white PM
    (0, lambda r, n: np.cumsum(r.standard_normal(n))),  # white FM
    (-2, lambda r, n: np.cumsum(np.cumsum(r.standard_normal(n)))),  # random-walk FM
])
def test_noise_id_on_power_law_noise(alpha, make):
    x = make(np.random.default_rng(7), 20000)
    d = D.deviation(x, 1.0, taus=np.array([1.0, 4.0, 16.0, 64.0]))
    assert list(d.alpha) == [alpha] * 4


def test_stability_table_columns():
    x = np.cumsum(np.random.default_rng(8).standard_normal(1000))
    t = D.stability_table(x, 1.0, kind="hdev")
    assert list(t.columns) == ["AF", "tau", "N", "alpha", "min_sigma", "sigma", "max_sigma", "edf"]
    d = D.deviation(x, 1.0, kind="hdev")
    np.testing.assert_array_equal(t["sigma"], d.dev)
    np.testing.assert_array_equal(t["N"], d.n)


def test_tdev_is_scaled_mdev_and_result_is_frozen():
    x = np.cumsum(np.random.default_rng(9).standard_normal(1000))
    md = D.deviation(x, 2.0, kind="mdev", alpha=0)
    td = D.deviation(x, 2.0, kind="tdev", alpha=0)
    np.testing.assert_allclose(td.dev, md.dev * md.tau / np.sqrt(3), rtol=1e-13)
    assert td.units == "s" and md.units == "1"
    with pytest.raises(ValueError):
        td.dev[0] = 1.0


# --------------------------------------------------------------------------------------------
# Stable32 tables
# --------------------------------------------------------------------------------------------


def _read_table(path: Path) -> dict[str, np.ndarray]:
    rows = [line.split() for line in path.read_text().splitlines()
            if line.strip() and not line.startswith("#")]
    a = np.array(rows, dtype=float)
    return dict(m=a[:, 0].astype(np.int64), n=a[:, 2].astype(np.int64),
                alpha=a[:, 3].astype(np.int64), lo=a[:, 4], dev=a[:, 5], hi=a[:, 6])


def _printed(values: np.ndarray) -> np.ndarray:
    """Values rounded as Stable32 prints them (%.4e)."""
    return np.array([float(f"{v:.4e}") for v in values])


@pytest.fixture(scope="module")
def stable32(shared_data):
    import pandas as pd

    root = shared_data / "stable32"

    def load(p):
        return pd.read_csv(p, comment="#", header=None, sep=r"\s+").iloc[:, 0].to_numpy(float)

    return {
        "root": root,
        "cs5071a": (load(root / "cs5071a" / "5071A_phase.txt.gz"), dict(data_type="phase")),
        "ocxo": (load(root / "ocxo" / "ocxo_frequency.txt"),
                 dict(data_type="freq", units="Hz", nominal_hz=1e7)),
        "phasedat": (load(root / "phasedat" / "PHASE.DAT"), dict(data_type="phase")),
    }


def _table_files():
    out = []
    for kind in KINDS:
        s = S32_NAMES[kind]
        out += [("cs5071a", f"{s}_decade.txt", kind), ("cs5071a", f"{s}_all.txt", kind),
                ("ocxo", f"{s}_octave.txt", kind), ("ocxo", f"stable32_{s}_alltau.txt", kind),
                ("phasedat", f"phase_dat_{s}_octave.txt", kind),
                ("phasedat", f"phase_dat_{s}.txt", kind)]
    return out


# The ocxo *_octave tables were computed by Stable32 from a copy of the frequency file that
# differs from ours (its sigma differs by 1e-4 .. 1.3e-3 at every tau and kind, in a pattern that
# is the same for every deviation, while the *_alltau tables from the same folder agree to the
# printed digits): there we check 2e-3 relative, as allantools' own test of these tables does.
_OCXO_OCTAVE_RTOL = 2e-3
# Stable32's chi-square quantiles: exact at edf < 100, an approximation above that sits
# at about the 0.84/0.16 quantiles instead of 0.8415/0.1585; relative to scipy's exact
# quantiles the printed bounds differ by up to 4.6e-4 (measured over these tables); the
# largest difference, 5.6e-4, is the 5071A MDEV at m = 1e5 (edf 3.2, Greenhall's case 1.3,
# where our edf equals allantools' to 1e-13).
_CI_RTOL = 6e-4
# Rows where Stable32's lag-1 ACF alpha differs from ours and allantools' autocorr_noise_id
# (both give the same alpha there; two are at delta within 0.002 of a rounding boundary).
_ACF_KNOWN = {("ocxo", 5), ("ocxo", 113), ("ocxo", 463)}


@pytest.mark.parametrize("dataset, name, kind", _table_files())
def test_stable32_table(stable32, dataset, name, kind):
    T = _read_table(stable32["root"] / dataset / name)
    data, kw = stable32[dataset]
    # the edf and TOTDEV's bias correction follow the noise type: take Stable32's, so that
    # this test checks the deviation, counts and intervals; the ID is checked below
    d = D.deviation(data, 1.0, kind=kind, taus=T["m"].astype(float), alpha=T["alpha"], **kw)
    np.testing.assert_array_equal(d.n, T["n"])
    octave_ocxo = dataset == "ocxo" and name.endswith("_octave.txt")
    if octave_ocxo:
        np.testing.assert_allclose(d.dev, T["dev"], rtol=_OCXO_OCTAVE_RTOL)
    else:
        printed = _printed(d.dev)
        bad = printed != T["dev"]
        # 3 of the ~1,700 rows differ from the exact sum by 6e-6 .. 8e-6 relative (Stable32's
        # own accumulation; allantools checks these tables at 1e-4): allow 1e-5 off the digits
        assert not np.any(bad & (np.abs(d.dev / T["dev"] - 1) > 1e-5)), \
            f"m = {T['m'][bad]}: {d.dev[bad]} vs {T['dev'][bad]}"
    if np.any(T["lo"] > 0):  # the tables with Min/Max Sigma
        lo, hi = d.ci(0.683)
        rtol = _OCXO_OCTAVE_RTOL + _CI_RTOL if octave_ocxo else _CI_RTOL
        np.testing.assert_allclose(lo, T["lo"], rtol=rtol)
        np.testing.assert_allclose(hi, T["hi"], rtol=rtol)


@pytest.mark.parametrize("dataset, name, kind", [f for f in _table_files()
                                                 if f[2] in ("adev", "mdev", "hdev")
                                                 and "octave" not in f[1]])
def test_stable32_noise_id(stable32, dataset, name, kind):
    """Stable32's alpha wherever the lag-1 ACF applies (at least 30 averages). TDEV's tables
    print MDEV's alphas; TOTDEV's print alpha = 0 throughout (noise ID off in those runs)."""
    T = _read_table(stable32["root"] / dataset / name)
    data, kw = stable32[dataset]
    x = D.to_phase(data, 1.0, **kw)
    acf = (x.size - 1) // T["m"] >= 30
    alpha = D.noise_id(x, T["m"][acf], kind=kind)
    known = np.array([(dataset, int(m)) in _ACF_KNOWN for m in T["m"][acf]])
    bad = (alpha != T["alpha"][acf]) & ~known
    assert not bad.any(), f"m = {T['m'][acf][bad]}: ours {alpha[bad]}, Stable32 {T['alpha'][acf][bad]}"
    assert acf.sum() >= 10
