"""The exact covariance tensor of non-overlapping AVAR estimates (closed-form pair counts).

The non-overlapping estimator (NIST SP 1065 eq. (7); allan_variance_ros, Stable32's
"Allan") averages the ``M_i = floor(n / m_i) - 1`` terms at ``k = s m_i``, s = 0..M_i - 1, so
the double sum of :mod:`noisefit.avar_tensor` runs over the pairs (s, t) at lag ``L = t m_j -
s m_i``, and the number of pairs at a lag is no longer a trapezoid but ``P(L) = #{(s, t): t m_j
- s m_i = L}``: with ``g = gcd(m_i, m_j)``, ``a = m_j / g``, ``b = m_i / g``, L must be a
multiple of g and the solutions of ``t a - s b = L / g`` are the progression ``t = t0 + b k``,
``s = s0 + a k`` (``t0 = (L/g) a^-1 mod b``), counted in closed form (:func:`pairs_nonoverlapping`).
Every lag in the compact support ``[-2 m_j, 2 m_i]`` (and 16 g beyond it) is summed exactly
with its count; beyond it only flicker contributes, and there the sum over lags is the
integral of the smooth summand against the pair density ``rho(L) = |{s: t(s, L) in the
record}| / m_j`` (continuous s, t with half-cell ends), by Gauss-Legendre on sub-intervals
doubling away from the support and split at the kinks of rho. For i = j this is the lag
``(t - s) m`` with ``M - |t - s|`` pairs. With at most 64 terms at one tau the far sum is
taken row by row of the (s, t) grid instead. Checked against the brute-force double sum over
(s, t) and Monte Carlo (tests/test_avar_likelihood.py, tests/test_nonoverlapping.py).
"""

from __future__ import annotations

import math

import numpy as np

from noisefit.avar_lagcov import H_NEAR, lag_covariance, quantization_lags
from noisefit.avar_tensor import GAUSS_LEGENDRE, tensor_block
from noisefit.params import NAMES

__all__ = ["covariance_tensor_nonoverlapping", "pairs_nonoverlapping"]

_GL_X, _GL_W = GAUSS_LEGENDRE
_FEW_TERMS = 64  # at most this many terms at one tau: the far sum row by row


