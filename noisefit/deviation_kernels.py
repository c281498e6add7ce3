"""Kernel layer of the clock deviations: sums of squares of stride-m phase differences.

Every deviation of :mod:`noisefit.deviations` is a sum of squares of differences of the phase
x with stride m (NIST SP 1065): the second difference ``x[k+2m] - 2x[k+m] + x[k]`` (ADEV,
eq. (11); TOTDEV on the series extended by reflection, eq. (25)), the third difference
``x[k+3m] - 3x[k+2m] + 3x[k+m] - x[k]`` (HDEV, eq. (18)), and MDEV's inner sum of m second
differences (eq. (14)), kept as a running sum of third differences restarted from a direct
sum every chunk, so no large cumulative sum loses digits (in eight interleaved lanes, so that
it is not one chain of dependent additions). ADEV, HDEV and TOTDEV on up to 128 taus run
in one parallel sweep over blocks of 4096 terms, every tau in each block (the phase near the
block stays in cache); MDEV and TDEV, and every kind on more taus, cut the k-range of each
tau into chunks (jobs) of at least 65536 terms, all run in one parallel loop (numba). The
phase is detrended first (every deviation here is blind to a line in the phase).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["DIFFERENCE_ORDER", "count_terms", "detrend_line", "term_sums"]

#: Order of the phase difference behind each kind (2: Allan family, 3: Hadamard).
DIFFERENCE_ORDER = {"adev": 2, "mdev": 2, "tdev": 2, "hdev": 3, "totdev": 2}

_FM = {"reassoc"}
_CHUNK = 1 << 16
_BLOCK = 4096  # terms per block of the blocked sweep (ADEV, HDEV, TOTDEV)
_BLOCKED_MAX_TAUS = 128  # more taus than this (taus="all"): jobs of _CHUNK terms per tau
_MODIFIED = 0  # `_job_sq_sums` order for MDEV's running sum
_LANES = 8  # interleaved running sums of MDEV (`_lane_sums` holds eight)
_TILE = 512  # terms per tile of MDEV's lane increments (a multiple of _LANES)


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
    start = np.zeros_like(m)
    if kind == "totdev":
        pad = int(m.max())
        xs = np.empty(N + 2 * pad)
        xs[pad:pad + N] = x
        # x*[-j] = 2 x[0] - x[j], x*[N-1+j] = 2 x[N-1] - x[N-1-j], j = 1..pad
        xs[:pad] = 2.0 * x[0] - x[1:pad + 1][::-1]
        xs[pad + N:] = 2.0 * x[-1] - x[N - 1 - pad:N - 1][::-1]
        x = xs
        start = pad + 1 - m  # term centred on i = 1 starts at x*[1 - m]
    if kind in ("mdev", "tdev"):
        jt, lo, hi = _jobs(m, nterm, start, 8 * m)  # the direct start costs m
        part = _job_sq_sums(x, m, jt, lo, hi, _MODIFIED)
    elif m.size <= _BLOCKED_MAX_TAUS:
        return _blocked_sq_sums(x, m, start, nterm, DIFFERENCE_ORDER[kind])
    else:
        jt, lo, hi = _jobs(m, nterm, start, np.zeros_like(m))
        part = _job_sq_sums(x, m, jt, lo, hi, DIFFERENCE_ORDER[kind])
    return np.bincount(jt, weights=part, minlength=m.size)


@njit(parallel=True, cache=True)
def _blocked_sq_sums(x, ms, start, nterm, order):  # pragma: no cover - compiled
    """Sum over t < nterm[i] of (D^order_m x)[start[i] + t]^2 for every tau i, in one sweep over
    blocks of _BLOCK values of t (every tau's terms of a block read x near the same place, so
    it stays in cache; `_diff_sq_sum`). Partials per block, added in block order."""
    nm = ms.shape[0]
    nblk = (nterm.max() + _BLOCK - 1) // _BLOCK
    part = np.zeros((nblk, nm))
    for b in prange(nblk):
        lo = b * _BLOCK
        for i in range(nm):
            hi = min(lo + _BLOCK, nterm[i])
            if hi > lo:
                part[b, i] = _diff_sq_sum(x, ms[i], start[i] + lo, start[i] + hi, order)
    out = np.zeros(nm)
    for b in range(nblk):
        for i in range(nm):
            out[i] += part[b, i]
    return out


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


@njit(fastmath=_FM, cache=True)
def _modified_sq_sum(x, m, lo, hi):  # pragma: no cover - compiled
    """sum_{k=lo}^{hi-1} v[k]^2 with v[k] = sum_{j=k}^{k+m-1} (x[j+2m] - 2x[j+m] + x[j]).

    v[lo] is summed directly and v[lo+1 .. lo+_LANES-1] follow from the third differences,
    v[k+1] = v[k] + d[k] with d[k] = x[k+3m] - 3x[k+2m] + 3x[k+m] - x[k]; after that the
    running sum is kept in _LANES interleaved lanes, v[k+_LANES] = v[k] + q[k] with
    q[k] = d[k] + ... + d[k+_LANES-1] (tiles of d and q vectorize; the lanes are independent
    dependency chains instead of one)."""
    v = np.zeros(_LANES)
    acc = np.zeros(_LANES)
    vk = _second_difference_sum(x, m, lo)
    for r in range(min(_LANES, hi - lo)):
        v[r] = vk
        acc[r] = vk * vk
        k = lo + r
        vk += x[k + 3 * m] - 3.0 * x[k + 2 * m] + 3.0 * x[k + m] - x[k]
    d = np.empty(_TILE + _LANES - 1)
    q = np.empty(_TILE)
    k0 = lo  # lane r holds v[k0 + r]; the tile gives v[k0 + _LANES + t], t < T
    while k0 + _LANES < hi:
        T = min(_TILE, hi - k0 - _LANES)
        _lane_increments(x, m, k0, T, d, q)
        if T == _TILE:
            _lane_sums(q, v, acc)
        else:  # the last tile: T need not be a multiple of _LANES
            for t in range(T):
                r = t % _LANES
                v[r] += q[t]
                acc[r] += v[r] * v[r]
        k0 += T
    return acc.sum()


@njit(fastmath=_FM, cache=True)
def _second_difference_sum(x, m, lo):  # pragma: no cover - compiled
    """sum_{j=lo}^{lo+m-1} (x[j+2m] - 2x[j+m] + x[j]): MDEV's v[lo]."""
    x0 = x[lo:lo + m]
    x1 = x[lo + m:lo + 2 * m]
    x2 = x[lo + 2 * m:lo + 3 * m]
    s = 0.0
    for i in range(m):
        s += x2[i] - 2.0 * x1[i] + x0[i]
    return s


