"""The joint covariance tensor of overlapping AVAR, MVAR and HVAR estimates (issue 15).

The three estimators average squares of a linear filter of ``x = cumsum(y)`` (rate-sum units,
``theta = dt x``; for clock data x is the phase over dt) over overlapping windows k:

* AVAR at ``tau = m dt`` (NIST SP 1065 eq. (11)): ``u_k = z_k``, the second difference
  ``z_k = x[k + 2m] - 2 x[k + m] + x[k]``, ``M = n - 2m + 1`` windows;
* MVAR (SP 1065 eq. (14)): ``u_k = (1/m) sum_{a=0}^{m-1} z_{k+a}``, the second difference
  averaged over m positions, ``M = n - 3m + 2`` windows (``N - 3m + 1`` for the N = n + 1
  phase points);
* HVAR (SP 1065 eq. (18)): ``u_k = z_{k+m} - z_k``, the third difference
  ``x[k + 3m] - 3 x[k + 2m] + 3 x[k + m] - x[k]``, ``M = n - 3m + 1`` windows;

and ``var = sum_k u_k^2 / (2 m^2 M)`` (AVAR, MVAR: a ramp's mean ``mu = R dt m^2`` gives
``R^2 tau^2 / 2`` for both) or ``sum_k u_k^2 / (6 m^2 M)`` (HVAR, where the ramp's mean is
0). So each ``u_k = sum_a alpha_a z_{k+a}`` is a combination of the second differences
(alpha: 1 at 0; 1/m at 0..m-1; -1 at 0 and +1 at m), and the per-lag covariance of two of
them is the second-difference covariance smoothed by both weight sequences

    D_ij(lag) = Cov(u_{i,k}, u_{j,k+lag}) = sum_a sum_b alpha_a beta_b C_ij(lag + b - a),

with ``C_ij`` of :func:`noisefit.avar_lagcov.lag_covariance` (Q, N, B, K) and flicker PM's
nine-term sum of its generalised covariance (:func:`noisefit.theory_flicker_pm.flicker_pm_gcov`,
exact at every integer lag). For Gaussian data (Isserlis; the "2 tr(A S B S)" of two
quadratic forms) with the ramp's deterministic mean,

    Cov(var_i, var_j) = sum_lag npairs(lag) [2 D_ij(lag)^2 + 4 mu_i mu_j D_ij(lag)] / (norm_i norm_j),

``norm = 2 m^2 M`` (``6 m^2 M`` and ``mu = 0`` for HVAR) and ``npairs(lag) = #{(k, l): l - k =
lag, k < M_i, l < M_j}`` (a trapezoid), the structure of :mod:`noisefit.avar_tensor`, assembled by its
:func:`~noisefit.avar_tensor.tensor_block`. Here the sum runs over *every* integer lag: C is
evaluated on the integer grid and MVAR's boxcars are cumulative sums (extended precision),
so the approximations are lag_covariance's own (flicker FM far out by its multipole series,
1e-13) and flicker PM's cut below. Q, N and K vanish outside ``[-2 m_j - s_j, 2 m_i + s_i]``
(s the largest offset a, :func:`filter_span`); flicker FM (B) reaches every lag; flicker
PM's C, a fourth difference of ``-ln|h| / (4 pi^2 dt^2)``, falls as ``lag^-4`` and is summed
to :data:`FPM_REACH` ``(m_i + m_j)`` lags past that support (beyond, under 1e-13 of its peak).
The cost is one evaluation of flicker FM's C per lag of the record and per pair of factors
(shared by the estimators at the same pair), about 0.5 s at n = 2^17 on one core; without
flicker FM it scales with the factors (up to the record).

Components and units: the tensor's slots are Q, N, B, K, R (NAMES order, per unit squared
parameter) and, with ``f_h``, flicker PM in slot 5 per unit h1 (u^2 s^2), so that
``Cov = sum_cd v_c v_d T[i, j, c, d]`` with ``v = (Q^2, N^2, B^2, K^2, R^2, h1)``; units u^4.
Flicker PM's bandwidth must be the Nyquist frequency ``1/(2 dt)``
(:func:`noisefit.avar_flicker_pm.check_nyquist_fh`), the process the generator draws.
Tested against the brute-force ``2 tr(A S B S)`` on small records and by Monte Carlo
(tests/test_mvar_tensor.py).
"""

