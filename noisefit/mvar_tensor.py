"""The joint covariance tensor of overlapping AVAR and MVAR estimates (issue 15).

Both estimators average squares of a linear filter of ``x = cumsum(y)`` (rate-sum units,
``theta = dt x``; for clock data x is the phase over dt) over overlapping windows k:

* AVAR at ``tau = m dt`` (NIST SP 1065 eq. (11)): ``u_k = z_k``, the second difference
  ``z_k = x[k + 2m] - 2 x[k + m] + x[k]``, ``M = n - 2m + 1`` windows;
* MVAR (SP 1065 eq. (14)): ``u_k = (1/m) sum_{a=0}^{m-1} z_{k+a}``, the second difference
  averaged over m positions, ``M = n - 3m + 2`` windows (``N - 3m + 1`` for the N = n + 1
  phase points);

and ``var = sum_k u_k^2 / (2 m^2 M)`` (so that a ramp's mean ``mu = R dt m^2`` gives
``R^2 tau^2 / 2`` for both). Write w = 1 (AVAR) or m (MVAR) for the boxcar width. The
per-lag covariance of two such filters is the boxcar-smoothed second-difference covariance

    D_ij(lag) = Cov(u_{i,k}, u_{j,k+lag}) = 1/(w_i w_j) sum_{a<w_i} sum_{b<w_j} C_ij(lag + b - a),

with ``C_ij`` of :func:`noisefit.avar_lagcov.lag_covariance` (Q, N, B, K) and flicker PM's
nine-term sum of its generalised covariance (:func:`noisefit.theory_flicker_pm.flicker_pm_gcov`,
exact at every integer lag). For Gaussian data (Isserlis; the "2 tr(A S B S)" of two
quadratic forms) with the ramp's deterministic mean,

    Cov(var_i, var_j) = sum_lag npairs(lag) [2 D_ij(lag)^2 + 4 mu_i mu_j D_ij(lag)] / (norm_i norm_j),

``norm = 2 m^2 M`` and ``npairs(lag) = #{(k, l): l - k = lag, k < M_i, l < M_j}`` (a trapezoid),
the structure of :mod:`noisefit.avar_tensor`, assembled by its
:func:`~noisefit.avar_tensor.tensor_block`. Here the sum runs over *every* integer lag: C is
evaluated on the integer grid and the two boxcars are cumulative sums (extended precision),
so the only approximation is lag_covariance's own (flicker FM far out by its multipole
series, 1e-13). Q, N and K vanish outside ``[-2 m_j - w_j + 1, 2 m_i + w_i - 1]``; flicker
FM (B) and flicker PM reach every lag. The cost is one evaluation of flicker FM's C per lag of
the record and per pair of factors (shared by the estimators at the same pair), about 0.5 s
at n = 2^17; flicker-free models are cheap.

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
from noisefit.avar_tensor import tensor_block
from noisefit.params import NAMES
from noisefit.theory_flicker_pm import flicker_pm_gcov

__all__ = ["ESTIMATORS", "window_count", "boxcar_width", "smoothed_lag_covariance",
           "joint_tensor"]

ESTIMATORS = ("avar", "mvar")
"""The estimators of the joint tensor: overlapping AVAR and overlapping (modified) MVAR."""
_COMPACT = "QNK"       # components with compact C (zero outside [-2 mj, 2 mi])


def window_count(kind: str, m, n_samples: int) -> np.ndarray:
    """Windows M averaged by estimator `kind` ("avar": ``n - 2m + 1``, "mvar": ``n - 3m +
    2``) at factors `m` for `n_samples` rate samples (n + 1 phase points)."""
    m = np.asarray(m, dtype=np.int64)
    if kind == "avar":
        return int(n_samples) - 2 * m + 1
    if kind == "mvar":
        return int(n_samples) - 3 * m + 2
    raise ValueError(f"kind = {kind!r}; use one of {ESTIMATORS}")


def boxcar_width(kind: str, m: int) -> int:
    """The boxcar width w of estimator `kind` at factor `m`: 1 (AVAR) or m (MVAR)."""
    if kind not in ESTIMATORS:
        raise ValueError(f"kind = {kind!r}; use one of {ESTIMATORS}")
    return 1 if kind == "avar" else int(m)


def _flicker_pm_c(grid, mi, mj, dt, f_h):
    """Flicker PM's C_ij (per h1) at integer lags `grid`: the nine-term sum of its exact G."""
    e, aa = second_difference_offsets(mi, mj)
    hmax = int(np.max(np.abs(grid))) + 2 * max(mi, mj) + 1
    g = flicker_pm_gcov(np.arange(hmax + 1, dtype=float), f_h, dt)
    idx = np.abs(grid.astype(np.int64)[:, None] + e.astype(np.int64).ravel()[None, :])
    return g[idx] @ aa.ravel()


def _c_columns(lo, hi, mi, mj, dt, comps, f_h):
    """(r, hi - lo + 1) C^c_ij at the integer lags lo..hi, rows in `comps` order (letters of
    QNBK, and "F" for flicker PM); the compact ones only where they can be nonzero."""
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
        out[comps.index("F")] = _flicker_pm_c(grid, mi, mj, dt, f_h)
    return out


