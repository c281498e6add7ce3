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

import dataclasses
import gzip
import math
import re
import warnings
from pathlib import Path

import numpy as np

from noisefit import units as _units

__all__ = ["Recording", "load", "NonUniformSamplingWarning"]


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
    """

    y: np.ndarray
    dt: float
    units: str | None
    columns: tuple[str, ...]
    column_units: tuple[str | None, ...]
    source: str = ""
    t0: float | None = None

    def __iter__(self):
        yield self.y
        yield self.dt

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
                raise ValueError(f"no column {key!r} in this recording; columns: {list(self.columns)}")
            i = self.columns.index(key)
        else:
            i = int(key)
            if not -len(self.columns) <= i < len(self.columns):
                raise ValueError(f"channel {key} out of range: this recording has {len(self.columns)}")
        y = self.y if self.y.ndim == 1 else self.y[:, i]
        u = self.column_units[i]
        return Recording(y, self.dt, u, (self.columns[i],), (u,), self.source, self.t0)

    def __repr__(self) -> str:
        return (f"Recording(n={self.n_samples}, dt={self.dt:g} s, columns={list(self.columns)}, "
                f"units={list(self.column_units)}, source={self.source!r})")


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


_TIME_NAME = re.compile(r"^(?:t|time|timestamp|stamp|%time)(?:[ _]?(?:\[(s|ms|us|ns)\]|\((s|ms|us|ns)\)|"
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


def _open_text(path: Path):
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_text(path: Path) -> _Table:
    import pandas as pd

    with _open_text(path) as fh:
        first = ""
        for line in fh:
            if line.strip() and not line.lstrip().startswith("#"):
                first = line.rstrip("\r\n")
                break
    if not first:
        raise ValueError(f"{path}: the file has no data rows")
    if "\t" in first:
        sep = "\t"
    elif "," in first:
        sep = ","
    elif ";" in first:
        sep = ";"
    else:
        sep = r"\s+"
    fields = first.strip().split() if sep == r"\s+" else first.split(sep)
    has_header = not all(_is_number(f.strip()) for f in fields if f.strip())
    frame = pd.read_csv(path, sep=sep, header=0 if has_header else None, comment="#",
                        skipinitialspace=True, compression="infer", engine="c")
    return _from_frame(frame, str(path))


def _from_frame(frame, source: str) -> _Table:
    columns = [str(c).strip() for c in frame.columns]
    data = {}
    for name, col in zip(columns, frame.columns):
        values = frame[col].to_numpy()
        if values.dtype.kind not in "biuf":
            try:
                values = values.astype(np.float64)
            except (TypeError, ValueError):
                continue  # a text column (labels): not selectable as data
        data[name] = values
    if not data:
        raise ValueError(f"{source}: no numeric columns (columns: {columns})")
    kept = [c for c in columns if c in data]
    return _Table(kept, data, {c: _unit_from_name(c) for c in kept},
                  time_scale={c: s for c in kept if (s := _time_scale_of(c)) is not None})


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
    if last == ".npy":
        return _read_npy(path)
    if last == ".npz":
        return _read_npz(path)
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
                             f"columns: {table.columns}")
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
        raise ValueError(f"{path}: no column {key!r}; columns: {table.columns}"
                         + (f", groups: {sorted(table.groups)}" if table.groups else ""))
    raise TypeError(f"{what} must be a column name, an index or a list of them, not {type(key).__name__}")


def _dt_from_stamps(t: np.ndarray, name: str, tolerance: float, nonuniform: str) -> float:
    """Median interval of time stamps `t` (s); reports duplicates and gaps (see module docs)."""
    if t.size < 2:
        raise ValueError(f"time column {name!r} has {t.size} stamp(s): need at least 2 to find dt")
    if not np.all(np.isfinite(t)):
        bad = np.flatnonzero(~np.isfinite(t))
        raise ValueError(f"time column {name!r} has {bad.size} NaN/inf stamps (first at row {bad[0]})")
    d = np.diff(t)
    dt = float(np.median(d))
    if not dt > 0:
        raise ValueError(f"time column {name!r} does not increase (median interval {dt:g} s); "
                         "is it the right column?")
    dup = d <= 0
    off = ~dup & (np.abs(d - dt) > tolerance * dt)
    if dup.any() or off.any():
        worst = int(np.argmax(d))
        parts = []
        if dup.any():
            parts.append(f"{int(dup.sum())} duplicated or backward stamps (first after row "
                         f"{int(np.flatnonzero(dup)[0])})")
        if off.any():
            parts.append(f"{int(off.sum())} of {d.size} intervals deviate from the median dt = {dt:.6g} s "
                         f"by more than {tolerance:.0%}")
        msg = (f"time column {name!r} is not uniform: {'; '.join(parts)}; worst gap {d[worst]:.6g} s "
               f"(= {d[worst] / dt:.3g} dt) between rows {worst} and {worst + 1} at t = {t[worst]:.6g} s")
        if nonuniform == "raise":
            raise ValueError(msg + ". noisefit assumes uniform sampling and does not resample: split the "
                             "record at the gaps, or pass rate=HZ (or dt=S) to ignore the stamps, or "
                             "nonuniform='warn' to go on with the median dt")
        warnings.warn(msg + f"; going on with the median dt = {dt:.6g} s (nonuniform='warn')",
                      NonUniformSamplingWarning, stacklevel=3)
        return dt
    # uniform: the mean interval is the better estimate (rounded stamps make the median noisy)
    return float((t[-1] - t[0]) / (t.size - 1))


def _as_list(value) -> list:
    if value is None:
        return []
    if isinstance(value, (str, int, np.integer)):
        return [value]
    return list(value)


def load(path, *, column=None, rate: float | None = None, dt: float | None = None,
         time_column=None, units=None, topic: str | None = None, tolerance: float = 0.25,
         nonuniform: str = "raise", time_units: str | None = None) -> Recording:
    """Read a static recording and return a :class:`Recording` (it unpacks as ``y, dt``).

    Args:
        path: a ``.csv``/``.tsv``/``.txt`` table (comma, tab, semicolon or whitespace
            separated, header row optional, ``#`` comments; ``.gz`` allowed), ``.npy``
            (shape (n,) or (n, c), or a structured array), ``.npz`` (1-D arrays are columns; a
            2-D array ``y`` gives columns ``y_0, y_1, ...`` and the group ``y``; scalars
            ``dt``/``rate`` and ``units`` are read as metadata), ``.parquet``, or a ROS bag
            (ROS 1 ``.bag``, ROS 2 folder or its ``.db3``/``.mcap``) with ``sensor_msgs/Imu``:
            columns ``t`` (header stamps, s), ``gyro_x..z`` (rad/s), ``accel_x..z`` (m/s^2), groups
            ``gyro``/``angular_velocity`` and ``accel``/``linear_acceleration``.
        column: a column name, a 0-based index into the file's columns, a group name, or a list of
            those (-> ``y`` of shape (n, c)). None: every numeric column except the time column
            (a single one gives shape (n,)).
        rate: sampling rate in Hz. dt: sampling interval in s. Give at most one of rate, dt,
            time_column. With none of them, a time column found by name (``t``, ``time``,
            ``timestamp``, ``t_s``, ``t_ns``, ``time [ms]``, ``%time`` (ns), ...) or a ``dt``
            stored in an ``.npz`` is used; an explicit rate/dt ignores the stamps.
        time_column: name or index of the time stamps; their unit is taken from the name's suffix
            (s, ms, us, ns; default s) unless `time_units` is given.
        units: rate unit of the data (one string for every column, or one per column), e.g.
            ``"deg/s"``, ``"rad/s"``, ``"deg/h"``, ``"m/s^2"``, ``"g"``, ``"mg"``. None: from the
            file where it says (see module docs), else unknown.
        topic: the Imu topic of a bag holding several.
        tolerance: relative deviation of an interval from the median dt counted as non-uniform.
        nonuniform: ``"raise"`` (default) or ``"warn"`` for non-uniform or duplicated stamps.

    Raises:
        FileNotFoundError: `path` does not exist.
        ValueError: unknown column, no way to find dt, non-uniform stamps, NaN/inf samples,
            units that are not rate units, too few samples.
    """
    path = Path(path).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    if nonuniform not in ("raise", "warn"):
        raise ValueError(f"nonuniform={nonuniform!r}: use 'raise' or 'warn'")
    if not (isinstance(tolerance, (int, float)) and 0 < tolerance < 1):
        raise ValueError(f"tolerance={tolerance!r} must be a fraction of dt in (0, 1), e.g. 0.25")
    given = [name for name, v in (("rate", rate), ("dt", dt), ("time_column", time_column)) if v is not None]
    if len(given) > 1:
        raise ValueError(f"give only one of rate, dt and time_column (got {', '.join(given)})")
    for name, v in (("rate", rate), ("dt", dt)):
        if v is not None and not (isinstance(v, (int, float, np.number)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name}={v!r} must be a positive number ({'Hz' if name == 'rate' else 's'})")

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
            raise ValueError(f"{path}: no data columns besides the time column {sorted(time_like)}")
    if len(set(names)) != len(names):
        raise ValueError(f"column={column!r} names a column twice: {names}")
    single = len(names) == 1 and (column is None or isinstance(column, (str, int, np.integer)))

    # sampling interval
    if rate is not None:
        step = 1.0 / float(rate)
        t0 = None
    elif dt is not None:
        step, t0 = float(dt), None
    elif tcol is not None:
        scale = table.time_scale.get(tcol, 1.0)
        if time_units is not None:
            scale = _units.convert(1.0, time_units, "s")
        t = np.asarray(table.data[tcol], dtype=np.float64) * scale
        step = _dt_from_stamps(t, tcol, tolerance, nonuniform)
        t0 = table.t0 if table.t0 is not None else float(t[0])
    elif table.dt is not None:
        step, t0 = table.dt, None
    else:
        raise ValueError(f"{path}: no sampling interval: pass rate=HZ (command line: --rate) or dt=SECONDS, "
                         f"or time_column=NAME if a column holds time stamps (columns: {table.columns})")

    # units
    if units is None:
        col_units = [table.units.get(c) for c in names]
    elif isinstance(units, str):
        col_units = [units] * len(names)
    else:
        col_units = list(units)
        if len(col_units) != len(names):
            raise ValueError(f"units has {len(col_units)} entries for {len(names)} columns {names}")
    for c, u in zip(names, col_units):
        if u is not None:
            try:
                _units.rate_kind(u)
            except ValueError as err:
                raise ValueError(f"units for column {c!r}: {err}") from None

    y = np.column_stack([np.asarray(table.data[c], dtype=np.float64) for c in names])
    bad = ~np.isfinite(y)
    if bad.any():
        rows, cols = np.nonzero(bad)
        raise ValueError(f"{path}: {int(bad.sum())} NaN/inf samples (first in column {names[cols[0]]!r} at "
                         f"row {rows[0]}); remove or split the record there: noisefit does not interpolate")
    if y.shape[0] < 3:
        raise ValueError(f"{path}: only {y.shape[0]} samples; an Allan variance needs many more")
    if single:
        y = y[:, 0]
    common = col_units[0] if len(set(col_units)) == 1 else None
    return Recording(y, step, common, tuple(names), tuple(col_units), str(path), t0)
