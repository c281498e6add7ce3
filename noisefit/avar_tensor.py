"""The exact covariance tensor of overlapping AVAR estimates, by quadrature over the lags.

The overlapping AVAR at ``tau_i = m_i dt`` of ``n`` rate samples is (NIST SP 1065 eq. (11))

    avar_i = 1/(2 m_i^2 M_i) sum_k z_{i,k}^2,   z_{i,k} = x[k + 2 m_i] - 2 x[k + m_i] + x[k],

with ``x = cumsum(y)`` (rate-sum units; ``theta = dt x``) and ``M_i = n - 2 m_i + 1`` terms.
For Gaussian data (Isserlis) with a deterministic mean ``mu_i`` of z (the ramp R: ``mu_i =
R dt m_i^2``, so that ``mu_i^2 / (2 m_i^2) = R^2 tau^2 / 2``)

    Cov(avar_i, avar_j) = sum_{k,l} [2 C_ij(l - k)^2 + 4 mu_i mu_j C_ij(l - k)] / (norm_i norm_j),

``norm_i = 2 m_i^2 M_i`` and ``C_ij(lag) = Cov(z_{i,k}, z_{j,k+lag})`` (:mod:`noisefit.avar_lagcov`).
The components are independent, ``C_ij = sum_c theta_c^2 C^c_ij``, so the covariance is a
quadratic form in the squared parameters, ``V = sum_{c,d} theta_c^2 theta_d^2 T[:, :, c, d]``
(the "2 tr(A_i S A_j S)" of design.md written per component). The tensor T is computed once
per (tau grid, n, dt) by :func:`covariance_tensor`; the likelihood then costs one 5x5
contraction and one small Cholesky factorisation per parameter value.

The sum over lags weights each lag with the number of (k, l) pairs at that lag (a trapezoid
in the lag). It is evaluated exactly on the integers within 16 lags of each of the nine
breakpoints ``p m_i - q m_j`` (where some argument of G vanishes), and elsewhere, where the
summand is smooth, as the integral over ``[A - 1/2, B + 1/2]`` (8-point Gauss-Legendre on
sub-intervals doubling away from the breakpoints) with the first Euler-Maclaurin correction
``-(f'(B + 1/2) - f'(A - 1/2)) / 24``. Flicker's tail is summed over every lag of the record.
Against the brute-force double sum (:func:`covariance_bruteforce`) the tensor agrees to 1.7e-8
of the diagonal scale at worst (the flicker blocks; n = 700 and 3000, tests/test_avar_likelihood.py
asserts 1e-6), and against Monte Carlo within its standard error.

Further Gaussian components (a filtered white noise, Gauss-Markov terms: :mod:`noisefit.avar_model`)
enter the same quadrature through their lag-covariance columns (``columns`` of
:func:`covariance_tensor`).
"""

from __future__ import annotations

import numpy as np

from noisefit.avar_lagcov import (
    H_NEAR,
    flicker_gcov_exact,
    lag_covariance,
    quantization_lags,
    second_difference_offsets,
)
from noisefit.params import NAMES

__all__ = ["GAUSS_LEGENDRE", "covariance_tensor", "covariance_bruteforce", "pair_counts", "tensor_block",
           "nbk_columns"]

GAUSS_LEGENDRE = np.polynomial.legendre.leggauss(8)
"""The 8-point Gauss-Legendre nodes and weights on [-1, 1] of the smooth parts of the sums."""
_GL_X, _GL_W = GAUSS_LEGENDRE


def _gap_nodes(A: int, B: int):
    """Gauss-Legendre nodes and weights on [A - 1/2, B + 1/2] (sub-intervals doubling away
    from both ends) and the Euler-Maclaurin derivative points of sum_A^B (weights +-1/24)."""
    x0, x1 = A - 0.5, B + 0.5
    cuts = [x0, x1]
    w = float(H_NEAR)
    while x0 + w < x1 - w:
        cuts += [x0 + w, x1 - w]
        w *= 2
    cuts = np.unique(np.array(cuts))
    a, b = cuts[:-1], cuts[1:]
    mid, half = (a + b) / 2, (b - a) / 2
    nodes = (mid[:, None] + half[:, None] * _GL_X[None, :]).ravel()
    nw = (half[:, None] * _GL_W[None, :]).ravel()
    # Euler-Maclaurin: sum_A^B f = int_{A-1/2}^{B+1/2} f - (f'(B+1/2) - f'(A-1/2))/24,
    # f'(B+1/2) ~ f(B+1) - f(B), f'(A-1/2) ~ f(A) - f(A-1)
    em = np.array([B + 1, B, A, A - 1], dtype=float)
    emw = np.array([-1, 1, 1, -1]) / 24.0
    return nodes, nw, em, emw


