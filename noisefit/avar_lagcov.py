"""Generalised covariances of the five noise terms and the per-lag covariance of the AVAR's
second differences.

The overlapping AVAR at ``tau_i = m_i dt`` averages the squared second differences
``z_{i,k} = x[k + 2 m_i] - 2 x[k + m_i] + x[k]`` of ``x = cumsum(y)`` (NIST SP 1065 eq. (11);
rate-sum units, ``theta = dt x``). Their covariance at a lag depends on the lag only
(stationary second increments; Siraya 2020, sec. 2):

    C^c_ij(lag) = Cov(z_{i,k}, z_{j,k+lag}) = sum_{p,q} a_p a_q G_c(lag + o_j[q] - o_i[p]),

``a = (1, -2, 1)``, ``o_i = (0, m_i, 2 m_i)``, per unit squared parameter of component c, with
``G_c`` a generalised covariance of x (an even function defined up to ``a + b h^2``, which the
(1, -2, 1) combinations annihilate; ``G = -D/2`` for a structure function D of stationary
increments, Siraya 2020 eq. (7)). In rate-sum units, lag h in samples:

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

N, K and Q have compact support (``-2 m_j <= lag <= 2 m_i``); flicker's ``C ~ -m_i^2 m_j^2 /
(pi lag^2)`` tail reaches every lag, and far out (``|lag - centre| > 16`` x the spread of the
nine arguments) it is summed by its multipole expansion ``sum_r G^(r)(u) mu_r / r!`` (r = 4..9)
to avoid cancellation. The quantization term C^Q is nonzero only at the nine breakpoints
``p m_i - q m_j`` (:func:`quantization_lags`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["SECOND_DIFF", "C_IDX", "H_NEAR", "averaging_factors", "flicker_gcov",
           "flicker_gcov_exact", "gcov", "second_difference_offsets", "lag_covariance",
           "quantization_lags"]

SECOND_DIFF = np.array([1.0, -2.0, 1.0])
"""The second-difference weights ``a = (1, -2, 1)`` of the AVAR (SP 1065 eq. (11))."""
H_NEAR = 16           # integers this close to a breakpoint are summed exactly
_MULTIPOLE = 16.0     # multipole expansion when |lag - centre| > 16 x the breakpoint spread
C_IDX = {"N": 0, "B": 1, "K": 2}  # smooth components handled by quadrature

_B_A2 = -1.0 / (8 * math.pi)
_B_C2 = -17.0 / (1920 * math.pi)
_B_C4 = 457.0 / (161280 * math.pi)
_B_C6 = -3287.0 / (1290240 * math.pi)


def averaging_factors(tau: np.ndarray, dt: float, *, rtol: float) -> np.ndarray:
    """The averaging factors ``m = tau / dt`` (int64) of taus `tau` (s, an array) at sample
    interval `dt` (s, a float). Raises ValueError unless dt is a positive number and every tau
    is a positive integer multiple of dt within ``rtol * tau``."""
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} must be a positive number of seconds")
    m = np.rint(tau / dt).astype(np.int64)
    if np.any(m < 1) or np.any(np.abs(m * dt - tau) > rtol * tau):
        raise ValueError("tau must be positive integer multiples of dt")
    return m


# ------------------------------------------------------------------------------------------
# Generalised covariances (rate-sum units, lag in samples)
# ------------------------------------------------------------------------------------------

def _flicker_table(h_max: int = 4 * H_NEAR) -> np.ndarray:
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
    small = h < H_NEAR
    hs = np.where(small, h, 0).astype(np.int64)
    hl = np.where(small, H_NEAR, h)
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


def flicker_gcov_exact(h) -> np.ndarray:
    """G_B at integer lags h by cumulative sums only (any gauge; for brute-force checks)."""
    h = np.abs(np.rint(np.asarray(h))).astype(np.int64)
    return _flicker_exact_table(int(h.max()) + 1)[h]


def gcov(c: str, h: np.ndarray, dt: float) -> np.ndarray:
    """Generalised covariance ``G_c(h)`` of the cumulative sum x of component `c` ("N", "B"
    or "K"), per unit squared parameter, at lags `h` (samples; NumPy, the dtype of `h` kept
    for N and K), rate-sum units (module docstring). Q's ``delta_h / dt^2`` is handled apart
    (:func:`quantization_lags`)."""
    if c == "N":
        return -np.abs(h) / (2.0 * dt)
    if c == "K":
        return dt * np.abs(h) ** 3 / 12.0
    if c == "B":
        return flicker_gcov(h)
    raise ValueError(c)


# ------------------------------------------------------------------------------------------
# Per-lag covariances of the second differences
# ------------------------------------------------------------------------------------------

def second_difference_offsets(mi: int, mj: int) -> tuple[np.ndarray, np.ndarray]:
    """(e, aa), both (3, 3): the argument offsets ``e[p, q] = o_j[q] - o_i[p]`` (samples,
    float) and weights ``aa[p, q] = a_p a_q`` of ``C_ij(lag) = sum_pq aa G(lag + e)``."""
    oi = np.array([0, mi, 2 * mi], dtype=float)
    oj = np.array([0, mj, 2 * mj], dtype=float)
    e = (oj[None, :] - oi[:, None])
    aa = SECOND_DIFF[:, None] * SECOND_DIFF[None, :]
    return e, aa


def _flicker_far(u, e, aa, centre):
    """Flicker's C at lags far from the breakpoints by the multipole series in u = lag -
    centre (module docstring)."""
    ec = (e + centre).ravel()        # offsets relative to the centre
    a2 = aa.ravel()
    acc = np.zeros(u.size)
    for rr in range(4, 10):
        mu = float(np.sum(a2 * ec**rr))
        acc += _flicker_deriv(u, rr) * mu / math.factorial(rr)
    return acc


def _c_smooth(lag, mi, mj, dt, comps=("N", "B", "K")):
    """C^c_ij(lag) for the smooth components (rows in `comps` order)."""
    e, aa = second_difference_offsets(mi, mj)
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
            out[r, inside] = np.sum(aa * gcov(c, args, dt), axis=(1, 2), dtype=np.longdouble)
        else:
            near = ~far
            args = lag[near, None, None] + e[None]
            out[r, near] = np.sum(aa * gcov(c, args, dt), axis=(1, 2))
            if far.any():
                out[r, far] = _flicker_far(u[far], e, aa, centre)
    return out


def quantization_lags(mi: int, mj: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(lags, values): the lags (samples, float) where C^Q_ij is nonzero, ascending, and its
    values there per Q^2, ``(1/dt^2) sum_{p,q: lag = p mi - q mj} a_p a_q``."""
    vals: dict[int, float] = {}
    for p in range(3):
        for q in range(3):
            b = p * mi - q * mj
            vals[b] = vals.get(b, 0.0) + SECOND_DIFF[p] * SECOND_DIFF[q]
    b = np.array(sorted(vals), dtype=np.int64)
    return b.astype(float), np.array([vals[x] for x in b]) / dt**2


def lag_covariance(lag, mi: int, mj: int, dt: float, components: str = "QNBK") -> np.ndarray:
    """``C^c_ij(lag) = Cov(z_{i,k}, z_{j,k+lag})`` per unit squared parameter at integer lags
    (second differences of ``x = cumsum(y)`` at factors `mi`, `mj`; rate-sum units, module
    docstring): rows in `components` order (letters of "QNBK"), shape (len(components), L).
    N, K and Q vanish outside ``[-2 mj, 2 mi]``; flicker (B) far out by its multipole series.
    N, B and K may also be evaluated between the integers (quadrature nodes)."""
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
        bq, cq = quantization_lags(mi, mj, dt)
        li = np.rint(lag).astype(np.int64)
        pos = np.searchsorted(bq.astype(np.int64), li)
        pos = np.minimum(pos, bq.size - 1)
        hit = bq.astype(np.int64)[pos] == li
        out[components.index("Q"), hit] = cq[pos[hit]]
    return out
