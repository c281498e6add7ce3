"""Clock data at the front door: allan_variance(data_type=...), load(data_type=...),
read_curve / read_stable32, and `noisefit analyze --data-type phase` end to end.

Oracles: Stable32's tables in ../shared/data/stable32 (overlapping and non-overlapping ADEV of
PHASE.DAT, the 5071A and the OCXO, to their printed digits, %.4e); allantools' oadev on random
phase and frequency data (1e-10 relative)."""

import json
import re
import warnings

import numpy as np
import pytest

import noisefit as nf
from noisefit.avar import PhaseDataWarning
from noisefit.cli import main
from noisefit.io import read_curve, read_stable32


def _printed(values):
    return np.array([float(f"{v:.4e}") for v in values])


def _digits_match(ours, table):
    """Equal to Stable32's printed digits, or within 1e-5 of them (its own accumulation differs
    from the exact sum by up to 8e-6 on a few rows, see test_deviations.py)."""
    printed = _printed(ours)
    bad = (printed != table) & (np.abs(ours / table - 1) > 1e-5)
    assert not bad.any(), f"rows {np.flatnonzero(bad)}: {ours[bad]} vs {table[bad]}"


@pytest.fixture(scope="module")
def s32(shared_data):
    root = shared_data / "stable32"
    return {
        "root": root,
        "phasedat": nf.load(root / "phasedat" / "PHASE.DAT", dt=1.0, data_type="phase"),
        "cs5071a": nf.load(root / "cs5071a" / "5071A_phase.txt.gz", dt=1.0, data_type="phase"),
        "ocxo": nf.load(root / "ocxo" / "ocxo_frequency.txt", dt=1.0, data_type="freq", units="Hz",
                        nominal_hz=1e7),
    }


# the OCXO *_octave tables come from another copy of the frequency file (test_deviations.py);
# the alltau tables of the same folder are checked to the digits
_TABLES = [("phasedat", "phasedat/phase_dat_oadev.txt"), ("phasedat", "phasedat/phase_dat_oadev_octave.txt"),
           ("cs5071a", "cs5071a/oadev_decade.txt"), ("ocxo", "ocxo/stable32_oadev_alltau.txt")]


@pytest.mark.parametrize("dataset, name", _TABLES)
def test_phase_and_freq_adev_match_stable32(s32, dataset, name):
    rec = s32[dataset]
    t = read_stable32(s32["root"] / name)
    assert t.kind == "adev" and t.data_type == rec.data_type
    # Stable32's alpha for the edf, so that the interval is checked too
    av = nf.allan_variance(rec.y, rec.dt, data_type=rec.data_type, taus=t.tau,
                           alpha=t.alpha.astype(int))
    assert av.units == "1" and av.n_samples == t.n_points - (rec.data_type == "phase")
    np.testing.assert_array_equal(av.n_terms, t.n)
    _digits_match(av.adev, t.sigma)
    if np.isfinite(t.min_sigma).any():
        lo, hi = av.ci(t.confidence)
        np.testing.assert_allclose(lo, t.min_sigma, rtol=6e-4)  # Stable32's chi2 quantiles
        np.testing.assert_allclose(hi, t.max_sigma, rtol=6e-4)


def test_nonoverlapping_adev_and_read_curve_match_stable32(s32):
    rec = s32["ocxo"]
    path = s32["root"] / "ocxo" / "stable32_adev_alltau.txt"
    curve = read_curve(path, "stable32")
    assert not curve.overlapping and curve.units == "1" and curve.n_samples == 19982
    t = read_stable32(path)
    np.testing.assert_array_equal(curve.n_terms, t.n)  # n // m - 1, Stable32's "#"
    av = nf.allan_variance(rec.y, 1.0, data_type="freq", taus=curve.tau, overlapping=False)
    _digits_match(av.adev, t.sigma)
    over = read_curve(s32["root"] / "phasedat" / "phase_dat_oadev_octave.txt", "stable32")
    assert over.overlapping and over.n_samples == 1000 and np.all(over.alpha == 0)
    with pytest.raises(ValueError, match="read_stable32"):
        read_curve(s32["root"] / "phasedat" / "phase_dat_mdev.txt", "stable32")


