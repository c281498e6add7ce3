"""Kernel layer of the clock deviations: sums of squares of stride-m phase differences.

Every deviation of :mod:`noisefit.deviations` is a sum of squares of differences of the phase
x with stride m (NIST SP 1065): the second difference ``x[k+2m] - 2x[k+m] + x[k]`` (ADEV,
eq. (11); TOTDEV on the series extended by reflection, eq. (25)), the third difference
``x[k+3m] - 3x[k+2m] + 3x[k+m] - x[k]`` (HDEV, eq. (18)), and MDEV's inner sum of m second
differences (eq. (14)), kept as a running sum of third differences restarted from a direct
sum every chunk, so no large cumulative sum loses digits. The k-range of each tau is cut into
chunks (jobs) of at least 65536 terms, all run in one parallel loop (numba); the phase is
detrended first (every deviation here is blind to a line in the phase).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["DIFFERENCE_ORDER", "count_terms", "detrend_line", "term_sums"]

#: Order of the phase difference behind each kind (2: Allan family, 3: Hadamard).
DIFFERENCE_ORDER = {"adev": 2, "mdev": 2, "tdev": 2, "hdev": 3, "totdev": 2}

_FM = {"reassoc"}
_CHUNK = 1 << 16
_MODIFIED = 0  # `_job_sq_sums` order for MDEV's running sum


def count_terms(kind: str, N: int, m: np.ndarray) -> np.ndarray:
    """Number of terms of `kind` at each factor m for N phase points (Stable32's "#" column):
    ``N - 2m`` adev, ``N - 3m + 1`` mdev and tdev, ``N - 3m`` hdev, ``N - 2`` totdev
    (NIST SP 1065 eqs. (11), (14), (15), (18), (25))."""
    if kind == "adev":
        return N - 2 * m
    if kind in ("mdev", "tdev"):
        return N - 3 * m + 1
    if kind == "hdev":
        return N - 3 * m
    return np.full(m.shape, N - 2, dtype=np.int64)


def term_sums(x: np.ndarray, kind: str, m: np.ndarray) -> np.ndarray:
    """Sum of the squared terms of `kind` at every m (x: phase in s, detrended; the sum in s^2;
    the terms of the module docstring, `count_terms` of them)."""
    N = x.size
    nterm = count_terms(kind, N, m)
    if kind == "totdev":
        pad = int(m.max())
        xs = np.empty(N + 2 * pad)
        xs[pad:pad + N] = x
        # x*[-j] = 2 x[0] - x[j], x*[N-1+j] = 2 x[N-1] - x[N-1-j], j = 1..pad
        xs[:pad] = 2.0 * x[0] - x[1:pad + 1][::-1]
        xs[pad + N:] = 2.0 * x[-1] - x[N - 1 - pad:N - 1][::-1]
        start = pad + 1 - m  # term centred on i = 1 starts at x*[1 - m]
        jt, lo, hi = _jobs(m, nterm, start, np.zeros_like(m))
        part = _job_sq_sums(xs, m, jt, lo, hi, 2)
    elif kind in ("mdev", "tdev"):
        jt, lo, hi = _jobs(m, nterm, np.zeros_like(m), 8 * m)  # the direct start costs m
        part = _job_sq_sums(x, m, jt, lo, hi, _MODIFIED)
    else:
        jt, lo, hi = _jobs(m, nterm, np.zeros_like(m), np.zeros_like(m))
        part = _job_sq_sums(x, m, jt, lo, hi, DIFFERENCE_ORDER[kind])
    return np.bincount(jt, weights=part, minlength=m.size)


def _jobs(m: np.ndarray, nterm: np.ndarray, start: np.ndarray, min_len: np.ndarray):
    """Split the k-range [start, start + nterm) of each tau into chunks of at least
    max(_CHUNK, min_len) terms: the (tau index, lo, hi) of each job."""
    tau_idx, los, his = [], [], []
    for i in range(m.size):
        L = int(max(_CHUNK, min_len[i]))
        lo = np.arange(int(start[i]), int(start[i] + nterm[i]), L, dtype=np.int64)
        tau_idx.append(np.full(lo.size, i, dtype=np.int64))
        los.append(lo)
        his.append(np.minimum(lo + L, start[i] + nterm[i]))
    return np.concatenate(tau_idx), np.concatenate(los), np.concatenate(his)


@njit(parallel=True, cache=True)
def _job_sq_sums(x, ms, job_tau, job_lo, job_hi, order):  # pragma: no cover - compiled
    """Sum of the squared terms over k = lo .. hi - 1 of every job (tau index, lo, hi), in one
    parallel loop: ``order`` 2 or 3 the stride-m difference D^order (`_diff_sq_sum`),
    `_MODIFIED` MDEV's running sum (`_modified_sq_sum`)."""
    nj = job_tau.shape[0]
    out = np.zeros(nj)
    for j in prange(nj):
        m = ms[job_tau[j]]
        lo = job_lo[j]
        hi = job_hi[j]
        if order == _MODIFIED:
            out[j] = _modified_sq_sum(x, m, lo, hi)
        else:
            out[j] = _diff_sq_sum(x, m, lo, hi, order)
    return out


@njit(fastmath=_FM, cache=True)
def _diff_sq_sum(x, m, lo, hi, order):  # pragma: no cover - compiled
    """sum_{k=lo}^{hi-1} (D^order_m x)[k]^2, D^2 = x[k+2m]-2x[k+m]+x[k], D^3 its next
    difference; the loop over slices starting at 0 vectorises."""
    s = 0.0
    x0 = x[lo:hi]
    x1 = x[lo + m:hi + m]
    x2 = x[lo + 2 * m:hi + 2 * m]
    if order == 2:
        for k in range(hi - lo):
            v = x2[k] - 2.0 * x1[k] + x0[k]
            s += v * v
    else:
        x3 = x[lo + 3 * m:hi + 3 * m]
        for k in range(hi - lo):
            v = x3[k] - 3.0 * x2[k] + 3.0 * x1[k] - x0[k]
            s += v * v
    return s


@njit(cache=True)
def _modified_sq_sum(x, m, lo, hi):  # pragma: no cover - compiled
    """sum_{k=lo}^{hi-1} v[k]^2 with v[k] = sum_{j=k}^{k+m-1} (x[j+2m] - 2x[j+m] + x[j]):
    v[lo] summed directly, then v[k+1] = v[k] + x[k+3m] - 3x[k+2m] + 3x[k+m] - x[k]."""
    v = 0.0
    for i in range(lo, lo + m):
        v += x[i + 2 * m] - 2.0 * x[i + m] + x[i]
    s = v * v
    for k in range(lo, hi - 1):
        v += x[k + 3 * m] - 3.0 * x[k + 2 * m] + 3.0 * x[k + m] - x[k]
        s += v * v
    return s


@njit(parallel=True, fastmath=_FM, cache=True)
def detrend_line(x):  # pragma: no cover - compiled
    """x minus its least-squares line (every deviation here is blind to a line in the phase)."""
    n = x.shape[0]
    c = 0.5 * (n - 1)
    sx = 0.0
    stx = 0.0
    for i in prange(n):
        sx += x[i]
        stx += (i - c) * x[i]
    stt = n * (n * n - 1.0) / 12.0
    a = sx / n
    b = stx / stt if n > 1 else 0.0
    out = np.empty(n)
    for i in prange(n):
        out[i] = x[i] - (a + b * (i - c))
    return out
