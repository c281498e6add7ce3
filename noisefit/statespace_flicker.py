"""Flicker noise as a sum of first-order Gauss-Markov states, for the Kalman path.

**B** (flicker, PSD B^2 / (2 pi f)) has no finite state-space form; the Kalman model
(:mod:`noisefit.statespace`) carries it as a sum of J first-order Gauss-Markov (AR(1))
states with log-spaced correlation times ``T_j`` from below dt to beyond the record and
stationary variances ``B^2 v_j`` (:func:`flicker_basis`): the AVAR of the sum matches the
exact discrete flicker AVAR ``B^2 flicker_unit(m)`` (which tends to eq. (14)'s
``(2 ln2/pi) B^2``, Siraya 2020; IEEE Std 952-1997 Annex C) within
:data:`FLICKER_TOLERANCE` for every ``m = tau/dt`` from 1 to half the record (the fit and
the error achieved are in :class:`FlickerBasis`). The AVAR of each AR(1) term is the exact
discrete form of design.md ("Numerical notes"), :func:`noisefit.theory.gauss_markov_avar`
with ``dt``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from noisefit import theory

__all__ = ["FLICKER_TOLERANCE", "FlickerBasis", "flicker_basis", "flicker_span"]

FLICKER_TOLERANCE = 0.01
"""Largest relative error allowed of the flicker approximation's AVAR against eq. (14)."""


class FlickerBasis(NamedTuple):
    """First-order Gauss-Markov terms whose sum approximates flicker noise of coefficient B.

    ``T`` (J,) correlation times in units of dt; ``variance`` (J,) stationary variances per
    B^2; ``max_error``: largest relative error of the sum's AVAR against (2 ln2/pi) B^2 over
    every m = 1..``m_max`` (AR(1) sequences ``x[k+1] = exp(-1/T) x[k] + w``, design.md);
    ``per_decade``: corners per decade of the log-spaced base grid.
    """

    T: tuple
    variance: tuple
    max_error: float
    m_max: int
    per_decade: float


def _ar1_avar_exact(T_dt: float, m: np.ndarray) -> np.ndarray:
    """AVAR per unit variance of m-sample means of an AR(1) with phi = exp(-1/T_dt):
    design.md's closed form, evaluated without cancellation by `theory.gauss_markov_avar`
    (relative error ~1e-15 for T from 1e-3 dt to 1e10 dt)."""
    m = np.asarray(m)
    return np.asarray(theory.gauss_markov_avar(1.0, float(T_dt), m.astype(np.float64), dt=1.0))


def _fit_grid(m_max: int) -> np.ndarray:
    small = np.arange(1, min(m_max, 32) + 1)
    big = np.round(np.logspace(np.log10(32), np.log10(max(m_max, 32)), 160)).astype(np.int64)
    m = np.unique(np.concatenate([small, big, [m_max]]))
    return m[(m >= 1) & (m <= m_max)]


@functools.lru_cache(maxsize=32)
def flicker_basis(n_span: int, per_decade: float = 2.0, averaged: int = 1) -> FlickerBasis:
    """Gauss-Markov sum for flicker noise over a record of `n_span` samples.

    Corners: `per_decade` log-spaced correlation times per decade from 10^-0.5 dt to
    10^0.5 n_span dt, plus four more in the first decade (10^-0.5 .. 10 dt). Weights: the
    minimax (linear program) fit of the sum's exact discrete AVAR to the exact discrete
    flicker AVAR (:func:`noisefit.theory.flicker_unit`, the Kasdin process that
    :func:`noisefit.simulate` draws and the AVAR path's theory describes: 1.44 (2 ln2/pi)
    at m = 1, 1.15 at m = 2, 1.05 at m = 4, tending to (2 ln2/pi)) on every m from 1 to
    n_span/2 (160 log-spaced m above 32, all m below), in relative error, non-negative.
    Design.md's equal weights ``A_i = ln10 B^2/(pi^2 p f_i)`` are the continuous-limit start.

    Achieved (per_decade = 2, checked against flicker_unit on every m in the tests):
    0.007% max error with 10, 11, 12, 14, 15, 17 terms for n_span = 2^6, 2^10, 2^12, 2^15,
    2^17, 2^20. (Fitted to the flat (2 ln2/pi) instead, as before, the error was 0.61%
    against the flat value but 31% against the process at m = 1: the Kalman path then read
    the excess as white noise and N came out 1-2% high where B carries 5-10% of AVAR(dt),
    benchmarks/calibration_kalman.py.)

    `averaged`: each sample of the record is the mean of `averaged` samples of the flicker
    process (block means, kalman_posterior above max_samples). The AVAR of block means at k
    blocks is the process's AVAR at k * averaged samples, so the sum is fitted to
    ``flicker_unit(k * averaged)`` on the block grid (1.44 (2 ln2/pi) at k = 1 only when
    averaged = 1; 1.05 for averaged = 4, say), not to the flicker of samples at the block
    spacing.
    """
    from scipy.optimize import linprog

    n_span, averaged = int(n_span), int(averaged)
    if averaged < 1:
        raise ValueError(f"averaged={averaged}: give the number of samples per block mean (>= 1)")
    if n_span < 8:
        raise ValueError(f"n_span={n_span}: the flicker basis needs a record of >= 8 samples")
    m_max = max(2, n_span // 2)
    p = float(per_decade)
    if not (0.5 <= p <= 8):
        raise ValueError(f"flicker_per_decade={per_decade}: use 1 to 8 corners per decade (2 is "
                         "the default: <1% AVAR error)")
    j_lo = math.floor(-0.5 * p)
    j_hi = math.ceil((math.log10(n_span) + 0.5) * p)
    base = 10.0 ** (np.arange(j_lo, j_hi + 1) / p)
    extra = 10.0 ** np.linspace(-0.5, 1.0, 6)
    T = np.unique(np.round(np.concatenate([base, extra]), 12))
    m = _fit_grid(m_max)
    # relative to the exact discrete flicker AVAR (theory.flicker_unit: 1.44 FLICKER_COEF at
    # m = 1, 1.15 at m = 2, 1.05 at m = 4), the process noisefit.simulate draws and the AVAR
    # path's theory describes; the flat (2 ln2/pi) would leave the excess to N
    G = (np.stack([_ar1_avar_exact(t, m) for t in T], axis=1)
         / theory.flicker_unit(m * averaged)[:, None])
    k = len(T)
    ones = np.ones((len(m), 1))
    res = linprog(np.r_[np.zeros(k), 1.0],
                  A_ub=np.block([[G, -ones], [-G, -ones]]),
                  b_ub=np.r_[np.ones(len(m)), -np.ones(len(m))],
                  bounds=[(0, None)] * (k + 1), method="highs")
    if not res.success:  # pragma: no cover - highs solves this small LP
        raise RuntimeError(f"flicker basis fit failed: {res.message}")
    w = res.x[:k]
    keep = w > 1e-12 * w.max()
    err = float(np.max(np.abs(G[:, keep] @ w[keep] - 1.0)))
    return FlickerBasis(T=tuple(float(t) for t in T[keep]), variance=tuple(float(v) for v in w[keep]),
                        max_error=err, m_max=m_max, per_decade=p)


def flicker_span(n: int) -> int:
    """Record length used to design the flicker basis: n rounded up to a power of two (>= 64),
    so records of similar length share one compiled model."""
    return 1 << max(6, int(math.ceil(math.log2(max(int(n), 2)))))