from __future__ import annotations

import numpy as np

from noisefit.avar_flicker_pm import check_nyquist_fh
from noisefit.avar_lagcov import lag_covariance, second_difference_offsets
from noisefit.avar_tensor import pair_counts, tensor_block
from noisefit.params import NAMES
from noisefit.theory_flicker_pm import flicker_pm_gcov

__all__ = ["ESTIMATORS", "FPM_REACH", "window_count", "filter_span",
           "smoothed_lag_covariance",
           "joint_tensor"]

ESTIMATORS = ("avar", "mvar", "hvar")
"""The estimators of the joint tensor: overlapping AVAR, MVAR and HVAR (Hadamard)."""
_COMPACT = "QNK"       # components with compact C (zero outside [-2 mj, 2 mi])
FPM_REACH = 1000
"""Flicker PM's C_ij falls as ``~ m^4 / (pi^2 lag^4)``: beyond ``FPM_REACH (m_i + m_j)`` lags
past the compact support it is below 1e-13 of its peak, and those lags are left out."""


def window_count(kind: str, m, n_samples: int) -> np.ndarray:
    """Windows M averaged by estimator `kind` ("avar": ``n - 2m + 1``, "mvar": ``n - 3m +
    2``, "hvar": ``n - 3m + 1``) at factors `m` for `n_samples` rate samples (n + 1 phase
    points)."""
    m = np.asarray(m, dtype=np.int64)
    if kind == "avar":
        return int(n_samples) - 2 * m + 1
    if kind == "mvar":
        return int(n_samples) - 3 * m + 2
    if kind == "hvar":
        return int(n_samples) - 3 * m + 1
    raise ValueError(f"kind = {kind!r}; use one of {ESTIMATORS}")


def filter_span(kind: str, m: int) -> int:
    """The largest offset a of estimator `kind`'s weights on the second differences at
    factor `m` (``u_k = sum_a alpha_a z_{k+a}``): 0 (AVAR), m - 1 (MVAR), m (HVAR)."""
    if kind not in ESTIMATORS:
        raise ValueError(f"kind = {kind!r}; use one of {ESTIMATORS}")
    return {"avar": 0, "mvar": int(m) - 1, "hvar": int(m)}[kind]


def _norm(kind: str, m: int, n: int) -> float:
    """``var = sum_k u_k^2 / norm``: 2 m^2 M (AVAR, MVAR), 6 m^2 M (HVAR)."""
    return (6.0 if kind == "hvar" else 2.0) * float(m) ** 2 * float(window_count(kind, m, n))


def _flicker_pm_c(grid, mi, mj, g):
    """Flicker PM's C_ij (per h1) at integer lags `grid`: the nine-term sum of its exact G,
    tabulated in `g` (``g[h] = G(h)``, h = 0 .. beyond every argument)."""
    e, aa = second_difference_offsets(mi, mj)
    idx = np.abs(grid.astype(np.int64)[:, None] + e.astype(np.int64).ravel()[None, :])
    return g[idx] @ aa.ravel()


def _c_columns(lo, hi, mi, mj, dt, comps, g):
    """(r, hi - lo + 1) C^c_ij at the integer lags lo..hi, rows in `comps` order (letters of
    QNBK, and "F" for flicker PM, its G tabulated in `g`); the compact ones only where they
    can be nonzero."""
    grid = np.arange(lo, hi + 1, dtype=float)
    out = np.zeros((len(comps), grid.size))
    inside = (grid >= -2 * mj) & (grid <= 2 * mi)
    compact = "".join(c for c in comps if c in _COMPACT)
    if compact and inside.any():
        C = lag_covariance(grid[inside], mi, mj, dt, compact)
        for r, c in enumerate(compact):
            out[comps.index(c), inside] = C[r]
    if "B" in comps:
        out[comps.index("B")] = lag_covariance(grid, mi, mj, dt, "B")[0]
    if "F" in comps:
        out[comps.index("F")] = _flicker_pm_c(grid, mi, mj, g)
    return out


