"""The noise components as one linear Gaussian state-space model; the exact Kalman likelihood.

Data convention (design.md): ``y[k]``, k = 0..n-1, is the mean rate over ``[k dt, (k+1) dt]``
in rate units ``u``. Every component of eq. (14) (Siraya 2020; IEEE Std 952-1997 Annex C) is
written as a state-space term of these interval means:

* **N** (white rate, two-sided PSD N^2): measurement noise of variance ``r = N^2 / dt``.
* **Q** (white noise of std Q in the integrated signal, differenced): ``(e[k+1] - e[k]) / dt``,
  an MA(1) carried in two states ``(e[k+1], e[k])``: ``A = [[0, 0], [1, 0]]``, process noise
  ``diag(Q^2, 0)``, loading ``(1/dt, -1/dt)``, start ``Q^2 I``.
* **K** (Wiener rate w, increments of variance K^2 dt): the sample is the exact interval mean
  ``w_k + u_k`` with ``w_k`` the rate at the interval start and
  ``u_k = (1/dt) int_0^dt (w(k dt + s) - w_k) ds``. For a Brownian motion of variance K^2
  per second, ``Var u = K^2 dt / 3``, ``Cov(dW, u) = K^2 dt / 2`` (``u = dW/2 + bridge``,
  ``Var bridge = K^2 dt / 12``). The increment given u is ``dW = (3/2) u + eps`` with
  ``Var eps = K^2 dt (1 - 3/4) = K^2 dt / 4``, independent of the next interval's u. So the
  two states ``(w_k, u_k)`` evolve with ``A = [[1, 3/2], [0, 0]]``, process noise
  ``diag(K^2 dt / 4, K^2 dt / 3)``, loading ``(1, 1)``; ``Var(w_{k+1} - w_k) = K^2 dt`` and
  the AVAR is ``K^2 tau / 3`` exactly (no point-sampling term). ``w_0 = 0``: the unknown
  initial rate is the constant bias below.
* **B** (flicker, PSD B^2 / (2 pi f)): a sum of J first-order Gauss-Markov (AR(1)) states with
  log-spaced correlation times ``T_j`` from below dt to beyond the record, stationary
  variances ``B^2 v_j`` (:func:`flicker_basis`): the AVAR of the sum matches
  ``(2 ln2/pi) B^2`` within :data:`FLICKER_TOLERANCE` for every ``m = tau/dt`` from 1 to
  half the record (the fit and the error achieved are in :class:`FlickerBasis`).
* **bias** (unknown constant) and **R** (drift ``R t``): deterministic, so they are a
  regression ``X beta`` with a diffuse (flat) prior on beta, never states of a Riccati
  equation (design.md's trap). The likelihood is the restricted (REML, de Jong 1991 "The
  likelihood for a state space model", Biometrika 75:165) density of the series with the
  regression removed::

      l = -1/2 [ (n - p) log 2 pi + log|Sigma| + log|X' Sigma^-1 X| - log|X' X|
                 + y' (Sigma^-1 - Sigma^-1 X (X' Sigma^-1 X)^-1 X' Sigma^-1) y ]

  (the density of ``A' y`` for any orthonormal basis A of the contrasts, ``A' X = 0``); it
  equals ``lim_{kappa -> inf} [l_kappa + (p/2) log(2 pi kappa)] + (1/2) log|X'X|`` for a
  ``N(0, kappa I)`` prior on beta, and Durbin & Koopman's exact diffuse log-likelihood plus
  the same constant. It does not depend on R (nor on the bias): R's estimate is the GLS
  (smoothed diffuse state) slope, :meth:`KalmanLikelihood.trend`.

Terms beyond eq. (14) (issue 11; ``extra=`` terms of :mod:`noisefit.theory`, their
parameters traced, a MovingAverage's L static). Some of them need a measurement noise
correlated with the process noise of the same step, ``Cov(w[k], v[k]) = S``
(:class:`CorrelatedStateSpaceMatrices`; the filter's gain is then ``(A P H' + S) / F``,
the DARE that of ``(A - S H'/r, Qs - S S'/r)``); the five-term model has no S and its
numbers are bit for bit what they were:

* **GaussMarkov(sigma, Tc)**, exact for interval means of the OU rate: one state, the point
  value ``x[k]`` at the interval start, ``a = dt/Tc``, ``phi = e^-a``: ``x[k+1] = phi x[k] +
  e1``, ``y[k] = c x[k] + e2`` with ``c = (1 - phi)/a``, ``Var e1 = sigma^2 (1 - phi^2)``,
  ``Cov(e1, e2) = sigma^2 (1 - phi)^2 / a``, ``Var e2 = 2 sigma^2 g(a) / a^2``,
  ``g(a) = a - 2 (1 - e^-a) + (1 - e^-2a)/2`` (a series below a = 1: no cancellation
  for Tc up to 1e5 dt and beyond), start ``N(0, sigma^2)``. Its autocovariance is the
  ARMA(1,1) of ``theory.extra_autocovariance`` exactly (tests, 1e-10).
* **Sinusoid(A, f0)**, random phase: two states rotating by ``w = 2 pi f0 dt`` per sample,
  ``(A', 0)`` read out, ``A' = A sinc(f0 dt)``, no process noise, start ``N(0, A'^2/2 I)``
  (the random phase's covariance: the Gaussian with the sinusoid's second moments, so the
  likelihood is Gaussian in the amplitude where the simulated sinusoid has fixed A).
* **LowPass(a)** on the white part ``w[k]`` (variance N^2/dt): ``x[k] = a x[k-1] + (1-a) w[k]``,
  one state ``x[k-1]``, ``y[k] = a x[k-1] + v[k]``, ``v[k] = (1-a) w[k]`` both the
  measurement noise and the state's innovation (S = r_LP), stationary start.
* **MovingAverage(L)** on the white part: L - 1 lag states ``(w[k-1], ..., w[k-L+1])``,
  ``y[k] = (w[k] + sum of the states)/L``, measurement noise ``w[k]/L``, S = ``(N^2/dt)/L``
  on the first lag state. With N alone the MA has zeros on the unit circle (no stabilising
  DARE solution): the steady state is then P = 0 on those modes, an exact fixed point, and
  the fast path's start correction stays exact (tests).

A filter replaces N's white measurement noise; GaussMarkov adds its own ``Var e2`` to r.
The extra states follow the five terms' (before the trend states of ``trend_variance``).

Two evaluations of the same number:

* ``method="exact"``: the textbook time-varying Kalman filter (``lax.scan`` over the samples),
  the regression columns filtered alongside the data (de Jong's augmented filter); NaN samples
  are gaps (prediction without update). O(n s^3).
* ``method="fast"`` (what ``"auto"`` picks when N is in the model and the record has at most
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

Everything is JAX in float64 (``import noisefit`` enables it), jit-, grad- and vmap-able in
the parameters; inputs are validated in Python before tracing; a value that cannot be
evaluated is ``-inf``, never NaN.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from noisefit import theory
from noisefit.params import NAMES, NoiseParams, parse_components
from noisefit.validation import check_dt, check_series

__all__ = [
    "BLOCK", "EXTRA_STATES", "FLICKER_TOLERANCE", "MAX_SEGMENTS", "CorrelatedStateSpaceMatrices",
    "FlickerBasis", "KalmanLikelihood", "StateSpaceMatrices", "StateSpaceModel", "TrendEstimate",
    "block_means", "build_loglik", "build_model", "extra_param_names", "extra_spec",
    "filter_loglik", "flicker_basis", "kalman_loglik",
]

FLICKER_COEF = 2.0 * math.log(2.0) / math.pi
FLICKER_TOLERANCE = 0.01
"""Largest relative error allowed of the flicker approximation's AVAR against eq. (14)."""
BLOCK = 64
"""Block length of the fast path's blocked linear filter (samples)."""
MAX_SEGMENTS = 64
"""The fast path handles records with at most this many runs of samples between gaps."""
_SDA_MIN_ITERATIONS = 24   # doubling steps of the DARE solver (horizon 2^k samples): at least
_SDA_EXTRA = 10            # ... and log2(record) + 10, i.e. 1000x the record (tests: 1e-12)
_LOG2PI = math.log(2.0 * math.pi)


