"""Reading a file into a :class:`Table`: ordered numeric columns, their units and groups.

The readers behind :func:`noisefit.io.load`: CSV/TSV/semicolon/whitespace text (optionally
gzip-compressed; decimal commas where the separator is not a comma), NumPy ``.npy`` and
``.npz``, Parquet (``pyarrow``) and ROS 1 / ROS 2 bags of ``sensor_msgs/Imu`` (``rosbags``;
REP 103 units: rad/s and m/s^2). Each returns a :class:`Table`; nothing here checks the
sampling (:mod:`noisefit.io_timestamps`) or selects the data columns (:func:`noisefit.io.load`).

Column names carry metadata: a time column by its name (``t``, ``time``, ``timestamp``,
``t_ns``, ``time [ms]``, ``%time`` in ns; :func:`time_scale_of`) and a rate unit in brackets or
as a conventional suffix (``"gyro_x [deg/s]"``, ``gyro_x_dps``; :func:`unit_from_name`).
"""

from __future__ import annotations

import csv
import dataclasses
import gzip
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np

from noisefit import units as _units

__all__ = ["Table", "read_table", "as_list", "column_list", "time_scale_of", "unit_from_name", "TIME_SCALE",
           "GZIP_MAGIC"]


@dataclasses.dataclass
class Table:
    """A table read from any format: ordered columns, arrays, units, named groups of columns.

    Attributes:
        columns: the numeric column names, in file order.
        data: column name -> 1-D array of its values.
        units: column name -> rate unit named in the file (None where it says none).
        groups: group name -> its columns (an ``.npz`` 2-D array, the axes of a ROS Imu field).
        dt: a sampling interval in s stored with the data (``.npz`` ``dt`` or ``rate``), else None.
        time_scale: time-like column -> seconds per unit of its values.
        t0: absolute first stamp in s where the time column holds relative times (ROS bags).
        bad_cells: column -> (count, first row, its text) of non-numeric cells read as NaN.
        text: text columns left out -> an example of their values.
    """

    columns: list[str]
    data: dict[str, np.ndarray]
    units: dict[str, str | None]
    groups: dict[str, list[str]] = dataclasses.field(default_factory=dict)
    dt: float | None = None  # stored with the data (npz)
    time_scale: dict[str, float] = dataclasses.field(default_factory=dict)  # column -> seconds per unit
    t0: float | None = None  # absolute first stamp (s) where the columns hold relative times
    bad_cells: dict[str, tuple[int, int, str]] = dataclasses.field(default_factory=dict)  # count, row, text
    text: dict[str, str] = dataclasses.field(default_factory=dict)  # text columns left out: an example


_TIME_NAME = re.compile(r"^(?:t|time|timestamps?|stamps?|%time)(?:[ _]?(?:\[(s|ms|us|ns)\]|\((s|ms|us|ns)\)|"
                        r"(s|ms|us|ns)))?$", re.IGNORECASE)
#: Seconds per unit of a time stamp: the units ``time_units`` and time column names may state.
TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_UNIT_SUFFIX = {
    "dps": "deg/s", "degs": "deg/s", "deg_s": "deg/s", "rads": "rad/s", "rad_s": "rad/s", "rps": "rad/s",
    "dph": "deg/h", "degh": "deg/h", "deg_h": "deg/h", "g": "g", "mg": "mg", "ug": "ug",
    "mps2": "m/s^2", "ms2": "m/s^2", "m_s2": "m/s^2",
}
_BRACKET = re.compile(r"[\[(]([^\[\]()]*(?:\([^()]*\))?[^\[\]()]*)[\])]\s*$")


def time_scale_of(name: str) -> float | None:
    """Seconds per unit for a column named like a time column, else None."""
    mt = _TIME_NAME.match(name.strip())
    if mt is None:
        return None
    suffix = next((g for g in mt.groups() if g), None)
    if name.strip().lower() == "%time":  # rostopic echo -p: nanoseconds
        return 1e-9
    return TIME_SCALE[suffix.lower()] if suffix else 1.0


def unit_from_name(name: str) -> str | None:
    """A rate unit written in a column name (``"gx [deg/s]"``, ``"gyro_x_dps"``), or None."""
    mt = _BRACKET.search(name)
    if mt:
        text = mt.group(1).strip()
        try:
            _units.rate_kind(text)
            return text
        except ValueError:
            pass
    for suffix, unit in _UNIT_SUFFIX.items():
        if name.lower().endswith("_" + suffix):
            return unit
    return None


def column_list(columns, limit: int = 8) -> str:
    """A column list for a message: all of them when few, else the first ones and a count."""
    columns = list(columns)
    if len(columns) <= limit:
        return str(columns)
    return f"[{', '.join(map(repr, columns[:limit]))}, ... ({len(columns)} columns)]"


