"""Covariance columns of the extra Gaussian terms of an AVAR model, and the model's tensor.

Each Gaussian component c (Q, N filtered or not, B, K, each GaussMarkov) enters the
covariance of the AVAR estimates through its generalised covariance ``G_c`` of the cumulative
sum (:mod:`noisefit.avar_lagcov`), so the exact ``Cov(avar_i, avar_j) = 2 tr(A_i S A_j S)`` is
again ``sum_{c,d} w_ci w_dj T[i, j, c, d]`` with the tensor T built by the same quadrature
(:func:`noisefit.avar_tensor.covariance_tensor` with the model's columns). In rate-sum units,
lag h in samples, ``a = dt/Tc``:

* GaussMarkov (interval means, per sigma^2): ``G(h) = -(Tc/dt)^2 (a|h| - 1 + e^{-a|h|})``;
* LowPass(a) adds to G_N the correction ``-a^(|h|+1) / ((1 - a^2) dt)`` (per N^2);
* MovingAverage(L) adds ``(|h| - dt D(h)) / (2 dt) - (L^2 - 1) / (6 L dt)`` for ``|h| < L``
  (0 beyond), ``D(h) = sum_{|j|<|h|} (|h| - |j|)(L - |j|) / (L^2 dt)``; L <= 16 so that the
  correction lies in the exactly summed lags (16) around each breakpoint;
* FlickerPM (per h1, f_h = 1/(2 dt)): ``G(h) = -Cin(pi |h|) / (4 pi^2 dt^2)``, its column in
  :mod:`noisefit.avar_flicker_pm` (exact near the breakpoints, its smooth part beyond), after
  the GaussMarkov columns.

A term's shape (Tc, a) changes its tensor columns, which are built once at a *plug-in* shape
(:mod:`noisefit.avar_model_likelihood` scales them between rebuilds). Tested against the
Toeplitz form ``2 tr(A S A S)`` at the plug-in shape (:func:`toeplitz_covariance`).
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np

from noisefit import theory
from noisefit.avar_flicker_pm import flicker_pm_column
from noisefit.avar_gaps import covariance_tensor_gapped, window_mask
from noisefit.avar_lagcov import lag_covariance, second_difference_offsets
from noisefit.avar_tensor import covariance_tensor
from noisefit.params import NoiseParams

if TYPE_CHECKING:
    from noisefit.avar_model_terms import AvarModel

__all__ = ["model_tensor", "toeplitz_covariance"]


@functools.lru_cache(maxsize=1024)
def _nbk_columns(lag_bytes: bytes, mi: int, mj: int, dt: float) -> np.ndarray:
    """N, B, K lag covariances (:func:`noisefit.avar_lagcov.lag_covariance`, read-only) at the
    quadrature lags `lag_bytes` (float64) of one tau pair. They do not depend on the model, and
    model selection rebuilds the tensor of one curve at the same lags for every candidate and
    shape (38 builds on the ADIS16405 accelerometer, where they were 60% of the build time):
    computed once. 306 entries per curve of 17 taus (3.7 MB), hence the bound."""
    out = lag_covariance(np.frombuffer(lag_bytes, dtype=float), mi, mj, dt, "NBK")
    out.setflags(write=False)
    return out


def _ma_corr(h, L, dt):
    """MovingAverage(L) correction to G_N (per N^2), |h| < L, else 0 (exact integers)."""
    h = np.abs(np.rint(np.asarray(h, dtype=float))).astype(np.int64)
    out = np.zeros(h.shape, dtype=np.longdouble)
    inside = h < L
    hs = h[inside]
    # L^2 dt D(h) = sum_{|j|<h} (h-|j|)(L-|j|) = h L + 2 sum_{j=1}^{h-1} (h-j)(L-j)
    j1 = hs - 1
    s = hs * L + 2 * (j1 * hs * L - (hs + L) * j1 * hs // 2 + j1 * hs * (2 * hs - 1) // 6)
    D = s.astype(np.longdouble) / (L * L)
    out[inside] = (hs - D) / (2.0 * dt) - (L * L - 1) / (6.0 * L * dt)
    return out


def _gm_gcov(h, Tc, dt):
    a = dt / Tc
    ah = a * np.abs(np.asarray(h, dtype=np.longdouble))
    return -(Tc / dt) ** 2 * (ah - 1.0 + np.exp(-ah))


def _gm_far(h, Tc, dt):
    a = dt / Tc
    return -(Tc / dt) ** 2 * np.exp(-a * np.abs(np.asarray(h, dtype=np.longdouble)))


def _lp_corr(h, a, dt):
    h = np.abs(np.asarray(h, dtype=float))
    cut = 1e3 if a <= 0 else min(1e3, 50.0 / max(-math.log(a), 1e-12))
    out = np.zeros(h.shape)
    near = h < cut
    out[near] = -np.power(a, h[near] + 1.0) / ((1.0 - a * a) * dt)
    return out



def _c_extra(lag, mi, mj, kind, par, dt):
    """C_ij(lag) = sum_pq a_p a_q G(lag + o_j[q] - o_i[p]) for one extra Gaussian column."""
    e, aa = second_difference_offsets(mi, mj)
    lag = np.asarray(lag, dtype=float)
    out = np.zeros(lag.size)
    if kind == "GaussMarkov":
        inside = (lag >= -2 * mj - 1) & (lag <= 2 * mi + 1)
        args = lag[inside, None, None].astype(np.longdouble) + e[None]
        out[inside] = np.sum(aa * _gm_gcov(args, par, dt), axis=(1, 2), dtype=np.longdouble)
        args = lag[~inside, None, None] + e[None]
        out[~inside] = np.sum(aa * _gm_far(args, par, dt), axis=(1, 2), dtype=np.longdouble)
    elif kind == "LowPass":
        args = lag[:, None, None] + e[None]
        out[:] = np.sum(aa * _lp_corr(args, par, dt), axis=(1, 2), dtype=np.longdouble)
    elif kind == "MovingAverage":
        args = lag[:, None, None] + e[None]
        out[:] = np.sum(aa * _ma_corr(args, par, dt), axis=(1, 2), dtype=np.longdouble)
    elif kind == "FlickerPM":
        out[:] = flicker_pm_column(lag, mi, mj, dt, par)
    else:
        raise ValueError(kind)
    return out


def _columns(model: AvarModel):
    """(filter (kind, par) or None, [(kind, Tc) per GaussMarkov]) at the model's plug-in shapes."""
    filt, gms = None, []
    for t in model.extra:
        if isinstance(t, theory.LowPass):
            filt = ("LowPass", float(t.a))
        elif isinstance(t, theory.MovingAverage):
            filt = ("MovingAverage", int(t.L))
        elif isinstance(t, theory.GaussMarkov):
            gms.append(("GaussMarkov", float(t.Tc)))
    # flicker PM after the GaussMarkov columns (per unit h1, its bandwidth f_h fixed)
    gms += [("FlickerPM", float(t.f_h)) for t in model.extra if isinstance(t, theory.FlickerPM)]
    return filt, gms