def test_read_stable32_reads_every_shared_table(s32):
    files = sorted(p for p in s32["root"].glob("*/*.txt") if "frequency" not in p.name)
    kinds = {read_stable32(p).kind for p in files}
    assert {"adev", "adev_nonoverlapping", "mdev", "tdev", "hdev", "totdev", "theo1",
            "tierms"} <= kinds
    t = read_stable32(s32["root"] / "cs5071a" / "tdev_decade.txt")
    frame = t.to_frame()
    assert list(frame.columns) == ["AF", "tau", "N", "alpha", "min_sigma", "sigma", "max_sigma"]
    assert frame["sigma"].iloc[0] == 1.9151e-10


def test_matches_allantools_on_random_phase_and_freq():
    import allantools
    rng = np.random.default_rng(3)
    tau0 = 0.5
    y = 1e-11 * rng.standard_normal(4000) + 3e-9            # white FM with an offset
    x = np.concatenate([[0.0], np.cumsum(y) * tau0]) + 2e-10 * rng.standard_normal(4001)
    for data, kind in ((x, "phase"), (y, "freq")):
        av = nf.allan_variance(data, tau0, data_type=kind, taus="octave")
        _, dev, _, _ = allantools.oadev(data, rate=1 / tau0, data_type=kind, taus=av.tau)
        np.testing.assert_allclose(av.adev, dev, rtol=1e-10)


def test_units_and_nominal_frequency():
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.standard_normal(3000)) * 1e-9                 # s
    ref = nf.allan_variance(x, 1.0, data_type="phase").adev
    for scale, unit in ((1e9, "ns"), (1e12, "ps")):
        np.testing.assert_allclose(nf.allan_variance(x * scale, 1.0, data_type="phase", units=unit).adev,
                                   ref, rtol=1e-12)
    y = np.diff(x)
    f0 = 10e6
    for data, kw in ((y * 1e6, dict(units="ppm")), (y * 1e9, dict(units="ppb")),
                     (f0 * (1 + y), dict(units="Hz", nominal_hz=f0))):
        np.testing.assert_allclose(nf.allan_variance(data, 1.0, data_type="freq", **kw).adev, ref,
                                   rtol=1e-6)
    with pytest.raises(ValueError, match="nominal_hz"):
        nf.allan_variance(y, 1.0, data_type="freq", units="Hz")
    with pytest.raises(ValueError, match="data_type"):
        nf.allan_variance(y, 1.0, data_type="phase_ns")
    with pytest.raises(ValueError, match="data_type='phase'"):
        nf.allan_variance(x, 1.0, units="ns")                        # a time unit as rate


def test_phase_gap_removes_both_neighbouring_frequencies():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.standard_normal(2001))
    xg = x.copy()
    xg[700] = np.nan
    av = nf.allan_variance(xg, 1.0, data_type="phase", taus=[1.0, 2.0])
    assert av.missing == 2
    y = np.diff(x)
    y[[699, 700]] = np.nan
    np.testing.assert_allclose(av.avar, nf.allan_variance(y, 1.0, taus=[1.0, 2.0]).avar, rtol=1e-12)