def as_list(value) -> list:
    """A column selector as a list: [] for None, [value] for one name or index, else list(value)."""
    if value is None:
        return []
    if isinstance(value, (str, int, np.integer)):
        return [value]
    return list(value)


#: The first two bytes of a gzip stream (RFC 1952).
GZIP_MAGIC = b"\x1f\x8b"
_MAGIC = ((b"\x93NUMPY", "a NumPy .npy array: name it .npy"),
          (b"PK\x03\x04", "a zip archive (an .npz? name it .npz)"),
          (b"PAR1", "a Parquet file: name it .parquet"),
          (b"#ROSBAG", "a ROS 1 bag: name it .bag"),
          (b"SQLite format 3", "an SQLite database (a ROS 2 .db3 bag?)"))
_HEAD_BYTES = 1 << 16


def _head(path: Path) -> tuple[bytes, bool]:
    """The first bytes of a text file's content (decompressed if gzip) and whether it is gzip.

    A ``.gz`` that is not gzip, a corrupt gzip and binary files are refused here, with a
    message, before pandas sees them."""
    with open(path, "rb") as fh:
        raw = fh.read(_HEAD_BYTES)
    is_gz = raw[:2] == GZIP_MAGIC
    if path.suffix.lower() == ".gz" and not is_gz:
        what = "empty" if not raw else f"it starts with {raw[:8]!r}"
        raise ValueError(f"{path}: named .gz but not gzip-compressed ({what}); if it is plain text, "
                         "rename it without .gz")
    if is_gz:
        try:
            with gzip.open(path, "rb") as fh:
                raw = fh.read(_HEAD_BYTES)
        except (OSError, EOFError) as err:  # gzip.BadGzipFile is an OSError
            raise ValueError(f"{path}: a damaged gzip file ({err})") from None
    for magic, what in _MAGIC:
        if raw.startswith(magic):
            raise ValueError(f"{path}: a binary file, {what}; not a text table")
    control = sum(raw.count(bytes([b])) for b in (*range(0, 9), 11, 12, *range(14, 32)))
    if b"\x00" in raw or control > 0.05 * max(len(raw), 1):
        raise ValueError(f"{path}: a binary file (control bytes in its first {len(raw)} bytes), not a "
                         "text table; noisefit reads .csv/.tsv/.txt (optionally .gz), .npy, .npz, "
                         ".parquet and ROS bags")
    return raw, is_gz


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _split(line: str, sep: str) -> list[str]:
    if sep == r"\s+":
        return line.split()
    return next(csv.reader([line], delimiter=sep, skipinitialspace=True), [])


_DECIMAL_COMMA = re.compile(r"^\s*[-+]?(?:\d+,\d*|,\d+)(?:[eE][-+]?\d+)?\s*$")


def _read_text(path: Path) -> Table:
    import pandas as pd

    raw, is_gz = _head(path)
    truncated = len(raw) == _HEAD_BYTES
    lines = raw.decode("utf-8", errors="replace").splitlines()
    if truncated:
        lines = lines[:-1]  # the last line may be cut
    numbered = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        what = "empty" if not raw.strip() else "only blank lines and # comments"
        raise ValueError(f"{path}: the file is {what}: no data rows")
    first = numbered[0][1]
    if "\t" in first:
        sep = "\t"
    elif "," in first:
        sep = ","
    elif ";" in first:
        sep = ";"
    else:
        sep = r"\s+"
    fields = [f.strip() for f in _split(first, sep)]
    has_header = not all(_is_number(f) for f in fields if f)
    if has_header and len(numbered) == 1 and not truncated:
        raise ValueError(f"{path}: a header ({column_list(fields)}) but no data rows")
    # every row must have the header's number of fields (pandas would otherwise turn the extra
    # leading fields into an index, silently): checked on the first rows here, on all by pandas
    width = len(_split(first, sep))
    for j, (lineno, line) in enumerate(numbered[1:200]):
        got = len(_split(line, sep))
        if got != width:
            hint = (": decimal commas in a comma-separated file? Write '.' decimals or use ';' as the "
                    "separator" if sep == "," and got > width and j == 0 and has_header else "")
            raise ValueError(f"{path}: line {lineno} has {got} fields but the "
                             f"{'header' if has_header else 'first row'} has {width}{hint}")
    kw = dict(sep=sep, header=0 if has_header else None, comment="#", skipinitialspace=True,
              compression="gzip" if is_gz else None, engine="c", encoding_errors="replace",
              index_col=False)
    try:
        frame = pd.read_csv(path, **kw)
        if sep != "," and _has_decimal_commas(frame):
            frame = pd.read_csv(path, decimal=",", **kw)
    except pd.errors.EmptyDataError:
        raise ValueError(f"{path}: no data rows") from None
    except pd.errors.ParserError as err:
        raise ValueError(f"{path}: not a regular table: {' '.join(str(err).split())}") from None
    except (OSError, EOFError) as err:  # damaged gzip past the first block
        raise ValueError(f"{path}: cannot read it to the end ({err})") from None
    if frame.shape[0] == 0:
        raise ValueError(f"{path}: a header ({column_list(map(str, frame.columns))}) but no data rows")
    return _from_frame(frame, str(path))


