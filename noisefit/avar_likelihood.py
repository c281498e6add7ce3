"""Likelihood of an empirical Allan variance curve: exact covariance and a gamma copula.

The overlapping AVAR at ``tau_i = m_i dt`` of ``n`` rate samples is (NIST SP 1065 eq. (11))

    avar_i = 1/(2 m_i^2 M_i) sum_k z_{i,k}^2,   z_{i,k} = x[k + 2 m_i] - 2 x[k + m_i] + x[k],

with ``x = cumsum(y)`` (rate-sum units; ``theta = dt x``) and ``M_i = n - 2 m_i + 1`` terms.
For Gaussian data (Isserlis) with a deterministic mean ``mu_i`` of z (the ramp R: ``mu_i =
R dt m_i^2``, so that ``mu_i^2 / (2 m_i^2) = R^2 tau^2 / 2``)

    Cov(avar_i, avar_j) = sum_{k,l} [2 C_ij(l - k)^2 + 4 mu_i mu_j C_ij(l - k)] / (norm_i norm_j),

``norm_i = 2 m_i^2 M_i`` and ``C_ij(lag) = Cov(z_{i,k}, z_{j,k+lag})``, which depends on the lag
only (stationary second increments; Siraya 2020, sec. 2). The components are independent,
``C_ij = sum_c theta_c^2 C^c_ij``, so the covariance is a quadratic form in the squared
parameters, ``V = sum_{c,d} theta_c^2 theta_d^2 T[:, :, c, d]`` (the "2 tr(A_i S A_j S)" of
design.md written per component). The tensor T is computed once per (tau grid, n, dt) by
:func:`covariance_tensor`; the likelihood then costs one 5x5 contraction and one small
Cholesky factorisation per parameter value.

``C^c_ij(lag) = sum_{p,q} a_p a_q G_c(lag + o_j[q] - o_i[p])``, ``a = (1, -2, 1)``, ``o_i = (0,
m_i, 2 m_i)``, with ``G_c`` a generalised covariance of x (an even function defined up to
``a + b h^2``, which the (1, -2, 1) combinations annihilate; ``G = -D/2`` for a structure
function D of stationary increments, Siraya 2020 eq. (7)). In rate-sum units, lag h in samples:

* N, white rate noise of variance N^2/dt:        ``G_N(h) = -|h| / (2 dt)``
* Q, white angle noise of std Q, differenced:     ``G_Q(h) = delta_h / dt^2``
* K, interval means of a Wiener rate (K^2 t):     ``G_K(h) = dt |h|^3 / 12`` (integrated
  Brownian motion sampled exactly)
* B, Kasdin-Walter d = 1/2 flicker (innovation variance B^2, what :func:`noisefit.simulate`
  makes): its rate increments have autocovariance ``s_k = -4/(pi (4 k^2 - 1))`` (theory.py),
  ``delta^4 G_B = s``; G_B is tabulated exactly by four cumulative sums for ``|h| < 16`` and
  beyond that from its asymptotic series (derived here by matching ``16 sinh^4(D/2) G = s``)

      G_B(h) = h^2 ln|h| / (2 pi) - ln|h| / (8 pi) - 17 / (1920 pi h^2)
               + 457 / (161280 pi h^4) - 3287 / (1290240 pi h^6)

  (absolute error < 1e-13 at h = 16), in the gauge fixed by the table.

The sum over lags weights each lag with the number of (k, l) pairs at that lag (a trapezoid
in the lag). It is evaluated exactly on the integers within 16 lags of each of the nine
breakpoints ``p m_i - q m_j`` (where some argument of G vanishes), and elsewhere, where the
summand is smooth, as the integral over ``[A - 1/2, B + 1/2]`` (8-point Gauss-Legendre on
sub-intervals doubling away from the breakpoints) with the first Euler-Maclaurin correction
``-(f'(B + 1/2) - f'(A - 1/2)) / 24``. N, K and Q have compact support (``-2 m_j <= lag <=
2 m_i``); flicker's ``C ~ -m_i^2 m_j^2 / (pi lag^2)`` tail is summed over every lag of the
record, far out by its multipole expansion ``sum_r G^(r)(u) mu_r / r!`` (r = 4..9) to avoid
cancellation. Against the brute-force double sum the tensor agrees to ~1e-9 relative
(tests/test_avar_likelihood.py), and against Monte Carlo within its standard error.

The non-overlapping estimator (NIST SP 1065 eq. (7); allan_variance_ros, Stable32's
"Allan") averages the ``M_i = floor(n / m_i) - 1`` terms at ``k = s m_i``, s = 0..M_i - 1, so
the same double sum runs over the pairs (s, t) at lag ``L = t m_j - s m_i``, and the number of
pairs at a lag is no longer a trapezoid but ``P(L) = #{(s, t): t m_j - s m_i = L}``: with
``g = gcd(m_i, m_j)``, ``a = m_j / g``, ``b = m_i / g``, L must be a multiple of g and the
solutions of ``t a - s b = L / g`` are the progression ``t = t0 + b k``, ``s = s0 + a k``
(``t0 = (L/g) a^-1 mod b``), counted in closed form (:func:`covariance_tensor_nonoverlapping`).
Every lag in the compact support ``[-2 m_j, 2 m_i]`` (and 16 g beyond it) is summed exactly
with its count; beyond it only flicker contributes, and there the sum over lags is the
integral of the smooth summand against the pair density ``rho(L) = |{s: t(s, L) in the
record}| / m_j`` (continuous s, t with half-cell ends), by Gauss-Legendre on sub-intervals
doubling away from the support and split at the kinks of rho. For i = j this is the lag
``(t - s) m`` with ``M - |t - s|`` pairs. Checked against the brute-force double sum over
(s, t) and Monte Carlo (tests/test_avar_likelihood.py).

The likelihood (issue 4) is a Gaussian copula of gamma marginals: marginal i is gamma with
the exact mean ``mu_i = theory.avar(theta, tau_i, dt)`` and variance ``V_ii``, and the
normal scores ``z_i = Phi^-1(F_i(avar_i))`` are jointly N(0, R) with R the exact correlation
matrix of V:

    log L = log N(z; 0, R) + sum_i z_i^2 / 2 + sum_i log gamma_pdf(avar_i; mu_i, V_ii).

``z_i`` uses ``ndtri(gammainc)`` in the lower tail and ``-ndtri(gammaincc)`` in the upper one;
for shape > 50 the Barndorff-Nielsen r* normal score of the gamma (a saddlepoint
approximation, |z error| < 3e-5 there) replaces the incomplete gamma, which is slow for large
shapes in JAX. Everything is JAX (float64), jit-compiled once per shape and vmapped over
walkers; a non-finite value becomes -inf, and :meth:`AvarLikelihood.debug` evaluates the
pieces in NumPy/SciPy to say why.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy.special
import scipy.stats

from noisefit.params import NAMES, NoiseParams

__all__ = ["AvarLikelihood", "covariance_tensor", "covariance_tensor_nonoverlapping",
           "unit_curves", "flicker_gcov", "SHAPE_EXACT"]

_A = np.array([1.0, -2.0, 1.0])
_H_NEAR = 16          # integers this close to a breakpoint are summed exactly
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_MULTIPOLE = 16.0     # multipole expansion when |lag - centre| > 16 x the breakpoint spread
SHAPE_EXACT = 50.0    # gamma shapes up to this use the incomplete gamma, above it r*
C_IDX = {"N": 0, "B": 1, "K": 2}  # smooth components handled by quadrature

# ------------------------------------------------------------------------------------------
# Generalised covariances (rate-sum units, lag in samples)
# ------------------------------------------------------------------------------------------

_B_A2 = -1.0 / (8 * math.pi)
_B_C2 = -17.0 / (1920 * math.pi)
_B_C4 = 457.0 / (161280 * math.pi)
_B_C6 = -3287.0 / (1290240 * math.pi)


def _flicker_table(h_max: int = 4 * _H_NEAR) -> np.ndarray:
    """G_B(h), h = 0..h_max, by four cumulative sums of s_k (extended precision), in the
    gauge of the asymptotic series (its a + b h^2 fitted on h in [h_max/2, h_max] removed)."""
    k = np.arange(h_max + 3, dtype=np.longdouble)
    s = -4.0 / (np.pi * (4.0 * k * k - 1.0))
    S = np.concatenate([[0.0], np.cumsum(s[1:])])          # S(n) = sum_{j=1..n} s_j
    E3 = s[0] / 2 + S[: h_max + 2]                         # Delta^3 G(j - 1), j = 0..
    D2 = np.concatenate([[0.0], np.cumsum(E3)])[1:]        # Delta^2 G(k), k = 0.., D2(-1) = 0
    D1 = np.concatenate([[0.0], np.cumsum(D2)])            # Delta G(k), Delta G(0) = 0
    G = np.concatenate([[0.0], np.cumsum(D1)])[: h_max + 1]
    h = np.arange(h_max + 1, dtype=np.longdouble)
    hh = np.maximum(h, 1)
    asym = (hh * hh * np.log(hh) / (2 * np.pi) + _B_A2 * np.log(hh) + _B_C2 / hh**2
            + _B_C4 / hh**4 + _B_C6 / hh**6)
    sel = slice(h_max // 2, h_max + 1)
    X = np.stack([np.ones(h_max + 1), (h * h)], axis=1).astype(np.float64)
    coef, *_ = np.linalg.lstsq(X[sel], (G - asym)[sel].astype(np.float64), rcond=None)
    return (G - coef[0] - coef[1] * h * h).astype(np.float64)


_GB_TABLE = _flicker_table()


def flicker_gcov(h) -> np.ndarray:
    """Generalised covariance G_B(h) of the cumulative sum of the Kasdin flicker rate (per
    B^2), ``delta^4 G_B(h) = s_h = -4/(pi (4h^2 - 1))``. Exact table for |h| < 16 (h must be
    an integer there), the asymptotic series (module docstring) beyond."""
    h = np.abs(np.asarray(h, dtype=float))
    small = h < _H_NEAR
    hs = np.where(small, h, 0).astype(np.int64)
    hl = np.where(small, _H_NEAR, h)
    big = (hl * hl * np.log(hl) / (2 * np.pi) + _B_A2 * np.log(hl) + _B_C2 / hl**2
           + _B_C4 / hl**4 + _B_C6 / hl**6)
    return np.where(small, _GB_TABLE[hs], big)


def _flicker_deriv(u: np.ndarray, r: int) -> np.ndarray:
    """r-th derivative (r >= 4) of the asymptotic G_B at u (|u| large)."""
    f = math.factorial
    d_main = 2.0 * (-1) ** (r - 1) * f(r - 3) / u ** (r - 2) / (2 * np.pi)
    d_log = _B_A2 * (-1) ** (r - 1) * f(r - 1) / u**r
    d_c2 = _B_C2 * (-1) ** r * f(r + 1) / u ** (r + 2)
    return d_main + d_log + d_c2


def _gcov(c: str, h: np.ndarray, dt: float) -> np.ndarray:
    if c == "N":
        return -np.abs(h) / (2.0 * dt)
    if c == "K":
        return dt * np.abs(h) ** 3 / 12.0
    if c == "B":
        return flicker_gcov(h)
    raise ValueError(c)


# ------------------------------------------------------------------------------------------
# The covariance tensor
# ------------------------------------------------------------------------------------------

def unit_curves(tau, dt: float) -> np.ndarray:
    """(n_tau, 5) exact discrete AVAR per unit squared parameter (NAMES order), u^2."""
    from noisefit import theory

    comp = theory.component_avar(NoiseParams(1.0, 1.0, 1.0, 1.0, 1.0), np.asarray(tau, float),
                                 dt=dt)
    return np.stack([np.asarray(comp[n], dtype=float) for n in NAMES], axis=1)


def _pair_points(mi: int, mj: int, Mi: int, Mj: int):
    """Evaluation lags and weights for sum_lag f(lag), lag in [-(Mi-1), Mj-1].

    Returns (lags, weights, compact_mask): exact integers near breakpoints (weight 1),
    Gauss-Legendre nodes elsewhere, and Euler-Maclaurin derivative points (weights +-1/24).
    """
    lo, hi = -(Mi - 1), Mj - 1
    bps = np.unique(np.array([p * mi - q * mj for p in range(3) for q in range(3)]))
    bps = bps[(bps >= lo) & (bps <= hi)]
    # near sets: integers within _H_NEAR of a breakpoint
    near = set()
    for b in bps:
        near.update(range(max(lo, b - _H_NEAR), min(hi, b + _H_NEAR) + 1))
    near = np.array(sorted(near), dtype=np.int64)
    lags = [near.astype(float)]
    wts = [np.ones(near.size)]
    # gaps: maximal integer ranges not in near
    edges = np.concatenate([[lo - 1], near, [hi + 1]])
    gaps = np.flatnonzero(np.diff(edges) > 1)
    for g in gaps:
        A, B = int(edges[g] + 1), int(edges[g + 1] - 1)
        x0, x1 = A - 0.5, B + 0.5
        # sub-intervals doubling away from both ends
        cuts = [x0, x1]
        w = float(_H_NEAR)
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
        lags += [nodes, em]
        wts += [nw, emw]
    return np.concatenate(lags), np.concatenate(wts), bps


def _npairs(lag, Mi, Mj):
    """Number of (k, l) with l - k = lag, 0 <= k < Mi, 0 <= l < Mj (linear pieces, >= 0)."""
    return np.maximum(np.minimum(Mi - 1, Mj - 1 - lag) - np.maximum(0, -lag) + 1, 0.0)


def _c_smooth(lag, mi, mj, dt, comps=("N", "B", "K")):
    """C^c_ij(lag) for the smooth components (rows in `comps` order)."""
    oi = np.array([0, mi, 2 * mi], dtype=float)
    oj = np.array([0, mj, 2 * mj], dtype=float)
    e = (oj[None, :] - oi[:, None])                  # argument offsets, lag + e_pq
    aa = _A[:, None] * _A[None, :]
    out = np.zeros((len(comps), lag.size))
    lo_s, hi_s = -2 * mj, 2 * mi                       # compact support of N, K
    inside = (lag >= lo_s) & (lag <= hi_s)
    centre = mi - mj
    spread = float(np.max(np.abs(e + centre)))
    u = lag - centre
    far = np.abs(u) > _MULTIPOLE * max(spread, 1.0)
    for r, c in enumerate(comps):
        if c in ("N", "K"):
            # extended precision: the nine |h|^3 terms cancel to ~m^3 where |h| ~ 4 m_max
            args = lag[inside, None, None].astype(np.longdouble) + e[None]
            out[r, inside] = np.sum(aa * _gcov(c, args, dt), axis=(1, 2), dtype=np.longdouble)
        else:
            near = ~far
            args = lag[near, None, None] + e[None]
            out[r, near] = np.sum(aa * _gcov(c, args, dt), axis=(1, 2))
            if far.any():
                ec = (e + centre).ravel()        # offsets relative to the centre
                a2 = aa.ravel()
                uf = u[far]
                acc = np.zeros(uf.size)
                for rr in range(4, 10):
                    mu = float(np.sum(a2 * ec**rr))
                    acc += _flicker_deriv(uf, rr) * mu / math.factorial(rr)
                out[r, far] = acc
    return out


def covariance_tensor(m, n_samples: int, dt: float) -> np.ndarray:
    """Exact covariance tensor T (n_tau, n_tau, 5, 5) of overlapping AVAR estimates.

    ``Cov(avar_i, avar_j) = sum_{c,d} theta_c^2 theta_d^2 T[i, j, c, d]`` for the five-term
    model (NAMES order Q, N, B, K, R) with parameters theta in rate units and seconds, for
    `n_samples` interval-mean rate samples at interval `dt` (s) and averaging factors `m`
    (tau = m dt, overlapping estimator with M = n - 2m + 1 terms). Units: u^4 per unit^4.
    See the module docstring for the formulas.
    """
    m = np.asarray(m, dtype=np.int64).ravel()
    n = int(n_samples)
    dt = float(dt)
    if m.size == 0 or np.any(m < 1) or np.any(n - 2 * m + 1 < 1):
        raise ValueError(f"covariance_tensor: every m must satisfy 1 <= m <= (n-1)/2 for "
                         f"n = {n} samples (got m = {m})")
    k = m.size
    Mv = n - 2 * m + 1
    norm = 2.0 * m.astype(float) ** 2 * Mv
    T = np.zeros((k, k, 5, 5))
    iQ, iN, iB, iK, iR = (NAMES.index(c) for c in NAMES)
    smooth = [iN, iB, iK]
    for i in range(k):
        for j in range(i, k):
            mi, mj, Mi, Mj = int(m[i]), int(m[j]), int(Mv[i]), int(Mv[j])
            lags, w, bps = _pair_points(mi, mj, Mi, Mj)
            np_ = _npairs_lin(lags, Mi, Mj)
            C = _c_smooth(lags, mi, mj, dt)           # (3, L)
            wn = w * np_
            S = (C * wn) @ C.T                         # (3, 3) sum npairs C^c C^d
            S1 = C @ wn                                # (3,)  sum npairs C^c
            # quantization: C^Q nonzero only at breakpoints b = p mi - q mj
            bq, cq = _quant_lags(mi, mj, dt)
            ok = (bq >= -(Mi - 1)) & (bq <= Mj - 1)
            bq, cq = bq[ok], cq[ok]
            npq = _npairs(bq, Mi, Mj)
            Cb = _c_smooth(bq, mi, mj, dt)             # (3, nb)
            SQ = np.zeros((5, 5))
            SQ1 = np.zeros(5)
            for a_, ia in enumerate(smooth):
                SQ1[ia] = S1[a_]
                for b_, ib in enumerate(smooth):
                    SQ[ia, ib] = S[a_, b_]
            qq = np.sum(npq * cq * cq)
            SQ[iQ, iQ] = qq
            for a_, ia in enumerate(smooth):
                v = np.sum(npq * cq * Cb[a_])
                SQ[iQ, ia] = SQ[ia, iQ] = v
            SQ1[iQ] = np.sum(npq * cq)
            Tij = 2.0 * SQ / (norm[i] * norm[j])
            ramp = 2.0 * dt**2 * float(mi) ** 2 * float(mj) ** 2 * SQ1 / (norm[i] * norm[j])
            Tij[iR, :] += ramp
            Tij[:, iR] += ramp
            Tij[iR, iR] = 0.0
            T[i, j] = Tij
            T[j, i] = Tij
    return T


def _pairs_nonoverlapping(L, mi, mj, Mi, Mj) -> np.ndarray:
    """Exact P(L) = #{(s, t): t mj - s mi = L, 0 <= s < Mi, 0 <= t < Mj} for integer lags L."""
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


