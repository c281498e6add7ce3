"""The noisefit command line, end to end in temporary folders with small settings.

Numbers are not the point here (the estimators have their own tests): these check that the
commands run, write the report files, read back what `simulate` wrote, and turn user errors
into one line on stderr with exit status 2."""

import json
import subprocess
import sys

import numpy as np
import pytest

import noisefit as nf
from noisefit.cli import demo_truth, main


def test_demo_quick_writes_report(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--quiet", "--out", str(out), "--seed", "1"]) == 0
    printed = capsys.readouterr().out
    for name in ("report.html", "results.json", "adev_gyro.png", "imu.yaml"):
        assert (out / name).is_file(), name
    assert list(out.glob("corner_gyro_*.png")), "no corner plot"
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "Datasheet claims" in html
    # the printed table has the truth beside the methods, in datasheet units
    assert "truth" in printed and "arw" in printed and "deg/sqrt(h)" in printed
    truth_arw = demo_truth().to_datasheet("deg/s")["arw"][0]
    assert f"{truth_arw:.4g}" in printed
    doc = json.loads((out / "results.json").read_text())
    methods = [r["method"] for r in doc["channels"][0]["results"]]
    assert len(methods) == 3 and doc["channels"][0]["truth"]["N"] == pytest.approx(demo_truth().N)


def test_simulate_then_analyze(tmp_path, capsys):
    data = tmp_path / "gyro.csv"
    assert main(["simulate", "--params", "arw=0.3,rrw=20", "--rate", "20", "--duration", "1200",
                 "--out", str(data), "--seed", "4", "--quiet"]) == 0
    rec = nf.load(data)
    assert rec.units == "deg/s" and rec.dt == pytest.approx(0.05) and rec.y.shape == (24000,)
    out = tmp_path / "rep"
    assert main(["analyze", str(data), "--method", "slope,lsq,avar", "--components", "NK",
                 "--claims", "arw<=0.4 deg/sqrt(h)", "rrw <= 1", "--out", str(out), "--quick",
                 "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert (out / "report.html").is_file() and (out / "results.json").is_file()
    assert "consistent" in printed and "inconsistent" in printed
    doc = json.loads((out / "results.json").read_text())
    assert [c["name"] for c in doc["channels"]] == ["y [deg/s]"]


def test_analyze_several_columns_npz(tmp_path, capsys):
    y = nf.simulate(nf.NoiseParams(N=0.01, K=1e-4), 6000, 0.1, seed=2, channels=2)
    np.savez(tmp_path / "two.npz", y=y, dt=0.1, units="rad/s")
    out = tmp_path / "rep"
    assert main(["analyze", str(tmp_path / "two.npz"), "--method", "slope,lsq", "--out", str(out),
                 "--quiet"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert [c["name"] for c in doc["channels"]] == ["y_0", "y_1"]
    assert (out / "adev_y_0.png").is_file() and (out / "adev_y_1.png").is_file()


def test_simulate_npz_round_trip(tmp_path):
    path = tmp_path / "s.npz"
    assert main(["simulate", "--params", "N=0.002,K=1e-5", "--units", "m/s^2", "--rate", "10",
                 "--duration", "100", "--out", str(path), "--quiet"]) == 0
    rec = nf.load(path)
    assert rec.units == "m/s^2" and rec.dt == 0.1 and rec.y.shape == (1000,)
    expected = nf.simulate(nf.NoiseParams(N=0.002, K=1e-5), 1000, 0.1, seed=0)
    np.testing.assert_array_equal(rec.y, expected)


@pytest.fixture()
def csv_no_time(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("gx,gy\n" + "\n".join(f"{i * 0.1},{-i * 0.1}" for i in range(50)) + "\n")
    return path


@pytest.mark.parametrize("argv, message", [
    (["analyze", "{dir}/missing.csv", "--rate", "100"], "no such file"),
    (["analyze", "{csv}", "--rate", "100", "--column", "gz"], "no column 'gz'"),
    (["analyze", "{csv}"], "no sampling interval: pass rate=HZ (command line: --rate)"),
    (["analyze", "{csv}", "--rate", "100", "--method", "magic"], "--method 'magic'"),
    (["analyze", "{csv}", "--rate", "100", "--claims", "arw<=1"], "--claims needs the units"),
    (["analyze", "{csv}", "--rate", "100", "--units", "deg/s", "--claims", "speed<=1"], "unknown quantity"),
    (["analyze", "{csv}", "--rate", "100", "--units", "furlongs"], "unknown unit"),
    (["analyze", "{csv}", "--rate", "10", "--dt", "0.1"], "not allowed with argument"),
    (["simulate", "--rate", "10", "--out", "{dir}/x.csv"], "required: --duration"),
    (["simulate", "--rate", "10", "--duration", "10", "--out", "{dir}/x.xyz"], "use .csv"),
    (["bogus"], "invalid choice"),
])
def test_user_errors_one_line_exit_2(tmp_path, csv_no_time, capsys, argv, message):
    argv = [a.format(dir=tmp_path, csv=csv_no_time) for a in argv]
    assert main(argv + ["--quiet"] if argv[0] == "analyze" else argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("noisefit") and ": error: " in err[0] and message in err[0]


def test_console_script_exit_status(tmp_path):
    # the real process: exit status 2, one line on stderr, no traceback
    proc = subprocess.run([sys.executable, "-m", "noisefit.cli", "analyze", str(tmp_path / "nope.csv"),
                           "--rate", "1", "--quiet"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "no such file" in proc.stderr
