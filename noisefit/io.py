"""Loading static sensor recordings from files.

:func:`load` reads CSV/TSV/whitespace text (optionally gzip-compressed), NumPy ``.npy`` and
``.npz``, Parquet (needs ``pyarrow``: ``pip install noisefit[parquet]``) and ROS 1 / ROS 2
bags of ``sensor_msgs/Imu`` (needs ``rosbags``: ``pip install noisefit[ros]``), and returns a
:class:`Recording`. A Recording unpacks as ``y, dt = load(...)`` (design.md's contract); its
other attributes carry the units, the column names and the first time stamp.

Sampling: the analysis assumes uniform sampling (the data convention of design.md: ``y[k]`` is
the mean rate over ``[k dt, (k+1) dt]``). The interval comes from ``rate`` (Hz), ``dt`` (s) or a
time column. Time stamps are checked: duplicated or backward stamps and intervals that deviate
from the median interval by more than ``tolerance`` are counted and reported (how many, the
worst gap and where) as a ``ValueError``, or as a :class:`NonUniformSamplingWarning` with
``nonuniform="warn"``. Samples are never averaged, dropped or resampled.

Units: the rate units of each column come from ``units`` (a string for all columns, or one per
column), else from the file: a bracketed unit in the column name (``"gyro_x [deg/s]"``), a
conventional suffix (``_dps`` deg/s, ``_rads`` or ``_rad_s`` rad/s, ``_dph`` deg/h, ``_g`` g,
``_mg`` mg, ``_mps2`` m/s^2), a ``units`` entry in an ``.npz``, or REP 103 for ROS ``Imu``
messages (rad/s and m/s^2). Nothing is converted: ``units`` declares what the numbers are.
"""

from __future__ import annotations

import csv
import dataclasses
import gzip
import math
import pickle
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np

from noisefit import units as _units
from noisefit.validation import check_dt, check_units

__all__ = ["Recording", "load", "NonUniformSamplingWarning", "TimeUnitWarning", "read_curve",
           "read_stable32", "StabilityTable", "STABLE32_SIGMA_TYPES"]


