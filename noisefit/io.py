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

The steps live in modules of their own: the file readers in :mod:`noisefit.io_tables`, the
time stamps and the uniform grid in :mod:`noisefit.io_timestamps`, the curves of other tools
(:func:`read_curve`, :func:`read_stable32`) in :mod:`noisefit.io_curves`; their public names
are importable from here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from noisefit import units as _units
from noisefit.io_curves import (  # noqa: F401  (public name kept at its old path)
    STABLE32_SIGMA_TYPES,
    StabilityTable,
    read_curve,
    read_stable32,
)
from noisefit.io_tables import TIME_SCALE, Table, as_list, column_list, read_table
from noisefit.io_timestamps import (  # noqa: F401  (the two warnings: public names kept at their old path)
    NonUniformSamplingWarning,
    TimeUnitWarning,
    check_rate,
    check_time_unit,
    fill_grid,
    runs,
    uniform_grid,
)
from noisefit.validation import check_dt, check_units

__all__ = ["Recording", "load", "NonUniformSamplingWarning", "TimeUnitWarning", "read_curve",
           "read_stable32", "StabilityTable", "STABLE32_SIGMA_TYPES"]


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
        return runs(self.missing)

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
                raise ValueError(f"no column {key!r} in this recording; columns: {column_list(self.columns)}")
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
        return (f"Recording(n={self.n_samples}, dt={self.dt:g} s, columns={column_list(self.columns)}, "
                f"units={column_list(self.column_units)}{gaps}, source={self.source!r})")


# ----------------------------------------------------------------------------------------------
# Selecting columns and samples from a Table

def _resolve(table: Table, key, path: Path, what: str) -> list[str]:
    """Column names for one selector: a name, a group name or an index into the columns."""
    if isinstance(key, (bool, np.bool_)):
        raise TypeError(f"{what}={key!r}: give a column name or an index")
    if isinstance(key, (int, np.integer)):
        if not -len(table.columns) <= key < len(table.columns):
            raise ValueError(f"{path}: {what} index {key} out of range; the file has {len(table.columns)} "
                             f"columns: {column_list(table.columns)}")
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
        raise ValueError(f"{path}: no column {key!r}; columns: {column_list(table.columns)}"
                         + (f", groups: {sorted(table.groups)}" if table.groups else ""))
    raise TypeError(f"{what} must be a column name, an index or a list of them, not {type(key).__name__}")


def _samples(table: Table, names: list[str], path: Path, gaps: str) -> np.ndarray:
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
    dt = _check_options(rate, dt, time_column, tolerance, nonuniform, gaps, time_units)
    table = read_table(path, topic)
    tcol = _time_column(table, path, time_column, rate, dt)
    names, single = _data_columns(table, path, column, tcol)
    step, index, t0 = _sampling(table, path, tcol, rate, dt, time_units, tolerance, nonuniform, gaps)
    if data_type != "rate":
        return _clock_recording(table, names, path, gaps, index, step, t0, single, data_type,
                                units, nominal_hz)
    return _rate_recording(table, names, path, gaps, index, step, t0, single, units, nominal_hz)


def _check_options(rate, dt, time_column, tolerance, nonuniform, gaps, time_units) -> float | None:
    """load()'s options checked before the file is read; returns `dt` checked (or None)."""
    if nonuniform not in ("raise", "warn"):
        raise ValueError(f"nonuniform={nonuniform!r}: use 'raise' or 'warn'")
    if gaps not in ("error", "nan"):
        raise ValueError(f"gaps={gaps!r}: use 'error' (default) or 'nan' (fill missing samples with NaN)")
    if not (isinstance(tolerance, (int, float)) and 0 < tolerance < 1):
        raise ValueError(f"tolerance={tolerance!r} must be a fraction of dt in (0, 1), e.g. 0.25")
    given = [name for name, v in (("rate", rate), ("dt", dt), ("time_column", time_column)) if v is not None]
    if len(given) > 1:
        raise ValueError(f"give only one of rate, dt and time_column (got {', '.join(given)})")
    if rate is not None:
        check_rate(rate)
    if dt is not None:
        dt = check_dt(dt, "dt")
    if time_units is not None and time_units not in TIME_SCALE:
        raise ValueError(f"time_units={time_units!r}: use one of {', '.join(TIME_SCALE)}")
    return dt


def _time_column(table: Table, path: Path, time_column, rate, dt) -> str | None:
    """The column of time stamps: `time_column` if given; else, when neither rate, dt nor a dt
    stored with the data gives the interval, the first column named like time stamps."""
    if time_column is not None:
        (tcol,) = _resolve(table, time_column, path, "time_column")[:1]
        return tcol
    if rate is None and dt is None and table.dt is None:
        found = [c for c in table.columns if c in table.time_scale]
        return found[0] if found else None
    return None


