"""Time stamps to a uniform sampling grid, and the gaps on it.

The analysis assumes uniform sampling (design.md's data convention: ``y[k]`` is the mean rate
over ``[k dt, (k+1) dt]``). :func:`uniform_grid` finds dt from time stamps in seconds (the
median interval, or the mean one where the stamps are uniform) and reports what breaks the
grid: duplicated or backward stamps, dropouts (an interval within `tolerance` of a whole
multiple k >= 2 of dt) and intervals off the grid, each counted with the worst case and where.
With ``gaps="nan"`` dropouts are kept as k - 1 missing samples: :func:`fill_grid` places the
rows on the grid with NaN between them, and :func:`runs` lists the runs of missing samples.
Samples are never averaged, dropped or resampled. :func:`check_time_unit` catches stamps in
the wrong unit (Unix time in ms read as s, whole milliseconds read as seconds).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

__all__ = ["NonUniformSamplingWarning", "TimeUnitWarning", "check_rate", "check_time_unit", "fill_grid",
           "runs", "uniform_grid"]


class NonUniformSamplingWarning(UserWarning):
    """Time stamps are not uniform but the caller asked to go on (``nonuniform="warn"``); see
    :func:`noisefit.io.load`."""


class TimeUnitWarning(UserWarning):
    """The time stamps' unit looks wrong (e.g. milliseconds read as seconds); see
    :func:`noisefit.io.load`."""


_EPOCH_S = (1e8, 1e10)  # Unix time in seconds between 1973 and 2286


def check_time_unit(t: np.ndarray, name: str, *, stacklevel: int = 2) -> None:
    """Plausibility of stamps `t` already scaled to seconds from the column name's unit (the
    rule is in :func:`noisefit.io.load`'s docstring: ``time_units`` is the way to state the unit).

    Stamps beyond 1e11 s raise ``ValueError``; whole-number stamps 1 s or more apart give a
    :class:`TimeUnitWarning` (`stacklevel` as for ``warnings.warn``, counted from here)."""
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
                      TimeUnitWarning, stacklevel=stacklevel)


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def runs(mask: np.ndarray) -> tuple[tuple[int, int], ...]:
    """(start, length) of each run of True in a 1-D boolean mask."""
    if not mask.any():
        return ()
    edges = np.diff(np.concatenate(([0], mask.view(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return tuple(zip(starts.tolist(), (ends - starts).tolist()))


def uniform_grid(t: np.ndarray, name: str, tolerance: float, nonuniform: str, gaps: str, *,
                 stacklevel: int = 2) -> tuple[float, np.ndarray | None]:
    """Sampling interval (s) from time stamps `t` (s), and where each row sits on the uniform
    grid when ``gaps="nan"`` fills dropouts (None: every row in place). Reports duplicated,
    backward and irregular stamps and dropouts (see the module docs) as a ``ValueError``, or
    with ``nonuniform="warn"`` as a :class:`NonUniformSamplingWarning` (`stacklevel` as for
    ``warnings.warn``, counted from here).

    dt is the median interval where the stamps are irregular or filled, else the mean
    interval ``(t[-1] - t[0]) / (n - 1)`` (rounded stamps make the median noisy)."""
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
                      NonUniformSamplingWarning, stacklevel=stacklevel)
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


def fill_grid(y: np.ndarray, index: np.ndarray | None) -> np.ndarray:
    """Rows `y` (shape (n, c)) placed at the grid positions `index` of :func:`uniform_grid`,
    NaN in the dropouts between them; `y` itself when `index` is None."""
    if index is None:
        return y
    full = np.full((int(index[-1]) + 1, y.shape[1]), np.nan)
    full[index] = y
    return full


def check_rate(rate) -> float:
    """`rate` (Hz) as a float; a ``ValueError`` unless it is a positive finite real number."""
    positive = (isinstance(rate, (int, float, np.number)) and not isinstance(rate, bool)
                and math.isfinite(rate) and rate > 0)
    if not positive:
        raise ValueError(f"rate={rate!r} must be a positive number (Hz)")
    return float(rate)
