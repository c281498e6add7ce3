"""Power-law noise identification of rate data by the lag-1 autocorrelation, per tau.

W. J. Riley and C. A. Greenhall, "Power law noise identification using the lag 1
autocorrelation", Proc. 18th EFTF (2004); NIST SP 1065 section 5.6, as Stable32 and
allantools.autocorr_noise_id apply it: the ``K = n // m`` non-overlapping m-group sums of
``y`` (at least 30 of them), less a least-squares line, are differenced d = 0, 1, 2 times
until the lag-1 autocorrelation r1 gives ``delta = r1 / (1 + r1) < 0.25``; then
``alpha = -round(2 delta) - 2 d`` (frequency-data alpha: 2 white PM, 1 flicker PM, 0 white
FM, -1 flicker FM, -2 random-walk FM). Where fewer than 30 groups remain, the alpha of the
nearest identified tau is used.

Gap-free channels work from the raw moments of the group sums gathered by the compiled
sweep (`noisefit.avar_kernels`), with the line removed algebraically; with missing samples
only the groups without a NaN count, and r1 is taken over pairs of present groups (numpy).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from noisefit.avar_input import prepare
from noisefit.avar_kernels import (
    FUSED_MAX_TAUS,
    balanced_bins,
    centered_cumsum,
    moments_binned,
    overlapping_fused,
    valid_counts,
)

__all__ = ["noise_alpha", "phase_noise_alpha", "id_factors", "group_trend", "identify_alpha",
           "gapped_identify_alpha"]

_MIN_ID_POINTS = 30  # Riley & Greenhall 2004: the lag-1 ACF needs about 30 averaged points
_MIN_ID_PAIRS = 10  # with gaps: present lag-1 pairs needed at each difference order
RELIABLE_ID_POINTS = 100  # below this many averaged points the edf's alpha is capped (edf_alpha)


def noise_alpha(y, m) -> np.ndarray:
    """Power-law noise type (frequency-data alpha, integer in -2..2) of rate data at each m.

    Lag-1 autocorrelation method (Riley & Greenhall 2004; NIST SP 1065 sec. 5.6): average ``y``
    over non-overlapping groups of m, remove a linear trend, then difference until the lag-1
    autocorrelation r1 gives ``delta = r1 / (1 + r1) < 0.25`` (at most twice, as for AVAR);
    ``alpha = -round(2 delta) - 2 d``. Where fewer than 30 averaged points remain, the alpha of
    the longest identifiable tau is used (0, white FM, if none is). With NaN samples, only the
    groups without a missing sample count, and r1 is taken over pairs of present groups.
    """
    s = prepare(y)
    m = np.atleast_1d(np.asarray(m, dtype=np.int64))
    if s.y2.shape[1] != 1:
        raise ValueError("noise_alpha: y must be 1-D (one channel); loop over channels")
    n = s.y2.shape[0]
    x = np.empty(n + 1)
    sx = centered_cumsum(s.cols[0], 0, s.mean[0], s.scale[0], x)
    if s.missing[0]:
        cnt = np.empty(n + 1, dtype=np.int64)
        valid_counts(s.cols[0], 0, cnt)
        return gapped_identify_alpha(x, cnt, m)
    return identify_alpha(x, m, id_factors(n, m), sx)


def edf_alpha(alpha: np.ndarray, m: np.ndarray, n: int) -> np.ndarray:
    """The noise type for the edf at each tau: the identified `alpha` (n_tau,) or (n_tau, c),
    except where fewer than RELIABLE_ID_POINTS = 100 averaged points (n // m) remain, where
    it is at most the alpha of the last tau with that many (0 if none has).

    Why: with 30-100 points the lag-1 ACF misreads the type often, and a reading one step too
    high (towards white PM) multiplies Greenhall's edf several-fold (white rate noise, n =
    65,536, m = 2,048: 14 of 60 records read alpha = 1, edf 440 against 47), which makes the
    intervals and every chi-square test at the long taus overconfident: a least-squares fit
    of pure white noise was rejected in 20% of records and flagged misfit at a long tau in
    28%, against 0% and 5% with this rule (40 records each). A lower alpha gives a smaller,
    conservative edf; on eq. (14) curves the type only falls with tau (Q, N, B, K, R: alpha
    2, 0, -1, -2), so the cap holds the true type there.
    """
    a = np.array(alpha, dtype=np.int64, copy=True)
    k = int(n) // np.asarray(m, dtype=np.int64)
    few = k < RELIABLE_ID_POINTS
    if not few.any():
        return a
    ok = np.flatnonzero(~few)
    cap = a[ok[-1]] if ok.size else np.zeros(a.shape[1:], dtype=np.int64)
    a[few] = np.minimum(a[few], cap)
    return a


def id_factors(n: int, m: np.ndarray) -> np.ndarray:
    """K = n // m groups where the lag-1 id has at least 30 of them, else 0."""
    k = n // np.asarray(m, dtype=np.int64)
    return np.where(k >= _MIN_ID_POINTS, k, 0).astype(np.int64)


