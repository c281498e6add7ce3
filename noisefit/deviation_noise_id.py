"""Power-law noise identification of clock phase data, per tau, as Stable32 does it.

``alpha`` (frequency-data power law ``S_y(f) ~ f^alpha``: 2 white PM, 1 flicker PM, 0 white
FM, -1 flicker FM, -2 random-walk FM, -3 flicker-walk FM, -4 random-run FM): the lag-1
autocorrelation (W. J. Riley and C. A. Greenhall, "Power law noise identification using the
lag 1 autocorrelation", Proc. 18th EFTF, 2004; NIST SP 1065 sec. 5.6) where at least 30
averaged points remain (the compiled kernel of :mod:`noisefit.avar_noise_id`, with a third
difference for HDEV), otherwise the B1 bias ratio with R(n) for the two PM noises (SP 1065
sec. 5.6; D. A. Howe, R. Beard, C. Greenhall, W. Riley, "Enhancements to GPS operations and
clock evaluations using a total Hadamard deviation", IEEE UFFC 52 (2005)).
"""

from __future__ import annotations

import math

import numpy as np

from noisefit.avar_noise_id import phase_noise_alpha
from noisefit.clock_data import check_series
from noisefit.deviation_kernels import count_terms, term_sums

__all__ = ["noise_id"]

_MIN_ACF_POINTS = 30  # Riley & Greenhall 2004: the lag-1 ACF needs about 30 averaged points


def noise_id(x, m, *, kind: str = "adev", tau0: float = 1.0) -> np.ndarray:
    """Power-law noise type alpha (int) of phase ``x`` (s, spacing tau0) at each factor m.

    Lag-1 autocorrelation (Riley & Greenhall 2004; SP 1065 sec. 5.6) as Stable32 applies it:
    the ``K = floor((N - 1) / m)`` non-overlapping m-averages of the fractional frequency
    (for phase input as well: this reproduces every Stable32 alpha of the 5071A phase
    tables), a least-squares line removed, differenced until ``delta = r1 / (1 + r1) < 0.25``
    or d = dmax (2; 3 for hdev); ``alpha = -round(2 delta) - 2 d``, clipped to -2..2 (-4..2
    for hdev). Where ``K < 30`` it is the B1 ratio method (`_b1_alpha`), with
    R(n) = MVAR/AVAR between white and flicker PM.
    """
    x = check_series(x, "x")
    m = np.atleast_1d(np.asarray(m, dtype=np.int64))
    dmax = 3 if kind == "hdev" else 2
    lo_alpha = -4 if kind == "hdev" else -2
    out = np.zeros(m.size, dtype=np.int64)
    N = x.size
    acf = (N - 1) // m >= _MIN_ACF_POINTS
    if acf.any():
        # the compiled lag-1 kernel of noisefit.avar (the same method on the same m-averaged
        # frequencies, d <= 2, alpha clipped to -2..2), read from the phase (y = diff(x))
        out[acf] = phase_noise_alpha(x, m[acf])
    for i, mi in enumerate(m):
        mi = int(mi)
        K = (N - 1) // mi
        if K >= _MIN_ACF_POINTS:
            if dmax == 3 and out[i] == -2:  # Hadamard: a third difference may be needed
                z = x[mi:K * mi + 1:mi] - x[0:(K - 1) * mi + 1:mi]  # m tau0 x group means
                out[i] = max(lo_alpha, _acf_alpha(z, 1, dmax))
        else:
            out[i] = min(2, max(lo_alpha, _b1_alpha(x, mi, tau0)))
    return out


def _acf_alpha(z: np.ndarray, deg: int, dmax: int) -> int:
    z = _detrend_poly(z, deg)
    d = 0
    while True:
        zc = z - z.mean()
        r1 = float(np.dot(zc[:-1], zc[1:]) / np.dot(zc, zc))
        delta = r1 / (1.0 + r1)
        if delta < 0.25 or d >= dmax:
            return int(-round(2.0 * delta) - 2 * d)  # Python round: half to even, as numpy
        z = np.diff(z)
        d += 1


def _detrend_poly(z: np.ndarray, deg: int) -> np.ndarray:
    """z minus its least-squares polynomial of degree deg (1 or 2) in a well-scaled basis."""
    n = z.size
    t = np.linspace(-1.0, 1.0, n)
    basis = [np.ones(n), t]
    if deg == 2:
        basis.append(t * t - np.mean(t * t))
    A = np.stack(basis)
    coef = np.linalg.solve(A @ A.T, A @ z)
    return z - coef @ A


def _b1_theory(K: int, mu: int) -> float:
    """Expected B1 = (standard variance) / (Allan variance) of K values for tau^mu AVAR
    (Barnes 1969; SP 1065 sec. 5.6)."""
    K = float(K)
    if mu == 0:
        return K * math.log(K) / (2.0 * (K - 1.0) * math.log(2.0))
    return K * (1.0 - K**mu) / (2.0 * (K - 1.0) * (1.0 - 2.0**mu))


def _b1_alpha(x: np.ndarray, m: int, tau0: float) -> int:
    """B1 ratio noise identification at m (for fewer than 30 averaged points).

    B1 = s^2 / AVAR of the K = floor((N-1)/m) m-averaged frequencies (non-overlapping),
    compared with the expected values for mu = 1 (RW FM), 0 (flicker FM), -1 (white FM),
    -2 (PM) at the geometric-mean boundaries; for PM the ratio R(n) = MVAR/AVAR at m against
    1/m (white PM) and its flicker PM value separates alpha = 2 from 1."""
    N = x.size
    K = (N - 1) // m
    if K < 3:
        return 0
    yb = (x[m:K * m + 1:m] - x[0:(K - 1) * m + 1:m]) / (m * tau0)
    avar = 0.5 * np.mean(np.diff(yb) ** 2)
    if not avar > 0:
        return 0
    b1 = np.var(yb, ddof=1) / avar
    mus = (1, 0, -1, -2)  # alpha = -2, -1, 0, PM
    mu_hat = -2
    for hi_mu, lo_mu in zip(mus[:-1], mus[1:]):
        bound = math.sqrt(_b1_theory(K, hi_mu) * _b1_theory(K, lo_mu))
        if b1 > bound:
            mu_hat = hi_mu
            break
    if mu_hat > -2:
        return {1: -2, 0: -1, -1: 0}[mu_hat]
    # R(n) between white PM (1/m) and flicker PM
    if N < 3 * m + 1:
        return 2
    ms = np.array([m])
    mvar = term_sums(x, "mdev", ms)[0] / (2.0 * m**4 * count_terms("mdev", N, ms)[0])
    av = term_sums(x, "adev", ms)[0] / (2.0 * m**2 * count_terms("adev", N, ms)[0])
    if not av > 0:
        return 2
    r = mvar / av
    bound = math.sqrt(_rn_theory(m, 2) * _rn_theory(m, 1))
    return 2 if r < bound else 1


def _rn_theory(m: int, alpha: int) -> float:
    """Expected R(n) = MVAR/AVAR at m for white PM (1/m) and flicker PM (IEEE 1139; SP 1065
    sec. 5.6: AVAR ~ (1.038 + 3 ln(2 pi f_h tau)) / (4 pi^2), f_h = 1/(2 tau0),
    MVAR ~ 3 ln(256/27) / (8 pi^2))."""
    if alpha == 2:
        return 1.0 / m
    avar = (1.038 + 3.0 * math.log(math.pi * m)) / (4.0 * math.pi**2)
    mvar = 3.0 * math.log(256.0 / 27.0) / (8.0 * math.pi**2)
    return mvar / avar
