"""Input of the Allan variance: checks, missing samples, constant channels and exact scaling.

``y`` (n,) or (n, c), time along axis 0, real numbers (converted to float64); NaN marks a
missing sample, infinities are refused, a channel whose present samples are all equal raises
`ConstantChannelError`. Each channel is computed on a copy scaled by a power of two p (exact:
no digit changes) to unit mean square, and its AVAR is scaled back by ``p**-2``; data whose
AVAR is a normal float64 (about 2.2e-308 .. 1.8e308 units^2 at every tau) work, outside that
range a ValueError says to change units (see `noisefit.avar`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

__all__ = ["ConstantChannelError", "Series", "prepare", "scale_back"]

_TINY = np.finfo(np.float64).tiny  # smallest normal float64: below it AVARs lose digits
_HUGE = np.finfo(np.float64).max
_MS_LO, _MS_HI = 1e-200, 1e200  # mean squares in this range need no rescaling pass
_FM = {"reassoc"}  # reassociation only, so the reductions vectorize; every operation stays IEEE


class ConstantChannelError(ValueError):
    """A channel whose present samples are all equal (a stuck sensor, a disconnected input,
    a constant fill value): its Allan variance is zero at every tau and no noise model applies.

    ``channels`` holds the indices of every such channel of the call (all are found before
    any AVAR is computed; ``(0,)`` for 1-D data), so that a multi-channel caller can drop them
    and analyse the others: ``allan_variance(np.delete(y, e.channels, axis=1), dt)``.
    """

    def __init__(self, message: str = "", channels=()):
        super().__init__(message)
        self.channels = tuple(int(c) for c in channels)


@dataclass(frozen=True)
class Series:
    """The checked rate samples of `prepare`, per channel: the float64 data, a contiguous
    view of each channel, its power-of-two scale, the mean of its present samples (scaled)
    and its number of missing (NaN) samples."""

    y2: np.ndarray  # (n, c) float64, C-contiguous (a view of float64 input)
    cols: tuple  # channel j as a contiguous (n, 1) array (a view of y2 for one channel)
    one_d: bool
    scale: np.ndarray  # (c,) power of two p: the channel is computed as y * p (exact)
    mean: np.ndarray  # (c,) mean of the present samples of y * p
    missing: np.ndarray  # (c,) number of NaN samples


def prepare(y) -> Series:
    """Check y, find NaN/inf, constant channels and each channel's power-of-two scale."""
    arr = np.asarray(y)
    if arr.dtype.kind not in "iuf":
        hint = {"c": " (complex: pass the real part explicitly, y.real)",
                "b": " (a boolean mask?)",
                "O": " (object: mixed or missing cells? convert with np.asarray(y, dtype=float), "
                     "NaN for a missing sample)",
                "M": " (timestamps are not rate samples)",
                "m": " (time differences are not rate samples)"}.get(arr.dtype.kind, "")
        raise TypeError(f"y must hold real numbers (float or int), not dtype {arr.dtype}{hint}; "
                        "pass the rate samples as a float array")
    if arr.ndim not in (1, 2):
        raise ValueError(f"y has shape {arr.shape}; it must be (n,) or (n, channels) with time along "
                         "axis 0 (use y.reshape(n, -1) or one channel at a time)")
    if arr.shape[0] == 0 or (arr.ndim == 2 and arr.shape[1] == 0):
        raise ValueError(f"y is empty (shape {arr.shape}); pass at least 3 rate samples")
    # a few rows of many columns is a transposed record (a Monte Carlo ensemble of many short
    # channels, e.g. (1024, 2000), is not)
    if arr.ndim == 2 and arr.shape[1] > arr.shape[0] and arr.shape[0] <= 64:
        raise ValueError(f"y has shape {arr.shape}: {arr.shape[0]} samples of {arr.shape[1]} "
                         f"channels? Time runs along axis 0; for {arr.shape[1]} samples of "
                         f"{arr.shape[0]} channels pass y.T")
    if arr.shape[0] < 3:
        raise ValueError(f"y has {arr.shape[0]} samples; the Allan variance needs at least 3 "
                         "(two second differences at tau = dt)")
    y2 = np.ascontiguousarray(arr.reshape(arr.shape[0], -1), dtype=np.float64)
    n, c = y2.shape
    one_d = arr.ndim == 1
    if c > 1:  # channel-major copy (one pass): every kernel then streams contiguous memory
        yt = np.ascontiguousarray(y2.T)
        cols = tuple(yt[j].reshape(n, 1) for j in range(c))
    else:
        cols = (y2,)
    total = np.empty(c)
    sq = np.empty(c)
    for j in range(c):
        t, q = _column_sums(cols[j])
        total[j], sq[j] = t[0], q[0]
    scale = np.ones(c)
    mean = np.zeros(c)
    missing = np.zeros(c, dtype=np.int64)
    for j in range(c):
        ms = sq[j] / n
        if math.isfinite(total[j]) and _MS_LO < ms < _MS_HI:
            p = 2.0 ** -round(0.5 * math.log2(ms))
            scale[j] = p
            mean[j] = total[j] * p / n
            continue
        nnan, ninf, first_inf, amax = _robust_stats(cols[j], 0)
        if ninf:
            where = f"index {first_inf}" if one_d else f"row {first_inf}, channel {j}"
            raise ValueError(f"y has {ninf} infinite sample(s), the first at {where}; remove them "
                             "or replace them by NaN to mark missing samples")
        missing[j] = nnan
        if amax > 0:
            scale[j] = 2.0 ** -math.frexp(amax)[1]
        s, _ = _scaled_sums(cols[j], 0, scale[j])
        mean[j] = s / (n - nnan) if nnan < n else 0.0
    _check_channels(cols, missing, one_d)
    return Series(y2=y2, cols=cols, one_d=one_d, scale=scale, mean=mean, missing=missing)


