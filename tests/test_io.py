"""noisefit.io.load: round trips through every format, time stamps, units, bad input.

The oracle for the round trips is the array that was written (numpy, pandas, pyarrow and
rosbags' own writers produce the files); values must come back exactly (text files with
repr-precision floats round-trip exactly in float64; Imu messages hold float64)."""

import gzip
import warnings

import numpy as np
import pandas as pd
import pytest

import noisefit as nf
from noisefit.io import NonUniformSamplingWarning, Recording

RATE = 50.0
N = 400

# optional user extras (the test extra installs both); without them these tests skip
_NO_PARQUET = "parquet input is the optional extra: pip install 'noisefit[parquet]'"
_NO_ROS = "ROS bags are the optional extra: pip install 'noisefit[ros]'"


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(42)
    return rng.normal(size=(N, 3)) * [0.01, 0.02, 0.03]


def _frame(data):
    t = np.arange(N) / RATE
    return pd.DataFrame({"t_s": t, "gyro_x_dps": data[:, 0], "gyro_y_dps": data[:, 1],
                         "accel_z_g": data[:, 2]})


def test_recording_unpacks_as_y_dt(tmp_path, data):
    path = tmp_path / "a.csv"
    _frame(data).to_csv(path, index=False)
    y, dt = nf.load(path, column="gyro_x_dps")
    np.testing.assert_array_equal(y, data[:, 0])
    assert dt == pytest.approx(1 / RATE, rel=1e-12)
    rec = nf.load(path, column="gyro_x_dps")
    assert isinstance(rec, Recording)
    assert rec.units == "deg/s" and rec.columns == ("gyro_x_dps",) and rec.rate == pytest.approx(RATE)


@pytest.mark.parametrize("name, sep", [("a.csv", ","), ("a.tsv", "\t"), ("a.csv.gz", ","),
                                       ("a.txt", " "), ("a.csv", ";")])
def test_text_round_trip(tmp_path, data, name, sep):
    path = tmp_path / name
    frame = _frame(data)
    if name.endswith(".gz"):
        with gzip.open(path, "wt") as fh:
            frame.to_csv(fh, index=False, sep=sep, float_format="%.17g")
    else:
        frame.to_csv(path, index=False, sep=sep, float_format="%.17g")
    rec = nf.load(path)  # time column found by name, data = every other column
    assert rec.columns == ("gyro_x_dps", "gyro_y_dps", "accel_z_g")
    assert rec.column_units == ("deg/s", "deg/s", "g")
    assert rec.units is None  # mixed
    np.testing.assert_array_equal(rec.y, data)
    assert rec.dt == pytest.approx(1 / RATE, rel=1e-12)
    # several columns by name and by index (index into the file's columns: 0 is t_s)
    two = nf.load(path, column=["gyro_y_dps", 3])
    np.testing.assert_array_equal(two.y, data[:, [1, 2]])
    assert two.column_units == ("deg/s", "g")


def test_headerless_text_and_rate(tmp_path, data):
    path = tmp_path / "raw.txt"
    np.savetxt(path, data, fmt="%.17g")
    rec = nf.load(path, column=1, rate=RATE, units="rad/s")
    np.testing.assert_array_equal(rec.y, data[:, 1])
    assert rec.dt == 1 / RATE and rec.units == "rad/s" and rec.columns == ("1",)


def test_npy_npz_round_trip(tmp_path, data):
    np.save(tmp_path / "a.npy", data)
    rec = nf.load(tmp_path / "a.npy", dt=0.02, units="m/s^2")
    np.testing.assert_array_equal(rec.y, data)
    assert rec.dt == 0.02 and rec.units == "m/s^2"
    np.testing.assert_array_equal(nf.load(tmp_path / "a.npy", column=2, rate=RATE).y, data[:, 2])

    np.savez(tmp_path / "b.npz", y=data, dt=0.02, units="deg/s")
    rec = nf.load(tmp_path / "b.npz")  # dt and units stored in the file
    np.testing.assert_array_equal(rec.y, data)
    assert rec.dt == 0.02 and rec.units == "deg/s" and rec.columns == ("y_0", "y_1", "y_2")
    np.testing.assert_array_equal(nf.load(tmp_path / "b.npz", column="y_1").y, data[:, 1])

    np.savez(tmp_path / "c.npz", t=np.arange(N) / RATE, gx=data[:, 0])
    rec = nf.load(tmp_path / "c.npz")
    np.testing.assert_array_equal(rec.y, data[:, 0])
    assert rec.dt == pytest.approx(1 / RATE, rel=1e-12) and rec.units is None