def _data_columns(table: Table, path: Path, column, tcol: str | None) -> tuple[list[str], bool]:
    """The data columns `column` selects (None: every column but the time-like ones), and
    whether ``y`` is 1-D (one column, selected by one name or index or by default)."""
    time_like = {c for c in table.columns if c in table.time_scale} | ({tcol} if tcol else set())
    selectors = as_list(column)
    if selectors:
        names = [name for key in selectors for name in _resolve(table, key, path, "column")]
    else:
        names = [c for c in table.columns if c not in time_like]
        if not names:
            raise ValueError(f"{path}: no data columns besides the time column {sorted(time_like)}"
                             + "".join(f"; {c!r} holds text such as {v!r}" for c, v in table.text.items()))
    if len(set(names)) != len(names):
        raise ValueError(f"column={column!r} names a column twice: {column_list(names)}")
    stamps = [c for c in names if c in time_like]
    if stamps:
        others = [c for c in table.columns if c not in time_like]
        raise ValueError(f"{path}: column {stamps[0]!r} holds the time stamps, not data: choose a data "
                         f"column (columns: {column_list(others)})")
    single = len(names) == 1 and (column is None or isinstance(column, (str, int, np.integer)))
    return names, single


def _sampling(table: Table, path: Path, tcol: str | None, rate, dt, time_units, tolerance, nonuniform,
              gaps) -> tuple[float, np.ndarray | None, float | None]:
    """(dt in s, the rows' places on the uniform grid or None, the first stamp t0 in s or None)
    from `rate`, `dt`, the time column `tcol` (:func:`noisefit.io_timestamps.uniform_grid`) or
    the dt stored with the data, in that order."""
    if rate is not None:
        return 1.0 / float(rate), None, None
    if dt is not None:
        return float(dt), None, None
    if tcol is None:
        if table.dt is not None:
            return table.dt, None, None
        raise ValueError(f"{path}: no sampling interval: pass rate=HZ (command line: --rate) or dt=SECONDS, "
                         f"or time_column=NAME if a column holds time stamps (columns: "
                         f"{column_list(table.columns)})")
    scale = table.time_scale.get(tcol, 1.0)
    if time_units is not None:
        scale = TIME_SCALE[time_units]
    t = np.asarray(table.data[tcol], dtype=np.float64) * scale
    if tcol in table.bad_cells:
        count, row, value = table.bad_cells[tcol]
        raise ValueError(f"{path}: time column {tcol!r} has {count} non-numeric stamp(s), first "
                         f"{value!r} at data row {row}")
    try:  # the warnings point at load()'s caller: stacklevel counts uniform_grid, here, load
        if time_units is None and t.size and np.all(np.isfinite(t)):
            check_time_unit(t, tcol, stacklevel=4)
        step, index = uniform_grid(t, tcol, tolerance, nonuniform, gaps, stacklevel=4)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    t0 = table.t0 if table.t0 is not None else float(t[0])
    return step, index, t0


def _column_units(table: Table, names: list[str], units) -> list[str | None]:
    """The rate unit of each selected column: `units` (one string or one per column), else
    what the file says; each checked to be a rate unit."""
    if units is None:
        col_units = [table.units.get(c) for c in names]
    elif isinstance(units, str):
        col_units = [units] * len(names)
    elif isinstance(units, (list, tuple)):
        col_units = list(units)
        if len(col_units) != len(names):
            raise ValueError(f"units has {len(col_units)} entries for {len(names)} columns "
                             f"{column_list(names)}")
    else:
        raise TypeError(f"units must be a string or a list of strings, not {type(units).__name__}")
    for c, u in zip(names, col_units):
        if u is not None:
            check_units(u, f"units for column {c!r}")
            try:
                _units.rate_kind(u)
            except ValueError as err:
                raise ValueError(f"units for column {c!r}: {err}") from None
    return col_units


def _rate_recording(table, names, path, gaps, index, step, t0, single, units, nominal_hz) -> Recording:
    """load() for sensor rate data: the samples in the rate units of each column."""
    if nominal_hz is not None:
        raise ValueError("nominal_hz is for data_type='freq' with units='Hz'")
    col_units = _column_units(table, names, units)
    y = fill_grid(_samples(table, names, path, gaps), index)
    if y.shape[0] < 3:
        raise ValueError(f"{path}: only {y.shape[0]} samples; an Allan variance needs many more")
    if single:
        y = y[:, 0]
    common = col_units[0] if len(set(col_units)) == 1 else None
    return Recording(y, step, common, tuple(names), tuple(col_units), str(path), t0)


def _clock_recording(table, names, path, gaps, index, step, t0, single, data_type, units,
                     nominal_hz) -> Recording:
    """load() for phase (-> s) and frequency (-> fractional) data."""
    from noisefit.clock_data import FREQ_UNITS, PHASE_UNITS, check_input_kind

    if data_type not in ("phase", "freq"):
        raise ValueError(f"data_type={data_type!r}: use 'rate' (default), 'phase' (time error) or "
                         "'freq' (frequency)")
    if units is not None and not isinstance(units, str):
        raise TypeError(f"units for {data_type} data must be one string such as "
                        f"{list(PHASE_UNITS if data_type == 'phase' else FREQ_UNITS)}, not "
                        f"{type(units).__name__}")
    try:
        _, scale, offset = check_input_kind(data_type, units, nominal_hz)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    y = fill_grid(_samples(table, names, path, gaps), index)
    y = (y - offset) / offset if offset is not None else y * scale
    if y.shape[0] < 4:
        raise ValueError(f"{path}: only {y.shape[0]} points; a stability analysis needs many more")
    if single:
        y = y[:, 0]
    unit = "s" if data_type == "phase" else "1"
    return Recording(y, step, unit, tuple(names), (unit,) * len(names), str(path), t0, data_type)

