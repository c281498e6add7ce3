"""The fast exact Kalman likelihood: steady-state filter in blocks plus an exact start correction.

``method="fast"`` (what ``"auto"`` picks when N is in the model and the record has at most
:data:`MAX_SEGMENTS` runs of samples between gaps): exact to rounding, not to a tolerance
(tests: 1e-13 relative, also when the Riccati transient outlasts the record).
The steady-state filter (gain from the DARE, solved by the structure-preserving doubling
algorithm, Chu, Fan & Lin 2005, with log2(record) + 10 doubling steps, i.e. a horizon of
1000 records) is exactly the Kalman filter for the prior ``N(m, P_ss)``
on the state at the start of a run; the true prior ``N(m, P)`` differs by ``D = P - P_ss``,
a rank-s random effect whose filtered design is ``Gamma_k = H Acl^k``. By Woodbury and the
determinant lemma (``M = sum_k Gamma_k' Gamma_k / F``, ``b = sum_k Gamma_k' v_k / F``,
``Sigma_2 = D (I + M D)^-1``)::

    sum_k log F_k = n log F_ss + log det(I + M D),   S = S_ss - b' Sigma_2 b,

and the state after the run is ``N(x_ss + Acl^n Sigma_2 b, P_ss + Acl^n Sigma_2 Acl^n')``;
a gap of g samples is g predictions, in closed form by doubling. So the transient after the
start and after each gap is handled exactly (the steady-state gain from the first sample
would bias K by +95%, design.md), and the steady-state recursion, a linear time-invariant
filter, is evaluated in blocks of :data:`BLOCK` samples by matrix products: within a block
a Toeplitz product with the impulse response, between blocks a scan over n / BLOCK steps.
The regression columns (affine in time within a run) never pass over the samples: they
are outputs of an autonomous linear system whose sums are Stein sums (doubling), and only
their cross products with the data cost one more small product per block. The cost is
about 2 BLOCK + 6 s flops per sample in large matrix products: for 10^6 samples of the
17-state QNBKR model 0.03 s (gradient 0.06 s) against about 5 s for the scan, on the
2-core development machine (benchmarks/bench_kalman.py).

The model is that of :mod:`noisefit.statespace_model`; the sums returned are those of the
exact filter (:class:`noisefit.kalman_exact.FilterSums`), to rounding; the likelihood built
from them is in :mod:`noisefit.statespace`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from noisefit.kalman_exact import FilterSums
from noisefit.statespace_model import StateSpaceMatrices, noise_cross

__all__ = ["BLOCK", "MAX_SEGMENTS", "fast_sums", "sda_iterations"]

BLOCK = 64
"""Block length of the fast path's blocked linear filter (samples)."""
MAX_SEGMENTS = 64
"""The fast path handles records with at most this many runs of samples between gaps."""
_SDA_MIN_ITERATIONS = 24   # doubling steps of the DARE solver (horizon 2^k samples): at least
_SDA_EXTRA = 10            # ... and log2(record) + 10, i.e. 1000x the record (tests: 1e-12)


# ============================================================================ linear algebra


def sda_iterations(n_span: int) -> int:
    """Doubling steps of the DARE solver for a record of `n_span` samples: log2(n_span) + 10
    (a horizon of 1000 records), at least 24."""
    return max(_SDA_MIN_ITERATIONS, int(math.ceil(math.log2(max(n_span, 2)))) + _SDA_EXTRA)


def _dare(A, H, Qs, r, iterations: int = 40):
    """Stabilising solution of the filter DARE P = A P A' - A P H'(H P H' + r)^-1 H P A' + Qs
    by the structure-preserving doubling algorithm (Chu, Fan & Lin 2005, for
    X = A_c' X (I + G X)^-1 A_c + Q with A_c = A', G = H'H/r, Q = Qs). Needs r > 0."""
    s = A.shape[0]
    eye = jnp.eye(s)

    def body(_, c):
        Ak, Gk, Hk = c
        W = eye + Gk @ Hk
        WAG = jnp.linalg.solve(W, jnp.concatenate([Ak, Gk], axis=1))
        WA, WG = WAG[:, :s], WAG[:, s:]
        A1 = Ak @ WA
        G1 = Gk + Ak @ WG @ Ak.T
        H1 = Hk + Ak.T @ Hk @ WA
        return A1, 0.5 * (G1 + G1.T), 0.5 * (H1 + H1.T)

    init = (A.T, jnp.outer(H, H) / r, Qs)
    _, _, P = jax.lax.fori_loop(0, iterations, body, init)
    return P