def _pair_points(mi: int, mj: int, Mi: int, Mj: int):
    """Evaluation lags and weights for sum_lag f(lag), lag in [-(Mi-1), Mj-1].

    Returns (lags, weights, breakpoints): exact integers near breakpoints (weight 1),
    Gauss-Legendre nodes elsewhere, and Euler-Maclaurin derivative points (weights +-1/24).
    """
    lo, hi = -(Mi - 1), Mj - 1
    bps = np.unique(np.array([p * mi - q * mj for p in range(3) for q in range(3)]))
    bps = bps[(bps >= lo) & (bps <= hi)]
    # near sets: integers within H_NEAR of a breakpoint
    near = set()
    for b in bps:
        near.update(range(max(lo, b - H_NEAR), min(hi, b + H_NEAR) + 1))
    near = np.array(sorted(near), dtype=np.int64)
    lags = [near.astype(float)]
    wts = [np.ones(near.size)]
    # gaps: maximal integer ranges not in near
    edges = np.concatenate([[lo - 1], near, [hi + 1]])
    gaps = np.flatnonzero(np.diff(edges) > 1)
    for g in gaps:
        nodes, nw, em, emw = _gap_nodes(int(edges[g] + 1), int(edges[g + 1] - 1))
        lags += [nodes, em]
        wts += [nw, emw]
    return np.concatenate(lags), np.concatenate(wts), bps


def pair_counts(lag, Mi, Mj):
    """Number of (k, l) with l - k = lag, 0 <= k < Mi, 0 <= l < Mj (linear pieces, >= 0)."""
    return np.maximum(np.minimum(Mi - 1, Mj - 1 - lag) - np.maximum(0, -lag) + 1, 0.0)


def _npairs_lin(lag, Mi, Mj):
    """pair_counts without the clip at zero beyond the record (linear continuation), used for the
    Euler-Maclaurin derivative points that may fall one lag past the ends."""
    return np.minimum(Mi - 1, Mj - 1 - lag) - np.maximum(0, -lag) + 1


def tensor_block(S, S1, idx, ncomp: int, mi: int, mj: int, dt: float, norm_i: float,
                 norm_j: float) -> np.ndarray:
    """The block T[i, j] (ncomp, ncomp) from the pair sums of the lag covariances.

    `S` (r, r): ``sum_pairs C^c C^d`` and `S1` (r,): ``sum_pairs C^c`` over the components at
    tensor positions `idx` (r of them); the ramp R sits at ``NAMES.index("R")``. Then
    ``T[c, d] = 2 S / (norm_i norm_j)`` and the ramp's cross terms ``T[R, c] = T[c, R] =
    2 dt^2 m_i^2 m_j^2 S1 / (norm_i norm_j)`` (the ``4 mu_i mu_j C`` term with ``mu = R dt m^2``;
    ``T[R, R] = 0``: a deterministic ramp has no variance of its own). ``norm = 2 m^2 M``."""
    iR = NAMES.index("R")
    Tij = np.zeros((ncomp, ncomp))
    Tij[np.ix_(idx, idx)] = 2.0 * S / (norm_i * norm_j)
    ramp = np.zeros(ncomp)
    ramp[idx] = 2.0 * dt**2 * float(mi) ** 2 * float(mj) ** 2 * S1 / (norm_i * norm_j)
    Tij[iR, :] += ramp
    Tij[:, iR] += ramp
    Tij[iR, iR] = 0.0
    return Tij


def _overlap_sums(mi, mj, Mi, Mj, dt, columns):
    """(S, S1) over Q and then the rows of `columns`: the pair-weighted sums of C^c C^d and
    of C^c over every lag of the overlapping estimator (quadrature for the smooth columns,
    the breakpoints exactly for Q)."""
    lags, w, _ = _pair_points(mi, mj, Mi, Mj)
    C = columns(lags, mi, mj)                      # (r, L)
    wn = w * _npairs_lin(lags, Mi, Mj)
    r = C.shape[0]
    S = np.zeros((r + 1, r + 1))
    S1 = np.zeros(r + 1)
    S[1:, 1:] = (C * wn) @ C.T                     # sum npairs C^c C^d
    S1[1:] = C @ wn                                # sum npairs C^c
    # quantization: C^Q nonzero only at breakpoints b = p mi - q mj
    bq, cq = quantization_lags(mi, mj, dt)
    ok = (bq >= -(Mi - 1)) & (bq <= Mj - 1)
    bq, cq = bq[ok], cq[ok]
    npq = pair_counts(bq, Mi, Mj)
    Cb = columns(bq, mi, mj)                       # (r, nb)
    S[0, 0] = np.sum(npq * cq * cq)
    for a in range(r):
        S[0, a + 1] = S[a + 1, 0] = np.sum(npq * cq * Cb[a])
    S1[0] = np.sum(npq * cq)
    return S, S1


def nbk_columns(dt: float):
    """The default ``columns`` of the tensors: ``(lag, mi, mj) -> (3, L)`` lag covariances of
    N, B, K (:func:`noisefit.avar_lagcov.lag_covariance`) at sample interval `dt` (s)."""
    def columns(lag, mi, mj):
        return lag_covariance(lag, mi, mj, dt, "NBK")
    return columns