def _nonoverlap_sums(mi, mj, Mi, Mj, dt):
    """(S, S1) over (Q, N, B, K): sum over pairs of C^c C^d and of C^c, non-overlapping."""
    g = math.gcd(mi, mj)
    lo_all, hi_all = -(Mi - 1) * mi, (Mj - 1) * mj
    margin = _H_NEAR * min(mi, mj)
    n_lo = max(lo_all, -2 * mj - margin)
    n_hi = min(hi_all, 2 * mi + margin)
    first = -((-n_lo) // g) * g                   # the multiples of g in [n_lo, n_hi]
    L = np.arange(first, n_hi + 1, g, dtype=np.int64)
    P = _pairs_nonoverlapping(L, mi, mj, Mi, Mj).astype(float)
    keep = P > 0
    L, P = L[keep], P[keep]
    C = np.zeros((4, L.size))
    C[1:] = _c_smooth(L.astype(float), mi, mj, dt)            # N, B, K
    bq, cq = _quant_lags(mi, mj, dt)
    pos = np.searchsorted(L, bq.astype(np.int64))
    hit = (pos < L.size) & (L[np.minimum(pos, L.size - 1)] == bq.astype(np.int64))
    C[0, pos[hit]] = cq[hit]
    S = (C * P) @ C.T
    S1 = C @ P
    # far lags: flicker only
    width = float(max(mi, mj, margin))
    if min(Mi, Mj) <= _FEW_TERMS:
        nodes, wts = _far_by_rows(mi, mj, Mi, Mj, n_lo, n_hi, width)
    else:  # both counts large: the pair density is smooth
        kinks = [-0.5 * mj + 0.5 * mi, -0.5 * mj - (Mi - 0.5) * mi, (Mj - 0.5) * mj + 0.5 * mi,
                 (Mj - 0.5) * mj - (Mi - 0.5) * mi]
        right = _far_nodes(n_hi + 0.5 * g, hi_all + 0.5 * g, kinks, width)
        left = _far_nodes(-(n_lo - 0.5 * g), -(lo_all - 0.5 * g), [-k for k in kinks], width)
        nodes = np.concatenate([right[0], -left[0]])
        wts = np.concatenate([right[1] * _pair_density(right[0], mi, mj, Mi, Mj),
                              left[1] * _pair_density(-left[0], mi, mj, Mi, Mj)])
    if nodes.size:
        cb = _c_smooth(nodes, mi, mj, dt, comps=("B",))[0]
        S[2, 2] += np.sum(wts * cb * cb)
        S1[2] += np.sum(wts * cb)
    return S, S1


_FEW_TERMS = 64  # at most this many terms at one tau: the far sum row by row


def _far_by_rows(mi, mj, Mi, Mj, n_lo, n_hi, width):
    """Quadrature nodes and weights (pairs per unit lag included) for the far lags, one row of
    the (s, t) grid at a time along the index with fewer terms: each row's lags are an
    arithmetic progression with the other stride, whose sum beyond the exact window is the
    integral over its cells (midpoint rule, exact ends), on sub-intervals doubling away from
    the window."""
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
    units as :func:`covariance_tensor` (module docstring for the pair counts)."""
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
    iR = NAMES.index("R")
    for i in range(k):
        for j in range(i, k):
            mi, mj, Mi, Mj = int(m[i]), int(m[j]), int(Mv[i]), int(Mv[j])
            S, S1 = _nonoverlap_sums(mi, mj, Mi, Mj, dt)
            Tij = np.zeros((5, 5))
            Tij[np.ix_(idx, idx)] = 2.0 * S / (norm[i] * norm[j])
            ramp = np.zeros(5)
            ramp[idx] = 2.0 * dt**2 * float(mi) ** 2 * float(mj) ** 2 * S1 / (norm[i] * norm[j])
            Tij[iR, :] += ramp
            Tij[:, iR] += ramp
            Tij[iR, iR] = 0.0
            T[i, j] = Tij
            T[j, i] = Tij.T
    return T


def _npairs_lin(lag, Mi, Mj):
    """_npairs without the clip at zero beyond the record (linear continuation), used for the
    Euler-Maclaurin derivative points that may fall one lag past the ends."""
    return np.minimum(Mi - 1, Mj - 1 - lag) - np.maximum(0, -lag) + 1


def _quant_lags(mi, mj, dt):
    """Lags where C^Q_ij is nonzero and its values: (1/dt^2) sum_{p,q: lag = p mi - q mj} a_p a_q."""
    vals: dict[int, float] = {}
    for p in range(3):
        for q in range(3):
            b = p * mi - q * mj
            vals[b] = vals.get(b, 0.0) + _A[p] * _A[q]
    b = np.array(sorted(vals), dtype=np.int64)
    return b.astype(float), np.array([vals[x] for x in b]) / dt**2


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
            if overlapping:
                lag = np.arange(-(Mi - 1), Mj, dtype=float)
                npr = _npairs(lag, Mi, Mj)
            else:
                every = (np.arange(Mj)[None, :] * mj - np.arange(Mi)[:, None] * mi).ravel()
                lag, npr = np.unique(every, return_counts=True)
                lag, npr = lag.astype(float), npr.astype(float)
            oi = np.array([0, mi, 2 * mi], dtype=float)
            oj = np.array([0, mj, 2 * mj], dtype=float)
            e = oj[None, :] - oi[:, None]
            aa = _A[:, None] * _A[None, :]
            args = lag[:, None, None] + e[None]
            C = np.zeros((5, lag.size))
            C[0] = np.sum(aa * (args == 0), axis=(1, 2)) / dt**2
            C[2] = np.sum(aa * _flicker_exact(args), axis=(1, 2))
            args = args.astype(np.longdouble)
            C[1] = np.sum(aa * (-np.abs(args) / (2 * dt)), axis=(1, 2))
            C[3] = np.sum(aa * (dt * np.abs(args) ** 3 / 12), axis=(1, 2))
            C[3, (lag < -2 * mj) | (lag > 2 * mi)] = 0.0
            C[1, (lag < -2 * mj) | (lag > 2 * mi)] = 0.0
            S = (C * npr) @ C.T
            S1 = C @ npr
            Tij = 2 * S / (norm[i] * norm[j])
            ramp = 2.0 * dt**2 * mi**2 * mj**2 * S1 / (norm[i] * norm[j])
            Tij[4, :] += ramp
            Tij[:, 4] += ramp
            Tij[4, 4] = 0.0
            T[i, j] = Tij
    return T


@functools.lru_cache(maxsize=4)
def _flicker_exact_table(h_max: int) -> np.ndarray:
    k = np.arange(h_max + 3, dtype=np.longdouble)
    s = -4.0 / (np.pi * (4.0 * k * k - 1.0))
    S = np.concatenate([[0.0], np.cumsum(s[1:])])
    E3 = s[0] / 2 + S[: h_max + 2]
    D2 = np.concatenate([[0.0], np.cumsum(E3)])[1:]
    D1 = np.concatenate([[0.0], np.cumsum(D2)])
    G = np.concatenate([[0.0], np.cumsum(D1)])[: h_max + 1]
    return G.astype(np.float64)


def _flicker_exact(h):
    """G_B at integer h by cumulative sums only (any gauge; for the brute-force check)."""
    h = np.abs(np.rint(h)).astype(np.int64)
    return _flicker_exact_table(int(h.max()) + 1)[h]


# ------------------------------------------------------------------------------------------
# The gamma-copula likelihood (JAX)
# ------------------------------------------------------------------------------------------



def _zscore_rstar(k, x):
    """Normal score Phi^-1(P(k, x)) of a unit-scale gamma(k) variate x by Barndorff-Nielsen's
    r* = w + log(u/w)/w (saddlepoint: w the signed root deviance, u = (x - k)/sqrt(k)), with
    a Taylor series for |x/k - 1| < 1e-2 where w and u vanish."""
    eps = x / k - 1.0
    small = jnp.abs(eps) < 1e-2
    e_l = jnp.where(small, 0.1, eps)
    w = jnp.sign(e_l) * jnp.sqrt(2.0 * k * (e_l - jnp.log1p(e_l)))
    r_large = w + jnp.log(jnp.sqrt(k) * e_l / w) / w
    e = jnp.where(small, eps, 0.0)
    g2 = 1 - 2 * e / 3 + e**2 / 2 - 2 * e**3 / 5 + e**4 / 3 - 2 * e**5 / 7 + e**6 / 4
    g = jnp.sqrt(g2)
    lng_over_e = -1 / 3 + 5 * e / 36 - 23 * e**2 / 270 + 11 * e**3 / 180
    r_small = jnp.sqrt(k) * e * g - lng_over_e / (jnp.sqrt(k) * g)
    return jnp.where(small, r_small, r_large)


_SERIES_TERMS = 80   # enough for a <= 50, x < a + 1 (terms fall like exp(-n^2 / 2a))
_CF_TERMS = 40      # modified Lentz continued fraction, x >= a + 1, a <= 50


def _gamma_pq(a, x):
    """Regularised incomplete gammas (P, Q) for a <= SHAPE_EXACT with fixed iteration counts
    (Numerical Recipes 6.2: the series for x < a + 1, the continued fraction otherwise; the
    other one as 1 minus it, so the smaller tail is always the accurate one). JAX's own
    gammainc runs a data-dependent loop that costs ~1 ms per ensemble here."""
    lead = -x + a * jnp.log(x) - jax.scipy.special.gammaln(a)
    use_series = x < a + 1.0

    def series_body(i, carry):
        term, total = carry
        term = term * x / (a + i)
        return term, total + term

    t0 = 1.0 / a
    _, ssum = jax.lax.fori_loop(1, _SERIES_TERMS, series_body, (t0, t0), unroll=4)
    p_series = jnp.exp(lead) * ssum
    tiny = 1e-300
    b0 = x + 1.0 - a
    d0 = 1.0 / jnp.where(jnp.abs(b0) < tiny, tiny, b0)

    def cf_body(i, carry):
        b, c, d, h = carry
        an = -i * (i - a)
        b = b + 2.0
        d = an * d + b
        d = jnp.where(jnp.abs(d) < tiny, tiny, d)
        c = b + an / c
        c = jnp.where(jnp.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        return b, c, d, h * d * c

    _, _, _, h = jax.lax.fori_loop(1, _CF_TERMS, cf_body, (b0, jnp.full_like(x, 1.0 / tiny), d0, d0),
                                  unroll=4)
    q_cf = jnp.exp(lead) * h
    p = jnp.where(use_series, p_series, 1.0 - q_cf)
    q = jnp.where(use_series, 1.0 - p_series, q_cf)
    return p, q


def _zscore(k, x, ex_idx):
    """Phi^-1 of the gamma(k, 1) cdf at x: r* everywhere, replaced by the exact incomplete
    gamma (ndtri(P) in the lower tail, -ndtri(Q) in the upper) where k <= SHAPE_EXACT among
    the columns `ex_idx` (the taus whose shape can be that small; chosen once per dataset)."""
    exact_all = k <= SHAPE_EXACT
    kr = jnp.where(exact_all, 1e3, k)
    xr = jnp.where(exact_all, 1e3, x)
    z = _zscore_rstar(kr, xr)
    if ex_idx.shape[0] == 0:
        return z
    ks, xs = k[ex_idx], x[ex_idx]
    exact = ks <= SHAPE_EXACT
    p, q = _gamma_pq(jnp.where(exact, ks, 1.0), jnp.where(exact, xs, 1.0))
    z_exact = jnp.where(p < 0.5, jax.scipy.special.ndtri(p), -jax.scipy.special.ndtri(q))
    return z.at[ex_idx].set(jnp.where(exact, z_exact, z[ex_idx]))


def _moments(v, T, U):
    """Mean (n,) and covariance (n, n) of the AVAR estimates for squared parameters v (5,)."""
    mu = U @ v
    V = jnp.einsum("ijcd,c,d->ij", T, v, v)
    return mu, V


def _loglik_one(x, T, U, avar, P, ex_idx):
    v = (10.0 ** (2.0 * x)) @ P
    mu, V = _moments(v, T, U)
    var = jnp.diagonal(V)
    sd = jnp.sqrt(var)
    R = V / (sd[:, None] * sd[None, :])
    k = mu * mu / var
    scale = var / mu
    xs = avar / scale
    log_pdf = ((k - 1.0) * jnp.log(avar) - xs - jax.scipy.special.gammaln(k)
               - k * jnp.log(scale))
    z = _zscore(k, xs, ex_idx)
    L = jnp.linalg.cholesky(R)
    y = jax.scipy.linalg.solve_triangular(L, z, lower=True)
    log_copula = -0.5 * jnp.dot(y, y) - jnp.sum(jnp.log(jnp.diagonal(L))) + 0.5 * jnp.dot(z, z)
    total = log_copula + jnp.sum(log_pdf)
    return jnp.where(jnp.isfinite(total), total, -jnp.inf)


@jax.jit
def _loglik_batch(x, T, U, avar, P, ex_idx):
    return jax.vmap(_loglik_one, in_axes=(0, None, None, None, None, None))(x, T, U, avar, P,
                                                                            ex_idx)


_value_and_grad = jax.jit(jax.value_and_grad(_loglik_one))


@dataclasses.dataclass(frozen=True, eq=False)
class AvarLikelihood:
    """Gamma-copula likelihood of an AVAR curve (see the module docstring).

    Fields: ``tau`` (n_tau,) s, ``m`` averaging factors, ``n_samples``, ``dt`` (s), ``T`` the
    covariance tensor (n_tau, n_tau, 5, 5), ``U`` (n_tau, 5) unit curves (u^2 per unit^2),
    ``avar`` the observed AVAR (u^2) or None (a model for predictive draws only), ``names``
    the sampled parameters (their log10 values are the likelihood's argument; the other
    components are fixed at zero).
    """

    tau: np.ndarray
    m: np.ndarray
    n_samples: int
    dt: float
    T: np.ndarray
    U: np.ndarray
    avar: np.ndarray | None
    names: tuple
    overlapping: bool = True
    _dev: Any = dataclasses.field(default=None, repr=False)

    @classmethod
    def build(cls, tau, n_samples: int, dt: float, *, avar=None, names=NAMES,
              overlapping: bool = True, mask=None) -> AvarLikelihood:
        """Tensor and unit curves for taus `tau` (s, multiples of `dt`) of `n_samples` samples,
        for the overlapping (default) or the non-overlapping estimator. `mask`: None (no gaps)
        or the (n_samples,) boolean sample mask of a gapped record (True where present): the
        tensor then counts the surviving windows (:mod:`noisefit.avar_gaps`)."""
        tau = np.asarray(tau, dtype=float).ravel()
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt} must be a positive number of seconds")
        m = np.rint(tau / dt).astype(np.int64)
        if np.any(m < 1) or np.any(np.abs(m * dt - tau) > 1e-8 * tau):
            raise ValueError("tau must be positive integer multiples of dt")
        names = tuple(names)
        bad = [n for n in names if n not in NAMES]
        if bad:
            raise ValueError(f"names {bad} are not noise parameters; use letters of 'QNBKR'")
        if avar is not None:
            avar = np.asarray(avar, dtype=float).ravel()
            if avar.shape != tau.shape:
                raise ValueError(f"avar has shape {avar.shape}; it must match tau {tau.shape}")
            if not np.all(np.isfinite(avar) & (avar > 0)):
                raise ValueError("avar must be positive and finite at every tau")
        overlapping = bool(overlapping)
        if mask is not None:
            from noisefit.avar_gaps import covariance_tensor_gapped

            mask = np.asarray(mask, dtype=bool).ravel()
            if mask.size != int(n_samples):
                raise ValueError(f"mask has {mask.size} samples; n_samples is {n_samples}")
            T = covariance_tensor_gapped(m, mask, dt, overlapping=overlapping)
        else:
            T = (covariance_tensor(m, n_samples, dt) if overlapping
                 else covariance_tensor_nonoverlapping(m, n_samples, dt))
        U = unit_curves(m * dt, dt)  # the same mean for both estimators
        return cls(tau=m * dt, m=m, n_samples=int(n_samples), dt=dt, T=T, U=U, avar=avar,
                   names=names, overlapping=overlapping)

    @classmethod
    def from_av(cls, av, names=NAMES) -> AvarLikelihood:
        """The likelihood of a one-channel AllanVariance `av` (overlapping or not, as
        ``av.overlapping`` says)."""
        if np.ndim(av.avar) != 1:
            raise ValueError("AvarLikelihood.from_av: av has several channels; pass av.channel(i)")
        mask = None
        if getattr(av, "missing", 0) and getattr(av, "runs", None) is not None:
            from noisefit.avar_gaps import present_mask  # gaps: count the surviving windows

            mask = present_mask(av.runs, av.n_samples)
        return cls.build(av.tau, av.n_samples, av.dt, avar=av.avar, names=names,
                         overlapping=getattr(av, "overlapping", True), mask=mask)

    # ---- JAX side ----------------------------------------------------------------------
    @property
    def _placement(self) -> np.ndarray:
        P = np.zeros((len(self.names), 5))
        for r, n in enumerate(self.names):
            P[r, NAMES.index(n)] = 1.0
        return P

    def _device(self):
        if self._dev is None:
            if self.avar is None:
                raise ValueError("this AvarLikelihood has no observed avar (a predictive model); "
                                 "build it with avar=...")
            dev = tuple(jnp.asarray(a) for a in (self.T, self.U, self.avar, self._placement))
            dev = dev + (jnp.asarray(self._exact_columns(), dtype=jnp.int32),)
            object.__setattr__(self, "_dev", dev)
        return self._dev

    def _exact_columns(self) -> np.ndarray:
        """Taus whose gamma shape can fall below SHAPE_EXACT: the smallest shape over the
        pure components (each alone), with a x2 margin."""
        idx = [NAMES.index(n) for n in self.names if n != "R"]  # R alone has no spread
        if not idx:
            return np.arange(0)
        shapes = []
        for c in idx:
            v = np.zeros(5)
            v[c] = 1.0
            mu = self.U @ v
            var = np.einsum("iicd,c,d->i", self.T, v, v)
            shapes.append(mu * mu / var)
        kmin = np.min(shapes, axis=0)
        return np.flatnonzero(kmin <= 2 * SHAPE_EXACT)

    def log_likelihood(self, x) -> np.ndarray:
        """log L at log10 parameters `x` (shape (W, d) or (d,), order :attr:`names`) ->
        (W,) NumPy array (or a float). -inf where it cannot be evaluated, never NaN."""
        x = np.asarray(x, dtype=float)
        one = x.ndim == 1
        xb = np.atleast_2d(x)
        if xb.shape[1] != len(self.names):
            raise ValueError(f"x has {xb.shape[1]} columns; expected {len(self.names)} "
                             f"({self.names})")
        out = np.asarray(_loglik_batch(jnp.asarray(xb), *self._device()))
        return float(out[0]) if one else out

    def __call__(self, x) -> np.ndarray:
        return self.log_likelihood(x)

    def batch(self, x) -> np.ndarray:
        """The vectorised log-likelihood without argument checks: (W, d) float64 NumPy array
        of log10 parameters -> (W,) NumPy array (what the sampler calls every step)."""
        return np.asarray(_loglik_batch(x, *self._device()))

    def value_and_grad(self, x) -> tuple[float, np.ndarray]:
        """log L and its gradient (JAX autodiff) at one log10 point `x` (d,)."""
        dev = self._device()
        v, g = _value_and_grad(jnp.asarray(np.asarray(x, dtype=float)), *dev)
        return float(v), np.asarray(g)

    def log_likelihood_params(self, params: NoiseParams) -> float:
        """log L at NoiseParams (the sampled names must be > 0)."""
        vals = np.array([getattr(params.filled(), n) for n in self.names], dtype=float)
        if np.any(vals <= 0):
            raise ValueError(f"parameters {self.names} must be > 0 (the likelihood is over log10)")
        return self.log_likelihood(np.log10(vals))

    # ---- NumPy side --------------------------------------------------------------------
    def _v(self, theta) -> np.ndarray:
        """Squared parameters (S, 5) from linear parameters theta (S, 5) NAMES order."""
        return np.atleast_2d(np.asarray(theta, dtype=float)) ** 2

    def moments(self, theta):
        """Mean (S, n) and covariance (S, n, n) of the AVAR estimates (u^2, u^4) at linear
        parameters `theta` (S, 5) in NAMES order."""
        v = self._v(theta)
        mu = v @ self.U.T
        V = np.einsum("ijcd,sc,sd->sij", self.T, v, v)
        return mu, V

    def marginal_cdf(self, theta, obs) -> np.ndarray:
        """(S, n) gamma-marginal cdf P(avar_i <= obs_i | theta_s)."""
        mu, V = self.moments(theta)
        var = np.diagonal(V, axis1=1, axis2=2)
        k = mu * mu / var
        return scipy.special.gammainc(k, np.asarray(obs)[None, :] * mu / var)

    def replicate(self, theta, seed=None) -> np.ndarray:
        """(S, n) replicated AVAR curves: one draw of the gamma-copula per row of `theta`
        (linear parameters (S, 5), NAMES order)."""
        from noisefit.validation import as_generator

        rng = as_generator(seed)
        mu, V = self.moments(theta)
        var = np.diagonal(V, axis1=1, axis2=2)
        sd = np.sqrt(var)
        R = V / (sd[:, :, None] * sd[:, None, :])
        R = R + 1e-12 * np.eye(R.shape[1])[None]
        L = np.linalg.cholesky(R)
        z = np.einsum("sij,sj->si", L, rng.standard_normal(mu.shape))
        k = mu * mu / var
        scale = var / mu
        lower = scipy.stats.gamma.ppf(scipy.special.ndtr(z), k)
        upper = scipy.stats.gamma.isf(scipy.special.ndtr(-z), k)
        return np.where(z < 0, lower, upper) * scale

    def debug(self, x) -> dict:
        """Evaluate the likelihood's pieces at one log10 point `x` in NumPy/SciPy and say
        which one is not finite (``reason``)."""
        x = np.asarray(x, dtype=float).ravel()
        theta = np.zeros(5)
        for r, n in enumerate(self.names):
            theta[NAMES.index(n)] = 10.0 ** x[r]
        mu, V = (a[0] for a in self.moments(theta[None]))
        out: dict[str, Any] = {"theta": dict(zip(NAMES, theta)), "mean": mu, "cov": V}
        var = np.diag(V)
        out["var"] = var
        reason = []
        if not np.all(np.isfinite(mu) & (mu > 0)):
            reason.append("mean not finite/positive (all sampled terms zero or overflow?)")
        if not np.all(np.isfinite(var) & (var > 0)):
            reason.append("variance not finite/positive")
        with np.errstate(all="ignore"):
            k = mu * mu / var
            scale = var / mu
            xs = self.avar / scale
            p = scipy.special.gammainc(k, xs)
            q = scipy.special.gammaincc(k, xs)
            z = np.where(p < 0.5, scipy.special.ndtri(p), -scipy.special.ndtri(q))
            log_pdf = scipy.stats.gamma.logpdf(self.avar, k, scale=scale)
        out.update(shape=k, scale=scale, u=p, z=z, log_pdf=log_pdf)
        if not np.all(np.isfinite(z)):
            bad = np.flatnonzero(~np.isfinite(z))
            reason.append(f"normal score infinite at tau = {self.tau[bad]} (observed AVAR "
                          "beyond ~37 sigma of the model)")
        try:
            sdv = np.sqrt(var)
            Rm = V / np.outer(sdv, sdv)
            Lc = np.linalg.cholesky(Rm)
            y = np.linalg.solve(Lc, z)
            out["log_copula"] = float(-0.5 * y @ y - np.sum(np.log(np.diag(Lc))) + 0.5 * z @ z)
        except np.linalg.LinAlgError:
            reason.append("correlation matrix not positive definite")
            out["log_copula"] = -np.inf
        out["log_likelihood"] = float(out["log_copula"] + np.sum(log_pdf))
        out["jax_log_likelihood"] = self.log_likelihood(x) if self.avar is not None else None
        out["reason"] = "; ".join(reason) if reason else "finite"
        return out


# ------------------------------------------------------------------------------------------
# Public per-lag pieces (used by noisefit.avar_gaps)
# ------------------------------------------------------------------------------------------

def lag_covariance(lag, mi: int, mj: int, dt: float, components: str = "QNBK") -> np.ndarray:
    """``C^c_ij(lag) = Cov(z_{i,k}, z_{j,k+lag})`` per unit squared parameter at integer lags
    (second differences of ``x = cumsum(y)`` at factors `mi`, `mj`; rate-sum units, module
    docstring): rows in `components` order (letters of "QNBK"), shape (len(components), L).
    N, K and Q vanish outside ``[-2 mj, 2 mi]``; flicker (B) far out by its multipole series."""
    lag = np.asarray(lag, dtype=float).ravel()
    mi, mj, dt = int(mi), int(mj), float(dt)
    smooth = tuple(c for c in components if c in "NBK")
    out = np.zeros((len(components), lag.size))
    if smooth:
        cs = _c_smooth(lag, mi, mj, dt, comps=smooth)
        for r, c in enumerate(components):
            if c in smooth:
                out[r] = cs[smooth.index(c)]
    if "Q" in components:
        bq, cq = _quant_lags(mi, mj, dt)
        li = np.rint(lag).astype(np.int64)
        pos = np.searchsorted(bq.astype(np.int64), li)
        pos = np.minimum(pos, bq.size - 1)
        hit = bq.astype(np.int64)[pos] == li
        out[components.index("Q"), hit] = cq[pos[hit]]
    return out


def flicker_gcov_exact(h) -> np.ndarray:
    """G_B at integer lags h by cumulative sums only (any gauge; for brute-force checks)."""
    return _flicker_exact(np.asarray(h))