def _box(C, m):
    """``(1/m) sum_{b<m} C(u + b)`` along the last axis (cumulative sums, extended precision)."""
    cs = np.concatenate([np.zeros((C.shape[0], 1), dtype=np.longdouble),
                         np.cumsum(C.astype(np.longdouble), axis=1)], axis=1)
    return ((cs[:, m:] - cs[:, :-m]) / float(m)).astype(np.float64)


def smoothed_lag_covariance(C, ki: str, mi: int, kj: str, mj: int) -> np.ndarray:
    """``D(l) = sum_a sum_b alpha_a beta_b C(l + b - a)`` (module docstring) for estimator
    `ki` at factor `mi` against `kj` at `mj` (alpha, beta their weights on the second
    differences: 1 at 0 for AVAR, 1/m at 0..m-1 for MVAR, -1 at 0 and +1 at m for HVAR),
    from `C` (r, G) on the consecutive integer lags ``lo - span_i .. hi + span_j``
    (:func:`filter_span`); returns D (r, G - span_i - span_j) on ``lo .. hi``."""
    C = np.asarray(C, dtype=np.float64)
    if kj == "mvar" and mj > 1:
        C = _box(C, mj)                                  # sum_b beta_b C(u + b)
    elif kj == "hvar":
        C = C[:, mj:] - C[:, :-mj]
    if ki == "mvar" and mi > 1:
        return _box(C, mi)                               # sum_a alpha_a E(l - a)
    if ki == "hvar":
        return C[:, :-mi] - C[:, mi:]
    return C


def _reach(comps, mi, mj):
    """How far (lags) beyond the compact support a column can matter: every lag for flicker
    FM (its 1/lag^2 tail); ``FPM_REACH (m_i + m_j)`` for flicker PM alone (module docstring);
    none for Q, N, K."""
    if "B" in comps:
        return None
    return FPM_REACH * (mi + mj) if "F" in comps else 0


class _ColumnCache:
    """C^c_ij on the lags ``-H..H`` of the last unordered pair of factors, shared by every
    estimator pair at those factors (``C_ji(lag) = C_ij(-lag)``); H covers the widest window
    any estimator pair there needs (boxcar widths up to max(mi, mj))."""

    def __init__(self, n, dt, comps, g):
        self.n, self.dt, self.comps, self.g = n, dt, comps, g
        self.key, self.C, self.H = None, None, 0

    def get(self, mi, mj, lo, hi):
        a, b = min(mi, mj), max(mi, mj)
        if self.key != (a, b):
            reach = _reach(self.comps, a, b)
            H = self.n + b if reach is None else min(self.n + b, 4 * b + reach + 1)
            self.key, self.H = (a, b), H
            self.C = _c_columns(-H, H, a, b, self.dt, self.comps, self.g)
        C, H = self.C, self.H
        if (mi, mj) != (a, b):
            C = C[:, ::-1]
        return C[:, lo + H: hi + H + 1]


def _pair_sums(cache, ki, mi, kj, mj, n):
    """(S, S1): ``sum npairs D^c D^d`` and ``sum npairs D^c`` over the lags where D can be
    nonzero (:func:`_reach`) for estimator `ki` at factor `mi` against `kj` at `mj`."""
    si, sj = filter_span(ki, mi), filter_span(kj, mj)
    Mi, Mj = int(window_count(ki, mi, n)), int(window_count(kj, mj, n))
    lo, hi = -(Mi - 1), Mj - 1
    reach = _reach(cache.comps, mi, mj)
    if reach is not None:
        lo = max(lo, -2 * mj - sj - reach)
        hi = min(hi, 2 * mi + si + reach)
    C = cache.get(mi, mj, lo - si, hi + sj)
    D = smoothed_lag_covariance(C, ki, mi, kj, mj)
    w = pair_counts(np.arange(lo, hi + 1, dtype=float), Mi, Mj)
    return (D * w) @ D.T, D @ w