# ============================================================================ flicker basis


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
def flicker_basis(n_span: int, per_decade: float = 2.0) -> FlickerBasis:
    """Gauss-Markov sum for flicker noise over a record of `n_span` samples.

    Corners: `per_decade` log-spaced correlation times per decade from 10^-0.5 dt to
    10^0.5 n_span dt, plus four more in the first decade (10^-0.5 .. 10 dt, where the
    discrete AVAR at m = 1, 2, 3 is hardest to flatten). Weights: the minimax (linear
    program) fit of the sum's exact discrete AVAR to (2 ln2/pi) on every m from 1 to
    n_span/2 (160 log-spaced m above 32, all m below), non-negative. Design.md's equal
    weights ``A_i = ln10 B^2/(pi^2 p f_i)`` are the continuous-limit start; the discrete fit
    is what makes m = 1..4 and the ends of the record flat.

    Achieved (per_decade = 2, checked against theory.gauss_markov_avar on every m in the
    tests): 0.61% max error with 5, 7, 8, 10, 11, 13 terms for n_span = 2^6, 2^10, 2^12,
    2^15, 2^17, 2^20 (the LP keeps only the corners it needs and spreads the error evenly
    over m; the floor is set by m = 1..3, where first-order terms cannot be flatter).
    per_decade = 1: 2.0%; 3: 0.59%; 6: 0.55%.
    """
    from scipy.optimize import linprog

    n_span = int(n_span)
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
    G = np.stack([_ar1_avar_exact(t, m) for t in T], axis=1) / FLICKER_COEF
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


# ============================================================================ the model


class StateSpaceMatrices(NamedTuple):
    """Time-invariant model ``x[k+1] = A x[k] + w``, ``y[k] = H x[k] + v`` (predicted form).

    ``A`` (s, s), ``H`` (s,), ``Qs`` (s, s) covariance of w, ``r`` variance of v (u^2),
    ``P0`` (s, s) covariance of x[0] (mean zero). With ``trend_variance`` the last two
    states are the level ``c`` and slope ``b`` of the bias and drift (``c[k+1] = c[k] + dt b``,
    ``c[0] ~ N(0, kappa)``, ``b ~ N(0, kappa)``), for peer filters that have no regression.
    """

    A: Any
    H: Any
    Qs: Any
    r: Any
    P0: Any


class CorrelatedStateSpaceMatrices(NamedTuple):
    """:class:`StateSpaceMatrices` plus ``S`` (s,), the covariance ``Cov(w[k], v[k])`` of the
    process noise and the measurement noise of the same step: what the terms beyond eq. (14)
    need (:meth:`StateSpaceModel.matrices` returns it when the model has ``extra`` terms).
    The one-step predictor is then ``x[k+1|k] = A x[k|k-1] + G (y[k] - H x[k|k-1])`` with
    ``G = (A P H' + S) / F`` and ``P' = A P A' + Qs - F G G'``; the implied autocovariance
    of a stationary model is ``H P0 H' + r`` at lag 0 and ``H A^h P0 H' + H A^(h-1) S`` at
    lag h >= 1."""

    A: Any
    H: Any
    Qs: Any
    r: Any
    P0: Any
    S: Any


def _cross(mats):
    """The noise cross-covariance S of `mats`, or None (five-term matrices)."""
    return getattr(mats, "S", None)