class NonUniformSamplingWarning(UserWarning):
    """Time stamps are not uniform but the caller asked to go on (``nonuniform="warn"``)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Recording:
    """Samples read by :func:`load`.

    Iterating a Recording yields ``(y, dt)``, so ``y, dt = noisefit.load(path, ...)`` works as
    the design contract says; the other fields are metadata.

    Attributes:
        y: samples, float64, shape ``(n,)`` for one column or ``(n, c)`` for several, in the
            rate units of `column_units`.
        dt: sampling interval in seconds.
        units: the rate unit shared by all columns (e.g. ``"deg/s"``), or None when unknown
            or when the columns differ (see `column_units`).
        columns: column names, one per channel.
        column_units: rate unit of each column (None where unknown).
        source: the path that was read.
        t0: first time stamp in seconds (None when dt came from `rate`/`dt`).
        data_type: ``"rate"`` (sensor rate data), ``"phase"`` (a clock's time error, ``y`` in
            s) or ``"freq"`` (fractional frequency, ``y`` dimensionless): pass it on to
            ``allan_variance(y, dt, data_type=rec.data_type)``.

    Properties ``missing`` (row mask), ``n_missing`` and ``gaps`` (``(start, length)`` runs)
    describe the NaN samples that ``load(..., gaps="nan")`` keeps.
    """

    y: np.ndarray
    dt: float
    units: str | None
    columns: tuple[str, ...]
    column_units: tuple[str | None, ...]
    source: str = ""
    t0: float | None = None
    data_type: str = "rate"

    def __iter__(self):
        yield self.y
        yield self.dt

    @property
    def missing(self) -> np.ndarray:
        """Boolean mask of the rows (samples) where some channel is NaN (see ``gaps="nan"``)."""
        nan = np.isnan(self.y)
        return nan if nan.ndim == 1 else nan.any(axis=1)

    @property
    def n_missing(self) -> int:
        """How many samples (rows) are missing: NaN in some channel."""
        return int(self.missing.sum())

    @property
    def gaps(self) -> tuple[tuple[int, int], ...]:
        """Runs of missing samples as ``(start index, length)``, in order; () when none."""
        return _runs(self.missing)

    @property
    def rate(self) -> float:
        """Sampling rate in Hz (1/dt)."""
        return 1.0 / self.dt

    @property
    def n_samples(self) -> int:
        return int(self.y.shape[0])

    @property
    def duration(self) -> float:
        """Record length ``n dt`` in seconds."""
        return self.n_samples * self.dt

    def channel(self, key: int | str) -> Recording:
        """One column as a 1-D Recording (`key`: position in `columns` or a column name)."""
        if isinstance(key, str):
            if key not in self.columns:
                raise ValueError(f"no column {key!r} in this recording; columns: {_names(self.columns)}")
            i = self.columns.index(key)
        else:
            i = int(key)
            if not -len(self.columns) <= i < len(self.columns):
                raise ValueError(f"channel {key} out of range: this recording has {len(self.columns)}")
        y = self.y if self.y.ndim == 1 else self.y[:, i]
        u = self.column_units[i]
        return Recording(y, self.dt, u, (self.columns[i],), (u,), self.source, self.t0,
                         self.data_type)

    def __repr__(self) -> str:
        gaps = f", missing={self.n_missing} in {len(self.gaps)} gaps" if self.n_missing else ""
        return (f"Recording(n={self.n_samples}, dt={self.dt:g} s, columns={_names(self.columns)}, "
                f"units={_names(self.column_units)}{gaps}, source={self.source!r})")


# ----------------------------------------------------------------------------------------------
# A table read from any format: ordered columns, arrays, units, named groups of columns.

@dataclasses.dataclass
class _Table:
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
_TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_UNIT_SUFFIX = {
    "dps": "deg/s", "degs": "deg/s", "deg_s": "deg/s", "rads": "rad/s", "rad_s": "rad/s", "rps": "rad/s",
    "dph": "deg/h", "degh": "deg/h", "deg_h": "deg/h", "g": "g", "mg": "mg", "ug": "ug",
    "mps2": "m/s^2", "ms2": "m/s^2", "m_s2": "m/s^2",
}
_BRACKET = re.compile(r"[\[(]([^\[\]()]*(?:\([^()]*\))?[^\[\]()]*)[\])]\s*$")


def _time_scale_of(name: str) -> float | None:
    """Seconds per unit for a column named like a time column, else None."""
    mt = _TIME_NAME.match(name.strip())
    if mt is None:
        return None
    suffix = next((g for g in mt.groups() if g), None)
    if name.strip().lower() == "%time":  # rostopic echo -p: nanoseconds
        return 1e-9
    return _TIME_SCALE[suffix.lower()] if suffix else 1.0


def _unit_from_name(name: str) -> str | None:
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


def _names(columns, limit: int = 8) -> str:
    """A column list for a message: all of them when few, else the first ones and a count."""
    columns = list(columns)
    if len(columns) <= limit:
        return str(columns)
    return f"[{', '.join(map(repr, columns[:limit]))}, ... ({len(columns)} columns)]"


_GZIP_MAGIC = b"\x1f\x8b"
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
    is_gz = raw[:2] == _GZIP_MAGIC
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


def _read_text(path: Path) -> _Table:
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
        raise ValueError(f"{path}: a header ({_names(fields)}) but no data rows")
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
        raise ValueError(f"{path}: a header ({_names(map(str, frame.columns))}) but no data rows")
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


def _from_frame(frame, source: str) -> _Table:
    """Numeric columns of a pandas frame. A column of numbers with a few non-numeric cells
    (``ERR``, ``--``) is kept with NaN there and the cells recorded (`_Table.bad_cells`), so
    that :func:`load` can name them; a column that is mostly text (labels) is left out and
    recorded in `_Table.text`."""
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
        raise ValueError(f"{source}: no numeric columns (columns: {_names(columns)}"
                         + (f"; {detail}" if detail else "") + ")")
    kept = [c for c in columns if c in data]
    return _Table(kept, data, {c: _unit_from_name(c) for c in kept},
                  time_scale={c: s for c in kept if (s := _time_scale_of(c)) is not None},
                  bad_cells=bad_cells, text=text)


def _read_npy(path: Path) -> _Table:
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
    return _Table(columns, data, {c: _unit_from_name(c) for c in columns},
                  time_scale={c: s for c in columns if (s := _time_scale_of(c)) is not None})


def _read_npz(path: Path) -> _Table:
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
    time_scale = {c: s for c in columns if (s := _time_scale_of(c)) is not None}
    data_cols = [c for c in columns if c not in time_scale]
    for c in columns:
        units[c] = _unit_from_name(c)
    if stored_units is not None:
        if len(stored_units) == 1:
            stored_units = stored_units * len(data_cols)
        if len(stored_units) == len(data_cols):
            units.update(dict(zip(data_cols, stored_units)))
    return _Table(columns, data, units, groups, stored_dt, time_scale)


def _read_parquet(path: Path) -> _Table:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise ImportError(f"reading {path.name} needs pyarrow: pip install 'noisefit[parquet]'") from None
    import pandas as pd

    return _from_frame(pd.read_parquet(path), str(path))


_IMU_FIELDS = (("gyro", "angular_velocity", "rad/s"), ("accel", "linear_acceleration", "m/s^2"))


def _read_rosbag(path: Path, topic: str | None) -> _Table:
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
    return _Table(columns, data, units, groups, time_scale={"t": 1.0},
                  t0=float(stamps[0]) * 1e-9 if i else None)


def _is_rosbag(path: Path) -> bool:
    if path.suffix.lower() in (".bag", ".db3", ".mcap"):
        return True
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _read_table(path: Path, topic: str | None) -> _Table:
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


# ----------------------------------------------------------------------------------------------

def _resolve(table: _Table, key, path: Path, what: str) -> list[str]:
    """Column names for one selector: a name, a group name or an index into the columns."""
    if isinstance(key, (bool, np.bool_)):
        raise TypeError(f"{what}={key!r}: give a column name or an index")
    if isinstance(key, (int, np.integer)):
        if not -len(table.columns) <= key < len(table.columns):
            raise ValueError(f"{path}: {what} index {key} out of range; the file has {len(table.columns)} "
                             f"columns: {_names(table.columns)}")
        return [table.columns[key]]
    if isinstance(key, str):
        if key in table.data:
            return [key]
        if key in table.groups:
            return list(table.groups[key])
        if key.strip().lstrip("-").isdigit():
            return _resolve(table, int(key), path, what)
        lower = {c.lower(): c for c in table.columns}
        if key.lower() in lower:
            return [lower[key.lower()]]
        raise ValueError(f"{path}: no column {key!r}; columns: {_names(table.columns)}"
                         + (f", groups: {sorted(table.groups)}" if table.groups else ""))
    raise TypeError(f"{what} must be a column name, an index or a list of them, not {type(key).__name__}")


class TimeUnitWarning(UserWarning):
    """The time stamps' unit looks wrong (e.g. milliseconds read as seconds); see :func:`load`."""


