"""Covariance of Allan variance estimates on a record with gaps (NaN samples).

:func:`noisefit.allan_variance` on gapped data averages only the windows that hold no missing
sample (``AllanVariance.n_terms`` of them per tau). The covariance of those estimates is the
double sum of :mod:`noisefit.avar_tensor` restricted to the surviving windows:

    Cov(avar_i, avar_j) = sum_lag w_ij(lag) [2 C_ij(lag)^2 + 4 mu_i mu_j C_ij(lag)] / (norm_i norm_j),

``norm_i = 2 m_i^2 M_i`` with ``M_i`` the number of valid windows at ``tau_i`` (``n_terms``), the
per-lag covariances ``C^c_ij(lag)`` of the second differences unchanged (they depend on the
lag only: :func:`noisefit.avar_lagcov.lag_covariance`), and the pair counts

    w_ij(lag) = #{(k, l): window k valid at tau_i, window l valid at tau_j, l - k = lag}

in place of the gap-free trapezoid. Window k at factor m is valid when ``y[k .. k + 2m - 1]``
are all present (overlapping: every k; non-overlapping: k = 0, m, 2m, ...). The counts are
the cross-correlation of the two validity masks, by a real FFT of length >= 2n (the mask FFTs
are computed once per tau; rounded to the nearest integer, exact for records far below 2^40
samples).

Every lag of the record with ``w > 0`` is summed exactly: N, K and Q only in their compact
support ``[-2 m_j, 2 m_i]``; flicker's long tail (``C^B ~ -m_i^2 m_j^2 / (pi lag^2)``) at every
lag, far out by the multipole series of avar_lagcov, so a gap far from a window still
counts as what it is. The cost is one inverse FFT and one flicker evaluation per lag for each
pair of taus: about ``n_tau^2 / 2`` times O(n log n) (0.5 - 1 s per pair of taus at n = 10^6
on one core), so flicker-free models and small records are cheap. With ``tail="scaled"``
the far flicker lags (beyond ``tail_lag`` of the compact support, default 64 max(m_i, m_j))
are not summed with the exact counts but taken from the gap-free tail (the same lags summed
against the trapezoid of a gap-free record of the same span) times the surviving pair fraction
``sum_far w / sum_far trapezoid``: exact when the gaps thin the far pairs uniformly (many short
gaps, random dropouts), and approximate for one long gap (the pairs lost there sit at
particular lags); its error against the exact sum is tested. The near lags are always exact.

The sums depend on the noise only through the columns C^c; the pair counts enter as fixed
weights (exact lags and bin nodes, :class:`_PairWeights`), so the columns of any Gaussian
component go through the same rule (``columns=``: the extra terms of
:func:`noisefit.avar_model_tensor.model_tensor`), and the weights are kept per gap pattern.

The estimates remain unbiased (each valid window has the gap-free mean), so the unit curves
(means) of the likelihood do not change; :class:`noisefit.avar_likelihood.AvarLikelihood`
takes the sample mask with ``build(..., mask=...)``,
:class:`noisefit.avar_model_likelihood.ModelLikelihood` with ``build(..., present=...)``, and
both ``from_av`` pass it when ``av.missing > 0`` (:func:`gap_mask`, from
``AllanVariance.runs``), which is what :func:`noisefit.avar_posterior` uses on every path.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from typing import NamedTuple

import numba
import numpy as np
import scipy.fft

from noisefit.avar_lagcov import SECOND_DIFF, flicker_gcov_exact, lag_covariance
from noisefit.avar_tensor import nbk_columns, tensor_block
from noisefit.params import NAMES

__all__ = ["present_mask", "gap_mask", "window_mask", "window_runs", "pair_counts",
           "covariance_tensor_gapped", "covariance_bruteforce_gapped"]

def present_mask(runs, n_samples: int) -> np.ndarray:
    """Boolean (n_samples,) mask, True where a sample is present, from the runs of present
    samples ((r, 2) int array of (start, length): ``AllanVariance.runs`` of one channel)."""
    n = int(n_samples)
    out = np.zeros(n, dtype=bool)
    runs = np.asarray(runs, dtype=np.int64).reshape(-1, 2)
    for s, ln in runs:
        if s < 0 or ln < 0 or s + ln > n:
            raise ValueError(f"run (start {s}, length {ln}) is outside a record of {n} samples")
        out[s:s + ln] = True
    return out


def gap_mask(av) -> np.ndarray | None:
    """The (n_samples,) boolean sample mask of a one-channel AllanVariance `av` with gaps
    (:func:`present_mask` of ``av.runs``), or None when nothing is missing (or the curve
    carries no runs, e.g. one read from a file)."""
    if not getattr(av, "missing", 0) or getattr(av, "runs", None) is None:
        return None
    return present_mask(av.runs, av.n_samples)


def _as_mask(present) -> np.ndarray:
    p = np.asarray(present)
    if p.ndim != 1 or p.dtype != bool:
        raise TypeError("present must be a 1-D boolean array (True where a sample is present); "
                        "from runs use present_mask(av.runs, av.n_samples)")
    return p


def window_mask(present, m: int, *, overlapping: bool = True) -> np.ndarray:
    """Validity of the averaging windows at factor `m`: (n - 2m + 1,) bool, window k valid
    when ``present[k .. k + 2m - 1]`` are all True (non-overlapping: only k = 0, m, 2m, ...
    with ``k + 2m <= n`` can be valid)."""
    p = _as_mask(present)
    n, m = p.size, int(m)
    if m < 1 or n - 2 * m + 1 < 1:
        raise ValueError(f"window_mask: m = {m} needs 1 <= m <= (n - 1)/2 for n = {n}")
    miss = np.concatenate([[0], np.cumsum(~p, dtype=np.int64)])
    v = (miss[2 * m:] - miss[: n - 2 * m + 1]) == 0
    if not overlapping:
        keep = np.zeros(v.size, dtype=bool)
        keep[::m] = True
        v &= keep
    return v


def window_runs(present, m) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per factor of `m`: (starts, lengths), int64, of the runs of consecutive valid windows of
    the overlapping AVAR under the gap mask `present` (:func:`window_mask`); kept with the
    pattern's pair weights. The phase scatter of a sinusoid sums over them
    (:mod:`noisefit.avar_model_likelihood`)."""
    p = _as_mask(present)
    runs = _pattern_store(p, True, True).setdefault("runs", {})
    out = []
    for k in np.asarray(m, dtype=np.int64).ravel().tolist():
        if k not in runs:
            edges = np.diff(np.concatenate(([0], window_mask(p, k).view(np.int8), [0])))
            starts = np.flatnonzero(edges == 1)
            runs[k] = (starts, np.flatnonzero(edges == -1) - starts)
        out.append(runs[k])
    return out