@dataclasses.dataclass(frozen=True)
class StateSpaceModel:
    """Static configuration (hashable): which components, dt, the flicker basis.

    Parameters are separate (a NoiseParams pytree, traced); :meth:`matrices` maps them to the
    state-space matrices. State order: Q ``(e[k+1], e[k])``, K ``(w_k, u_k)``, B (J GM
    states), then the ``extra`` terms in their order (:data:`EXTRA_STATES`). The bias
    (always) and the drift (when R is a component) are the regression.

    ``extra``: the static description of the terms beyond eq. (14), one ``(KIND, L)`` pair
    per term (``L`` the MovingAverage length, else None), as :func:`extra_spec` gives it;
    their parameter values are passed to :meth:`matrices` (traced).
    """

    components: tuple
    dt: float
    flicker: FlickerBasis | None = None
    n_span: int = 1024
    extra: tuple = ()

    @property
    def n_states(self) -> int:
        return (2 * ("Q" in self.components) + 2 * ("K" in self.components)
                + (len(self.flicker.T) if "B" in self.components else 0)
                + sum(_extra_states(kind, L) for kind, L in self.extra))

    @property
    def n_regressors(self) -> int:
        return 2 if "R" in self.components else 1

    @property
    def has_white(self) -> bool:
        return "N" in self.components

    def matrices(self, params: NoiseParams, *, trend_variance: float | None = None,
                 extra=None) -> StateSpaceMatrices | CorrelatedStateSpaceMatrices:
        """State-space matrices for `params` (Q u s, N u s^1/2, B u, K u s^-1/2; R unused).

        `trend_variance`: add the bias and drift as states with that prior variance (for
        comparing with filters that have no diffuse regression).
        `extra`: the values of the model's extra terms (a tuple of noisefit.theory terms
        matching :attr:`extra`; floats or tracers); required when the model has extra terms,
        and then the result is a :class:`CorrelatedStateSpaceMatrices` (module docstring,
        "Terms beyond eq. (14)").
        """
        dt = self.dt
        f64 = jnp.float64
        blocks_A, blocks_Q, blocks_P, loads = [], [], [], []
        if "Q" in self.components:
            q2 = jnp.asarray(params.Q, f64) ** 2
            blocks_A.append(jnp.array([[0.0, 0.0], [1.0, 0.0]]))
            blocks_Q.append(jnp.array([[1.0, 0.0], [0.0, 0.0]]) * q2)
            blocks_P.append(jnp.eye(2) * q2)
            loads.append(jnp.array([1.0 / dt, -1.0 / dt]))
        if "K" in self.components:
            k2 = jnp.asarray(params.K, f64) ** 2 * dt
            blocks_A.append(jnp.array([[1.0, 1.5], [0.0, 0.0]]))
            blocks_Q.append(jnp.diag(jnp.array([0.25, 1.0 / 3.0])) * k2)
            blocks_P.append(jnp.diag(jnp.array([0.0, 1.0 / 3.0])) * k2)
            loads.append(jnp.ones(2))
        if "B" in self.components:
            b2 = jnp.asarray(params.B, f64) ** 2
            T = np.asarray(self.flicker.T)
            v = np.asarray(self.flicker.variance)
            blocks_A.append(jnp.diag(jnp.asarray(np.exp(-1.0 / T))))
            blocks_Q.append(jnp.diag(jnp.asarray(-np.expm1(-2.0 / T) * v)) * b2)
            blocks_P.append(jnp.diag(jnp.asarray(v)) * b2)
            loads.append(jnp.ones(len(T)))
        n_plain = sum(b.shape[0] for b in blocks_A)
        r_extra = None
        cross = []
        if self.extra:
            terms = _check_extra_values(extra, self.extra)
            nvar = (jnp.asarray(params.N, f64) ** 2 / dt if "N" in self.components
                    else jnp.zeros((), f64))
            r_extra = jnp.zeros((), f64)
            for term in terms:
                blk = _extra_block(term, dt, nvar)
                r_extra = r_extra + blk[4]
                if blk[0] is None:
                    continue
                blocks_A.append(blk[0])
                blocks_Q.append(blk[1])
                blocks_P.append(blk[3])
                loads.append(blk[2])
                cross.append(blk[5])
        elif extra:
            raise ValueError("extra terms given, but this model has none: build it with "
                             "build_model(..., extra=terms)")
        if trend_variance is not None:
            kappa = float(trend_variance)
            blocks_A.append(jnp.array([[1.0, dt], [0.0, 1.0]]))
            blocks_Q.append(jnp.zeros((2, 2)))
            blocks_P.append(jnp.eye(2) * kappa)
            loads.append(jnp.array([1.0, 0.0]))
        if not blocks_A:
            raise ValueError(f"components={''.join(self.components)!r} has no stochastic term: "
                             "add N, Q, B or K")
        A = jax.scipy.linalg.block_diag(*blocks_A)
        Qs = jax.scipy.linalg.block_diag(*blocks_Q)
        P0 = jax.scipy.linalg.block_diag(*blocks_P)
        H = jnp.concatenate(loads)
        if r_extra is None:
            r = (jnp.asarray(params.N, f64) ** 2 / dt if "N" in self.components
                 else jnp.zeros((), f64))
            return StateSpaceMatrices(A=A, H=H, Qs=Qs, r=r, P0=P0)
        filtered = any(_is_filter(kind) for kind, _ in self.extra)
        r = r_extra
        if "N" in self.components and not filtered:
            r = r + jnp.asarray(params.N, f64) ** 2 / dt
        tail = A.shape[0] - n_plain - sum(c.shape[0] for c in cross)
        S = jnp.concatenate([jnp.zeros(n_plain, f64), *cross, jnp.zeros(tail, f64)])
        return CorrelatedStateSpaceMatrices(A=A, H=H, Qs=Qs, r=r, P0=P0, S=S)

    def regressors(self, n: int) -> np.ndarray:
        """(n, p) regression columns: 1 and, with R, the scaled time ``((k + 1/2) - n/2) / n``
        (interval midpoints; the scaling only conditions the numbers, the REML value does not
        depend on the basis)."""
        cols = [np.ones(n)]
        if "R" in self.components:
            cols.append((np.arange(n) + 0.5 - 0.5 * n) / n)
        return np.stack(cols, axis=1)


# ============================================================================ extra terms


EXTRA_STATES = {"GaussMarkov": 1, "Sinusoid": 2, "LowPass": 1, "MovingAverage": None}
"""States per extra term (MovingAverage: L - 1 lag states, one placeholder state for L = 1)."""


def _extra_states(kind: str, L) -> int:
    if kind == "MovingAverage":
        return max(int(L) - 1, 1)
    return EXTRA_STATES[kind]


def _is_filter(kind: str) -> bool:
    return kind in ("MovingAverage", "LowPass")


def extra_spec(extra) -> tuple:
    """The static (hashable) description of extra terms: ``((KIND, L or None), ...)`` (L the
    MovingAverage length). Accepts noisefit.theory terms or an existing spec."""
    if isinstance(extra, tuple) and all(isinstance(t, tuple) and len(t) == 2
                                        and isinstance(t[0], str) for t in extra):
        return extra
    terms = theory.check_extra(extra)
    return tuple((t.KIND, int(t.L) if t.KIND == "MovingAverage" else None) for t in terms)


def _check_extra_values(extra, spec: tuple) -> tuple:
    """`extra` (terms) against the model's static `spec`; float leaves as float64 scalars."""
    if extra is None:
        raise ValueError(f"this model has extra terms {[k for k, _ in spec]}: pass their values "
                         "(extra=(theory.GaussMarkov(sigma, Tc), ...))")
    terms = theory.check_extra(extra)
    got = tuple((t.KIND, int(t.L) if t.KIND == "MovingAverage" else None) for t in terms)
    if got != spec:
        raise ValueError(f"extra terms {got} do not match the model's {spec} (same kinds, order "
                         "and MovingAverage L; build a new likelihood for other terms)")
    out = []
    for t in terms:
        leaves, tree = jax.tree_util.tree_flatten(t)
        vals = []
        for v in leaves:
            if not isinstance(v, jax.core.Tracer) and np.ndim(v) != 0:
                raise ValueError(f"{t.KIND} has a field of shape {np.shape(v)}: the Kalman path "
                                 "takes scalar parameters; use jax.vmap over a batch")
            vals.append(jnp.asarray(v, dtype=jnp.float64))
        out.append(jax.tree_util.tree_unflatten(tree, vals))
    return tuple(out)


