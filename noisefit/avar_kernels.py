"""Compiled sweeps of the Allan variance (numba): sums of squared second differences.

``x`` is the centered cumulative sum of ``y * p`` (p the channel's power-of-two scale, no dt;
`centered_cumsum`): the overlapping sum over ``(x[k+2m] - 2x[k+m] + x[k])^2`` (NIST SP 1065
eq. (11)) divided by ``2 m^2`` times the number of terms is the AVAR of ``y * p``; the
non-overlapping one (eq. (7)) takes ``k = 0, m, 2m, ...``. The overlapping sweep also gathers
the raw moments of the m-group sums that the lag-1 noise identification needs
(`noisefit.avar_noise_id`). fastmath only allows reassociation, which lets the reductions
vectorize; every operation stays IEEE float64. Partial sums are per block of terms, added in
block order, so results do not depend on the number of threads. NaN (a missing sample)
enters x as 0, and a window is used only where the count of present samples over it
(`valid_counts`) is full.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

__all__ = ["FUSED_MAX_TAUS", "balanced_bins", "centered_cumsum", "valid_counts", "overlapping_fused",
           "overlapping_binned", "nonoverlapping_sums", "moments_binned", "gapped_binned"]

_FM = {"reassoc"}
_BLOCK = 4096  # terms per block of the overlapping sweep: x[k .. k + 2m] stays in cache for small m
FUSED_MAX_TAUS = 128  # more taus than this (taus="all"): one streaming pass per tau instead


_LANES = 4  # interleaved running sums per thread in `centered_cumsum`


@njit(inline="always", cache=True)
def _centered(v, p, mean):  # pragma: no cover - compiled
    return 0.0 if v != v else v * p - mean


@njit(parallel=True, fastmath=_FM, cache=True)
def _sub_block_sums(y, col, mean, p, nsub):  # pragma: no cover - compiled
    """Sums of the centered values y[i, col] p - mean (NaN counts 0) over nsub equal
    sub-blocks (the last one shorter)."""
    n = y.shape[0]
    sub = (n + nsub - 1) // nsub
    sums = np.zeros(nsub)
    for b in prange(nsub):
        s = 0.0
        for i in range(b * sub, min(n, (b + 1) * sub)):
            s += _centered(y[i, col], p, mean)
        sums[b] = s
    return sums


@njit(parallel=True, cache=True)
def centered_cumsum(y, col, mean, p, x):  # pragma: no cover - compiled
    """x[0] = 0, x[k+1] = sum_{i<=k} (y[i, col] p - mean) (NaN samples count 0). Returns
    sum_{k=1}^{n-1} x[k] (which gives the record's linear trend for the noise id).

    Two parallel passes over sub-blocks: their sums, then each thread's running sums over
    `_LANES` sub-blocks at once (interleaved, so that the additions of the prefix sum, a chain
    of dependent adds in one lane, overlap). The sub-block offsets are sums of the centered
    values, so a large offset in y (1 g, 10 MHz) does not put rounding jumps of order
    eps * offset * block at the block boundaries. The sub-blocks depend on n only, so the
    result does not depend on the number of threads.
    """
    n = y.shape[0]
    ntask = max(1, min(n // 65536, 64))
    nsub = ntask * _LANES
    sub = (n + nsub - 1) // nsub
    sums = _sub_block_sums(y, col, mean, p, nsub)
    offs = np.zeros(nsub)
    for b in range(1, nsub):
        offs[b] = offs[b - 1] + sums[b - 1]
    xs = np.zeros(nsub)
    x[0] = 0.0
    for t in prange(ntask):
        s0 = t * _LANES
        i0 = s0 * sub
        i1, i2, i3 = i0 + sub, i0 + 2 * sub, i0 + 3 * sub
        a0, a1, a2, a3 = offs[s0], offs[s0 + 1], offs[s0 + 2], offs[s0 + 3]
        t0 = t1 = t2 = t3 = 0.0
        common = max(0, min(sub, n - i3))  # every lane has this many samples
        for k in range(common):
            a0 += _centered(y[i0 + k, col], p, mean)
            a1 += _centered(y[i1 + k, col], p, mean)
            a2 += _centered(y[i2 + k, col], p, mean)
            a3 += _centered(y[i3 + k, col], p, mean)
            x[i0 + k + 1] = a0
            x[i1 + k + 1] = a1
            x[i2 + k + 1] = a2
            x[i3 + k + 1] = a3
            t0 += a0
            t1 += a1
            t2 += a2
            t3 += a3
        xs[s0], xs[s0 + 1], xs[s0 + 2], xs[s0 + 3] = t0, t1, t2, t3
        for lane in range(_LANES):  # the rest of the last, shorter sub-blocks
            lo = i0 + lane * sub
            acc = offs[s0 + lane]
            if common > 0:
                acc = x[lo + common]
            tt = 0.0
            for i in range(lo + common, min(n, lo + sub)):
                acc += _centered(y[i, col], p, mean)
                x[i + 1] = acc
                tt += acc
            xs[s0 + lane] += tt
    return xs.sum() - x[n]


@njit(parallel=True, cache=True)
def valid_counts(y, col, cnt):  # pragma: no cover - compiled
    """cnt[k] = number of present (non-NaN) samples among y[:k, col]."""
    n = y.shape[0]
    nblk = max(1, min(n // 65536, 64))
    blk = (n + nblk - 1) // nblk
    sums = np.zeros(nblk, dtype=np.int64)
    for b in prange(nblk):
        s = 0
        for i in range(b * blk, min(n, (b + 1) * blk)):
            s += y[i, col] == y[i, col]
        sums[b] = s
    offs = np.zeros(nblk, dtype=np.int64)
    for b in range(1, nblk):
        offs[b] = offs[b - 1] + sums[b - 1]
    cnt[0] = 0
    for b in prange(nblk):
        acc = offs[b]
        for i in range(b * blk, min(n, (b + 1) * blk)):
            acc += y[i, col] == y[i, col]
            cnt[i + 1] = acc


@njit(fastmath=_FM, cache=True)
def _sq_block(x, m, lo, hi):  # pragma: no cover - compiled
    """sum_{k=lo}^{hi-1} (x[k+2m] - 2x[k+m] + x[k])^2."""
    # slices start the loop at 0, so the indices are provably non-negative and the loop
    # vectorizes (indexing x[k + m] with k from lo does not)
    x0 = x[lo:hi]
    x1 = x[lo + m:hi + m]
    x2 = x[lo + 2 * m:hi + 2 * m]
    s = 0.0
    for k in range(hi - lo):
        v = x2[k] - 2.0 * x1[k] + x0[k]
        s += v * v
    return s


@njit(inline="always", cache=True)
def _accumulate(acc, jf, w0, w1, w2, w3):  # pragma: no cover - compiled
    """acc + (w0, j w0, w0 w0, w0 w1, w0 w2, w0 w3): one group's share of the moments."""
    a0, a1, p0, p1, p2, p3 = acc
    return a0 + w0, a1 + jf * w0, p0 + w0 * w0, p1 + w0 * w1, p2 + w0 * w2, p3 + w0 * w3


@njit(fastmath=_FM, cache=True)
def _moments(xs, j0, T, al, be):  # pragma: no cover - compiled
    """Raw moments of the group sums for the lag-1 noise id, j = j0 .. j0 + T - 1, for m = 1.

    ``xs[t] = x[j0 + t]`` (contiguous, so the loop vectorizes); the group sum
    w_j = x[j+1] - x[j] less the record's linear trend (al + be j) is w'_j. Returns
    sum w'_j, sum j w'_j and sum w'_j w'_{j+l} for l = 0..3."""
    acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    jf = float(j0)  # a float counter (exact below 2^53): int64 -> float does not vectorize
    for t in range(T):
        c = al + be * jf
        acc = _accumulate(acc, jf, xs[t + 1] - xs[t] - c, xs[t + 2] - xs[t + 1] - (c + be),
                          xs[t + 3] - xs[t + 2] - (c + 2.0 * be), xs[t + 4] - xs[t + 3] - (c + 3.0 * be))
        jf += 1.0
    return acc


@njit(fastmath=_FM, cache=True)
def _moments_strided(x, m, j0, T, al, be):  # pragma: no cover - compiled
    """`_moments` for a stride m > 1: the same sums, with w'_j .. w'_{j+3} kept in a window
    that moves by one group per step (one load of x and one group sum per step instead of
    eight and four: a strided loop does not vectorize, so the loads are its cost)."""
    acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    b = j0 * m
    c = al + be * j0
    w0 = x[b + m] - x[b] - c
    w1 = x[b + 2 * m] - x[b + m] - (c + be)
    w2 = x[b + 3 * m] - x[b + 2 * m] - (c + 2.0 * be)
    xp = x[b + 3 * m]
    for t in range(T):
        jf = float(j0 + t)
        xn = x[b + (t + 4) * m]
        w3 = xn - xp - (al + be * (jf + 3.0))
        xp = xn
        acc = _accumulate(acc, jf, w0, w1, w2, w3)
        w0 = w1
        w1 = w2
        w2 = w3
    return acc


@njit(cache=True)
def _moments_range(x, m, j0, j1, al, be):  # pragma: no cover - compiled
    """`_moments` for j0 <= j < j1 (j1 <= K - 3: w'_{j+3} exists)."""
    T = j1 - j0
    if T <= 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if m == 1:
        return _moments(x[j0:j0 + T + 4], j0, T, al, be)
    return _moments_strided(x, m, j0, T, al, be)


@njit(parallel=True, fastmath=_FM, cache=True)
def overlapping_fused(x, ms, idk, alm, bem, sums):  # pragma: no cover - compiled
    """One blocked sweep for every m in ms (each with n >= 2m + 1): the overlapping sums of squared second
    differences (zeros where ``sums`` is False: the moments alone, each block of x read once
    for every m) and, where idk[i] = K > 0, the noise-id moments of the K group sums
    (j <= K - 4; the last three are edge terms, done by the noise id in
    `noisefit.avar_noise_id`). Partials per block, added in block order, so the result does
    not depend on the number of threads."""
    N = x.shape[0]
    nm = ms.shape[0]
    nterm = N - 2 * ms.min()
    nblk = (nterm + _BLOCK - 1) // _BLOCK
    part = np.zeros((nblk, nm))
    mom = np.zeros((nblk, nm, 6))
    for b in prange(nblk):
        lo = b * _BLOCK
        for i in range(nm):
            m = ms[i]
            hi = min(lo + _BLOCK, N - 2 * m)
            if sums and hi > lo:
                part[b, i] = _sq_block(x, m, lo, hi)
            K = idk[i]
            if K > 0:
                j0 = (lo + m - 1) // m
                j1 = min((lo + _BLOCK + m - 1) // m, K - 3)
                if j1 > j0:
                    r = _moments_range(x, m, j0, j1, alm[i], bem[i])
                    for q in range(6):
                        mom[b, i, q] = r[q]
    out = np.zeros(nm)
    tot = np.zeros((nm, 6))
    for b in range(nblk):
        for i in range(nm):
            out[i] += part[b, i]
            for q in range(6):
                tot[i, q] += mom[b, i, q]
    return out, tot


@njit(parallel=True, cache=True)
def overlapping_binned(x, ms, bins, nbins):  # pragma: no cover - compiled
    """Overlapping sums, one streaming pass per m (for many taus); bins[i] is the worker of
    tau i (balanced by `_balance`). Partials per block of _BLOCK terms as in the fused sweep."""
    N = x.shape[0]
    out = np.zeros(ms.shape[0])
    for w in prange(nbins):
        for i in range(ms.shape[0]):
            if bins[i] != w:
                continue
            m = ms[i]
            nt = N - 2 * m
            s = 0.0
            for lo in range(0, nt, _BLOCK):
                s += _sq_block(x, m, lo, min(lo + _BLOCK, nt))
            out[i] = s
    return out


@njit(parallel=True, fastmath=_FM, cache=True)
def nonoverlapping_sums(x, ms):  # pragma: no cover - compiled
    """sum over k = 0, m, 2m, ... (floor(n/m) - 1 terms) of (x[k+2m] - 2x[k+m] + x[k])^2 for
    every m, in one parallel region over blocks of k."""
    N = x.shape[0]
    nm = ms.shape[0]
    nblk = (N + _BLOCK - 1) // _BLOCK
    part = np.zeros((nblk, nm))
    for b in prange(nblk):
        lo = b * _BLOCK
        hi = min(lo + _BLOCK, N)
        for j in range(nm):
            m = ms[j]
            K = (N - 1) // m - 1  # terms i = 0 .. K-1 at k = i m
            i0 = (lo + m - 1) // m
            i1 = min((hi + m - 1) // m, K)
            s = 0.0
            for i in range(i0, i1):
                k = i * m
                v = x[k + 2 * m] - 2.0 * x[k + m] + x[k]
                s += v * v
            part[b, j] = s
    out = np.zeros(nm)
    for b in range(nblk):
        for j in range(nm):
            out[j] += part[b, j]
    return out


@njit(parallel=True, cache=True)
def moments_binned(x, ms, idk, alm, bem, bins, nbins):  # pragma: no cover - compiled
    """The noise-id moments of `overlapping_fused`, one strided pass per m (for many taus)."""
    tot = np.zeros((ms.shape[0], 6))
    for w in prange(nbins):
        for i in range(ms.shape[0]):
            if bins[i] != w or idk[i] == 0:
                continue
            r = _moments_range(x, ms[i], 0, idk[i] - 3, alm[i], bem[i])
            for q in range(6):
                tot[i, q] = r[q]
    return tot


@njit(fastmath=_FM, cache=True)
def _gapped_block(x, cnt, m, lo, hi, step):  # pragma: no cover - compiled
    """Sum of squared second differences and count over the windows k = lo, lo + step, ... < hi
    whose 2m samples are all present."""
    s = 0.0
    c = 0
    two = 2 * m
    for k in range(lo, hi, step):
        ok = (cnt[k + two] - cnt[k]) == two
        v = x[k + two] - 2.0 * x[k + m] + x[k]
        s += v * v * ok
        c += ok
    return s, c


@njit(parallel=True, cache=True)
def gapped_binned(x, cnt, ms, overlapping, bins, nbins):  # pragma: no cover - compiled
    """Sums of squared second differences over the windows without a missing sample, and
    their number, at every m (overlapping: k = 0, 1, ...; non-overlapping: k = 0, m, ...); one
    pass per m, bins[i] the worker of tau i. ``cnt`` is `valid_counts` of the channel."""
    N = x.shape[0]
    out = np.zeros(ms.shape[0])
    terms = np.zeros(ms.shape[0], dtype=np.int64)
    for w in prange(nbins):
        for i in range(ms.shape[0]):
            if bins[i] != w:
                continue
            m = ms[i]
            if overlapping:
                nt = N - 2 * m
                step = 1
            else:
                nt = ((N - 1) // m - 1) * m
                step = m
            s = 0.0
            c = 0
            for lo in range(0, nt, _BLOCK * step):
                ps, pc = _gapped_block(x, cnt, m, lo, min(lo + _BLOCK * step, nt), step)
                s += ps
                c += pc
            out[i] = s
            terms[i] = c
    return out, terms


# --------------------------------------------------------------------------------------------
# Work balance: which thread sweeps which tau
# --------------------------------------------------------------------------------------------


def _balance(work: np.ndarray, nbins: int) -> np.ndarray:
    """Greedy longest-first assignment of jobs to nbins workers; returns the bin of each job."""
    bins = np.zeros(work.size, dtype=np.int64)
    load = np.zeros(max(1, nbins))
    for i in np.argsort(-work, kind="stable"):
        b = int(np.argmin(load))
        bins[i] = b
        load[b] += work[i]
    return bins


def balanced_bins(work: np.ndarray) -> tuple[np.ndarray, int]:
    """(worker of each job, number of workers) for jobs of the given work (e.g. terms per
    tau): longest first to the least loaded worker (`_balance`) for up to 256 jobs, dealt out
    in a snake order for more."""
    nb = numba.get_num_threads()
    work = np.asarray(work, dtype=np.float64)
    if work.size <= 256:
        return _balance(work, nb), nb
    # many jobs (taus="all"): longest first, dealt out in a snake 0 1 .. nb-1 nb-1 .. 0 0 1 ..
    order = np.argsort(-work, kind="stable")
    lap = np.arange(work.size) % (2 * nb)
    bins = np.empty(work.size, dtype=np.int64)
    bins[order] = np.where(lap < nb, lap, 2 * nb - 1 - lap)
    return bins, nb
