"""Allan variance curves computed by other tools, read into noisefit's types.

:func:`read_stable32` reads a Stable32 "STATISTICS FOR FILE" table of any sigma type into a
:class:`StabilityTable`; :func:`read_curve` turns an Allan table of Stable32 (overlapping or
not) or the ``allan_variance.csv`` of allan_variance_ros (ori-drs; non-overlapping ADEV over
periods k 0.1 s) into an :class:`~noisefit.avar.AllanVariance` that the AVAR posterior
fits. Stable32's min/max sigma are its chi-square interval with the edf of Greenhall & Riley;
the tool's averaging factor ``m = int(k 0.1 rate)`` is reproduced from its source.
"""

from __future__ import annotations

import dataclasses
import gzip
import re
from pathlib import Path

import numpy as np

from noisefit.io_tables import GZIP_MAGIC, as_list
from noisefit.io_timestamps import check_rate
from noisefit.validation import check_dt

__all__ = ["read_curve", "read_stable32", "StabilityTable", "STABLE32_SIGMA_TYPES"]


def _decoded_text(path: Path) -> str:
    """The text of `path`, gunzipped when it starts with the gzip magic (bad bytes replaced)."""
    raw = path.read_bytes()
    if raw[:2] == GZIP_MAGIC:
        raw = gzip.decompress(raw)
    return raw.decode("utf-8", errors="replace")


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
    text = _decoded_text(path)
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

    Raises:
        FileNotFoundError: `path` does not exist.
        ValueError: a table that is not of this format: for ``"ros"`` a file without rows, a
            row with another number of fields than the first, a field that is not a number
            (``nan`` is one), fewer than 7 columns, or no row with two averages.
    """
    if format == "stable32":
        if any(v is not None for v in (rate, dt, n_samples, column, taus)):
            raise ValueError("read_curve(format='stable32') takes everything from the table; drop "
                             "rate/dt/n_samples/column/taus")
        return _stable32_curve(path)
    if format != "ros":
        raise ValueError(f"format={format!r}: use 'stable32' or 'ros'")
    return _ros_curve(path, rate, dt, n_samples, column, taus)


def _stable32_curve(path):
    """read_curve(format="stable32"): tau0 = tau / AF; N = phase points - 1 (or the frequency
    points); Stable32's alpha; units "1"."""
    from noisefit.avar import AllanVariance

    t = read_stable32(path)
    if t.kind not in ("adev", "adev_nonoverlapping"):
        raise ValueError(f"{path}: sigma type {t.sigma_type!r} is not an Allan variance; "
                         "read_stable32(path) reads every Stable32 table")
    step = float(t.tau[0] / t.af[0])
    n = t.n_points - 1 if t.data_type == "phase" else t.n_points
    return AllanVariance.from_curve(t.af * step, t.sigma**2, n, step, alpha=t.alpha.astype(np.int64),
                                    overlapping=t.kind == "adev", units="1")


_ROS_COLUMNS = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
_ROS_PERIOD = 0.1  # s: the tool's periods are k 0.1 s


def _ros_curve(path, rate, dt, n_samples, column, taus):
    """read_curve(format="ros"): the non-overlapping AVAR at m = int(k 0.1 rate) samples (the
    tool's own averaging factor), rows with fewer than two averages dropped."""
    from noisefit.avar import AllanVariance

    if (rate is None) == (dt is None):
        raise ValueError("read_curve(format='ros') needs the sampling: rate=HZ (the tool's "
                         "measure_rate) or dt=SECONDS, one of them")
    step = 1.0 / check_rate(rate) if rate is not None else check_dt(dt, "dt")
    if not isinstance(n_samples, (int, np.integer)) or isinstance(n_samples, bool) or n_samples < 3:
        raise ValueError("read_curve(format='ros') needs n_samples, the number of IMU samples the tool "
                         "averaged (rate x sequence_time), an int >= 3: the file does not say")
    path = Path(path).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    a = _ros_table(path)
    idx = _ros_channels(column)
    units = "deg/s" if idx[0] >= 3 else "m/s^2"
    m, adev = _ros_rows(a, idx, step, n_samples, path)
    if taus is not None:
        m, adev = _nearest_to_grid(m, adev, taus, step)
    avar = adev**2
    return AllanVariance.from_curve(m * step, avar[:, 0] if len(idx) == 1 else avar, int(n_samples),
                                    step, overlapping=False, units=units)