_EPOCH_S = (1e8, 1e10)  # Unix time in seconds between 1973 and 2286


def _check_time_unit(t: np.ndarray, name: str) -> None:
    """Plausibility of stamps `t` already scaled to seconds from the column name's unit (the
    rule is in :func:`load`'s docstring: ``time_units`` is the way to state the unit)."""
    top = float(np.max(np.abs(t)))
    if top > 1e11:  # more than 3,000 years of seconds: not seconds
        guess = [u for u, f in (("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9))
                 if _EPOCH_S[0] <= abs(float(t[0])) * f <= _EPOCH_S[1]]
        what = (f"they look like Unix time in {guess[0]}" if guess else "they cannot be seconds")
        fix = guess[0] if guess else "ms"
        raise ValueError(f"time column {name!r} reaches {top:.4g} s ({top / 3.15576e7:.3g} years): "
                         f"{what}; pass time_units='{fix}' (command line: --time-units {fix})")
    d = np.diff(t[: min(t.size, 10_000)])
    step = float(np.median(d)) if d.size else 0.0
    if step >= 1.0 and np.all(t[: min(t.size, 10_000)] == np.round(t[: min(t.size, 10_000)])):
        warnings.warn(f"time column {name!r} gives dt = {step:g} s ({1 / step:.3g} Hz) from whole-number "
                      f"stamps: if they are milliseconds ({1000 / step:.3g} Hz), pass time_units='ms' "
                      "(command line: --time-units ms); pass time_units='s' to confirm seconds",
                      TimeUnitWarning, stacklevel=3)


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _runs(mask: np.ndarray) -> tuple[tuple[int, int], ...]:
    """(start, length) of each run of True in a 1-D boolean mask."""
    if not mask.any():
        return ()
    edges = np.diff(np.concatenate(([0], mask.view(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return tuple(zip(starts.tolist(), (ends - starts).tolist()))


def _stamps(t: np.ndarray, name: str, tolerance: float, nonuniform: str, gaps: str
            ) -> tuple[float, np.ndarray | None]:
    """Sampling interval (s) from time stamps `t` (s), and where each row sits on the uniform
    grid when ``gaps="nan"`` fills dropouts (None: every row in place). Reports duplicated,
    backward and irregular stamps and dropouts (see the module docs)."""
    if t.size < 2:
        raise ValueError(f"time column {name!r} has {t.size} stamp(s): need at least 2 to find dt")
    if not np.all(np.isfinite(t)):
        bad = np.flatnonzero(~np.isfinite(t))
        raise ValueError(f"time column {name!r} has {bad.size} NaN/inf stamps (first at row {bad[0]})")
    d = np.diff(t)
    dt = float(np.median(d))
    if not dt > 0:
        raise ValueError(f"time column {name!r} does not increase (median interval {dt:g} s): is it "
                         "the right column, or is the file in reverse order?")
    dup, back = d == 0, d < 0
    disorder = bool(dup.any() or back.any())
    k = np.maximum(np.rint(d / dt), 1.0)
    on_grid = np.abs(d - k * dt) <= tolerance * dt
    # around a duplicated or swapped stamp the next interval is 2 dt: no dropout is counted then
    drop = ~dup & ~back & on_grid & (k >= 2) & (not disorder)
    off = ~dup & ~back & ~on_grid
    parts = []
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        parts.append(f"{_count(int(dup.sum()), 'duplicated stamp')} (first at rows {i} and {i + 1}: "
                     f"t = {t[i]:.6g} s)")
    if back.any():
        i = int(np.flatnonzero(back)[0])
        parts.append(f"{_count(int(back.sum()), 'backward step')} (first from row {i} to {i + 1}: "
                     f"t = {t[i]:.6g} -> {t[i + 1]:.6g} s)")
    fill = gaps == "nan" and not disorder
    if drop.any() and not fill:
        missing = int((k[drop] - 1).sum())
        i = int(np.flatnonzero(drop)[np.argmax(k[drop])])
        parts.append(f"{_count(int(drop.sum()), 'dropout')} ({_count(missing, 'missing sample')}; the "
                     f"longest, {_count(int(k[i]) - 1, 'sample')}, after row {i} at t = {t[i]:.6g} s)")
    if off.any():
        worst = int(np.flatnonzero(off)[np.argmax(np.abs(d[off] - dt))])
        parts.append(f"{int(off.sum())} of {d.size} intervals off the grid of the median dt = {dt:.6g} s "
                     f"by more than {tolerance:.0%} (worst {d[worst]:.6g} s = {d[worst] / dt:.3g} dt "
                     f"between rows {worst} and {worst + 1} at t = {t[worst]:.6g} s)")
    if parts:
        msg = f"time column {name!r} is not uniform: {'; '.join(parts)}"
        if nonuniform == "raise":
            fixes = ["split the record there", "pass rate=HZ (or dt=S) to ignore the stamps"]
            if disorder:
                fixes.insert(0, "remove the repeated rows or sort the file by time")
            elif drop.any() and not fill:
                fixes.insert(0, "pass gaps='nan' to fill the dropouts with NaN (command line: --gaps nan)")
            fixes.append("or nonuniform='warn' to go on with the median dt")
            raise ValueError(msg + ". noisefit assumes uniform sampling and does not resample: "
                             + ", ".join(fixes))
        warnings.warn(msg + f"; going on with the median dt = {dt:.6g} s (nonuniform='warn')",
                      NonUniformSamplingWarning, stacklevel=3)
        if not (fill and drop.any()):
            return dt, None
    if fill and drop.any():
        index = np.concatenate(([0], np.cumsum(k))).astype(np.int64)
        total, n_missing = int(index[-1]) + 1, int(index[-1]) + 1 - t.size
        if n_missing > t.size:
            raise ValueError(f"time column {name!r}: filling the dropouts would make {total} samples of "
                             f"which {n_missing} missing (more than half): check the stamps, or split "
                             "the record")
        step = dt if off.any() else float((t[-1] - t[0]) / index[-1])
        return step, index
    # uniform: the mean interval is the better estimate (rounded stamps make the median noisy)
    return float((t[-1] - t[0]) / (t.size - 1)), None


def _as_list(value) -> list:
    if value is None:
        return []
    if isinstance(value, (str, int, np.integer)):
        return [value]
    return list(value)


def load(path, *, column=None, rate: float | None = None, dt: float | None = None,
         time_column=None, units=None, topic: str | None = None, tolerance: float = 0.25,
         nonuniform: str = "raise", time_units: str | None = None, gaps: str = "error",
         data_type: str = "rate", nominal_hz: float | None = None) -> Recording:
    """Read a static recording and return a :class:`Recording` (it unpacks as ``y, dt``).

    Args:
        path: a ``.csv``/``.tsv``/``.txt`` table (comma, tab, semicolon or whitespace
            separated, header row optional, ``#`` comments; ``.gz`` allowed; decimal commas
            are read in tables not separated by commas), ``.npy``
            (shape (n,) or (n, c), or a structured array), ``.npz`` (1-D arrays are columns; a
            2-D array ``y`` gives columns ``y_0, y_1, ...`` and the group ``y``; scalars
            ``dt``/``rate`` and ``units`` are read as metadata), ``.parquet``, or a ROS bag
            (ROS 1 ``.bag``, ROS 2 folder or its ``.db3``/``.mcap``) with ``sensor_msgs/Imu``:
            columns ``t`` (header stamps, s), ``gyro_x..z`` (rad/s), ``accel_x..z`` (m/s^2), groups
            ``gyro``/``angular_velocity`` and ``accel``/``linear_acceleration``.
        column: a column name, a 0-based index into the file's columns, a group name, or a list of
            those (-> ``y`` of shape (n, c)). None: every numeric column except the time column
            (a single one gives shape (n,)). The time column is refused as data.
        rate: sampling rate in Hz. dt: sampling interval in s. Give at most one of rate, dt,
            time_column. With none of them, a time column found by name (``t``, ``time``,
            ``timestamp``, ``stamps``, ``t_s``, ``t_ns``, ``time [ms]``, ``%time`` (ns), ...) or a
            ``dt`` stored in an ``.npz`` is used; an explicit rate/dt ignores the stamps.
        time_column: name or index of the time stamps; their unit is taken from the name's suffix
            (s, ms, us, ns; default s) unless `time_units` is given.
        units: rate unit of the data (one string for every column, or one per column), e.g.
            ``"deg/s"``, ``"rad/s"``, ``"deg/h"``, ``"m/s^2"``, ``"g"``, ``"mg"``. None: from the
            file where it says (see module docs), else unknown.
        topic: the Imu topic of a bag holding several.
        tolerance: relative deviation of an interval from the median dt counted as non-uniform.
        nonuniform: ``"raise"`` (default) or ``"warn"`` for non-uniform or duplicated stamps.
        time_units: the unit of the time stamps (``"s"``, ``"ms"``, ``"us"``, ``"ns"``), overriding
            the column name. Without it the stamps are checked for plausibility: stamps beyond
            1e11 s (3,000 years) are refused (Unix time in ms, us or ns read as s; the message
            names the unit that makes them a date between 1973 and 2286); whole-number stamps
            1 s or more apart give a :class:`TimeUnitWarning` (milliseconds read as seconds,
            e.g. 0, 10, 20 for 100 Hz); both are silenced by stating `time_units`.
        gaps: ``"error"`` (default): a missing or non-numeric sample, or a dropout in the time
            stamps, is an error whose message names this option. ``"nan"``: empty and
            non-numeric cells become NaN, and dropouts (intervals within `tolerance` of a whole
            multiple k >= 2 of dt) are filled with k - 1 NaN rows on the uniform grid; the
            Recording's ``gaps`` lists the runs of missing samples as (start index, length) and
            ``n_missing`` counts them. Duplicated or backward stamps are errors either way, and
            so is a record that would be more than half NaN after filling.
        data_type: ``"rate"`` (default: rate units as above), ``"phase"`` (a clock's time
            error; `units` s (default), ms, us, ns, ps, fs; returned in s) or ``"freq"``
            (frequency; `units` "1" fractional (default), ppm, ppb, ppt, or "Hz" with
            `nominal_hz`; returned as fractional frequency ``(f - f0) / f0``). The Recording's
            ``units`` are then "s" or "1" and its ``data_type`` says which. Stable32's data
            files (one column, ``#`` comments, e.g. ``5071A_phase.txt.gz``, ``PHASE.DAT``) read
            this way with ``dt=`` their tau0.
        nominal_hz: the nominal frequency f0 in Hz, for ``data_type="freq", units="Hz"``.

    Raises:
        FileNotFoundError: `path` does not exist.
        ValueError: unknown column, no way to find dt, non-uniform stamps, NaN/inf samples,
            non-numeric cells, units that are not rate units, too few samples, a file that is
            empty, binary, a fake ``.gz`` or not a regular table (every message one line).
        TypeError: a column selector or `units` of the wrong kind.
    """
    path = Path(path).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    if nonuniform not in ("raise", "warn"):
        raise ValueError(f"nonuniform={nonuniform!r}: use 'raise' or 'warn'")
    if gaps not in ("error", "nan"):
        raise ValueError(f"gaps={gaps!r}: use 'error' (default) or 'nan' (fill missing samples with NaN)")
    if not (isinstance(tolerance, (int, float)) and 0 < tolerance < 1):
        raise ValueError(f"tolerance={tolerance!r} must be a fraction of dt in (0, 1), e.g. 0.25")
    given = [name for name, v in (("rate", rate), ("dt", dt), ("time_column", time_column)) if v is not None]
    if len(given) > 1:
        raise ValueError(f"give only one of rate, dt and time_column (got {', '.join(given)})")
    if rate is not None and not _positive(rate):
        raise ValueError(f"rate={rate!r} must be a positive number (Hz)")
    if dt is not None:
        dt = check_dt(dt, "dt")
    if time_units is not None and time_units not in _TIME_SCALE:
        raise ValueError(f"time_units={time_units!r}: use one of {', '.join(_TIME_SCALE)}")

    table = _read_table(path, topic)

    # time stamps
    tcol = None
    if time_column is not None:
        (tcol,) = _resolve(table, time_column, path, "time_column")[:1]
    elif rate is None and dt is None and table.dt is None:
        found = [c for c in table.columns if c in table.time_scale]
        tcol = found[0] if found else None
    time_like = {c for c in table.columns if c in table.time_scale} | ({tcol} if tcol else set())

    # data columns
    selectors = _as_list(column)
    if selectors:
        names: list[str] = []
        for key in selectors:
            names.extend(_resolve(table, key, path, "column"))
    else:
        names = [c for c in table.columns if c not in time_like]
        if not names:
            raise ValueError(f"{path}: no data columns besides the time column {sorted(time_like)}"
                             + "".join(f"; {c!r} holds text such as {v!r}" for c, v in table.text.items()))
    if len(set(names)) != len(names):
        raise ValueError(f"column={column!r} names a column twice: {_names(names)}")
    stamps = [c for c in names if c in time_like]
    if stamps:
        others = [c for c in table.columns if c not in time_like]
        raise ValueError(f"{path}: column {stamps[0]!r} holds the time stamps, not data: choose a data "
                         f"column (columns: {_names(others)})")
    single = len(names) == 1 and (column is None or isinstance(column, (str, int, np.integer)))

    # sampling interval
    index = None
    if rate is not None:
        step = 1.0 / float(rate)
        t0 = None
    elif dt is not None:
        step, t0 = float(dt), None
    elif tcol is not None:
        scale = table.time_scale.get(tcol, 1.0)
        if time_units is not None:
            scale = _TIME_SCALE[time_units]
        t = np.asarray(table.data[tcol], dtype=np.float64) * scale
        if tcol in table.bad_cells:
            count, row, value = table.bad_cells[tcol]
            raise ValueError(f"{path}: time column {tcol!r} has {count} non-numeric stamp(s), first "
                             f"{value!r} at data row {row}")
        if time_units is None and t.size and np.all(np.isfinite(t)):
            try:
                _check_time_unit(t, tcol)
            except ValueError as err:
                raise ValueError(f"{path}: {err}") from None
        try:
            step, index = _stamps(t, tcol, tolerance, nonuniform, gaps)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
        t0 = table.t0 if table.t0 is not None else float(t[0])
    elif table.dt is not None:
        step, t0 = table.dt, None
    else:
        raise ValueError(f"{path}: no sampling interval: pass rate=HZ (command line: --rate) or dt=SECONDS, "
                         f"or time_column=NAME if a column holds time stamps (columns: "
                         f"{_names(table.columns)})")

    # units
    if data_type != "rate":
        return _clock_recording(table, names, path, gaps, index, step, t0, single, data_type,
                                units, nominal_hz)
    if nominal_hz is not None:
        raise ValueError("nominal_hz is for data_type='freq' with units='Hz'")
    if units is None:
        col_units = [table.units.get(c) for c in names]
    elif isinstance(units, str):
        col_units = [units] * len(names)
    elif isinstance(units, (list, tuple)):
        col_units = list(units)
        if len(col_units) != len(names):
            raise ValueError(f"units has {len(col_units)} entries for {len(names)} columns {_names(names)}")
    else:
        raise TypeError(f"units must be a string or a list of strings, not {type(units).__name__}")
    for c, u in zip(names, col_units):
        if u is not None:
            check_units(u, f"units for column {c!r}")
            try:
                _units.rate_kind(u)
            except ValueError as err:
                raise ValueError(f"units for column {c!r}: {err}") from None

    y = _samples(table, names, path, gaps)
    if index is not None:
        full = np.full((int(index[-1]) + 1, y.shape[1]), np.nan)
        full[index] = y
        y = full
    if y.shape[0] < 3:
        raise ValueError(f"{path}: only {y.shape[0]} samples; an Allan variance needs many more")
    if single:
        y = y[:, 0]
    common = col_units[0] if len(set(col_units)) == 1 else None
    return Recording(y, step, common, tuple(names), tuple(col_units), str(path), t0)


def _clock_recording(table, names, path, gaps, index, step, t0, single, data_type, units,
                     nominal_hz) -> Recording:
    """load() for phase (-> s) and frequency (-> fractional) data."""
    from noisefit.deviations import FREQ_UNITS, PHASE_UNITS, _check_input_kind

    if data_type not in ("phase", "freq"):
        raise ValueError(f"data_type={data_type!r}: use 'rate' (default), 'phase' (time error) or "
                         "'freq' (frequency)")
    if units is not None and not isinstance(units, str):
        raise TypeError(f"units for {data_type} data must be one string such as "
                        f"{list(PHASE_UNITS if data_type == 'phase' else FREQ_UNITS)}, not "
                        f"{type(units).__name__}")
    try:
        _, scale, offset = _check_input_kind(data_type, units, nominal_hz)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    y = _samples(table, names, path, gaps)
    if index is not None:
        full = np.full((int(index[-1]) + 1, y.shape[1]), np.nan)
        full[index] = y
        y = full
    y = (y - offset) / offset if offset is not None else y * scale
    if y.shape[0] < 4:
        raise ValueError(f"{path}: only {y.shape[0]} points; a stability analysis needs many more")
    if single:
        y = y[:, 0]
    unit = "s" if data_type == "phase" else "1"
    return Recording(y, step, unit, tuple(names), (unit,) * len(names), str(path), t0, data_type)


def _positive(v) -> bool:
    return isinstance(v, (int, float, np.number)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _samples(table: _Table, names: list[str], path: Path, gaps: str) -> np.ndarray:
    """The selected columns as an (n, c) float64 array; non-numeric cells and NaN samples are
    errors unless ``gaps="nan"``, infinities always are."""
    for c in names:
        if c in table.bad_cells and gaps == "error":
            count, row, value = table.bad_cells[c]
            raise ValueError(f"{path}: column {c!r} has {count} non-numeric cell(s), first {value!r} at "
                             f"data row {row}; fix the file, or pass gaps='nan' to read them as missing "
                             "(command line: --gaps nan)")
        kind = np.asarray(table.data[c]).dtype.kind
        if kind not in "biuf":
            raise TypeError(f"{path}: column {c!r} has dtype {np.asarray(table.data[c]).dtype}, not real "
                            "numbers")
    y = np.column_stack([np.asarray(table.data[c], dtype=np.float64) for c in names])
    inf = np.isinf(y)
    if inf.any():
        rows, cols = np.nonzero(inf)
        raise ValueError(f"{path}: {int(inf.sum())} infinite samples (first in column {names[cols[0]]!r} "
                         f"at row {rows[0]}); remove or split the record there")
    nan = np.isnan(y)
    if nan.any():
        rows, cols = np.nonzero(nan)
        if gaps == "error":
            raise ValueError(f"{path}: {int(nan.sum())} NaN/missing samples (first in column "
                             f"{names[cols[0]]!r} at row {rows[0]}); pass gaps='nan' to keep them as "
                             "gaps (command line: --gaps nan), or remove or split the record there: "
                             "noisefit does not interpolate")
        empty = [c for j, c in enumerate(names) if nan[:, j].all()]
        if empty:
            raise ValueError(f"{path}: column {empty[0]!r} holds no numbers")
    return y


# ----------------------------------------------------------------------------------------------
# Curves computed elsewhere: Stable32 tables and allan_variance_ros's allan_variance.csv

#: Stable32's "Sigma Type" -> noisefit's name (deviations.KINDS where it has one).
STABLE32_SIGMA_TYPES = {"allan": "adev_nonoverlapping", "overlapping allan": "adev",
                        "modified allan": "mdev", "time": "tdev", "hadamard": "hdev_nonoverlapping",
                        "overlapping hadamard": "hdev", "total": "totdev",
                        "modified total": "mtotdev", "time total": "ttotdev",
                        "hadamard total": "htotdev", "tie rms": "tierms", "theo1": "theo1"}


@dataclasses.dataclass(frozen=True, eq=False)
class StabilityTable:
    """A Stable32 "STATISTICS FOR FILE" table, read by :func:`read_stable32`.

    Attributes:
        kind: noisefit's name of the sigma type (`STABLE32_SIGMA_TYPES`: "adev" for
            Overlapping Allan, "adev_nonoverlapping" for Allan, "mdev", "tdev", "hdev",
            "totdev", ...); sigma_type: Stable32's own words.
        data_type: "phase" or "freq" (Stable32's "Phase/Frequency Data Points").
        n_points: number of data points analysed.
        af, tau, n, alpha: averaging factor, tau (s), number of terms ("#"), noise type (a
            float array, NaN where the table has none, e.g. TIE rms).
        min_sigma, sigma, max_sigma: the deviation and its interval (NaN where Stable32
            printed 0, i.e. did not compute one); fractional frequency, s for the time
            deviations.
        confidence: Stable32's confidence factor (0.683 by default).
        source: the file read.
    """

    kind: str
    sigma_type: str
    data_type: str
    n_points: int
    af: np.ndarray
    tau: np.ndarray
    n: np.ndarray
    alpha: np.ndarray
    min_sigma: np.ndarray
    sigma: np.ndarray
    max_sigma: np.ndarray
    confidence: float
    source: str

    def to_frame(self):
        """The table as a pandas DataFrame (columns AF, tau, N, alpha, min_sigma, sigma,
        max_sigma), like :meth:`noisefit.deviations.Deviation.to_frame`."""
        import pandas as pd

        return pd.DataFrame({"AF": self.af, "tau": self.tau, "N": self.n, "alpha": self.alpha,
                             "min_sigma": self.min_sigma, "sigma": self.sigma,
                             "max_sigma": self.max_sigma})

_S32_POINTS = re.compile(r"#\s*(Phase|Frequency)\s+Data\s+Points\s+(\d+)\s+thru\s+(\d+)", re.I)
_S32_TYPE = re.compile(r"#\s*Sigma\s+Type:\s*(.+?)\s*$", re.I)
_S32_CONF = re.compile(r"#\s*Confidence\s+Factor\s*=\s*([0-9.eE+-]+)", re.I)


def read_stable32(path) -> StabilityTable:
    """Read a Stable32 statistics table (the text Stable32 writes for a sigma-tau run: ``#``
    header with "Phase/Frequency Data Points i thru j", "Sigma Type: ...", "Confidence
    Factor = ..."; rows ``AF Tau # Alpha MinSigma Sigma MaxSigma``)."""
    path = Path(path).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    raw = path.read_bytes()
    text = raw.decode("utf-8", errors="replace") if not raw[:2] == _GZIP_MAGIC else \
        gzip.decompress(raw).decode("utf-8", errors="replace")
    data_type = sigma_type = None
    n_points = None
    conf = 0.683
    rows = []
    for line in text.splitlines():
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            if (mt := _S32_POINTS.match(s)) is not None:
                data_type = "phase" if mt.group(1).lower() == "phase" else "freq"
                n_points = int(mt.group(3)) - int(mt.group(2)) + 1
            elif (mt := _S32_TYPE.match(s)) is not None:
                sigma_type = mt.group(1)
            elif (mt := _S32_CONF.match(s)) is not None:
                conf = float(mt.group(1))
            continue
        parts = s.split()
        if len(parts) == 4:  # TIE rms: AF Tau # Sigma
            parts = [*parts[:3], "nan", "0", parts[3], "0"]
        if len(parts) != 7:
            raise ValueError(f"{path}: a Stable32 table row has 7 columns (AF Tau # Alpha Min Sigma "
                             f"Max) or 4 (TIE rms); found {len(parts)} in {s!r}")
        rows.append([float(p) for p in parts])
    if sigma_type is None or data_type is None or not rows:
        raise ValueError(f"{path}: not a Stable32 statistics table (needs the '# Sigma Type:' and "
                         "'# Phase/Frequency Data Points' header lines and table rows)")
    key = re.sub(r"[^a-z0-9 ]", "", sigma_type.lower().replace("ê", "e")).strip()
    key = "theo1" if key.startswith("th") and key.endswith("o1") else key
    if key not in STABLE32_SIGMA_TYPES:
        raise ValueError(f"{path}: unknown Stable32 sigma type {sigma_type!r}")
    a = np.array(rows)
    lo, hi = a[:, 4].copy(), a[:, 6].copy()
    lo[lo == 0] = np.nan
    hi[hi == 0] = np.nan
    return StabilityTable(kind=STABLE32_SIGMA_TYPES[key], sigma_type=sigma_type, data_type=data_type,
                          n_points=int(n_points), af=a[:, 0].astype(np.int64), tau=a[:, 1],
                          n=a[:, 2].astype(np.int64), alpha=a[:, 3], min_sigma=lo,
                          sigma=a[:, 5], max_sigma=hi, confidence=conf, source=str(path))


_ROS_COLUMNS = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")


def read_curve(path, format: str, *, rate: float | None = None, dt: float | None = None,
               n_samples: int | None = None, column=None, taus=None):
    """An Allan variance curve written by another tool, as a :class:`~noisefit.avar.AllanVariance`.

    Args:
        path: the file.
        format: ``"stable32"``: a Stable32 table of sigma type "Overlapping Allan" or "Allan"
            (:func:`read_stable32`); tau0 is tau / AF, the number of frequency samples is the
            phase points - 1 (or the frequency points), alpha (and the edf from it,
            Greenhall & Riley) is Stable32's; units "1". ``"ros"``: ``allan_variance.csv`` of
            allan_variance_ros (ori-drs; space separated, no header: the period tau = k 0.1 s,
            k = 1..9999, then the non-overlapping ADEV of accel x y z (m/s^2) and gyro x y z
            (deg/s, converted there from the bag's rad/s)). It needs the record: ``rate`` (the
            tool's ``measure_rate`` in Hz) or ``dt``, and ``n_samples`` (the number of samples
            it averaged); the averaging factor is the tool's own ``m = int(k 0.1 rate)``, so
            tau = m dt may differ from the printed period in the last digits, and rows with
            fewer than two averages (NaN) are dropped.
        column: ros only: one of ``accel_x .. gyro_z`` or a 0-based index, or a list (the
            channels must share units: accelerometer or gyro); default: the three gyro axes.
        taus: ros only: None (every row) or a grid name "octave" / "decade" / "dense" of
            :func:`noisefit.allan_variance` (the rows whose m is nearest each grid value,
            distinct), to keep the posterior's covariance small.

    Returns:
        AllanVariance (1-D for one column, (n_tau, c) for several). ``overlapping`` says
        which estimator; :func:`noisefit.avar_posterior` works on both.
    """
    from noisefit.avar import AllanVariance

    if format == "stable32":
        if any(v is not None for v in (rate, dt, n_samples, column, taus)):
            raise ValueError("read_curve(format='stable32') takes everything from the table; drop "
                             "rate/dt/n_samples/column/taus")
        t = read_stable32(path)
        if t.kind not in ("adev", "adev_nonoverlapping"):
            raise ValueError(f"{path}: sigma type {t.sigma_type!r} is not an Allan variance; "
                             "read_stable32(path) reads every Stable32 table")
        step = float(t.tau[0] / t.af[0])
        n = t.n_points - 1 if t.data_type == "phase" else t.n_points
        return AllanVariance.from_curve(t.af * step, t.sigma**2, n, step, alpha=t.alpha.astype(np.int64),
                                        overlapping=t.kind == "adev", units="1")
    if format != "ros":
        raise ValueError(f"format={format!r}: use 'stable32' or 'ros'")
    if (rate is None) == (dt is None):
        raise ValueError("read_curve(format='ros') needs the sampling: rate=HZ (the tool's "
                         "measure_rate) or dt=SECONDS, one of them")
    if rate is not None and not _positive(rate):
        raise ValueError(f"rate={rate!r} must be a positive number (Hz)")
    step = 1.0 / float(rate) if rate is not None else check_dt(dt, "dt")
    if not isinstance(n_samples, (int, np.integer)) or isinstance(n_samples, bool) or n_samples < 3:
        raise ValueError("read_curve(format='ros') needs n_samples, the number of IMU samples the tool "
                         "averaged (rate x sequence_time), an int >= 3: the file does not say")
    path = Path(path).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = np.genfromtxt(path, dtype=float)
    a = np.atleast_2d(a)
    if a.shape[1] < 7:
        raise ValueError(f"{path}: allan_variance.csv has 7 columns (period, accel x y z, gyro x y "
                         f"z); found {a.shape[1]}")
    a = a[:, :7]
    cols = list(_as_list(column)) or ["gyro_x", "gyro_y", "gyro_z"]
    idx = []
    for c in cols:
        if isinstance(c, (int, np.integer)) and not isinstance(c, bool) and 0 <= c < 6:
            idx.append(int(c))
        elif c in _ROS_COLUMNS:
            idx.append(_ROS_COLUMNS.index(c))
        else:
            raise ValueError(f"column={c!r}: use one of {', '.join(_ROS_COLUMNS)} or 0..5")
    kinds = {i >= 3 for i in idx}
    if len(kinds) > 1:
        raise ValueError("read_curve(format='ros'): accelerometer and gyro columns have different "
                         "units; read them separately")
    units = "deg/s" if idx[0] >= 3 else "m/s^2"
    k = np.rint(a[:, 0] / 0.1).astype(np.int64)
    rate_i = int(round(1.0 / step))  # measure_rate is an int in the tool
    m = np.maximum(np.array([int(kk * 0.1 * rate_i) for kk in k], dtype=np.int64), 1)
    adev = a[:, 1:][:, idx]
    ok = np.all(np.isfinite(adev) & (adev > 0), axis=1) & (n_samples // m >= 3)
    m, adev = m[ok], adev[ok]
    m, first = np.unique(m, return_index=True)
    adev = adev[first]
    if m.size == 0:
        raise ValueError(f"{path}: no row with at least two averages for n_samples={n_samples}")
    if taus is not None:
        from noisefit.avar import averaging_factors

        grid = averaging_factors(taus, int(m[-1]) * 3, step, overlapping=False)
        pick = np.unique([int(np.argmin(np.abs(np.log(m / g)))) for g in grid])
        m, adev = m[pick], adev[pick]
    avar = adev**2
    return AllanVariance.from_curve(m * step, avar[:, 0] if len(idx) == 1 else avar, int(n_samples),
                                    step, overlapping=False, units=units)