# g(a)/a^3 with g(a) = a - 2 (1 - e^-a) + (1 - e^-2a)/2 = sum_{k>=3} (-1)^(k+1) (2^(k-1) - 2) a^k / k!
_GMU_SERIES = tuple((-1) ** (k + 1) * (2 ** (k - 1) - 2) / math.factorial(k) for k in range(3, 30))


def _horner(coefs, x):
    acc = jnp.zeros_like(x) + coefs[-1]
    for c in coefs[-2::-1]:
        acc = acc * x + c
    return acc


def _gm_noise(a):
    """For interval means of an OU process with a = dt/Tc, per unit sigma^2: (c, Var e1,
    Cov(e1, e2), Var e2) of the exact form ``x[k+1] = phi x[k] + e1``, ``y[k] = c x[k] + e2``
    (x the point value at the interval start, e1 and e2 the same interval's noise):
    c = (1 - phi)/a, Var e1 = 1 - phi^2, Cov = (1 - phi)^2 / a, Var e2 = 2 g(a)/a^2, all
    without cancellation (series below a = 1)."""
    small = a < 1.0
    a_s = jnp.where(small, a, 0.5)
    a_l = jnp.where(small, 2.0, a)
    e1 = -jnp.expm1(-a)                       # 1 - phi
    c = e1 / a
    var_e1 = -jnp.expm1(-2.0 * a)
    cov = e1 * c
    g_l = (a_l + 2.0 * jnp.expm1(-a_l) - 0.5 * jnp.expm1(-2.0 * a_l)) / a_l**2
    var_e2 = 2.0 * jnp.where(small, a_s * _horner(_GMU_SERIES, a_s), g_l)
    return c, var_e1, cov, var_e2


def _extra_block(term, dt: float, nvar):
    """(A, Qs, H, P0, r, S) of one extra term; `nvar` = N^2/dt, the white variance a filter
    acts on. The exact interval-mean forms (module docstring, "Terms beyond eq. (14)")."""
    f64 = jnp.float64
    if term.KIND == "GaussMarkov":
        s2 = term.sigma**2
        a = dt / term.Tc
        c, var_e1, cov, var_e2 = _gm_noise(a)
        phi = jnp.exp(-a)
        return (phi.reshape(1, 1), (s2 * var_e1).reshape(1, 1), c.reshape(1),
                s2.reshape(1, 1), s2 * var_e2, (s2 * cov).reshape(1))
    if term.KIND == "Sinusoid":
        w = 2.0 * math.pi * term.f0 * dt
        cw, sw = jnp.cos(w), jnp.sin(w)
        amp2 = (term.A * jnp.sinc(term.f0 * dt)) ** 2
        A = jnp.stack([jnp.stack([cw, sw]), jnp.stack([-sw, cw])])
        return (A, jnp.zeros((2, 2), f64), jnp.array([1.0, 0.0]), 0.5 * amp2 * jnp.eye(2),
                jnp.zeros((), f64), jnp.zeros(2, f64))
    if term.KIND == "LowPass":
        a = term.a
        v = (1.0 - a) ** 2 * nvar
        return (a.reshape(1, 1), v.reshape(1, 1), a.reshape(1),
                (nvar * (1.0 - a) / (1.0 + a)).reshape(1, 1), v, v.reshape(1))
    # MovingAverage: states (w[k-1], ..., w[k-L+1]), y[k] = (w[k] + sum of the states) / L
    L = int(term.L)
    if L == 1:
        z = jnp.zeros((1, 1), f64)
        return z, z, jnp.zeros(1, f64), z, nvar, jnp.zeros(1, f64)
    s = L - 1
    A = jnp.asarray(np.eye(s, k=-1))
    e0 = np.zeros((s, s))
    e0[0, 0] = 1.0
    return (A, jnp.asarray(e0) * nvar, jnp.full(s, 1.0 / L), jnp.eye(s) * nvar,
            nvar / L**2, jnp.asarray(np.eye(s)[0]) * (nvar / L))


@functools.lru_cache(maxsize=64)
def _build_model(components="QNBKR", dt: float = 1.0, n: int = 1024, *,
                 flicker_per_decade: float = 2.0, extra: tuple = ()) -> StateSpaceModel:
    comps = parse_components(components)
    dt = check_dt(dt)
    if any(_is_filter(kind) for kind, _ in extra) and "N" not in comps:
        raise ValueError("a filter (MovingAverage, LowPass) acts on the white rate noise N: "
                         "add N to components")
    basis = flicker_basis(flicker_span(n), float(flicker_per_decade)) if "B" in comps else None
    return StateSpaceModel(components=comps, dt=dt, flicker=basis, n_span=flicker_span(n),
                           extra=extra)


def build_model(components="QNBKR", dt: float = 1.0, n: int = 1024, *,
                flicker_per_decade: float = 2.0, extra=()) -> StateSpaceModel:
    """The StateSpaceModel for `components`, sample interval `dt` (s) and a record of `n`
    samples (the flicker basis spans ``flicker_span(n)`` samples). Cached.

    `extra`: terms beyond eq. (14) (noisefit.theory GaussMarkov, Sinusoid, and at most one
    filter MovingAverage / LowPass on N), or their :func:`extra_spec`; only their kinds and
    the MovingAverage L are part of the model, their values go to :meth:`StateSpaceModel.matrices`."""
    return _build_model(components, dt, n, flicker_per_decade=flicker_per_decade,
                        extra=extra_spec(extra) if extra else ())


# ============================================================================ linear algebra


def _sda_iterations(n_span: int) -> int:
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


class _Sums(NamedTuple):
    logdet: Any       # sum of log F_k over observed samples
    S: Any            # (c, c) sum of v_k v_k' / F_k over observed samples (c = 1 + p columns)


# ---------------------------------------------------------------------------- exact filter