def group_trend(n: int, m: np.ndarray, sx: float, xn: float) -> tuple[np.ndarray, np.ndarray]:
    """The record's least-squares rate trend beta (k - c) (c = (n-1)/2; from the cumulative sum:
    sum_k k y_k = (n - 1) x_n - sum_{k=1}^{n-1} x_k) as a line al + be j of the m-group sums."""
    c = 0.5 * (n - 1)
    skd = (n - 1) * xn - sx - c * xn  # sum_k (k - c) y_k
    beta = skd / (n * (n * n - 1.0) / 12.0) if n > 1 else 0.0
    mf = np.asarray(m, dtype=np.float64)
    return beta * mf * (0.5 * (mf - 1.0) - c), beta * mf * mf


def identify_alpha(x: np.ndarray, m: np.ndarray, idk: np.ndarray, sx: float, mom=None) -> np.ndarray:
    """Lag-1 noise id of a gap-free channel from its cumulative sum (moments computed here
    unless the fused sweep gave them)."""
    n = x.shape[0] - 1
    alm, bem = group_trend(n, m, sx, float(x[n]))
    return _trend_identify(x, m, idk, alm, bem, mom)


def phase_noise_alpha(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """`noise_alpha` of the frequency ``y[k] = x[k+1] - x[k]`` of a gap-free phase ``x``
    (n + 1 finite points, any scale: r1 is scale-free) at each m, without forming y.

    The centered cumulative sum of y that `identify_alpha` works on is
    ``x[k] - x[0] - k ybar`` (``ybar = (x[n] - x[0]) / n``, so it ends at 0), and the noise id
    reads it only through the group sums ``x[(j+1)m] - x[jm]``: x itself serves, with the mean
    group sum ``m ybar`` added to the trend line removed from them (`group_trend`)."""
    m = np.atleast_1d(np.asarray(m, dtype=np.int64))
    n = x.shape[0] - 1
    ybar = (x[n] - x[0]) / n
    alm, bem = group_trend(n, m, _centered_phase_sum(x, ybar), 0.0)
    return _trend_identify(x, m, id_factors(n, m), alm + m * ybar, bem, None)


def _trend_identify(x, m, idk, alm, bem, mom) -> np.ndarray:
    """Lag-1 alpha from the cumulative sum x and the trend al + be j of its m-group sums."""
    if mom is None:
        mom = np.zeros((m.size, 6))
        ok = idk > 0  # the taus with at least 30 groups (n >= 30 m)
        if 0 < ok.sum() <= FUSED_MAX_TAUS:  # one blocked sweep: x is read once
            mom[ok] = overlapping_fused(x, m[ok], idk[ok], alm[ok], bem[ok], False)[1]
        elif ok.any():
            bins, nb = balanced_bins(np.where(ok, idk * np.where(m == 1, 1.0, 2.0), 0.0))
            mom = moments_binned(x, m, idk, alm, bem, bins, nb)
    deltas = _deltas_all(x, m, idk, alm, bem, mom)
    return _alpha_from_deltas(deltas, idk > 0)


def gapped_identify_alpha(x: np.ndarray, cnt: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Lag-1 noise id over the m-groups without a missing sample (numpy, per m): the line is
    fitted to the present groups, a difference is present where all its groups are, and
    r1 = c1 / c0 * (L - 1) / (number of present pairs), L the number of present points (the
    gap-free formula when nothing is missing)."""
    n = x.shape[0] - 1
    deltas = np.zeros((m.size, 3))
    known = np.zeros(m.size, dtype=bool)
    for i, k in enumerate(np.asarray(m, dtype=np.int64)):
        K = n // k
        if K < _MIN_ID_POINTS:
            continue
        xs = x[: K * k + 1: k]
        ok = np.diff(cnt[: K * k + 1: k]) == k
        if ok.sum() < _MIN_ID_POINTS:
            continue
        known[i] = True
        w = np.diff(xs)
        j = np.arange(K, dtype=np.float64)
        jm, wm = j[ok].mean(), w[ok].mean()
        dj = j[ok] - jm
        b = float(np.dot(dj, w[ok] - wm) / np.dot(dj, dj))
        r = np.where(ok, w - wm - b * (j - jm), np.nan)
        for d in range(3):
            g = np.diff(r, d) if d else r
            fin = np.isfinite(g)
            L = int(fin.sum())
            if L < 2:
                break
            gc = np.where(fin, g - g[fin].mean(), 0.0)
            pairs = fin[:-1] & fin[1:]
            npairs = int(pairs.sum())
            if npairs < _MIN_ID_PAIRS:
                known[i] = False  # too few lag-1 pairs to decide: the nearest tau's alpha
                break
            c0 = float(np.dot(gc, gc))
            c1 = float(np.dot(gc[:-1], gc[1:])) * (L - 1) / npairs if npairs else 0.0
            den = c0 + c1
            deltas[i, d] = c1 / den if den > 0 else 0.0
    return _alpha_from_deltas(deltas, known)


def _alpha_from_deltas(deltas: np.ndarray, known: np.ndarray) -> np.ndarray:
    out = np.zeros(deltas.shape[0], dtype=np.int64)
    # d = the first difference order with delta < 0.25 (at most 2)
    d = np.where(deltas[:, 0] < 0.25, 0, np.where(deltas[:, 1] < 0.25, 1, 2))
    row = deltas[np.arange(deltas.shape[0]), d]
    ident = np.clip(-np.round(2 * row) - 2 * d, -2, 2).astype(np.int64)
    idx = np.flatnonzero(known)
    out[idx] = ident[idx]
    if idx.size and not known.all():
        # nearest identified tau: the longest one below, else the shortest above (0 if none)
        miss = np.flatnonzero(~known)
        below = np.searchsorted(idx, miss) - 1
        out[miss] = out[idx[np.maximum(below, 0)]]
    return out


# --------------------------------------------------------------------------------------------
# Compiled lag-1 autocorrelation of the detrended, differenced group sums (numba)
# --------------------------------------------------------------------------------------------


@njit(parallel=True, fastmath={"reassoc"}, cache=True)
def _centered_phase_sum(x, ybar):  # pragma: no cover - compiled
    """sum_{k=1}^{n-1} (x[k] - x[0] - k ybar): `centered_cumsum`'s second sum for y = diff(x)."""
    n = x.shape[0] - 1
    x0 = x[0]
    s = 0.0
    for k in prange(1, n):
        s += x[k] - x0 - k * ybar
    return s


@njit(inline="always", cache=True)
def _resid(x, m, i, A, B):  # pragma: no cover - compiled
    """r_i = w_i - (A + B i): the detrended group sum i."""
    return x[(i + 1) * m] - x[i * m] - (A + B * i)


@njit(cache=True)
def _range_sum(x, m, A, B, K, total, lo, hi):  # pragma: no cover - compiled
    """sum_{i=lo}^{hi} r_i from the full sum by removing the few edge terms."""
    s = total
    for i in range(0, lo):
        s -= _resid(x, m, i, A, B)
    for i in range(hi + 1, K):
        s -= _resid(x, m, i, A, B)
    return s


@njit(cache=True)
def _range_lag_sum(x, m, A, B, K, lag, u, v, p, q):  # pragma: no cover - compiled
    """sum_{j=p}^{q} r_{j+u} r_{j+v} from lag[|u - v|] by removing the few edge products."""
    l = abs(v - u)
    lo = min(u, v)
    s = lag[l]
    for i in range(0, p + lo):
        s -= _resid(x, m, i, A, B) * _resid(x, m, i + l, A, B)
    for i in range(q + lo + 1, K - l):
        s -= _resid(x, m, i, A, B) * _resid(x, m, i + l, A, B)
    return s


@njit(cache=True)
def _deltas(x, m, K, al, be, mom):  # pragma: no cover - compiled
    """delta_d = r1 / (1 + r1) for d = 0, 1, 2 differences of the detrended m-group sums.

    The group sums w_j = x[(j+1)m] - x[jm] (j < K; m times the group means, and r1 is
    scale-free) less the record's linear trend (al + be j: removed first so that a strong ramp
    costs no digits) are w'_j; ``mom`` holds their raw moments for j <= K - 4 (the sweep of
    `noisefit.avar_kernels`). The least-squares line a + b j of w' is removed algebraically
    (residuals r_j), the result differenced d times (g_j = sum_u c_u r_{j+u}, c = (1), (-1, 1),
    (1, -2, 1)), and r1 is the lag-1 autocorrelation of g about its mean (Riley & Greenhall
    2004, eq. (2), as allantools.autocorr_noise_id). Where g is identically zero (a pure ramp)
    delta is 0.
    """
    a0, a1, P = _full_moments(x, m, K, al, be, mom)
    a, b, rs = _line_fit(K, a0, a1)
    lag = _residual_lag_sums(x, m, K, al, be, a, b, a0, a1, P)
    A = al + a
    B = be + b
    out = np.empty(3)
    for d in range(3):
        out[d] = _difference_delta(x, m, K, A, B, rs, lag, d)
    return out


@njit(cache=True)
def _full_moments(x, m, K, al, be, mom):  # pragma: no cover - compiled
    """Raw moments of w'_j over every j < K: the sweep's ``mom`` (j <= K - 4) plus the last
    three group sums, which lack a full window of four. Returns (a0, a1, P): a0 = sum w'_j,
    a1 = sum j w'_j, P[l] = sum_j w'_j w'_{j+l} (l = 0..3)."""
    a0 = mom[0]
    a1 = mom[1]
    P = np.empty(4)
    for q in range(4):
        P[q] = mom[2 + q]
    for j in range(K - 3, K):  # the last three, without a full window
        wj = _resid(x, m, j, al, be)
        a0 += wj
        a1 += j * wj
        P[0] += wj * wj
        if j + 1 < K:
            P[1] += wj * _resid(x, m, j + 1, al, be)
        if j + 2 < K:
            P[2] += wj * _resid(x, m, j + 2, al, be)
    return a0, a1, P


@njit(cache=True)
def _line_fit(K, a0, a1):  # pragma: no cover - compiled
    """Least-squares line a + b j of w'_j (j < K) from a0 = sum w'_j and a1 = sum j w'_j, with
    sum_j j = K (K - 1) / 2 and sum_j j^2 = (K - 1) K (2K - 1) / 6. Returns (a, b, rs), rs the
    sum of the residuals r_j = w'_j - (a + b j)."""
    kf = float(K)
    sj = kf * (kf - 1.0) / 2.0
    sjj = (kf - 1.0) * kf * (2.0 * kf - 1.0) / 6.0
    b = (a1 - sj / kf * a0) / (sjj - sj * sj / kf)
    a = (a0 - b * sj) / kf
    rs = a0 - kf * a - b * sj
    return a, b, rs


@njit(cache=True)
def _residual_lag_sums(x, m, K, al, be, a, b, a0, a1, P):  # pragma: no cover - compiled
    """lag[l] = sum_{j<K-l} r_j r_{j+l} (l = 0..3) of the residuals r_j = w'_j - (a + b j),
    expanded from the raw moments (a0, a1, P) with the l edge terms at each end removed."""
    kf = float(K)
    lag = np.empty(4)
    for l in range(4):
        t0 = 0.0
        t1 = 0.0
        for j in range(K - l, K):
            wj = _resid(x, m, j, al, be)
            t0 += wj
            t1 += j * wj
        h0 = 0.0
        h1 = 0.0
        for j in range(l):
            wj = _resid(x, m, j, al, be)
            h0 += wj
            h1 += j * wj
        L = kf - l
        poly = (L * a * (a + b * l) + b * (2.0 * a + b * l) * L * (L - 1.0) / 2.0
                + b * b * (L - 1.0) * L * (2.0 * L - 1.0) / 6.0)
        lag[l] = (P[l] - (a + b * l) * (a0 - t0) - b * (a1 - t1)
                  - (a - b * l) * (a0 - h0) - b * (a1 - h1) + poly)
    return lag


@njit(cache=True)
def _difference_coefficients(d):  # pragma: no cover - compiled
    """c_u of the d-th difference g_j = sum_u c_u r_{j+u}: (1), (-1, 1), (1, -2, 1)."""
    c = np.zeros(3)
    if d == 0:
        c[0] = 1.0
    elif d == 1:
        c[0] = -1.0
        c[1] = 1.0
    else:
        c[0] = 1.0
        c[1] = -2.0
        c[2] = 1.0
    return c


@njit(cache=True)
def _difference_delta(x, m, K, A, B, rs, lag, d):  # pragma: no cover - compiled
    """delta = r1 / (1 + r1) of the d-times differenced residuals g (length L = K - d), r1 the
    lag-1 autocorrelation of g about its mean, from the residual sum ``rs`` and the lag sums
    ``lag`` (A + B j the whole line removed); 0 where g is identically zero."""
    c = _difference_coefficients(d)
    L = K - d  # length of the d-times differenced series
    g0sq = 0.0  # sum_{j<L} g_j^2
    g01 = 0.0  # sum_{j<L-1} g_j g_{j+1}
    gsum = 0.0  # sum_{j<L} g_j
    for u in range(d + 1):
        gsum += c[u] * _range_sum(x, m, A, B, K, rs, u, L - 1 + u)
        for v in range(d + 1):
            g0sq += c[u] * c[v] * _range_lag_sum(x, m, A, B, K, lag, u, v, 0, L - 1)
            g01 += c[u] * c[v] * _range_lag_sum(x, m, A, B, K, lag, u, v + 1, 0, L - 2)
    g_first = 0.0
    g_last = 0.0
    for u in range(d + 1):
        g_first += c[u] * _resid(x, m, u, A, B)
        g_last += c[u] * _resid(x, m, L - 1 + u, A, B)
    mu = gsum / L
    c0 = g0sq - L * mu * mu
    c1 = g01 - mu * ((gsum - g_last) + (gsum - g_first)) + (L - 1) * mu * mu
    den = c0 + c1
    return c1 / den if den > 0.0 and math.isfinite(den) else 0.0


@njit(cache=True)
def _deltas_all(x, ms, idk, alm, bem, mom):  # pragma: no cover - compiled
    out = np.zeros((ms.shape[0], 3))
    for i in range(ms.shape[0]):
        if idk[i] > 0:
            out[i] = _deltas(x, ms[i], idk[i], alm[i], bem[i], mom[i])
    return out