def test_phase_passed_as_rate_warns(s32):
    rec = s32["phasedat"]
    with pytest.warns(PhaseDataWarning, match="data_type='phase'"):
        wrong = nf.allan_variance(rec.y, 1.0)
    assert wrong.adev[0] == pytest.approx(0.2039, abs=1e-4)        # issue 15's 0.20
    with warnings.catch_warnings():
        warnings.simplefilter("error", PhaseDataWarning)
        good = nf.allan_variance(rec.y, 1.0, data_type="phase")
        assert good.adev[0] == pytest.approx(0.29223, abs=1e-5)    # Stable32's 2.9223e-01
        y = nf.simulate(nf.NoiseParams(N=1e-3, K=1e-6), 20000, 0.01, seed=0)
        nf.allan_variance(y, 0.01)                                 # gyro data: no warning
        # a sensor's filter raises only the first taus (theory: ADEV slope +0.27..+0.37 over
        # m = 1..4, below +0.05 from 4 to 64 for these): rate data, no warning
        from noisefit import theory

        for f in (theory.MovingAverage(4), theory.MovingAverage(16), theory.LowPass(0.9)):
            yf = nf.simulate(nf.NoiseParams(N=1e-3), 20000, 0.01, seed=1, extra=(f,))
            nf.allan_variance(yf, 0.01)
    # a random walk of the rate (white FM phase read as rate) keeps rising: still warned
    with pytest.warns(PhaseDataWarning):
        nf.allan_variance(np.cumsum(np.random.default_rng(2).standard_normal(20000)), 1.0)


def test_load_clock_units(s32, tmp_path):
    ph = s32["phasedat"]
    assert ph.data_type == "phase" and ph.units == "s" and ph.y.shape == (1001,)
    p = tmp_path / "x_ns.txt"
    np.savetxt(p, ph.y * 1e9)
    rec = nf.load(p, dt=1.0, data_type="phase", units="ns")
    np.testing.assert_allclose(rec.y, ph.y, rtol=1e-12)
    oc = s32["ocxo"]
    assert oc.units == "1" and abs(np.mean(oc.y) - 1.27e-8) < 1e-9
    with pytest.raises(ValueError, match="nominal_hz"):
        nf.load(s32["root"] / "ocxo" / "ocxo_frequency.txt", dt=1.0, data_type="freq", units="Hz")
    with pytest.raises(ValueError, match="not a phase unit"):
        nf.load(p, dt=1.0, data_type="phase", units="deg/s")