def _stein_partial(Phi, C, n: int):
    """(Phi^n, sum_{k<n} Phi'^k C Phi^k) by binary doubling; n a static int >= 0."""
    s = Phi.shape[0]
    acc_P, acc_S = jnp.eye(s), jnp.zeros_like(C)
    pw_P, pw_S = Phi, C
    first = True
    while n:
        if n & 1:
            if first:
                acc_P, acc_S = pw_P, pw_S
                first = False
            else:
                acc_S = acc_S + acc_P.T @ pw_S @ acc_P
                acc_P = pw_P @ acc_P
        n >>= 1
        if n:
            pw_S = pw_S + pw_P.T @ pw_S @ pw_P
            pw_P = pw_P @ pw_P
    return acc_P, acc_S


# ---------------------------------------------------------------------------- steady state


class _Steady(NamedTuple):
    P: Any        # steady-state predicted covariance
    F: Any        # innovation variance
    Acl: Any      # A - A K H
    AK: Any       # A K
    Apow: Any     # (BLOCK + 1, s, s) Acl^0 .. Acl^BLOCK
    Cpow: Any     # (BLOCK, s) H Acl^i
    Gm: Any       # (s, BLOCK) Acl^(BLOCK-1-j) A K
    T: Any        # (BLOCK, BLOCK) strictly lower Toeplitz of h_i = H Acl^i A K
    Phi: Any      # (s+2, s+2) generator of the regression columns' filter (see _segment)
    Cphi: Any     # (BLOCK, s+2) rows c' Phi^i
    PhiL: Any     # Phi^BLOCK


def _steady(mats: StateSpaceMatrices, L: int, iterations: int) -> _Steady:
    A, H, Qs, r = mats[:4]
    s = A.shape[0]
    Sx = noise_cross(mats)
    if Sx is None:
        P = _dare(A, H, Qs, r, iterations)
        F = H @ P @ H + r
        Kg = P @ H / F
        AK = A @ Kg
    else:
        # correlated noises: the DARE of (A - Sx H'/r, Qs - Sx Sx'/r) (Anderson & Moore)
        Qt = Qs - jnp.outer(Sx, Sx) / r
        P = _dare(A - jnp.outer(Sx, H) / r, H, 0.5 * (Qt + Qt.T), r, iterations)
        F = H @ P @ H + r
        AK = (A @ (P @ H) + Sx) / F
    Acl = A - jnp.outer(AK, H)

    def pw(Pk, _):
        return Pk @ Acl, Pk

    last, pows = jax.lax.scan(pw, jnp.eye(s), None, length=L)
    Apow = jnp.concatenate([pows, last[None]], axis=0)
    Cpow = jnp.einsum("s,lst->lt", H, pows)         # (L, s): H Acl^i
    gcols = pows @ AK                                # (L, s): Acl^i A K
    Gm = gcols[::-1].T                               # (s, L): column j = Acl^(L-1-j) A K
    h = Cpow @ AK                                    # (L,): H Acl^i A K
    i = np.arange(L)[:, None]
    j = np.arange(L)[None, :]
    idx = i - 1 - j
    T = jnp.where(jnp.asarray(idx >= 0), h[np.clip(idx, 0, L - 1)], 0.0)
    # regression columns X_j = c0 + c1 j: xi_j = (xhat_j, c0 + c1 j, c1), xi_{j+1} = Phi xi_j,
    # innovation c' xi_j with c = (-H, 1, 0)
    top = jnp.concatenate([Acl, AK[:, None], jnp.zeros((s, 1))], axis=1)
    Phi = jnp.concatenate([top, jnp.asarray(np.eye(s + 2)[s:])
                           + jnp.asarray(np.eye(s + 2, k=1)[s:])], axis=0)
    cvec = jnp.concatenate([-H, jnp.array([1.0, 0.0])])

    def cp(row, _):
        return row @ Phi, row

    _, Cphi = jax.lax.scan(cp, cvec, None, length=L)
    PhiL, _ = _stein_partial(Phi, jnp.zeros((s + 2, s + 2)), L)
    return _Steady(P=P, F=F, Acl=Acl, AK=AK, Apow=Apow, Cpow=Cpow, Gm=Gm, T=T, Phi=Phi,
                   Cphi=Cphi, PhiL=PhiL)