def _exact_sums(mats: StateSpaceMatrices, Y, ok) -> _Sums:
    """Time-varying Kalman filter over all samples (gaps: predict only), columns of Y filtered
    with the same gains (de Jong's augmented filter). Y (n, c) with zeros at gaps, ok (n,)."""
    A, H, Qs, r, P0 = mats[:5]
    s = A.shape[0]
    c = Y.shape[1]
    Sx = _cross(mats)
    if Sx is not None:
        return _exact_sums_correlated(A, H, Qs, r, P0, Sx, Y, ok)

    def step(carry, inp):
        x, P, logdet, S = carry
        yk, okk = inp
        v = yk - H @ x
        PH = P @ H
        F = H @ PH + r
        Kg = PH / F
        x_u = x + Kg[:, None] * v[None, :]
        P_u = P - jnp.outer(Kg, PH)
        x = jnp.where(okk, x_u, x)
        P = jnp.where(okk, P_u, P)
        logdet = logdet + jnp.where(okk, jnp.log(F), 0.0)
        S = S + jnp.where(okk, jnp.outer(v, v) / F, 0.0)
        x = A @ x
        P = A @ P @ A.T + Qs
        return (x, 0.5 * (P + P.T), logdet, S), None

    init = (jnp.zeros((s, c)), P0, jnp.zeros(()), jnp.zeros((c, c)))
    (_, _, logdet, S), _ = jax.lax.scan(step, init, (Y, ok))
    return _Sums(logdet, S)


def _exact_sums_correlated(A, H, Qs, r, P0, Sx, Y, ok) -> _Sums:
    """:func:`_exact_sums` with correlated process and measurement noise, Cov(w[k], v[k]) =
    Sx: the one-step predictor with gain G = (A P H' + Sx)/F (gaps: predict only)."""
    s = A.shape[0]
    c = Y.shape[1]

    def step(carry, inp):
        x, P, logdet, S = carry
        yk, okk = inp
        v = yk - H @ x
        PH = P @ H
        F = H @ PH + r
        G = (A @ PH + Sx) / F
        Ax = A @ x
        APA = A @ P @ A.T + Qs
        x = jnp.where(okk, Ax + G[:, None] * v[None, :], Ax)
        P = jnp.where(okk, APA - F * jnp.outer(G, G), APA)
        logdet = logdet + jnp.where(okk, jnp.log(F), 0.0)
        S = S + jnp.where(okk, jnp.outer(v, v) / F, 0.0)
        return (x, 0.5 * (P + P.T), logdet, S), None

    init = (jnp.zeros((s, c)), P0, jnp.zeros(()), jnp.zeros((c, c)))
    (_, _, logdet, S), _ = jax.lax.scan(step, init, (Y, ok))
    return _Sums(logdet, S)


def filter_loglik(mats: StateSpaceMatrices, y) -> jax.Array:
    """Plain Kalman log-likelihood (known start ``x[0] ~ N(0, P0)``, no regression) of a 1-D
    series `y` (NaN = gap), summed over the observed samples:
    ``-1/2 sum (log 2 pi + log F_k + v_k^2 / F_k)``. The reference that filterpy and
    statsmodels are checked against (tests); `mats` from :meth:`StateSpaceModel.matrices`."""
    y = np.asarray(y, dtype=np.float64)
    ok = ~np.isnan(y)
    sums = _exact_sums(mats, jnp.asarray(np.where(ok, y, 0.0))[:, None], jnp.asarray(ok))
    return -0.5 * (ok.sum() * _LOG2PI + sums.logdet + sums.S[0, 0])


# ---------------------------------------------------------------------------- fast path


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
    Sx = _cross(mats)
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
    are ``c0 + c1 j``): (_Sums, xy after, xX after, covariance after).

    The data go through the steady-state filter in blocks; the regression columns, affine in
    j, are the outputs of the autonomous system Phi and need no pass over the samples: their
    sums are Stein sums of Phi (doubling), and their cross products with the data come from
    omega = sum_j Phi'^j c v_j, one more product per block. The start correction D = P_in -
    P_ss enters by Woodbury (module docstring)."""
    n_s = y.shape[0]
    L = st.T.shape[0]
    s = st.P.shape[0]
    nb, rem = divmod(n_s, L)
    Syy = jnp.zeros(())
    omega = jnp.zeros(s + 2)
    x = xy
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
    return _Sums(logdet, S), xy_end, xX_end, 0.5 * (P_end + P_end.T)


def _fast_sums(mats: StateSpaceMatrices, segments, structure) -> _Sums:
    """Fast exact path: `segments` a tuple of (n_s,) arrays of observed runs; the static
    `structure` holds the gaps before each run and the regression columns' coefficients."""
    A, Qs, P0 = mats.A, mats.Qs, mats.P0
    st = _steady(mats, structure.block, _sda_iterations(structure.model.n_span))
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
    return _Sums(logdet, S)


# ============================================================================ likelihood


class _Structure(NamedTuple):
    """Static (hashable) description of the data: what the compiled function depends on."""

    model: StateSpaceModel
    method: str
    n: int
    n_obs: int
    p: int
    logdet_xtx: float
    gaps: tuple       # fast: missing samples before each run
    lengths: tuple    # fast: run lengths
    columns: tuple    # fast: per run, (c0, c1) of the regression columns c0 + c1 j
    block: int


class TrendEstimate(NamedTuple):
    """GLS (= smoothed diffuse state) estimate of the bias and the drift slope.

    ``bias`` (u) at the middle of the record and its standard deviation; ``drift`` (u/s) the
    slope of ``R t`` (signed) and its standard deviation (None without R in the model)."""

    bias: float
    bias_sd: float
    drift: float | None
    drift_sd: float | None


def _reml(sums: _Sums, st: _Structure):
    S = sums.S
    p = st.p
    Syy = S[0, 0]
    SXy = S[1:, 0]
    SXX = S[1:, 1:]
    Lc = jnp.linalg.cholesky(SXX)
    logdet_sxx = 2.0 * jnp.sum(jnp.log(jnp.diag(Lc)))
    z = jax.scipy.linalg.solve_triangular(Lc, SXy, lower=True)
    ll = -0.5 * ((st.n_obs - p) * _LOG2PI + sums.logdet + logdet_sxx - st.logdet_xtx
                 + Syy - z @ z)
    return jnp.where(jnp.isfinite(ll), ll, -jnp.inf)


def _sums_for(st: _Structure, params: NoiseParams, data, extra=()) -> _Sums:
    mats = st.model.matrices(params, extra=extra) if st.model.extra else st.model.matrices(params)
    if st.method == "exact":
        Y, ok = data
        return _exact_sums(mats, Y, ok)
    return _fast_sums(mats, data, st)