def smoothed_lag_covariance(C, wi: int, wj: int) -> np.ndarray:
    """``D(l) = 1/(wi wj) sum_{a<wi} sum_{b<wj} C(l + b - a)`` (module docstring) from `C`
    (r, G) on the consecutive integer lags ``lo - wi + 1 .. hi + wj - 1``; returns (r,
    G - wi - wj + 2) on ``lo .. hi``. Two boxcars by cumulative sums in extended precision."""
    C = np.asarray(C, dtype=np.longdouble)
    zero = np.zeros((C.shape[0], 1), dtype=np.longdouble)
    cs = np.concatenate([zero, np.cumsum(C, axis=1)], axis=1)
    E = cs[:, wj:] - cs[:, :-wj]                         # sum_{b<wj} C(u + b)
    ce = np.concatenate([zero, np.cumsum(E, axis=1)], axis=1)
    D = ce[:, wi:] - ce[:, :-wi]                         # sum_{a<wi} E(l - a)
    return (D / (float(wi) * float(wj))).astype(np.float64)


def _npairs(lag, Mi, Mj):
    """#{(k, l): l - k = lag, 0 <= k < Mi, 0 <= l < Mj} (>= 0)."""
    return np.maximum(np.minimum(Mi - 1, Mj - 1 - lag) - np.maximum(0, -lag) + 1, 0.0)


class _ColumnCache:
    """C^c_ij on the lags ``-G..G`` (G = n + max(mi, mj)) of the last unordered pair of
    factors, shared by every estimator pair at those factors (``C_ji(lag) = C_ij(-lag)``)."""

    def __init__(self, n, dt, comps, f_h):
        self.n, self.dt, self.comps, self.f_h = n, dt, comps, f_h
        self.key, self.C = None, None

    def get(self, mi, mj, lo, hi):
        a, b = min(mi, mj), max(mi, mj)
        G = self.n + b
        if self.key != (a, b):
            self.key, self.C = (a, b), _c_columns(-G, G, a, b, self.dt, self.comps, self.f_h)
        C = self.C
        if (mi, mj) != (a, b):
            C = C[:, ::-1]
        return C[:, lo + G: hi + G + 1]


def _pair_sums(cache, ki, mi, kj, mj, n):
    """(S, S1): ``sum npairs D^c D^d`` and ``sum npairs D^c`` over every lag for estimator
    `ki` at factor `mi` against `kj` at `mj`."""
    wi, wj = boxcar_width(ki, mi), boxcar_width(kj, mj)
    Mi, Mj = int(window_count(ki, mi, n)), int(window_count(kj, mj, n))
    lo, hi = -(Mi - 1), Mj - 1
    C = cache.get(mi, mj, lo - wi + 1, hi + wj - 1)
    D = smoothed_lag_covariance(C, wi, wj)
    w = _npairs(np.arange(lo, hi + 1, dtype=float), Mi, Mj)
    Dl = D.astype(np.longdouble)
    S = ((Dl * w) @ Dl.T).astype(np.float64)
    S1 = (Dl @ w.astype(np.longdouble)).astype(np.float64)
    return S, S1


def _check_factors(m, kind, n):
    m = np.asarray(m, dtype=np.int64).ravel()
    if np.any(m < 1) or np.any(window_count(kind, m, n) < 1):
        top = (n - 1) // 2 if kind == "avar" else (n + 1) // 3
        raise ValueError(f"joint_tensor: {kind} factors must satisfy 1 <= m <= {top} for "
                         f"n = {n} samples (got {m})")
    return m


def joint_tensor(m_avar, m_mvar, n_samples: int, dt: float, *, f_h: float | None = None,
                 components: str = "QNBK") -> np.ndarray:
    """Covariance tensor T (k, k, 5 or 6, 5 or 6), ``k = len(m_avar) + len(m_mvar)``, of the
    overlapping AVAR estimates at factors `m_avar` followed by the overlapping MVAR estimates
    at `m_mvar`, for `n_samples` interval-mean rate samples at interval `dt` (s):
    ``Cov(est_i, est_j) = sum_cd v_c v_d T[i, j, c, d]`` with ``v = (Q^2, N^2, B^2, K^2,
    R^2)`` (rate units; u^4 per unit^4) and, where the bandwidth `f_h` (Hz, = 1/(2 dt)) is
    given, flicker PM's h1 in slot 5. `components`: the Gaussian terms whose columns are
    computed (letters of "QNBK"; the others' slots stay 0, e.g. "QN" skips flicker FM's
    every-lag sums). Module docstring for the formulas."""
    n, dt = int(n_samples), float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} must be a positive number of seconds")
    bad = [c for c in components if c not in "QNBK"]
    if bad:
        raise ValueError(f"components {components!r}: use letters of 'QNBK' (R enters through "
                         "its cross terms, flicker PM through f_h)")
    comps = "".join(c for c in "QNBK" if c in components)
    if f_h is not None:
        check_nyquist_fh(f_h, dt)
        comps += "F"
    est = [("avar", int(m)) for m in _check_factors(m_avar, "avar", n)]
    est += [("mvar", int(m)) for m in _check_factors(m_mvar, "mvar", n)]
    if not est:
        raise ValueError("joint_tensor: give at least one factor (m_avar or m_mvar)")
    ncomp = 5 if f_h is None else 6
    idx = [NAMES.index(c) if c != "F" else 5 for c in comps]
    norm = [2.0 * m**2 * float(window_count(k, m, n)) for k, m in est]
    cache = _ColumnCache(n, dt, comps, f_h)
    T = np.zeros((len(est), len(est), ncomp, ncomp))
    pairs = [(i, j) for i in range(len(est)) for j in range(i, len(est))]
    pairs.sort(key=lambda p: sorted((est[p[0]][1], est[p[1]][1])))   # one C per factor pair
    for i, j in pairs:
        (ki, mi), (kj, mj) = est[i], est[j]
        S, S1 = _pair_sums(cache, ki, mi, kj, mj, n)
        T[i, j] = T[j, i] = tensor_block(S, S1, idx, ncomp, mi, mj, dt, norm[i], norm[j])
    return T