def _has_decimal_commas(frame) -> bool:
    """True if the text columns of `frame` hold numbers written with decimal commas (``0,5``)."""
    for col in frame.columns:
        values = frame[col]
        if values.dtype.kind in "biuf":
            continue
        sample = values.dropna().astype(str).head(50)
        if sample.str.match(_DECIMAL_COMMA.pattern).any():
            return True
    return False


def _from_frame(frame, source: str) -> Table:
    """Numeric columns of a pandas frame. A column of numbers with a few non-numeric cells
    (``ERR``, ``--``) is kept with NaN there and the cells recorded (`Table.bad_cells`), so
    that :func:`load` can name them; a column that is mostly text (labels) is left out and
    recorded in `Table.text`."""
    import pandas as pd

    columns = [str(c).strip() for c in frame.columns]
    data, bad_cells, text = {}, {}, {}
    for name, col in zip(columns, frame.columns):
        series = frame[col]
        values = series.to_numpy()
        if values.dtype.kind not in "biuf":
            num = pd.to_numeric(series, errors="coerce")
            present = series.notna().to_numpy() & (series.astype(str).str.strip() != "").to_numpy()
            ok = num.notna().to_numpy()
            bad = present & ~ok
            if ok.sum() == 0 or ok.sum() < bad.sum():
                if present.any():
                    text[name] = str(series[present].iloc[0])
                continue  # a text column (labels): not selectable as data
            values = num.to_numpy(dtype=np.float64)
            if bad.any():
                rows = np.flatnonzero(bad)
                bad_cells[name] = (int(rows.size), int(rows[0]), str(series.iloc[rows[0]]).strip())
        if name.startswith("Unnamed: ") and values.dtype.kind == "f" and np.isnan(values).all():
            continue  # the empty column after a trailing separator
        data[name] = values
    if not data:
        detail = "; ".join(f"{c!r} holds text such as {v!r}" for c, v in list(text.items())[:3])
        raise ValueError(f"{source}: no numeric columns (columns: {column_list(columns)}"
                         + (f"; {detail}" if detail else "") + ")")
    kept = [c for c in columns if c in data]
    return Table(kept, data, {c: unit_from_name(c) for c in kept},
                  time_scale={c: s for c in kept if (s := time_scale_of(c)) is not None},
                  bad_cells=bad_cells, text=text)


def _read_npy(path: Path) -> Table:
    arr = np.load(path, allow_pickle=False)
    if arr.dtype.names:
        columns = list(arr.dtype.names)
        data = {c: np.asarray(arr[c]) for c in columns}
    elif arr.ndim == 1:
        columns, data = ["0"], {"0": arr}
    elif arr.ndim == 2:
        columns = [str(i) for i in range(arr.shape[1])]
        data = {c: arr[:, i] for i, c in enumerate(columns)}
    else:
        raise ValueError(f"{path}: a {arr.ndim}-D array; expected shape (n,) or (n, channels)")
    return Table(columns, data, {c: unit_from_name(c) for c in columns},
                  time_scale={c: s for c in columns if (s := time_scale_of(c)) is not None})


def _read_npz(path: Path) -> Table:
    columns, data, groups, units = [], {}, {}, {}
    stored_dt = None
    stored_units: list[str] | None = None
    with np.load(path, allow_pickle=False) as z:
        for key in z.files:
            arr = z[key]
            if arr.ndim == 0:
                if key == "dt":
                    stored_dt = float(arr)
                elif key == "rate":
                    stored_dt = 1.0 / float(arr)
                elif key == "units":
                    stored_units = [str(arr)]
                continue
            if key == "units" and arr.dtype.kind == "U":
                stored_units = [str(u) for u in arr.ravel()]
                continue
            if arr.ndim == 1:
                columns.append(key)
                data[key] = arr
            elif arr.ndim == 2:
                names = [f"{key}_{i}" for i in range(arr.shape[1])]
                groups[key] = names
                for i, name in enumerate(names):
                    columns.append(name)
                    data[name] = arr[:, i]
            else:
                raise ValueError(f"{path}: array {key!r} is {arr.ndim}-D; expected (n,) or (n, channels)")
    if not columns:
        raise ValueError(f"{path}: no 1-D or 2-D arrays in this .npz")
    time_scale = {c: s for c in columns if (s := time_scale_of(c)) is not None}
    data_cols = [c for c in columns if c not in time_scale]
    for c in columns:
        units[c] = unit_from_name(c)
    if stored_units is not None:
        if len(stored_units) == 1:
            stored_units = stored_units * len(data_cols)
        if len(stored_units) == len(data_cols):
            units.update(dict(zip(data_cols, stored_units)))
    return Table(columns, data, units, groups, stored_dt, time_scale)