@functools.lru_cache(maxsize=64)
def _compiled(st: _Structure, names: tuple | None = None) -> dict:
    """The one jit cache of the Kalman path, per record structure (every dataset of that
    shape reuses it): ``loglik`` and ``trend`` of NoiseParams; with `names` (sampled log10
    parameters, :func:`noisefit.priors.to_params`) also ``batch`` (vmapped loglik),
    ``value_grad`` (of minus loglik) and ``drift`` (vmapped GLS slope and sd, u/s)."""
    from noisefit.priors import to_params

    def loglik(params, data, extra=()):
        return _reml(_sums_for(st, params, data, extra), st)

    def trend(params, data, extra=()):
        return _gls(_sums_for(st, params, data, extra))

    fns = {"loglik": jax.jit(loglik), "trend": jax.jit(trend)}
    if names is None:
        return fns

    if st.model.extra:
        # the extra terms' values: sampled fields from x (log10), the others from `base`
        # (the likelihood's build-time terms, an argument so that values never recompile)
        def one(x, data, base):
            return loglik(to_params(x, names), data, _terms_from_log10(x, names, base))

        def drift(x, data, base):
            beta, cov = trend(to_params(x, names), data, _terms_from_log10(x, names, base))
            scale = _drift_scale(st)
            return beta[1] * scale, jnp.sqrt(cov[1, 1]) * scale

        fns["batch"] = jax.jit(jax.vmap(one, in_axes=(0, None, None)))
        fns["value_grad"] = jax.jit(jax.value_and_grad(lambda x, data, base: -one(x, data, base)))
        fns["drift"] = jax.jit(jax.vmap(drift, in_axes=(0, None, None)))
        return fns

    def one(x, data):
        return loglik(to_params(x, names), data)

    def drift(x, data):
        beta, cov = trend(to_params(x, names), data)
        scale = _drift_scale(st)
        return beta[1] * scale, jnp.sqrt(cov[1, 1]) * scale

    fns["batch"] = jax.jit(jax.vmap(one, in_axes=(0, None)))
    fns["value_grad"] = jax.jit(jax.value_and_grad(lambda x, data: -one(x, data)))
    fns["drift"] = jax.jit(jax.vmap(drift, in_axes=(0, None)))
    return fns


def extra_param_names(extra) -> tuple[str, ...]:
    """Names of the extra terms' float parameters as the samplers and results use them:
    ``"<key>.<field>"`` with ``key`` the term's :func:`noisefit.theory.extra_names` key
    (``"GaussMarkov"``, ``"GaussMarkov_2"``, ``"Sinusoid"``) or, for the filter, its KIND
    (``"LowPass"``): e.g. ``("GaussMarkov.sigma", "GaussMarkov.Tc", "LowPass.a")``. A
    MovingAverage has none (its L is static). Units: ``theory.<Term>.UNITS[field]``."""
    terms = theory.check_extra(extra)
    keys = iter(theory.extra_names(terms))
    out = []
    for t in terms:
        key = t.KIND if t.IS_FILTER else next(keys)
        out.extend(f"{key}.{f.name}" for f in dataclasses.fields(t) if f.name != "L")
    return tuple(out)


def _terms_from_log10(x, names, base) -> tuple:
    """`base` terms with every field named in `names` (:func:`extra_param_names`) set to
    10^x[k]; the others keep their values. No validation (values may be tracers)."""
    idx = {n: k for k, n in enumerate(names)}
    pnames = iter(extra_param_names(base))
    out = []
    for t in base:
        leaves, tree = jax.tree_util.tree_flatten(t)
        new = []
        for v in leaves:                 # the leaves are the float fields, in field order
            key = next(pnames)
            new.append(10.0 ** x[idx[key]] if key in idx else v)
        out.append(jax.tree_util.tree_unflatten(tree, new))
    return tuple(out)


def _gls(sums: _Sums):
    """GLS regression coefficients (bias, drift column) and their covariance
    ``(X' Sigma^-1 X)^-1`` from the filter's sums; the drift column is ``t / (n dt) - 1/2``,
    so its coefficient times :func:`_drift_scale` is the slope in u/s."""
    S = sums.S
    cov = jnp.linalg.inv(S[1:, 1:])
    return cov @ S[1:, 0], cov


def _drift_scale(st: _Structure) -> float:
    """Factor from the drift column's coefficient to the slope in u/s (1 / record length)."""
    return 1.0 / (st.n * st.model.dt)


@dataclasses.dataclass(frozen=True, eq=False)
class KalmanLikelihood:
    """The restricted Kalman log-likelihood of one series, as a pure function of the params.

    Build with :func:`build_loglik`. Calling it with a NoiseParams (float or traced fields:
    jit, grad, vmap) returns the log-likelihood (a JAX scalar); :meth:`trend` gives the GLS
    bias and drift. ``model`` and ``structure`` are static; ``data`` the arrays.
    """

    structure: _Structure
    data: Any
    extra: tuple = ()

    @property
    def model(self) -> StateSpaceModel:
        return self.structure.model

    @property
    def method(self) -> str:
        return self.structure.method

    def _extra(self, extra):
        if not self.model.extra:
            if extra:
                raise ValueError("extra terms given, but this likelihood was built without "
                                 "them: build_loglik(..., extra=terms)")
            return None
        return _check_extra_values(self.extra if extra is None else extra, self.model.extra)

    def __call__(self, params: NoiseParams, extra=None) -> jax.Array:
        """Log-likelihood at `params` and, for a model with extra terms, at their values
        `extra` (a tuple of noisefit.theory terms of the kinds, order and MovingAverage L
        the likelihood was built with; floats or tracers). ``None``: the build-time terms."""
        theta = _check_params(params, self.model.components)
        terms = self._extra(extra)
        if terms is None:
            return _compiled(self.structure)["loglik"](theta, self.data)
        return _compiled(self.structure)["loglik"](theta, self.data, terms)

    def trend(self, params: NoiseParams, extra=None) -> TrendEstimate:
        """GLS estimate of the bias (u, at mid-record) and drift slope (u/s) at `params`:
        the smoothed estimate of the diffuse regression states, with its standard deviation
        (``(X' Sigma^-1 X)^-1``). `extra` as in :meth:`__call__`."""
        theta = _check_params(params, self.model.components)
        terms = self._extra(extra)
        fn = _compiled(self.structure)["trend"]
        beta, cov = fn(theta, self.data) if terms is None else fn(theta, self.data, terms)
        beta = np.asarray(beta)
        sd = np.sqrt(np.diag(np.asarray(cov)))
        if self.structure.p == 1:
            return TrendEstimate(float(beta[0]), float(sd[0]), None, None)
        scale = _drift_scale(self.structure)
        return TrendEstimate(float(beta[0]), float(sd[0]), float(beta[1] * scale),
                             float(sd[1] * scale))


    def log10(self, names, batch: int = 16) -> Log10Kalman:
        """This likelihood over log10 parameters `names` (the sampled ones; R is a
        regression, never among them): :class:`Log10Kalman`."""
        names = tuple(names)
        allowed = extra_param_names(self.extra) if self.model.extra else ()
        bad = [n for n in names if (n not in self.model.components or n == "R")
               and n not in allowed]
        if bad:
            more = f"; extra parameters: {list(allowed)}" if allowed else ""
            raise ValueError(f"names {bad} are not sampled noise components of this model "
                             f"({''.join(self.model.components)}; R is a regression{more})")
        return Log10Kalman(self, names, int(batch))