def covariance_tensor(m, n_samples: int, dt: float, *, columns=None) -> np.ndarray:
    """Exact covariance tensor T (n_tau, n_tau, 5, 5) of overlapping AVAR estimates.

    ``Cov(avar_i, avar_j) = sum_{c,d} theta_c^2 theta_d^2 T[i, j, c, d]`` for the five-term
    model (NAMES order Q, N, B, K, R) with parameters theta in rate units and seconds, for
    `n_samples` interval-mean rate samples at interval `dt` (s) and averaging factors `m`
    (tau = m dt, overlapping estimator with M = n - 2m + 1 terms). Units: u^4 per unit^4.
    See the module docstring for the formulas.

    `columns`: None (N, B, K of :func:`noisefit.avar_lagcov.lag_covariance`), or a function
    ``(lag, mi, mj) -> (3 + g, L)`` giving the lag covariances of N, B, K and of g further
    Gaussian components (per unit squared amplitude, at real lags: the quadrature evaluates
    between the integers); the tensor is then (n_tau, n_tau, 5 + g, 5 + g), the further
    components after R.
    """
    m = np.asarray(m, dtype=np.int64).ravel()
    n = int(n_samples)
    dt = float(dt)
    if m.size == 0 or np.any(m < 1) or np.any(n - 2 * m + 1 < 1):
        raise ValueError(f"covariance_tensor: every m must satisfy 1 <= m <= (n-1)/2 for "
                         f"n = {n} samples (got m = {m})")
    if columns is None:
        columns = nbk_columns(dt)
    k = m.size
    Mv = n - 2 * m + 1
    norm = 2.0 * m.astype(float) ** 2 * Mv
    T = None
    for i in range(k):
        for j in range(i, k):
            mi, mj, Mi, Mj = int(m[i]), int(m[j]), int(Mv[i]), int(Mv[j])
            S, S1 = _overlap_sums(mi, mj, Mi, Mj, dt, columns)
            ncomp = S.shape[0] + 1
            idx = [NAMES.index(c) for c in "QNBK"] + list(range(5, ncomp))
            if T is None:
                T = np.zeros((k, k, ncomp, ncomp))
            Tij = tensor_block(S, S1, idx, ncomp, mi, mj, dt, norm[i], norm[j])
            T[i, j] = Tij
            T[j, i] = Tij
    return T


def _bruteforce_lags(mi, mj, Mi, Mj, overlapping):
    """Every lag of the double sum and its number of pairs (overlapping: the trapezoid;
    non-overlapping: enumerated from every pair of terms (s, t), ``lag = t m_j - s m_i``)."""
    if overlapping:
        lag = np.arange(-(Mi - 1), Mj, dtype=float)
        return lag, pair_counts(lag, Mi, Mj)
    every = (np.arange(Mj)[None, :] * mj - np.arange(Mi)[:, None] * mi).ravel()
    lag, npr = np.unique(every, return_counts=True)
    return lag.astype(float), npr.astype(float)


def _bruteforce_columns(lag, mi, mj, dt):
    """(5, L) C^c_ij at the integer lags straight from the generalised covariances (flicker
    by cumulative sums only), NAMES order (the R row zero)."""
    e, aa = second_difference_offsets(mi, mj)
    args = lag[:, None, None] + e[None]
    C = np.zeros((5, lag.size))
    C[0] = np.sum(aa * (args == 0), axis=(1, 2)) / dt**2
    C[2] = np.sum(aa * flicker_gcov_exact(args), axis=(1, 2))
    args = args.astype(np.longdouble)
    C[1] = np.sum(aa * (-np.abs(args) / (2 * dt)), axis=(1, 2))
    C[3] = np.sum(aa * (dt * np.abs(args) ** 3 / 12), axis=(1, 2))
    C[3, (lag < -2 * mj) | (lag > 2 * mi)] = 0.0
    C[1, (lag < -2 * mj) | (lag > 2 * mi)] = 0.0
    return C


def covariance_bruteforce(m, n_samples: int, dt: float, *, overlapping: bool = True) -> np.ndarray:
    """The tensor by direct summation over every lag (slow; for tests with small n). With
    ``overlapping=False`` the lags and their counts are enumerated from every pair of terms
    (s, t), ``lag = t m_j - s m_i`` (the literal double sum)."""
    m = np.asarray(m, dtype=np.int64).ravel()
    n = int(n_samples)
    Mv = n - 2 * m + 1 if overlapping else n // m - 1
    norm = 2.0 * m.astype(float) ** 2 * Mv
    k = m.size
    T = np.zeros((k, k, 5, 5))
    for i in range(k):
        for j in range(k):
            mi, mj, Mi, Mj = int(m[i]), int(m[j]), int(Mv[i]), int(Mv[j])
            lag, npr = _bruteforce_lags(mi, mj, Mi, Mj, overlapping)
            C = _bruteforce_columns(lag, mi, mj, dt)
            S = (C * npr) @ C.T
            S1 = C @ npr
            T[i, j] = tensor_block(S, S1, list(range(5)), 5, mi, mj, dt, norm[i], norm[j])
    return T