def _ros_table(path: Path) -> np.ndarray:
    """The numbers of an allan_variance.csv as a (rows, 7) array: whitespace-separated fields,
    ``#`` comments and blank lines skipped, ``nan`` where the tool had fewer than two averages.
    A ragged row, a field that is not a number and a file without rows are ``ValueError``s."""
    rows, width = [], None
    for lineno, line in enumerate(_decoded_text(path).splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        width = len(fields) if width is None else width
        if len(fields) != width:
            raise ValueError(f"{path}: line {lineno} has {len(fields)} columns but the first row "
                             f"has {width}")
        try:
            rows.append([float(f) for f in fields])
        except ValueError:
            raise ValueError(f"{path}: line {lineno} holds a field that is not a number: "
                             f"{line.strip()!r}") from None
    if not rows:
        raise ValueError(f"{path}: no rows (an allan_variance.csv has one row a period: period, "
                         "accel x y z, gyro x y z)")
    if width < 7:
        raise ValueError(f"{path}: allan_variance.csv has 7 columns (period, accel x y z, gyro x y "
                         f"z); found {width}")
    return np.array(rows, dtype=float)[:, :7]


def _ros_channels(column) -> list[int]:
    """Indices into the ADEV columns (accel x y z = 0..2, gyro x y z = 3..5) of `column`."""
    cols = list(as_list(column)) or ["gyro_x", "gyro_y", "gyro_z"]
    idx = []
    for c in cols:
        if isinstance(c, (int, np.integer)) and not isinstance(c, bool) and 0 <= c < 6:
            idx.append(int(c))
        elif c in _ROS_COLUMNS:
            idx.append(_ROS_COLUMNS.index(c))
        else:
            raise ValueError(f"column={c!r}: use one of {', '.join(_ROS_COLUMNS)} or 0..5")
    if len({i >= 3 for i in idx}) > 1:
        raise ValueError("read_curve(format='ros'): accelerometer and gyro columns have different "
                         "units; read them separately")
    return idx


def _ros_rows(a: np.ndarray, idx: list[int], step: float, n_samples: int, path) -> tuple:
    """(m, adev) of the rows with a finite positive ADEV and at least 3 bins of m samples, one
    row per distinct m (the first); m = int(k 0.1 rate) with the tool's integer rate."""
    k = np.rint(a[:, 0] / _ROS_PERIOD).astype(np.int64)
    rate_i = int(round(1.0 / step))  # measure_rate is an int in the tool
    m = np.maximum(np.array([int(kk * _ROS_PERIOD * rate_i) for kk in k], dtype=np.int64), 1)
    adev = a[:, 1:][:, idx]
    ok = np.all(np.isfinite(adev) & (adev > 0), axis=1) & (n_samples // m >= 3)
    m, adev = m[ok], adev[ok]
    m, first = np.unique(m, return_index=True)
    adev = adev[first]
    if m.size == 0:
        raise ValueError(f"{path}: no row with at least two averages for n_samples={n_samples}")
    return m, adev


def _nearest_to_grid(m: np.ndarray, adev: np.ndarray, taus: str, step: float) -> tuple:
    """The rows whose m is nearest (in log) each factor of the grid `taus` (distinct rows)."""
    from noisefit.avar import averaging_factors

    grid = averaging_factors(taus, int(m[-1]) * 3, step, overlapping=False)
    pick = np.unique([int(np.argmin(np.abs(np.log(m / g)))) for g in grid])
    return m[pick], adev[pick]