def test_analyze_phase_file_end_to_end(s32, tmp_path, capsys):
    out = tmp_path / "rep"
    src = s32["root"] / "phasedat" / "PHASE.DAT"
    code = main(["analyze", str(src), "--data-type", "phase", "--tau0", "1", "--method", "slope,lsq",
                 "--deviations", "adev,mdev,tdev,hdev,totdev", "--quiet", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "mdev (Stable32 table" in printed
    html = (out / "report.html").read_text()
    assert html.count("Stable32 table") == 5 and "min_sigma" in html
    assert (out / "adev_0_deviations.png").is_file() and "Power-law coefficients" in html
    doc = json.loads((out / "results.json").read_text())
    ch = doc["channels"][0]
    tables = {t["kind"]: t["columns"] for t in ch["stability"]}
    assert set(tables) == {"adev", "mdev", "tdev", "hdev", "totdev"}
    names = {"adev": "oadev", "mdev": "mdev", "tdev": "tdev", "hdev": "ohdev", "totdev": "totdev"}
    for kind, cols in tables.items():
        t = read_stable32(s32["root"] / "phasedat" / f"phase_dat_{names[kind]}_octave.txt")
        k = min(len(t.sigma), len(cols["sigma"]))
        np.testing.assert_array_equal(cols["AF"][:k], t.af[:k])
        np.testing.assert_array_equal(cols["N"][:k], t.n[:k])
        # noise id by the lag-1 ACF (>= 30 averages) as Stable32's; the B1 rows beyond may differ
        acf = 1000 // t.af[:k] >= 30
        np.testing.assert_array_equal(np.array(cols["alpha"][:k])[acf], t.alpha[:k][acf])
        _digits_match(np.array(cols["sigma"][:k]), t.sigma[:k])
    # the fits are in fractional frequency, with the power-law coefficients beside
    res = ch["results"][1]
    assert res["units"] == "1" and "datasheet" not in res
    h = {row["coefficient"]: row for row in res["h_coefficients"]}
    assert h["h0"]["value"] == pytest.approx(2 * res["params"]["N"] ** 2)
    assert h["h1"]["imu_parameter"] == "not in model"
    # printed as a clock user reads them: the terms by their noise types, and the table of
    # h-coefficients, whose h0 cell is 2 N^2 of the same fit (4 digits)
    assert "N (white FM)" in printed and "angle random walk" not in printed
    row = next(line for line in printed.splitlines() if line.startswith("h0 (white FM)"))
    cells = re.sub(r"\[[^\]]*\]", "", row).split()[4:]   # slope_fit, lsq_fit (no intervals)
    assert float(cells[1]) == pytest.approx(2 * res["params"]["N"] ** 2, rel=1e-3)
    assert next(line for line in printed.splitlines() if line.startswith("h1 (flicker PM)")
                ).split()[-2:] == ["-", "-"]


def test_analyze_clock_usage_errors(tmp_path, capsys):
    p = tmp_path / "x.txt"
    np.savetxt(p, np.cumsum(np.random.default_rng(0).standard_normal(100)))
    assert main(["analyze", str(p), "--data-type", "phase", "--tau0", "1", "--units", "ppm",
                 "--out", str(tmp_path / "o")]) == 2
    assert "not a phase unit" in capsys.readouterr().err
    assert main(["analyze", str(p), "--data-type", "freq", "--units", "Hz", "--tau0", "1",
                 "--out", str(tmp_path / "o")]) == 2
    assert "--nominal-hz" in capsys.readouterr().err
    assert main(["analyze", str(p), "--data-type", "phase", "--tau0", "1", "--deviations", "xdev",
                 "--out", str(tmp_path / "o")]) == 2
    assert "--deviations" in capsys.readouterr().err


@pytest.mark.slow
def test_analyze_joint_adev_mdev_is_clock_posterior(tmp_path, capsys):
    # --method avar+mdev is clock.posterior of the same record and seed, draw for draw: the
    # results.json median equals the API's, and the joint check and upper limits are written
    from noisefit import clock, simulate

    params, extra = clock.h_to_model({"h2": 1e-22, "h1": 3e-23, "h0": 1e-24}, f_h=0.5)
    x = np.concatenate([[0.0], np.cumsum(simulate(params, 2048, 1.0, seed=5, extra=extra))])
    p = tmp_path / "phase.txt"
    np.savetxt(p, x, fmt="%.18e")
    out = tmp_path / "rep"
    assert main(["analyze", str(p), "--data-type", "phase", "--tau0", "1", "--method",
                 "avar+mdev", "--components", "QN", "--quick", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "avar+mdev: predictive check" in printed
    res = json.loads((out / "results.json").read_text())["channels"][0]["results"][0]
    post = clock.posterior(x, 1.0, components="QN", seed=0, max_steps=3000)
    assert res["method"] == "avar+mdev" == post.method
    for n in ("Q", "N"):
        assert res["params"][n] == pytest.approx(float(np.median(post.samples[n])), rel=1e-12)
    assert res["upper_limits"] == {k: bool(v) for k, v in post.upper_limits.items()}
    chk = post.predictive_check()
    assert res["misfit_taus"] == [float(t) for t in chk["tau"][chk["misfit"]]]
    assert res["misfit_curves"] == list(chk["curve"][chk["misfit"]])


def test_analyze_joint_is_for_clock_data(tmp_path, capsys):
    p = tmp_path / "x.txt"
    np.savetxt(p, np.random.default_rng(0).standard_normal(100))
    assert main(["analyze", str(p), "--rate", "100", "--method", "avar,avar+mdev",
                 "--out", str(tmp_path / "o")]) == 2
    assert "--data-type phase" in capsys.readouterr().err