def _read_parquet(path: Path) -> Table:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise ImportError(f"reading {path.name} needs pyarrow: pip install 'noisefit[parquet]'") from None
    import pandas as pd

    return _from_frame(pd.read_parquet(path), str(path))


_IMU_FIELDS = (("gyro", "angular_velocity", "rad/s"), ("accel", "linear_acceleration", "m/s^2"))


def _read_rosbag(path: Path, topic: str | None) -> Table:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ImportError("reading ROS bags needs rosbags: pip install 'noisefit[ros]'") from None
    bag = path
    if path.is_file() and path.suffix.lower() in (".db3", ".mcap"):
        bag = path.parent  # a ROS 2 bag is the folder with metadata.yaml
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        imu = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/Imu"]
        topics = sorted({c.topic for c in imu})
        if not topics:
            found = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
            raise ValueError(f"{path}: no sensor_msgs/Imu topic in this bag (topics: {found})")
        if topic is None:
            if len(topics) > 1:
                raise ValueError(f"{path}: several Imu topics {topics}; pass topic=... to choose one")
            topic = topics[0]
        elif topic not in topics:
            raise ValueError(f"{path}: no Imu topic {topic!r}; Imu topics in this bag: {topics}")
        conns = [c for c in imu if c.topic == topic]
        n = sum(c.msgcount for c in conns)
        stamps = np.empty(n, dtype=np.int64)
        recv = np.empty(n, dtype=np.int64)
        values = np.empty((n, 6))
        i = 0
        for conn, timestamp, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            st = msg.header.stamp
            stamps[i] = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            recv[i] = timestamp
            av, la = msg.angular_velocity, msg.linear_acceleration
            values[i] = (av.x, av.y, av.z, la.x, la.y, la.z)
            i += 1
    stamps, recv, values = stamps[:i], recv[:i], values[:i]
    if i and not np.any(stamps):  # drivers that leave header.stamp empty: use the bag's clock
        stamps = recv
    t = (stamps - (stamps[0] if i else 0)).astype(np.float64) * 1e-9
    columns, data, units, groups = ["t"], {"t": t}, {"t": None}, {}
    for j, (short, field, unit) in enumerate(_IMU_FIELDS):
        names = [f"{short}_{a}" for a in "xyz"]
        groups[short] = groups[field] = names
        for k, name in enumerate(names):
            columns.append(name)
            data[name] = values[:, 3 * j + k]
            units[name] = unit
            groups[f"{field}.{'xyz'[k]}"] = [name]
    return Table(columns, data, units, groups, time_scale={"t": 1.0},
                  t0=float(stamps[0]) * 1e-9 if i else None)


def _is_rosbag(path: Path) -> bool:
    if path.suffix.lower() in (".bag", ".db3", ".mcap"):
        return True
    return path.is_dir() and (path / "metadata.yaml").is_file()


def read_table(path: Path, topic: str | None) -> Table:
    """The numeric columns of the file at `path`, by its suffix (a ROS bag by ``.bag``,
    ``.db3``, ``.mcap`` or a folder with ``metadata.yaml``; `topic` picks its Imu topic).
    Unreadable, binary or unknown files raise a one-line ``ValueError``."""
    suffixes = [s.lower() for s in path.suffixes]
    last = suffixes[-1] if suffixes else ""
    if _is_rosbag(path):
        return _read_rosbag(path, topic)
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a recording (a ROS 2 bag folder has metadata.yaml)")
    try:
        if last == ".npy":
            return _read_npy(path)
        if last == ".npz":
            return _read_npz(path)
    except (zipfile.BadZipFile, EOFError, pickle.UnpicklingError) as err:
        raise ValueError(f"{path}: not a readable {last} file ({err or type(err).__name__})") from None
    except ValueError as err:
        if "pickle" not in str(err) and "magic" not in str(err).lower():
            raise
        raise ValueError(f"{path}: not a readable {last} file (numpy says: {err})") from None
    if last in (".parquet", ".pq"):
        return _read_parquet(path)
    if last in (".csv", ".tsv", ".tab", ".txt", ".dat", ".gz", ""):
        return _read_text(path)
    raise ValueError(f"{path}: unknown file type {last!r}; noisefit reads .csv/.tsv/.txt (optionally .gz), "
                     ".npy, .npz, .parquet and ROS bags (.bag, ROS 2 folders)")