@dataclasses.dataclass(frozen=True, eq=False)
class Log10Kalman:
    """The Kalman likelihood as the samplers see it: a function of log10 parameters.

    ``batch(X)``: (W, d) -> (W,) log-likelihoods, evaluated in chunks of exactly
    ``batch_size`` rows (one compiled shape), -inf where not finite; ``value_and_grad(x)``:
    log L and its JAX gradient at one point; ``drift(X)``: the GLS drift slope (u/s) and its
    sd at each row. One jit cache per record structure (:func:`_compiled`). `names` may
    include the extra terms' parameters (:func:`extra_param_names`, log10 like the others;
    a field not named keeps the likelihood's build-time value); :meth:`extra_terms` maps
    a point back to terms.
    """

    likelihood: KalmanLikelihood
    names: tuple
    batch_size: int = 16

    def _fns(self) -> dict:
        return _compiled(self.likelihood.structure, self.names)

    def extra_terms(self, x) -> tuple:
        """The likelihood's extra terms at log10 point `x` (order :attr:`names`): concrete
        noisefit.theory terms, the sampled fields set from `x` (``()`` without extra terms)."""
        base = self.likelihood.extra
        if not base:
            return ()
        vals = _terms_from_log10(np.asarray(x, dtype=np.float64), self.names, base)
        return tuple(type(t)(**{f.name: (getattr(t, f.name) if f.name == "L"
                                         else float(getattr(t, f.name)))
                                for f in dataclasses.fields(t)}) for t in vals)

    def _args(self) -> tuple:
        lik = self.likelihood
        if not lik.model.extra:
            return (lik.data,)
        return (lik.data, _check_extra_values(lik.extra, lik.model.extra))

    def batch(self, X) -> np.ndarray:
        from noisefit._batching import in_batches

        fn, args = self._fns()["batch"], self._args()
        out = in_batches(lambda c: fn(jnp.asarray(c), *args), X, self.batch_size)[0]
        return np.where(np.isnan(out), -np.inf, out)

    def value_and_grad(self, x) -> tuple[float, np.ndarray]:
        v, g = self._fns()["value_grad"](jnp.asarray(x, dtype=jnp.float64), *self._args())
        return -float(v), -np.asarray(g, dtype=np.float64)

    def drift(self, X) -> tuple[np.ndarray, np.ndarray]:
        from noisefit._batching import in_batches

        fn, args = self._fns()["drift"], self._args()
        drift, sd = in_batches(lambda c: fn(jnp.asarray(c), *args), X, self.batch_size)
        return drift, sd


def build_loglik(y, dt: float, *, components="QNBKR", method: str = "auto",
                 flicker_per_decade: float = 2.0, n_span: int | None = None,
                 block: int = BLOCK, extra=()) -> KalmanLikelihood:
    """Validate a series and build its Kalman likelihood (:class:`KalmanLikelihood`).

    `y` (n,) rate samples in ``u`` (interval means, design.md), NaN = missing sample (gap);
    `dt` (s); `components` as in :func:`kalman_loglik`; `method` "auto" | "exact" | "fast";
    `n_span`: record length the flicker basis is designed for (default: len(y)); `block`:
    block length of the fast path; `extra`: terms beyond eq. (14) (as in
    :func:`kalman_loglik`): their kinds, order and MovingAverage L fix the model, their
    values are the likelihood's defaults (``lik(params)``; ``lik(params, extra=terms)`` for
    other values, traced).
    """
    terms = theory.check_extra(extra)
    comps = parse_components(components)
    dt = check_dt(dt)
    y = check_series(y, "y")
    _check_scale(y)
    n = y.shape[0]
    if method not in ("auto", "exact", "fast"):
        raise ValueError(f"method={method!r}: use 'auto', 'exact' or 'fast'")
    block = int(block)
    if block < 2:
        raise ValueError(f"block={block}: use a block length >= 2 (64 is the default)")
    model = build_model(comps, dt, n if n_span is None else int(n_span),
                        flicker_per_decade=float(flicker_per_decade), extra=terms)
    if model.n_states == 0:
        raise ValueError(f"components={''.join(comps)!r}: the Kalman model needs at least one "
                         "stochastic term (N, Q, B or K)")
    ok = ~np.isnan(y)
    X = model.regressors(n)
    p = X.shape[1]
    n_obs = int(ok.sum())
    if n_obs < p + 2:
        raise ValueError(f"y has {n_obs} finite samples; the Kalman likelihood needs at least "
                         f"{p + 2} (bias{' and drift' if p == 2 else ''} are estimated)")
    Xo = X[ok]
    sign, logdet_xtx = np.linalg.slogdet(Xo.T @ Xo)
    if sign <= 0:  # pragma: no cover - only for p = 2 with all samples at one time
        raise ValueError("y: the observed samples cannot separate bias and drift")
    Yfull = np.concatenate([np.where(ok, y, 0.0)[:, None], X], axis=1)
    starts, lengths, gaps = _runs(ok)
    if method == "auto":
        method = "fast" if (model.has_white and len(lengths) <= MAX_SEGMENTS) else "exact"
    if method == "fast" and not model.has_white:
        raise ValueError("method='fast' needs N (white rate noise) in components: the steady-state "
                         "solver divides by its variance; use method='exact'")
    if method == "fast":
        data = tuple(jnp.asarray(Yfull[s0:s0 + ln, 0]) for s0, ln in zip(starts, lengths))
        columns = tuple(_columns(model, n, s0) for s0 in starts)
        st = _Structure(model, "fast", n, n_obs, p, float(logdet_xtx), tuple(gaps), tuple(lengths),
                        columns, block)
    else:
        data = (jnp.asarray(Yfull), jnp.asarray(ok))
        st = _Structure(model, "exact", n, n_obs, p, float(logdet_xtx), (), (), (), block)
    return KalmanLikelihood(structure=st, data=data, extra=terms)