def _segment(st: _Steady, xy, xX, P_in, y, c0, c1):
    """Exact filter over a run y (n_s,) of observed samples, prior N(x, P_in) on the first
    state (x = xy for the data, xX (s, p) for the regression columns, whose values in the run
    are ``c0 + c1 j``): (FilterSums, xy after, xX after, covariance after).

    The data go through the steady-state filter in blocks (:func:`_data_pass`); the
    regression columns, affine in j, are the outputs of the autonomous system Phi and need no
    pass over the samples: their sums are Stein sums of Phi (doubling), and their cross
    products with the data come from omega = sum_j Phi'^j c v_j, one more product per block.
    The start correction D = P_in - P_ss enters by Woodbury (module docstring)."""
    n_s = y.shape[0]
    s = st.P.shape[0]
    x, Syy, omega = _data_pass(st, xy, y)
    cvec = st.Cphi[0]
    Phin, Mphi = _stein_partial(st.Phi, jnp.outer(cvec, cvec), n_s)
    Xi0 = jnp.concatenate([xX, jnp.asarray(c0)[None, :], jnp.asarray(c1)[None, :]], axis=0)
    F = st.F
    M = Mphi[:s, :s] / F                         # sum Gamma' Gamma / F, Gamma_j = H Acl^j
    SXX = Xi0.T @ Mphi @ Xi0
    SyX = omega @ Xi0
    By = -omega[:s]                              # sum Gamma_j' v_j
    BX = -Mphi[:s, :] @ Xi0                      # sum Gamma_j' v^X_j
    S = jnp.block([[Syy[None, None], SyX[None, :]], [SyX[:, None], SXX]]) / F
    B = jnp.concatenate([By[:, None], BX], axis=1) / F
    An = Phin[:s, :s]
    D = P_in - st.P
    IDM = jnp.eye(s) + D @ M
    sign, logdet_c = jnp.linalg.slogdet(IDM)
    Sig2 = jnp.linalg.solve(IDM, D)
    Sig2 = 0.5 * (Sig2 + Sig2.T)
    S = S - B.T @ Sig2 @ B
    logdet = n_s * jnp.log(F) + jnp.where(sign > 0, logdet_c, jnp.nan)
    corr = An @ (Sig2 @ B)
    xy_end = x + corr[:, 0]
    xX_end = Phin[:s, :] @ Xi0 + corr[:, 1:]
    P_end = st.P + An @ Sig2 @ An.T
    return FilterSums(logdet, S), xy_end, xX_end, 0.5 * (P_end + P_end.T)


def _data_pass(st: _Steady, x, y):
    """The run y (n_s,) through the steady-state filter from state x, in blocks of L samples
    (a Toeplitz product within a block, a scan over the blocks): (state after, sum of the
    squared steady-state innovations, omega = sum_j Phi'^j c v_j)."""
    n_s = y.shape[0]
    L = st.T.shape[0]
    nb, rem = divmod(n_s, L)
    Syy = jnp.zeros(())
    if nb:
        Yb = y[: nb * L].reshape(nb, L)
        U = Yb @ st.Gm.T                                                  # (nb, s)
        PL = st.Apow[L]

        def fwd(xb, u):
            return PL @ xb + u, xb

        x, xs = jax.lax.scan(fwd, x, U)                                   # xs: block starts
        V = Yb - xs @ st.Cpow.T - Yb @ st.T.T                            # (nb, L)
        Syy = Syy + jnp.sum(V * V)
        Wphi = V @ st.Cphi                                                # (nb, s+2)
    if rem:
        yr = y[nb * L:]
        Vr = yr - st.Cpow[:rem] @ x - st.T[:rem, :rem] @ yr
        x = st.Apow[rem] @ x + st.Gm[:, L - rem:] @ yr
        Syy = Syy + Vr @ Vr
        Wr = Vr @ st.Cphi[:rem]
    # omega = sum_b (Phi^L)'^b Wphi_b (+ the remainder as block nb): Horner from the end
    if nb:
        PhiLt = st.PhiL.T

        def bwd(a, w):
            return w + PhiLt @ a, None

        init = Wr if rem else Wphi[-1]
        rest = Wphi if rem else Wphi[:-1]
        omega, _ = jax.lax.scan(bwd, init, rest, reverse=True)
    else:
        omega = Wr
    return x, Syy, omega


def fast_sums(mats: StateSpaceMatrices, segments, structure) -> FilterSums:
    """Fast exact path (module docstring): the exact filter's
    :class:`~noisefit.kalman_exact.FilterSums` of the data and regression columns. `mats` from
    :meth:`noisefit.statespace_model.StateSpaceModel.matrices` (with N); `segments` a tuple
    of (n_s,) arrays of observed runs (u); the static `structure` (a
    :class:`noisefit.kalman_reml.RecordStructure`) holds the block length, the gaps before
    each run and the regression columns' coefficients."""
    A, Qs, P0 = mats.A, mats.Qs, mats.P0
    st = _steady(mats, structure.block, sda_iterations(structure.model.n_span))
    s = A.shape[0]
    p = structure.p
    xy = jnp.zeros(s)
    xX = jnp.zeros((s, p))
    P = P0
    logdet = jnp.zeros(())
    S = jnp.zeros((1 + p, 1 + p))
    for g, y, (c0, c1) in zip(structure.gaps, segments, structure.columns):
        if g:
            At_g, W = _stein_partial(A.T, Qs, g)
            Ag = At_g.T
            xy, xX = Ag @ xy, Ag @ xX
            P = Ag @ P @ Ag.T + W
            P = 0.5 * (P + P.T)
        sums, xy, xX, P = _segment(st, xy, xX, P, y, np.asarray(c0), np.asarray(c1))
        logdet = logdet + sums.logdet
        S = S + sums.S
    return FilterSums(logdet, S)