def test_parquet_round_trip(tmp_path, data):
    pytest.importorskip("pyarrow", reason=_NO_PARQUET)
    path = tmp_path / "a.parquet"
    frame = _frame(data).rename(columns={"gyro_x_dps": "gx [deg/s]"})
    frame.to_parquet(path)
    rec = nf.load(path, column=["gx [deg/s]", "gyro_y_dps"])
    np.testing.assert_array_equal(rec.y, data[:, :2])
    assert rec.units == "deg/s"


def _imu_messages(typestore, data, stamps_ns):
    Imu = typestore.types["sensor_msgs/msg/Imu"]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    Vector3 = typestore.types["geometry_msgs/msg/Vector3"]
    Quaternion = typestore.types["geometry_msgs/msg/Quaternion"]
    cov = np.zeros(9)
    ros1 = "seq" in Header.__dataclass_fields__
    for i, (row, ns) in enumerate(zip(data, stamps_ns)):
        stamp = Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))
        header = Header(seq=i, stamp=stamp, frame_id="imu") if ros1 else Header(stamp=stamp, frame_id="imu")
        yield int(ns), Imu(header=header, orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                           orientation_covariance=cov,
                           angular_velocity=Vector3(x=row[0], y=row[1], z=row[2]),
                           angular_velocity_covariance=cov,
                           linear_acceleration=Vector3(x=-row[2], y=row[1], z=9.8 + row[0]),
                           linear_acceleration_covariance=cov)


def _stamps():
    return 1_700_000_000_000_000_000 + np.arange(N, dtype=np.int64) * 20_000_000  # 50 Hz