def model_tensor(m, n_samples: int, dt: float, model: AvarModel, *, present=None) -> np.ndarray:
    """Covariance tensor (n_tau, n_tau, 5 + g, 5 + g) of the overlapping AVAR estimates for
    the Gaussian components Q, N (filtered by the model's filter at its plug-in shape), B, K,
    R (its cross terms) and the model's g GaussMarkov terms (unit sigma, plug-in Tc), in that
    order: ``Cov(avar_i, avar_j) = sum_cd v_c v_d T[i, j, c, d]`` with v the squared
    amplitudes. The quadrature of :func:`noisefit.avar_tensor.covariance_tensor` over the
    model's lag-covariance columns; with `present` (the (n_samples,) boolean sample mask of a
    record with gaps, True where present: :func:`noisefit.avar_gaps.gap_mask`) the same
    columns summed over the windows that survive the gaps
    (:func:`noisefit.avar_gaps.covariance_tensor_gapped`)."""
    m = np.asarray(m, dtype=np.int64).ravel()
    n = int(n_samples)
    if m.size == 0 or np.any(m < 1) or np.any(n - 2 * m + 1 < 1):
        raise ValueError(f"model_tensor: every m must satisfy 1 <= m <= (n-1)/2 for n = {n}")
    if present is not None:
        present = np.asarray(present)
        if present.dtype != bool or present.shape != (n,):
            raise ValueError(f"present must be a boolean mask of the {n} samples (True where "
                             f"present), not {present.dtype} of shape {present.shape}")
    filt, gms = _columns(model)

    def cols(lag, mi, mj):
        C = _nbk_columns(np.ascontiguousarray(lag, dtype=float).tobytes(), int(mi), int(mj),
                         float(dt))
        rows = [C[0], C[1], C[2]]
        if filt is not None:
            rows[0] = rows[0] + _c_extra(lag, mi, mj, filt[0], filt[1], dt)
        for kind, Tc in gms:
            rows.append(_c_extra(lag, mi, mj, kind, Tc, dt))
        return np.stack(rows)

    if present is not None and not present.all():
        return covariance_tensor_gapped(m, present, dt, columns=cols)
    return covariance_tensor(m, n, dt, columns=cols)


def toeplitz_covariance(m, n_samples: int, dt: float, params: NoiseParams, extra=(), *,
                        present=None) -> np.ndarray:
    """Brute-force ``2 tr(A_i S A_j S)`` for the Gaussian part (no R, no Sinusoid) of a short
    record (n_samples up to a few hundred): the oracle of :func:`model_tensor`'s tests. With
    `present` (boolean sample mask) ``A_i`` averages only the windows without a missing
    sample (:func:`noisefit.avar_gaps.window_mask`), as the gapped AVAR does."""
    n = int(n_samples)
    present = np.ones(n, dtype=bool) if present is None else np.asarray(present, dtype=bool)
    h = np.arange(n)
    r = np.zeros(n)
    p = params.filled()
    terms = theory.check_extra(extra)
    filt = [t for t in terms if t.IS_FILTER]
    if p.N:
        r += (np.asarray(theory.extra_autocovariance(filt[0], h, dt=dt)) * p.N**2 if filt
              else np.where(h == 0, p.N**2 / dt, 0.0))
    if p.Q:
        r += p.Q**2 / dt**2 * np.select([h == 0, h == 1], [2.0, -1.0], 0.0)
    if p.K:  # interval means of a Wiener rate: not stationary
        raise ValueError("toeplitz_covariance: the Wiener rate (K) is not stationary; leave K out")
    for t in terms:
        if isinstance(t, (theory.GaussMarkov, theory.FlickerPM)):
            r += np.asarray(theory.extra_autocovariance(t, h, dt=dt))
    S = r[np.abs(np.subtract.outer(h, h))]
    if p.B:
        raise ValueError("toeplitz_covariance: flicker is not stationary; leave B out")
    A = []
    for mm in np.asarray(m, dtype=int):
        valid = np.flatnonzero(window_mask(present, mm))
        w = np.zeros((valid.size, n))
        for row, kk in enumerate(valid):
            w[row, kk:kk + mm] = -1.0 / mm
            w[row, kk + mm:kk + 2 * mm] = 1.0 / mm
        A.append(w.T @ w / (2 * w.shape[0]) @ S)        # A_i S
    return np.array([[2 * np.sum(ASi * ASj.T) for ASj in A] for ASi in A])  # 2 tr(A_i S A_j S)