def _check_factors(m, kind, n):
    m = np.asarray(m, dtype=np.int64).ravel()
    if np.any(m < 1) or np.any(window_count(kind, m, n) < 1):
        top = {"avar": (n - 1) // 2, "mvar": (n + 1) // 3, "hvar": n // 3}[kind]
        raise ValueError(f"joint_tensor: {kind} factors must satisfy 1 <= m <= {top} for "
                         f"n = {n} samples (got {m})")
    return m


def _components(components: str, f_h, dt) -> str:
    """The column letters: those of `components` in QNBK order, then "F" with a bandwidth."""
    bad = [c for c in components if c not in "QNBK"]
    if bad:
        raise ValueError(f"components {components!r}: use letters of 'QNBK' (R enters through "
                         "its cross terms, flicker PM through f_h)")
    comps = "".join(c for c in "QNBK" if c in components)
    if f_h is not None:
        check_nyquist_fh(f_h, dt)
        comps += "F"
    return comps


def joint_tensor(m_avar, m_mvar, n_samples: int, dt: float, *, m_hvar=(),
                 f_h: float | None = None, components: str = "QNBK") -> np.ndarray:
    """Covariance tensor T (k, k, 5 or 6, 5 or 6) of the overlapping AVAR estimates at
    factors `m_avar`, then the overlapping MVAR estimates at `m_mvar`, then the overlapping
    HVAR estimates at `m_hvar` (k of them in all), for `n_samples` interval-mean rate samples
    at interval `dt` (s): ``Cov(est_i, est_j) = sum_cd v_c v_d T[i, j, c, d]`` with ``v =
    (Q^2, N^2, B^2, K^2, R^2)`` (rate units; u^4 per unit^4) and, where the bandwidth `f_h`
    (Hz, = 1/(2 dt)) is given, flicker PM's h1 in slot 5. The ramp R has cross terms with
    AVAR and MVAR and none with HVAR (its third differences vanish). `components`: the
    Gaussian terms whose columns are computed (letters of "QNBK"; the others' slots stay 0,
    e.g. "QN" skips flicker FM's every-lag sums). Module docstring for the formulas."""
    n, dt = int(n_samples), float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} must be a positive number of seconds")
    comps = _components(components, f_h, dt)
    est = [(kind, int(m)) for kind, ms in zip(ESTIMATORS, (m_avar, m_mvar, m_hvar))
           for m in _check_factors(ms, kind, n)]
    if not est:
        raise ValueError("joint_tensor: give at least one factor (m_avar, m_mvar or m_hvar)")
    ncomp, iR = (5 if f_h is None else 6), NAMES.index("R")
    idx = [NAMES.index(c) if c != "F" else 5 for c in comps]
    g = None
    if f_h is not None:
        mmax = max(m for _, m in est)
        g = flicker_pm_gcov(np.arange(n + 8 * mmax + 2, dtype=float), f_h, dt)
    cache = _ColumnCache(n, dt, comps, g)
    T = np.zeros((len(est), len(est), ncomp, ncomp))
    pairs = [(i, j) for i in range(len(est)) for j in range(i, len(est))]
    pairs.sort(key=lambda p: sorted((est[p[0]][1], est[p[1]][1])))   # one C per factor pair
    for i, j in pairs:
        (ki, mi), (kj, mj) = est[i], est[j]
        S, S1 = _pair_sums(cache, ki, mi, kj, mj, n)
        Tij = tensor_block(S, S1, idx, ncomp, mi, mj, dt, _norm(ki, mi, n), _norm(kj, mj, n))
        if "hvar" in (ki, kj):
            Tij[iR, :] = Tij[:, iR] = 0.0
        T[i, j] = T[j, i] = Tij
    return T