def test_rosbag2_round_trip(tmp_path, data):
    pytest.importorskip("rosbags", reason=_NO_ROS)
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "bag2"
    with Writer(path, version=8) as writer:
        conn = writer.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        for stamp, msg in _imu_messages(ts, data, _stamps()):
            writer.write(conn, stamp, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    rec = nf.load(path, column="gyro")
    np.testing.assert_array_equal(rec.y, data)
    assert rec.units == "rad/s" and rec.columns == ("gyro_x", "gyro_y", "gyro_z")
    assert rec.dt == pytest.approx(0.02, rel=1e-12)
    assert rec.t0 == pytest.approx(1.7e9)
    acc = nf.load(path, column="linear_acceleration.z")
    np.testing.assert_array_equal(acc.y, 9.8 + data[:, 0])
    assert acc.units == "m/s^2"


def test_rosbag1_round_trip(tmp_path, data):
    pytest.importorskip("rosbags", reason=_NO_ROS)
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "imu.bag"
    with Writer(path) as writer:
        conn = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        for stamp, msg in _imu_messages(ts, data, _stamps()):
            writer.write(conn, stamp, ts.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
    rec = nf.load(path)  # all six channels, units from REP 103
    assert rec.columns == ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
    assert rec.column_units == ("rad/s",) * 3 + ("m/s^2",) * 3
    np.testing.assert_array_equal(rec.y[:, :3], data)
    with pytest.raises(ValueError, match="no Imu topic '/other'"):
        nf.load(path, topic="/other")


def test_nonuniform_stamps_reported(tmp_path, data):
    t = np.arange(N) / RATE
    t[100:] += 3 / RATE          # a gap of 4 dt after row 99 (three samples lost)
    t[200] = t[199]              # one duplicated stamp
    frame = pd.DataFrame({"time": t, "x": data[:, 0]})
    path = tmp_path / "gap.csv"
    frame.to_csv(path, index=False, float_format="%.17g")
    with pytest.raises(ValueError) as err:
        nf.load(path, column="x")
    msg = str(err.value)
    assert "1 duplicated stamp (first at rows 199 and 200" in msg
    assert "remove the repeated rows or sort the file by time" in msg
    t[200] = t[199] + 1 / RATE   # without the duplicate: a dropout of 3 samples, filled on request
    frame = pd.DataFrame({"time": t, "x": data[:, 0]})
    frame.to_csv(path, index=False, float_format="%.17g")
    with pytest.raises(ValueError) as err:
        nf.load(path, column="x")
    msg = str(err.value)
    assert "1 dropout (3 missing samples; the longest, 3 samples, after row 99" in msg
    assert "pass gaps='nan'" in msg
    rec = nf.load(path, column="x", gaps="nan")
    assert rec.y.shape == (N + 3,) and rec.gaps == ((100, 3),) and rec.n_missing == 3
    np.testing.assert_array_equal(rec.y[~rec.missing], data[:, 0])
    assert rec.dt == pytest.approx(1 / RATE, rel=1e-12)
    t[200] = t[199]
    frame = pd.DataFrame({"time": t, "x": data[:, 0]})
    frame.to_csv(path, index=False, float_format="%.17g")
    with pytest.warns(NonUniformSamplingWarning, match="median dt = 0.02"):
        rec = nf.load(path, column="x", nonuniform="warn")
    assert rec.dt == pytest.approx(0.02) and rec.y.shape == (N,)  # nothing dropped or averaged
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert nf.load(path, column="x", rate=RATE).dt == 1 / RATE  # explicit rate ignores stamps


def test_time_units_from_name(tmp_path, data):
    path = tmp_path / "ns.csv"
    pd.DataFrame({"t_ns": np.arange(N) * 20_000_000, "x": data[:, 0]}).to_csv(path, index=False)
    assert nf.load(path).dt == pytest.approx(0.02, rel=1e-12)
    path = tmp_path / "custom.csv"
    pd.DataFrame({"clock": np.arange(N) * 20.0, "x": data[:, 0]}).to_csv(path, index=False)
    assert nf.load(path, column="x", time_column="clock", time_units="ms").dt == pytest.approx(0.02)


def test_bad_input(tmp_path, data):
    path = tmp_path / "a.csv"
    pd.DataFrame({"x": data[:, 0], "y": data[:, 1]}).to_csv(path, index=False)
    with pytest.raises(FileNotFoundError, match="no such file"):
        nf.load(tmp_path / "missing.csv", rate=1)
    with pytest.raises(ValueError, match=r"no column 'z'; columns: \['x', 'y'\]"):
        nf.load(path, column="z", rate=1)
    with pytest.raises(ValueError, match="no sampling interval: pass rate=HZ"):
        nf.load(path)
    with pytest.raises(ValueError, match="give only one of rate, dt"):
        nf.load(path, rate=1, dt=1)
    with pytest.raises(ValueError, match="rate=-1 must be a positive number"):
        nf.load(path, rate=-1)
    with pytest.raises(ValueError, match="not a rate unit"):
        nf.load(path, rate=1, units="deg")
    with pytest.raises(ValueError, match="unknown unit"):
        nf.load(path, rate=1, units="furlong/s")
    bad = data[:, 0].copy()
    bad[7] = np.nan
    pd.DataFrame({"x": bad}).to_csv(tmp_path / "nan.csv", index=False)
    with pytest.raises(ValueError, match=r"1 NaN/missing samples \(first in column 'x' at row 7\); pass gaps='nan'"):
        nf.load(tmp_path / "nan.csv", rate=1)
    rec = nf.load(tmp_path / "nan.csv", rate=1, gaps="nan")
    assert rec.gaps == ((7, 1),) and rec.n_missing == 1 and np.isnan(rec.y[7])
    with pytest.raises(ValueError, match="gaps='maybe': use 'error'"):
        nf.load(tmp_path / "nan.csv", rate=1, gaps="maybe")
    with pytest.raises(ValueError, match="column 'x' holds the time stamps, not data"):
        nf.load(tmp_path / "nan.csv", column="x", time_column="x")


def test_units_strings_accepted(tmp_path, data):
    np.save(tmp_path / "a.npy", data[:, 0])
    for u in ("deg/s", "rad/s", "deg/h", "m/s^2", "g", "mg"):
        assert nf.load(tmp_path / "a.npy", rate=1, units=u).units == u


# ----------------------------------------------------------------------------------------------
# the corpus of malformed files: each gets its one-line message (or is read correctly)

BAD = __import__("pathlib").Path(__file__).parent / "data" / "bad"


@pytest.mark.parametrize("name, kwargs, message", [
    ("empty.csv", {}, "the file is empty: no data rows"),
    ("header_only.csv", {}, r"a header \(\['t_s', 'gyro_x_dps', 'gyro_y_dps'\]\) but no data rows"),
    ("text_cell.csv", {}, "column 'gyro_y_dps' has 1 non-numeric cell\\(s\\), first 'ERR' at data row 17; "
                          "fix the file, or pass gaps='nan'"),
    ("text_cell_one_column.csv", {"rate": 100}, "column 'gyro_x_dps' has 1 non-numeric cell\\(s\\), first "
                                                "'ERR' at data row 5"),
    ("decimal_commas_comma.csv", {}, "line 2 has 3 fields but the header has 2: decimal commas in a "
                                     "comma-separated file"),
    ("ragged.csv", {}, "line 11 has 3 fields but the header has 2$"),
    ("binary.csv", {}, "a binary file \\(control bytes in its first 520 bytes\\), not a text table"),
    ("fake.csv.gz", {}, "named .gz but not gzip-compressed \\(it starts with b't_s,gyro'\\); if it is plain "
                        "text, rename it without .gz"),
    ("duplicate_stamps.csv", {}, "1 duplicated stamp \\(first at rows 29 and 30: t = 0.29 s\\).*remove the "
                                 "repeated rows or sort the file by time"),
    ("backward_stamps.csv", {}, "1 backward step \\(first from row 30 to 31: t = 0.31 -> 0.3 s\\)"),
    ("backward_stamps.csv", {"gaps": "nan"}, "1 backward step"),
    ("reversed_stamps.csv", {}, "does not increase .* or is the file in reverse order"),
    ("dropouts.csv", {}, "2 dropouts \\(4 missing samples; the longest, 3 samples, after row 19 at "
                         "t = 0.19 s\\).*pass gaps='nan' to fill the dropouts with NaN \\(command line: "
                         "--gaps nan\\)"),
    ("ms_epoch.csv", {}, "time column 'timestamp' reaches 1.7e\\+12 s \\(5.39e\\+04 years\\): they look like "
                         "Unix time in ms; pass time_units='ms' \\(command line: --time-units ms\\)"),
    ("only_text.csv", {}, "no numeric columns \\(columns: \\['label', 'status'\\]; 'label' holds text such "
                          "as 'a'; 'status' holds text such as 'OK'\\)"),
    ("columns_200.csv", {"rate": 100, "column": "nope"},
     r"no column 'nope'; columns: \['c0', .*'c7', \.\.\. \(200 columns\)\]$"),
])
def test_bad_corpus_one_line_message(name, kwargs, message):
    with pytest.raises(ValueError) as err:
        nf.load(BAD / name, **kwargs)
    text = str(err.value)
    assert "\n" not in text and len(text) < 600, text
    assert text.startswith(str(BAD / name)) or "time column" in text, text
    import re
    assert re.search(message, text), text


def test_bad_corpus_read_correctly():
    # decimal commas in a ';'-separated table (a European spreadsheet export) are read as numbers
    rec = nf.load(BAD / "decimal_commas_semicolon.csv")
    dots = nf.load(BAD / "ms_relative.csv", time_units="ms")
    assert rec.columns == ("gyro_x_dps",) and rec.dt == pytest.approx(0.01)
    np.testing.assert_allclose(rec.y, dots.y, rtol=0, atol=0)
    assert dots.dt == pytest.approx(0.01)
    # 200 columns: read, not refused; the repr stays one short line
    rec = nf.load(BAD / "columns_200.csv", rate=100)
    assert rec.y.shape == (12, 200) and len(repr(rec)) < 400
    # one text cell with gaps='nan': NaN there, reported as a gap
    rec = nf.load(BAD / "text_cell.csv", gaps="nan")
    assert rec.y.shape == (60, 3) and rec.gaps == ((17, 1),) and np.isnan(rec.y[17, 1])
    assert np.isfinite(rec.y[17, [0, 2]]).all()
    rec = nf.load(BAD / "dropouts.csv", gaps="nan")
    assert rec.y.shape == (60,) and rec.gaps == ((20, 3), (40, 1)) and rec.n_missing == 4
    assert rec.dt == pytest.approx(0.01, rel=1e-9)


def test_millisecond_stamps_warned():
    with pytest.warns(nf.io.TimeUnitWarning, match="dt = 10 s .* if they are milliseconds \\(100 Hz\\), "
                                                   "pass time_units='ms'"):
        rec = nf.load(BAD / "ms_relative.csv")
    assert rec.dt == 10.0  # the warning does not change what was read
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert nf.load(BAD / "ms_relative.csv", time_units="s").dt == 10.0
        assert nf.load(BAD / "ms_epoch.csv", time_units="ms").dt == pytest.approx(0.01)


def test_gzip_detected_by_content(tmp_path):
    # a gzip file whose name lacks .gz is still read; a damaged gzip gets a message
    text = (BAD / "dropouts.csv").read_bytes()
    (tmp_path / "a.csv").write_bytes(gzip.compress(text))
    assert nf.load(tmp_path / "a.csv", gaps="nan").n_missing == 4
    (tmp_path / "cut.csv.gz").write_bytes(gzip.compress(text)[:40])
    with pytest.raises(ValueError, match="damaged gzip"):
        nf.load(tmp_path / "cut.csv.gz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="not a readable .npz file"):
        nf.load(tmp_path / "bad.npz", rate=1)
    (tmp_path / "bad.npy").write_bytes(b"not an npy at all")
    with pytest.raises(ValueError, match="not a readable .npy file"):
        nf.load(tmp_path / "bad.npy", rate=1)