@njit(fastmath=_FM, cache=True)
def _lane_increments(x, m, k0, T, d, q):  # pragma: no cover - compiled
    """q[t] = sum_{r<_LANES} d[k0+t+r] for t < T, d[k] the stride-m third difference of x
    (held in d[0 .. T + _LANES - 2])."""
    nd = T + _LANES - 1
    x0 = x[k0:k0 + nd]
    x1 = x[k0 + m:k0 + m + nd]
    x2 = x[k0 + 2 * m:k0 + 2 * m + nd]
    x3 = x[k0 + 3 * m:k0 + 3 * m + nd]
    for t in range(nd):
        d[t] = x3[t] - 3.0 * x2[t] + 3.0 * x1[t] - x0[t]
    for t in range(T):
        q[t] = ((d[t] + d[t + 1]) + (d[t + 2] + d[t + 3])) + ((d[t + 4] + d[t + 5]) + (d[t + 6] + d[t + 7]))


@njit(fastmath=_FM, cache=True)
def _lane_sums(q, v, acc):  # pragma: no cover - compiled
    """v[r] += q[t] and acc[r] += v[r]^2 for t = r, r + 8, ... < q.size (a multiple of 8), the
    eight lanes held in registers."""
    v0, v1, v2, v3, v4, v5, v6, v7 = v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]
    a0, a1, a2, a3, a4, a5, a6, a7 = acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], acc[6], acc[7]
    for t in range(0, q.size, 8):
        v0 += q[t]
        v1 += q[t + 1]
        v2 += q[t + 2]
        v3 += q[t + 3]
        v4 += q[t + 4]
        v5 += q[t + 5]
        v6 += q[t + 6]
        v7 += q[t + 7]
        a0 += v0 * v0
        a1 += v1 * v1
        a2 += v2 * v2
        a3 += v3 * v3
        a4 += v4 * v4
        a5 += v5 * v5
        a6 += v6 * v6
        a7 += v7 * v7
    v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7] = v0, v1, v2, v3, v4, v5, v6, v7
    acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], acc[6], acc[7] = a0, a1, a2, a3, a4, a5, a6, a7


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