def _check_channels(cols, missing, one_d):
    c = len(cols)
    n = cols[0].shape[0]
    empty = [j for j in range(c) if missing[j] == n]
    if empty:
        who = "y is" if one_d else f"channel(s) {empty} are"
        raise ValueError(f"{who} all NaN: no sample is present")
    const = [j for j in range(c) if _is_constant(cols[j], 0)]
    if const:
        values = ", ".join(f"{_first_present(cols[j], 0)!r}" for j in const[:3])
        if one_d:
            msg = (f"y is constant (every present sample equals {values}): a stuck sensor or a "
                   "fill value? Its Allan variance is zero at every tau")
        else:
            which = "channel " + str(const[0]) if len(const) == 1 else f"channels {const}"
            msg = (f"{which} {'is' if len(const) == 1 else 'are'} constant (every present sample "
                   f"equals {values}: stuck sensor?); its Allan variance is zero at every tau. "
                   f"Analyse the others with np.delete(y, {const}, axis=1)")
        raise ConstantChannelError(msg, const)


def _first_present(y2, j) -> float:
    col = y2[:, j]
    i = int(np.argmax(~np.isnan(col)))
    return float(col[i])


def scale_back(scaled: np.ndarray, p: float, j: int, one_d: bool) -> np.ndarray:
    """AVAR of y from the AVAR of y * p (p a power of two: exact unless it leaves float64)."""
    e = -math.frexp(p)[1] + 1  # p = 2**-e
    with np.errstate(over="ignore", under="ignore"):
        out = np.ldexp(scaled, 2 * e)
    bad = (scaled > 0) & ~((out >= _TINY) & (out <= _HUGE))
    if bad.any():
        adev = math.sqrt(float(scaled[bad][0])) * 2.0 ** e
        who = "y" if one_d else f"channel {j} of y"
        raise ValueError(f"the Allan variance of {who} leaves the float64 range (ADEV about "
                         f"{adev:.3g} units; AVAR must lie in {_TINY:.3g} .. {_HUGE:.3g} "
                         "units^2 at every tau): express y in other units (multiply it by a "
                         "power of ten and pass units= accordingly)")
    return out


# --------------------------------------------------------------------------------------------
# Compiled passes over one column (numba)
# --------------------------------------------------------------------------------------------


@njit(parallel=True, fastmath=_FM, cache=True)
def _column_sums(y):  # pragma: no cover - compiled
    """Sum and sum of squares of each column (NaN/inf propagate: the caller then looks closer)."""
    n, c = y.shape
    out = np.zeros(c)
    sq = np.zeros(c)
    for j in range(c):
        s = 0.0
        q = 0.0
        for i in prange(n):
            v = y[i, j]
            s += v
            q += v * v
        out[j] = s
        sq[j] = q
    return out, sq


@njit(cache=True)
def _robust_stats(y, col):  # pragma: no cover - compiled
    """(NaN count, inf count, index of the first inf, max |finite value|) of one column."""
    nnan = 0
    ninf = 0
    first = -1
    amax = 0.0
    for i in range(y.shape[0]):
        v = y[i, col]
        if v != v:
            nnan += 1
        elif math.isinf(v):
            ninf += 1
            if first < 0:
                first = i
        elif abs(v) > amax:
            amax = abs(v)
    return nnan, ninf, first, amax


@njit(parallel=True, fastmath=_FM, cache=True)
def _scaled_sums(y, col, p):  # pragma: no cover - compiled
    """Sum and sum of squares of the present (non-NaN) values of y[:, col] * p."""
    s = 0.0
    q = 0.0
    for i in prange(y.shape[0]):
        v = y[i, col]
        v = 0.0 if v != v else v * p
        s += v
        q += v * v
    return s, q


@njit(cache=True)
def _is_constant(y, col):  # pragma: no cover - compiled
    """True if every present sample of the column is equal (exits at the first change)."""
    n = y.shape[0]
    i = 0
    while i < n and y[i, col] != y[i, col]:
        i += 1
    if i == n:
        return False
    v0 = y[i, col]
    for k in range(i + 1, n):
        v = y[k, col]
        if v == v and v != v0:
            return False
    return True