def pair_counts(vi, vj) -> tuple[np.ndarray, np.ndarray]:
    """(lags, w): ``w[L] = #{k: vi[k] and vj[k + L]}`` for L = -(len(vi) - 1) .. len(vj) - 1,
    by FFT (integers)."""
    vi = np.asarray(vi, dtype=float)
    vj = np.asarray(vj, dtype=float)
    nfft = scipy.fft.next_fast_len(vi.size + vj.size - 1, real=True)
    w = scipy.fft.irfft(np.conj(scipy.fft.rfft(vi, nfft)) * scipy.fft.rfft(vj, nfft), nfft)
    lags = np.arange(-(vi.size - 1), vj.size)
    return lags, np.rint(w[lags % nfft])


_H_EXACT = 64   # integer lags this close to a breakpoint of C are summed one by one
_NODES = 8      # Chebyshev nodes per bin (the bin rule is exact for degree 7)
_BIN_REL = 8    # bin width about (distance to the nearest breakpoint) / 8
_TQ = np.cos(np.pi * (2 * np.arange(_NODES) + 1) / (2 * _NODES))
_CHEB_INV = np.linalg.inv(np.polynomial.chebyshev.chebvander(_TQ, _NODES - 1))  # (p, q)


def _bins(mi: int, mj: int, lo: int, hi: int):
    """Split the lags lo..hi into exact integers (within _H_EXACT of a breakpoint p mi - q mj
    of C) and bins [start, stop) between breakpoints whose width grows like the distance to
    the nearest breakpoint (C is smooth there: polynomial for N, K, analytic for B)."""
    bps = np.unique(np.array([p * mi - q * mj for p in range(3) for q in range(3)]))
    near = np.zeros(hi - lo + 1, dtype=bool)
    for b in bps:
        a0, a1 = max(lo, b - _H_EXACT), min(hi, b + _H_EXACT)
        if a0 <= a1:
            near[a0 - lo:a1 - lo + 1] = True
    edges = np.diff(np.concatenate(([1], near.view(np.int8), [1])))
    r_start = np.flatnonzero(edges == -1) + lo        # ranges of non-near lags
    r_stop = np.flatnonzero(edges == 1) + lo          # exclusive
    starts, stops = [], []
    for A, B in zip(r_start.tolist(), r_stop.tolist()):
        left = bps[bps < A]
        right = bps[bps >= B]
        bl = int(left[-1]) if left.size else None
        br = int(right[0]) if right.size else None
        if bl is not None and br is not None:
            mid = (A + B) // 2
        elif bl is not None:
            mid = B
        else:
            mid = A
        e = A
        while e < mid:                                   # from the left breakpoint
            w = max(_NODES, (e - bl) // _BIN_REL)
            starts.append(e)
            e = min(e + w, mid)
            stops.append(e)
        cuts = []
        e = B
        while e > mid:                                   # from the right breakpoint
            w = max(_NODES, (br - e) // _BIN_REL)
            cuts.append(e)
            e = max(e - w, mid)
        cuts.append(mid)
        for a, b in zip(cuts[::-1][:-1], cuts[::-1][1:]):
            starts.append(a)
            stops.append(b)
    starts = np.array(starts, dtype=np.int64)
    stops = np.array(stops, dtype=np.int64)
    small = stops - starts <= _NODES
    for a, b in zip(starts[small], stops[small]):
        near[a - lo:b - lo] = True
    return near, starts[~small], stops[~small]


@numba.njit(cache=True)
def _bin_moments(w, lo, bs, be, nodes):  # pragma: no cover - compiled
    """Chebyshev moments sum_L w[L - lo] T_p(t_L), t in [-1, 1] across each bin [bs, be)."""
    out = np.zeros((nodes, bs.size))
    for b in range(bs.size):
        half = (be[b] - bs[b] - 1) / 2.0
        for L in range(bs[b], be[b]):
            wl = w[L - lo]
            if wl == 0.0:
                continue
            t = (L - bs[b] - half) / half
            tp, tq = 1.0, t
            out[0, b] += wl
            out[1, b] += wl * t
            for p in range(2, nodes):
                tp, tq = tq, 2.0 * t * tq - tp
                out[p, b] += wl * tq
    return out


class _PairWeights(NamedTuple):
    """The lag sum of one pair of taus as weights: ``sum_lag w(lag) f(lag) = sum_r a[r] f(x[r])``
    exactly for f = C^c C^d and C^c (``x`` the exact integer lags with w > 0 followed by the
    bins' Chebyshev nodes, ``a`` the pair counts there and the nodes' weights). It depends on
    the gap mask and the pair (m_i, m_j) only, not on the noise columns."""

    x: np.ndarray
    a: np.ndarray


def _pair_weights(mi, mj, lags, w, quadrature=True) -> _PairWeights:
    """The weights of the pair (mi, mj) from the pair counts `w` at the integer `lags`."""
    lo, hi = int(lags[0]), int(lags[-1])
    if quadrature:
        near, bs, be = _bins(mi, mj, lo, hi)
    else:
        near, bs, be = np.ones(lags.size, dtype=bool), np.zeros(0, np.int64), np.zeros(0, np.int64)
    sel = near & (w > 0)
    xs, ws = [lags[sel].astype(float)], [w[sel]]
    if bs.size:
        # Chebyshev moments of w in each bin -> weights at the bin's Chebyshev nodes
        half = (be - bs - 1) / 2.0
        mom = _bin_moments(w, lo, bs, be, _NODES)
        xs.append(((bs + half)[:, None] + half[:, None] * _TQ[None, :]).ravel())
        ws.append((_CHEB_INV.T @ mom).T.ravel())           # (bins, nodes)
    return _PairWeights(np.concatenate(xs), np.concatenate(ws))


def _tensor_entry(pw: _PairWeights, mi, mj, dt, norm_i, norm_j, columns) -> np.ndarray:
    """T[i, j] (5 + g, 5 + g): Q and the rows of ``columns(lag, mi, mj)`` (N, B, K, then g
    further components) summed with the pair weights `pw`; Q vanishes off the breakpoints,
    which are among the exact lags."""
    C = np.concatenate([lag_covariance(pw.x, mi, mj, dt, "Q"), columns(pw.x, mi, mj)])
    S = (C * pw.a) @ C.T
    S1 = C @ pw.a
    ncomp = C.shape[0] + 1
    idx = [NAMES.index(c) for c in "QNBK"] + list(range(5, ncomp))
    return tensor_block(S, S1, idx, ncomp, mi, mj, dt, norm_i, norm_j)


_CACHE: OrderedDict = OrderedDict()   # gap pattern -> {"M": {m: count}, (mi, mj): _PairWeights,
#                                       "runs": {m: window_runs}}
_CACHE_PATTERNS = 4                   # the gap patterns kept (the most recently used)
_CACHE_LOCK = threading.Lock()


def _pattern_store(p: np.ndarray, overlapping: bool, quadrature: bool) -> dict:
    """The cached weights of the gap pattern `p` (a dict filled by :func:`_pair_store`)."""
    key = (p.size, hashlib.sha1(np.packbits(p).tobytes()).hexdigest(), bool(overlapping),
           bool(quadrature))
    with _CACHE_LOCK:
        store = _CACHE.get(key)
        if store is None:
            store = _CACHE[key] = {"M": {}}
        else:
            _CACHE.move_to_end(key)
        while len(_CACHE) > _CACHE_PATTERNS:
            _CACHE.popitem(last=False)
    return store


def _pair_store(p: np.ndarray, m: np.ndarray, overlapping: bool, quadrature: bool) -> dict:
    """The valid-window counts ``store["M"][m]`` and the pair weights ``store[(mi, mj)]``
    (mi <= mj) of every pair of `m` under the gap mask `p`: computed for the pairs not yet in
    the cache of that pattern (mask FFTs only for the taus they need), then kept."""
    store = _pattern_store(p, overlapping, quadrature)
    uniq = np.unique(m).tolist()
    todo = [(a, b) for i, a in enumerate(uniq) for b in uniq[i:] if (a, b) not in store]
    need = sorted({k for ab in todo for k in ab} | {k for k in uniq if k not in store["M"]})
    if not need:
        return store
    masks = {k: window_mask(p, k, overlapping=overlapping) for k in need}
    counts = {k: int(v.sum()) for k, v in masks.items()}
    empty = [k for k, c in counts.items() if c < 1]
    if empty:
        raise ValueError(f"covariance_tensor_gapped: no valid window at m = {empty}")
    nfft = scipy.fft.next_fast_len(2 * p.size, real=True)
    F = {k: scipy.fft.rfft(masks[k].astype(float), nfft) for k in {k for ab in todo for k in ab}}
    new = {}
    for a, b in todo:
        Ma, Mb = masks[a].size, masks[b].size
        full = scipy.fft.irfft(np.conj(F[a]) * F[b], nfft)
        w = np.rint(np.concatenate([full[nfft - (Ma - 1):], full[:Mb]]))
        new[(a, b)] = _pair_weights(a, b, np.arange(-(Ma - 1), Mb), w, quadrature)
    with _CACHE_LOCK:
        store["M"].update(counts)
        store.update(new)
    return store


def covariance_tensor_gapped(m, present, dt: float, *, overlapping: bool = True,
                             quadrature: bool = True, columns=None) -> np.ndarray:
    """Covariance tensor T (n_tau, n_tau, 5, 5) of the AVAR estimates of a gapped record.

    ``Cov(avar_i, avar_j) = sum_{c,d} theta_c^2 theta_d^2 T[i, j, c, d]`` as
    :func:`noisefit.avar_tensor.covariance_tensor` (same layout, NAMES order, units), for
    the windows that survive the gaps: `present` is the (n,) boolean sample mask (True where
    present; :func:`present_mask` from ``AllanVariance.runs``), `m` the averaging factors,
    `dt` the sample interval in s, `overlapping` the estimator. Every m needs at least one
    valid window. ``quadrature=False`` evaluates C at every lag (slow; the reference for the
    bin rule). With nothing missing it equals the gap-free tensor (to ~1e-9).

    `columns`: as in :func:`noisefit.avar_tensor.covariance_tensor`, None (N, B, K) or a
    function ``(lag, mi, mj) -> (3 + g, L)`` of the lag covariances of N, B, K and g further
    Gaussian components (per unit squared amplitude, at real lags: the bin rule evaluates
    between the integers, more than 64 lags from every breakpoint); the tensor is then
    (n_tau, n_tau, 5 + g, 5 + g), the further components after R
    (:func:`noisefit.avar_model_tensor.model_tensor` passes the model's).

    The pair weights depend on the gap pattern and the taus only; they are kept per process
    for the last four patterns (keyed by a hash of the mask), so that each further model or
    posterior on the same gaps evaluates only its columns (n = 360,000 with 300 short gaps,
    16 taus: 5.3 s the first time, 0.3 s after; auto's model choice 66 s without the cache,
    17 s with it: benchmarks/bench_gaps.py).
    """
    p = _as_mask(present)
    n = p.size
    m = np.asarray(m, dtype=np.int64).ravel()
    dt = float(dt)
    if m.size == 0 or np.any(m < 1) or np.any(n - 2 * m + 1 < 1):
        raise ValueError(f"covariance_tensor_gapped: every m must satisfy 1 <= m <= (n-1)/2 for "
                         f"n = {n} samples (got m = {m})")
    columns = nbk_columns(dt) if columns is None else columns
    store = _pair_store(p, m, overlapping, quadrature)
    norm = 2.0 * m.astype(float) ** 2 * np.array([store["M"][int(k)] for k in m])
    k = m.size
    T = None
    for i in range(k):
        for j in range(i, k):
            mi, mj = int(m[i]), int(m[j])
            pw = store[(min(mi, mj), max(mi, mj))]
            if mi > mj:   # the weights of (mj, mi) at mirrored lags: w_ij(L) = w_ji(-L)
                pw = _PairWeights(-pw.x, pw.a)
            Tij = _tensor_entry(pw, mi, mj, dt, norm[i], norm[j], columns)
            if T is None:
                T = np.zeros((k, k) + Tij.shape)
            T[i, j] = Tij
            T[j, i] = Tij
    return T


def covariance_bruteforce_gapped(m, present, dt: float, *, overlapping: bool = True) -> np.ndarray:
    """The same tensor by the literal double sum over every pair of valid windows (k, l),
    with C from the generalised covariances at integer arguments (flicker by cumulative sums;
    slow: for tests with a few hundred samples)."""
    p = _as_mask(present)
    m = np.asarray(m, dtype=np.int64).ravel()
    dt = float(dt)
    ks = [np.flatnonzero(window_mask(p, int(k), overlapping=overlapping)) for k in m]
    norm = 2.0 * m.astype(float) ** 2 * np.array([x.size for x in ks])
    aa = SECOND_DIFF[:, None] * SECOND_DIFF[None, :]
    n_t = m.size
    T = np.zeros((n_t, n_t, 5, 5))
    for i in range(n_t):
        for j in range(n_t):
            mi, mj = int(m[i]), int(m[j])
            oi = np.array([0, mi, 2 * mi])
            oj = np.array([0, mj, 2 * mj])
            # argument of G for window k (tau i, offset p) and window l (tau j, offset q)
            args = (ks[j][None, :, None, None] + oj[None, None, None, :]
                    - ks[i][:, None, None, None] - oi[None, None, :, None])   # (K, L, 3, 3)
            C = np.zeros((5,) + args.shape[:2])
            C[0] = np.sum(aa * (args == 0), axis=(2, 3)) / dt**2
            C[1] = np.sum(aa * (-np.abs(args.astype(np.longdouble)) / (2 * dt)), axis=(2, 3))
            C[2] = np.sum(aa * flicker_gcov_exact(args), axis=(2, 3))
            C[3] = np.sum(aa * (dt * np.abs(args.astype(np.longdouble)) ** 3 / 12), axis=(2, 3))
            C = C.reshape(5, -1)
            S = C @ C.T
            S1 = C.sum(axis=1)
            T[i, j] = tensor_block(S, S1, list(range(5)), 5, mi, mj, dt, norm[i], norm[j])
    return T