def pairs_nonoverlapping(L, mi: int, mj: int, Mi: int, Mj: int) -> np.ndarray:
    """Exact P(L) = #{(s, t): t mj - s mi = L, 0 <= s < Mi, 0 <= t < Mj} for integer lags L
    (samples; int64 array of L's shape)."""
    L = np.asarray(L, dtype=np.int64)
    g = math.gcd(mi, mj)
    a, b = mj // g, mi // g
    out = np.zeros(L.shape, dtype=np.int64)
    ok = L % g == 0
    lv = L[ok] // g
    inv = pow(a, -1, b) if b > 1 else 0
    t0 = (lv * inv) % b if b > 1 else np.zeros_like(lv)
    s0 = (t0 * a - lv) // b                      # exact: t0 a = lv (mod b)
    k_hi = np.minimum((Mj - 1 - t0) // b, (Mi - 1 - s0) // a)
    k_lo = np.maximum(0, -(s0 // a))             # ceil(-s0 / a)
    out[ok] = np.maximum(k_hi - k_lo + 1, 0)
    return out



def _pair_density(L, mi, mj, Mi, Mj) -> np.ndarray:
    """Continuous pair density rho(L) (pairs per unit lag), half-cell ends."""
    lo = np.maximum(-0.5, (-0.5 * mj - L) / mi)
    hi = np.minimum(Mi - 0.5, ((Mj - 0.5) * mj - L) / mi)
    return np.maximum(hi - lo, 0.0) / mj


def _far_nodes(x0: float, x1: float, kinks, start_width: float):
    """Gauss-Legendre nodes and weights on [x0, x1] (x0 < x1), sub-intervals doubling away
    from x0 (the near end) and split at `kinks`."""
    if not x1 > x0:
        return np.zeros(0), np.zeros(0)
    cuts = [x0, x1] + [k for k in kinks if x0 < k < x1]
    w = float(start_width)
    while x0 + w < x1:
        cuts.append(x0 + w)
        w *= 2
    cuts = np.unique(np.array(cuts, dtype=float))
    a, b = cuts[:-1], cuts[1:]
    mid, half = (a + b) / 2, (b - a) / 2
    nodes = (mid[:, None] + half[:, None] * _GL_X[None, :]).ravel()
    return nodes, (half[:, None] * _GL_W[None, :]).ravel()


def _near_sums(mi, mj, Mi, Mj, dt, n_lo, n_hi):
    """(S, S1) over (Q, N, B, K) of the lags in [n_lo, n_hi], each with its exact count."""
    g = math.gcd(mi, mj)
    first = -((-n_lo) // g) * g                   # the multiples of g in [n_lo, n_hi]
    L = np.arange(first, n_hi + 1, g, dtype=np.int64)
    P = pairs_nonoverlapping(L, mi, mj, Mi, Mj).astype(float)
    keep = P > 0
    L, P = L[keep], P[keep]
    C = np.zeros((4, L.size))
    C[1:] = lag_covariance(L.astype(float), mi, mj, dt, "NBK")
    bq, cq = quantization_lags(mi, mj, dt)
    pos = np.searchsorted(L, bq.astype(np.int64))
    hit = (pos < L.size) & (L[np.minimum(pos, L.size - 1)] == bq.astype(np.int64))
    C[0, pos[hit]] = cq[hit]
    return (C * P) @ C.T, C @ P


def _far_by_density(mi, mj, Mi, Mj, n_lo, n_hi, width):
    """Quadrature nodes and weights (the pair density included) for the far lags on both
    sides of [n_lo, n_hi], split at the kinks of the density (both counts large)."""
    g = math.gcd(mi, mj)
    lo_all, hi_all = -(Mi - 1) * mi, (Mj - 1) * mj
    kinks = [-0.5 * mj + 0.5 * mi, -0.5 * mj - (Mi - 0.5) * mi, (Mj - 0.5) * mj + 0.5 * mi,
             (Mj - 0.5) * mj - (Mi - 0.5) * mi]
    right = _far_nodes(n_hi + 0.5 * g, hi_all + 0.5 * g, kinks, width)
    left = _far_nodes(-(n_lo - 0.5 * g), -(lo_all - 0.5 * g), [-k for k in kinks], width)
    nodes = np.concatenate([right[0], -left[0]])
    wts = np.concatenate([right[1] * _pair_density(right[0], mi, mj, Mi, Mj),
                          left[1] * _pair_density(-left[0], mi, mj, Mi, Mj)])
    return nodes, wts


def _nonoverlap_sums(mi, mj, Mi, Mj, dt):
    """(S, S1) over (Q, N, B, K): sum over pairs of C^c C^d and of C^c, non-overlapping."""
    lo_all, hi_all = -(Mi - 1) * mi, (Mj - 1) * mj
    margin = H_NEAR * min(mi, mj)
    n_lo = max(lo_all, -2 * mj - margin)
    n_hi = min(hi_all, 2 * mi + margin)
    S, S1 = _near_sums(mi, mj, Mi, Mj, dt, n_lo, n_hi)
    # far lags: flicker only
    width = float(max(mi, mj, margin))
    if min(Mi, Mj) <= _FEW_TERMS:
        nodes, wts = _far_by_rows(mi, mj, Mi, Mj, n_lo, n_hi, width)
    else:  # both counts large: the pair density is smooth
        nodes, wts = _far_by_density(mi, mj, Mi, Mj, n_lo, n_hi, width)
    if nodes.size:
        cb = lag_covariance(nodes, mi, mj, dt, "B")[0]
        S[2, 2] += np.sum(wts * cb * cb)
        S1[2] += np.sum(wts * cb)
    return S, S1


def _row_pieces(mi, mj, Mi, Mj, n_lo, n_hi):
    """The far pieces of the rows of the (s, t) grid (along the index with fewer terms):
    (x0 near ends, lengths, signs +1 right / -1 left, stride)."""
    if Mj <= Mi:   # rows t: L = t mj - s mi, s = 0..Mi-1
        stride, last = mi, Mi - 1
        top = np.arange(Mj, dtype=np.int64) * mj
    else:          # rows s: L = t mj - s mi, t = 0..Mj-1
        stride, last = mj, Mj - 1
        top = (Mj - 1) * mj - np.arange(Mi, dtype=np.int64) * mi
    bottom = top - last * stride
    # right pieces: the points above n_hi (q = 0..q_r from the top)
    q_r = np.minimum(np.where(top > n_hi, -((n_hi - top) // stride) - 1, -1), last)
    r = q_r >= 0
    r_start = top[r] - q_r[r] * stride - 0.5 * stride            # near end
    r_len = (top[r] + 0.5 * stride) - r_start
    # left pieces: the points below n_lo (q = q_l..last)
    q_l = np.maximum((top - n_lo) // stride + 1, 0)
    lft = (bottom < n_lo) & (q_l <= last)
    l_start = top[lft] - q_l[lft] * stride + 0.5 * stride        # near end
    l_len = l_start - (bottom[lft] - 0.5 * stride)
    x0 = np.concatenate([r_start, l_start]).astype(float)
    length = np.concatenate([r_len, l_len]).astype(float)
    sign = np.concatenate([np.ones(r_start.size), -np.ones(l_start.size)])
    return x0, length, sign, stride


def _far_by_rows(mi, mj, Mi, Mj, n_lo, n_hi, width):
    """Quadrature nodes and weights (pairs per unit lag included) for the far lags, one row of
    the (s, t) grid at a time along the index with fewer terms: each row's lags are an
    arithmetic progression with the other stride, whose sum beyond the exact window is the
    integral over its cells (midpoint rule, exact ends), on sub-intervals doubling away from
    the window."""
    x0, length, sign, stride = _row_pieces(mi, mj, Mi, Mj, n_lo, n_hi)
    if x0.size == 0:
        return np.zeros(0), np.zeros(0)
    kmax = int(np.ceil(np.log2(float(length.max()) / width + 1.0))) + 1
    edges = width * (2.0 ** np.arange(kmax + 1) - 1.0)          # 0, w, 3w, 7w, ...
    a = np.minimum(edges[None, :-1], length[:, None])
    b = np.minimum(edges[None, 1:], length[:, None])
    b[:, -1] = length
    half = (b - a) / 2
    mid = (a + b) / 2
    u = mid[:, :, None] + half[:, :, None] * _GL_X[None, None, :]   # distance from near end
    w = np.broadcast_to(half[:, :, None] * _GL_W[None, None, :], u.shape)
    nodes = x0[:, None, None] + sign[:, None, None] * u
    keep = np.broadcast_to(half[:, :, None] > 0, u.shape)
    return nodes[keep], w[keep] / stride


def covariance_tensor_nonoverlapping(m, n_samples: int, dt: float) -> np.ndarray:
    """Exact covariance tensor T (n_tau, n_tau, 5, 5) of non-overlapping AVAR estimates
    (``M = n // m - 1`` terms at ``k = 0, m, 2m, ...``; NIST SP 1065 eq. (7)), same layout and
    units as :func:`noisefit.avar_tensor.covariance_tensor` (module docstring for the pair
    counts)."""
    m = np.asarray(m, dtype=np.int64).ravel()
    n = int(n_samples)
    dt = float(dt)
    if m.size == 0 or np.any(m < 1) or np.any(n // m - 1 < 1):
        raise ValueError(f"covariance_tensor_nonoverlapping: every m must satisfy 1 <= m <= n/2 "
                         f"(two terms) for n = {n} samples (got m = {m})")
    k = m.size
    Mv = n // m - 1
    norm = 2.0 * m.astype(float) ** 2 * Mv
    T = np.zeros((k, k, 5, 5))
    idx = [NAMES.index(c) for c in ("Q", "N", "B", "K")]
    for i in range(k):
        for j in range(i, k):
            mi, mj, Mi, Mj = int(m[i]), int(m[j]), int(Mv[i]), int(Mv[j])
            S, S1 = _nonoverlap_sums(mi, mj, Mi, Mj, dt)
            Tij = tensor_block(S, S1, idx, 5, mi, mj, dt, norm[i], norm[j])
            T[i, j] = Tij
            T[j, i] = Tij.T
    return T
