"""The noisefit command line, end to end in temporary folders with small settings.

Numbers are not the point here (the estimators have their own tests): these check that the
commands run, write the report files, read back what `simulate` wrote, and turn user errors
into one line on stderr with exit status 2."""

import json
import subprocess
import sys
from pathlib import Path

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
    (["analyze", "{csv}", "--rate", "100", "--units", "deg/s", "--claims", "speed<=1"],
     "unknown datasheet quantity 'speed'"),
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


# ----------------------------------------------------------------------------------------------
# hostile input and output (issue 12)

BAD = Path(__file__).parent / "data" / "bad"


def test_help_imports_no_numerics():
    # --help parses before importing the numerics: no pandas, matplotlib, numba, scipy, numpy
    # (jax is imported by noisefit/__init__.py itself, outside the CLI)
    code = ("import sys\nfrom noisefit.cli import main\ntry:\n    main(['analyze', '--help'])\n"
            "except SystemExit:\n    pass\n"
            "print(sorted(m for m in ('pandas', 'matplotlib', 'numba', 'scipy', 'emcee') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
    assert "--gaps" in proc.stdout and "--claim" in proc.stdout and "--time-units" in proc.stdout


@pytest.mark.parametrize("claim, message", [
    ("arw<=2 furlongs", "arw: unit 'furlongs' does not fit"),
    ("arw<=abc", "arw='<= abc': write e.g. '<= 0.15 deg/sqrt(h)'"),
    ("arw<=2 m/s", "arw: unit 'm/s' does not fit"),
    ("arw<=-1", "arw: claim value -1.0 must be finite and >= 0"),
    ("arw<=nan", "arw='<= nan': write e.g."),
    ("vrw<=1 deg/sqrt(h)", "vrw: unit 'deg/sqrt(h)' does not fit"),
])
def test_malformed_claim_fails_before_anything(tmp_path, capsys, claim, message):
    # the file does not exist: the claim is refused first, while the arguments are read
    assert main(["analyze", str(tmp_path / "absent.csv"), "--claim", claim, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert err[0].startswith(f"noisefit analyze: error: --claims '{claim}': ")


def test_claim_unit_checked_against_units(tmp_path, capsys):
    # with --units the claim must fit that kind: a gyro claim on accelerometer data
    assert main(["analyze", str(tmp_path / "absent.csv"), "--units", "m/s^2", "--claim", "arw<=1",
                 "--quiet"]) == 2
    assert "arw does not apply to linear data" in capsys.readouterr().err


@pytest.fixture(scope="module")
def imu_csv(tmp_path_factory):
    # one gyro (deg/s) and one accelerometer (mg) channel, 20 Hz, 20 min
    rng = np.random.default_rng(5)
    n, dt = 24000, 0.05
    gyro = nf.simulate(nf.NoiseParams.from_datasheet("deg/s", arw=0.3, bias_instability=5), n, dt, seed=1)
    accel = rng.normal(size=n) * 0.5
    path = tmp_path_factory.mktemp("imu") / "imu.csv"
    path.write_text("t_s,gyro_x_dps,accel_x_mg\n" + "".join(
        f"{i * dt:.10g},{g:.10g},{a:.10g}\n" for i, (g, a) in enumerate(zip(gyro, accel))))
    return path


def test_claims_on_one_quantity_in_two_units_are_kept(imu_csv, tmp_path, capsys):
    out = tmp_path / "rep"
    # --claims first, then the file: the file is not swallowed into the claims
    rc = main(["analyze", "--claims", "bias_instability<=25 deg/h", "bias_instability<=0.2 mg",
               str(imu_csv), "--method", "slope,lsq", "--out", str(out), "--quiet"])
    printed = capsys.readouterr().out
    assert rc == 0
    assert "<= 25 deg/h" in printed and "<= 0.2 mg" in printed
    assert "claim bias_instability<=0.2 mg does not apply to angular data" in printed
    html = (out / "report.html").read_text()
    assert "25 deg/h" in html and "0.2 mg" in html
    # the same with --claim repeated, and two claims on one quantity for the same channel
    rc = main(["analyze", str(imu_csv), "--column", "gyro_x_dps", "--claim", "arw<=0.4 deg/sqrt(h)",
               "--claim", "arw<=0.1 deg/sqrt(h)", "--method", "lsq", "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0
    assert "<= 0.4 deg/sqrt(h)" in captured.out and "<= 0.1 deg/sqrt(h)" in captured.out
    assert "overwriting them" in captured.err  # the earlier report in out


def test_claim_for_no_channel_fails_before_analysis(imu_csv, tmp_path, capsys):
    rc = main(["analyze", str(imu_csv), "--column", "accel_x_mg", "--claim", "arw<=1", "--out",
               str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "applies to none of the channels" in err[0]
    assert not (tmp_path / "r").exists()


def test_failed_channel_is_isolated(tmp_path, capsys):
    rng = np.random.default_rng(1)
    n = 6000
    path = tmp_path / "three.csv"
    cols = np.column_stack([rng.normal(size=n) * 0.01, np.full(n, 3.0), rng.normal(size=n) * 0.02])
    path.write_text("gx,gy,gz\n" + "".join(",".join(f"{v:.8g}" for v in r) + "\n" for r in cols))
    out = tmp_path / "rep"
    rc = main(["analyze", str(path), "--rate", "10", "--units", "deg/s", "--method", "slope,lsq",
               "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "channel 'gy' not analysed: constant: every sample is 3" in err
    assert "1 of 3 channels not analysed (gy)" in err
    doc = json.loads((out / "results.json").read_text())
    assert [c["name"] for c in doc["channels"]] == ["gx", "gz"]
    assert "gy: constant" in (out / "report.html").read_text()
    # every channel failing: exit 3, nothing written
    rc = main(["analyze", str(path), "--rate", "10", "--column", "gy", "--method", "lsq",
               "--out", str(tmp_path / "none"), "--quiet"])
    assert rc == 3 and not (tmp_path / "none").exists()
    assert "no channel could be analysed" in capsys.readouterr().err


def test_gaps_option_reaches_load(tmp_path, capsys):
    n, dt = 6000, 0.1
    keep = np.ones(n, bool)
    keep[1000:1005] = keep[4000] = False
    y = np.random.default_rng(3).normal(size=n) * 0.01
    src = tmp_path / "drop.csv"
    src.write_text("t_s,gx_dps\n" + "".join(f"{i * dt:.10g},{y[i]:.8g}\n" for i in range(n) if keep[i]))
    assert main(["analyze", str(src), "--method", "lsq", "--out", str(tmp_path / "a"), "--quiet"]) == 2
    assert "--gaps nan" in capsys.readouterr().err
    rc = main(["analyze", str(src), "--gaps", "nan", "--method", "lsq", "--out", str(tmp_path / "b"),
               "--quiet"])
    err = capsys.readouterr().err
    # the load fills the 4 missing samples; the AVAR either takes the gaps or names why not
    assert rc in (0, 3), err
    if rc == 3:
        assert "NaN" in err or "missing" in err or "gap" in err, err
    else:
        assert "6 of 6000 samples missing in 2 gaps" in (tmp_path / "b" / "report.html").read_text()


def test_bad_files_one_line_exit_2(tmp_path, capsys):
    for name in ("empty.csv", "header_only.csv", "text_cell.csv", "binary.csv", "fake.csv.gz",
                 "duplicate_stamps.csv", "ms_epoch.csv", "decimal_commas_comma.csv"):
        assert main(["analyze", str(BAD / name), "--out", str(tmp_path / "r"), "--quiet"]) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("noisefit analyze: error: "), (name, err)
    assert main(["analyze", str(BAD / "text_cell_one_column.csv"), "--rate", "100", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "column 'gyro_x_dps' has 1 non-numeric cell(s), first 'ERR' at data row 5" in err
    assert "no column" not in err


def test_simulate_too_large_refused_before_allocating(tmp_path, capsys):
    assert main(["simulate", "--rate", "1e9", "--duration", "3600", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "3.6e+12 samples: simulating them needs about 105 TiB" in err[0]
    assert "lower --rate or --duration" in err[0]
    assert not list(tmp_path.iterdir())


def test_simulate_writes_atomically_never_through_a_link(tmp_path, capsys):
    target = tmp_path / "precious.csv"
    target.write_text("keep me\n")
    link = tmp_path / "out.csv"
    link.symlink_to(target)
    assert main(["simulate", "--params", "N=0.01", "--units", "deg/s", "--rate", "10", "--duration", "10",
                 "--out", str(link), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "is a symbolic link to" in err and "the target is untouched" in err
    assert target.read_text() == "keep me\n" and not link.is_symlink()
    assert nf.load(link).y.shape == (100,)
    assert main(["simulate", "--params", "N=0.01", "--units", "deg/s", "--rate", "10", "--duration", "10",
                 "--out", str(link), "--quiet"]) == 0
    assert f"overwriting {link}" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv", "precious.csv"]  # no temporaries


def test_report_symlink_replaced_not_written_through(imu_csv, tmp_path, capsys):
    out = tmp_path / "rep"
    out.mkdir()
    target = tmp_path / "other_report.html"
    target.write_text("earlier report elsewhere")
    (out / "report.html").symlink_to(target)
    assert main(["analyze", str(imu_csv), "--column", "gyro_x_dps", "--method", "lsq", "--out", str(out),
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "was a symbolic link to" in err and "overwriting them" in err
    assert target.read_text() == "earlier report elsewhere"
    assert not (out / "report.html").is_symlink() and "<html" in (out / "report.html").read_text()


def test_atomic_write_helpers(tmp_path):
    import os

    from noisefit._files import Replaced, atomic_open, atomic_write_bytes, atomic_write_text

    path = tmp_path / "a.txt"
    assert atomic_write_text(path, "one\n") is Replaced.NOTHING
    assert atomic_write_text(path, "two\n") is Replaced.FILE and path.read_text() == "two\n"
    umask = os.umask(0o022)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would, not mkstemp's 0o600
    target = tmp_path / "target.bin"
    target.write_bytes(b"keep")
    link = tmp_path / "link.bin"
    link.symlink_to(target)
    assert atomic_write_bytes(link, b"new") is Replaced.SYMLINK
    assert target.read_bytes() == b"keep" and link.read_bytes() == b"new" and not link.is_symlink()
    # an interrupted write leaves the old content and no temporary file
    with pytest.raises(RuntimeError), atomic_open(path, "w") as fh:
        fh.write("half")
        raise RuntimeError("interrupted")
    assert path.read_text() == "two\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "link.bin", "target.bin"]
    with pytest.raises(IsADirectoryError):
        atomic_write_text(tmp_path, "x")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        atomic_write_text(tmp_path / "no" / "x.txt", "x")


def test_solver_failure_in_one_channel_is_isolated(tmp_path, capsys, monkeypatch):
    # A fit whose iterative solver gives up (scipy's nnls raised "Maximum number of
    # iterations reached" on a real ADIS16405 channel) must be recorded as that channel's
    # reason, not end the run with a traceback: the other channels are still written.
    real = nf.lsq_fit

    def flaky(av, *a, **k):
        if np.max(av.avar) > 1e-3:  # the noisier channel only
            raise RuntimeError("Maximum number of iterations reached.")
        return real(av, *a, **k)

    monkeypatch.setattr(nf, "lsq_fit", flaky)
    rng = np.random.default_rng(2)
    n = 6000
    path = tmp_path / "two.csv"
    cols = np.column_stack([rng.normal(size=n) * 0.01, rng.normal(size=n) * 1.0])
    path.write_text("gx,gz\n" + "".join(",".join(f"{v:.8g}" for v in r) + "\n" for r in cols))
    rc = main(["analyze", str(path), "--rate", "10", "--units", "deg/s", "--method", "lsq",
               "--out", str(tmp_path / "rep"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "channel 'gz' not analysed: numerical failure in RuntimeError" in err
    doc = json.loads((tmp_path / "rep" / "results.json").read_text())
    assert [c["name"] for c in doc["channels"]] == ["gx"]