def kalman_loglik(params: NoiseParams, y, dt: float, *, components="QNBKR", method: str = "auto",
                  flicker_per_decade: float = 2.0, n_span: int | None = None,
                  extra=()) -> jax.Array:
    """Exact log-likelihood of interval-mean rate samples under the five-term noise model.

    Parameters
    ----------
    params : NoiseParams
        Q [u s], N [u s^1/2], B [u], K [u s^-1/2] (floats, or JAX tracers under jit/grad/vmap).
        Components not in `components` are ignored (fixed at zero); R does not enter (the
        drift is a diffuse regression, see the module docstring).
    y : array (n,), u
        ``y[k]`` = mean rate over ``[k dt, (k+1) dt]``; NaN marks a missing sample (a gap:
        prediction without update). inf is an error.
    dt : float, s
    components : str
        Letters of "QNBKR". The unknown bias is always estimated (diffuse); with R a drift
        slope too.
    method : "auto" | "exact" | "fast"
        See the module docstring; both give the same value (to ~1e-10 relative).
    flicker_per_decade, n_span : the flicker basis (:func:`flicker_basis`).
    extra : tuple of noisefit.theory terms, optional
        Terms beyond eq. (14), with their values (floats or tracers: jit/grad-able; the
        MovingAverage L is static): ``GaussMarkov(sigma, Tc)``, ``Sinusoid(A, f0)`` (random
        phase), and at most one filter on the white part, ``MovingAverage(L)`` or
        ``LowPass(a)`` (needs N in `components`). The model's AVAR is then
        ``theory.avar(params, tau, dt=dt, extra=extra)`` (module docstring).

    Returns
    -------
    JAX float64 scalar: the restricted (diffuse, de Jong 1991) log-likelihood, ``-inf`` where it
    cannot be evaluated. Differences between parameter values equal those of the dense
    multivariate normal density of the regression-free contrasts of `y`.

    For repeated calls on one series (optimisers, samplers) use :func:`build_loglik` once.
    """
    return build_loglik(y, dt, components=components, method=method,
                        flicker_per_decade=flicker_per_decade, n_span=n_span,
                        extra=extra)(params)


# ============================================================================ helpers


def block_means(y, m: int) -> np.ndarray:
    """Means of consecutive blocks of `m` samples (the tail that does not fill a block is
    dropped; a block with any NaN is NaN, a gap). The block means are again interval means,
    of length m dt, so the same model applies with ``dt -> m dt``: exactly for Q, N, K, R,
    and for B with its basis refitted. Taus below m dt are then no longer seen."""
    y = np.asarray(y, dtype=np.float64)
    m = int(m)
    if m < 1:
        raise ValueError(f"m={m}: the block length must be a positive integer")
    nb = y.shape[0] // m
    return y[: nb * m].reshape(nb, m).mean(axis=1)


def longest_run(y) -> np.ndarray:
    """The longest stretch of `y` without a NaN (all of `y` when there is none)."""
    y = np.asarray(y, dtype=np.float64)
    ok = ~np.isnan(y)
    if ok.all():
        return y
    if not ok.any():
        raise ValueError("y has no sample that is not NaN")
    starts, lengths, _ = _runs(ok)
    k = int(np.argmax(lengths))
    return y[starts[k]:starts[k] + lengths[k]]


def _columns(model: StateSpaceModel, n: int, k0: int) -> tuple:
    """Regression columns in a run starting at sample k0, as ``c0 + c1 j`` (j = k - k0):
    the constant (1, 0) and, with R, the scaled time ((k0 + 1/2 - n/2)/n, 1/n)."""
    c0, c1 = [1.0], [0.0]
    if "R" in model.components:
        c0.append((k0 + 0.5 - 0.5 * n) / n)
        c1.append(1.0 / n)
    return tuple(c0), tuple(c1)


def _runs(ok: np.ndarray):
    """Starts and lengths of runs of True in ok, and the number of False before each run."""
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    lengths = ends - starts
    prev_end = np.concatenate([[0], ends[:-1]])
    gaps = starts - prev_end
    return [int(v) for v in starts], [int(v) for v in lengths], [int(v) for v in gaps]


def _check_params(params, components: Iterable[str]) -> NoiseParams:
    if not isinstance(params, NoiseParams):
        raise TypeError(f"params must be a NoiseParams, not {type(params).__name__}")
    vals = {}
    for name in NAMES:
        v = getattr(params, name)
        if name not in components or name == "R":
            vals[name] = 0.0
            continue
        if v is None:
            raise ValueError(f"params.{name} is None but {name} is in components: give a number "
                             f"or drop {name} from components")
        if not isinstance(v, jax.core.Tracer) and np.ndim(v) != 0:
            raise ValueError(f"params.{name} has shape {np.shape(v)}: kalman_loglik takes scalar "
                             "parameters; use jax.vmap over a batch")
        vals[name] = v
    # one dtype for every call (strong float64): Python floats and arrays share a trace
    return NoiseParams(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in vals.items()})


# the filter squares the data and the parameters: beyond these scales float64 overflows or
# underflows in the innovations' variances, and the likelihood would come out -inf
_SCALE_RANGE = (1e-100, 1e100)


def _check_scale(y: np.ndarray) -> None:
    """Refuse data whose sample-to-sample scale leaves the range where the filter's squares
    stay inside float64, with the fix (other units), instead of returning -inf."""
    d = np.diff(y[np.isfinite(y)])
    scale = float(np.max(np.abs(d))) if d.size else 0.0
    if d.size and scale == 0.0:
        raise ValueError("y is constant (a stuck sensor?): its noise cannot be estimated")
    if d.size and not (_SCALE_RANGE[0] <= scale <= _SCALE_RANGE[1]):
        raise ValueError(f"y changes by up to {scale:.3g} from sample to sample: the Kalman "
                         "likelihood squares the data and its parameters, which leaves float64 "
                         f"outside {_SCALE_RANGE[0]:g} .. {_SCALE_RANGE[1]:g}; express y in other "
                         "units (e.g. deg/h instead of deg/s) and scale the parameters alike")
