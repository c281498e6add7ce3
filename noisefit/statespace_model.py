"""The noise model as a linear Gaussian state-space model: its matrices from the parameters.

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
  variances ``B^2 v_j`` (:func:`noisefit.statespace_flicker.flicker_basis`): the AVAR of
  the sum matches ``(2 ln2/pi) B^2`` within
  :data:`~noisefit.statespace_flicker.FLICKER_TOLERANCE` for every ``m = tau/dt`` from 1 to
  half the record (the fit and the error achieved are in
  :class:`~noisefit.statespace_flicker.FlickerBasis`).
* **bias** (unknown constant) and **R** (drift ``R t``): deterministic, so they are a
  regression ``X beta`` (:meth:`StateSpaceModel.regressors`) with a diffuse prior, never
  states of a Riccati equation (design.md's trap); the likelihood that removes them is in
  :mod:`noisefit.statespace`.
* the terms beyond eq. (14) (``extra``): :mod:`noisefit.statespace_extra`.

The model (:class:`StateSpaceModel`) is static, hashable configuration; the parameters are a
traced NoiseParams pytree, mapped to :class:`StateSpaceMatrices` (or
:class:`CorrelatedStateSpaceMatrices` with extra terms) by :meth:`StateSpaceModel.matrices`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from noisefit.params import NoiseParams, parse_components
from noisefit.statespace_extra import (
    check_extra_values,
    extra_block,
    extra_spec,
    extra_states,
    is_filter,
)
from noisefit.statespace_flicker import FlickerBasis, flicker_basis, flicker_span
from noisefit.validation import check_dt

__all__ = ["CorrelatedStateSpaceMatrices", "StateSpaceMatrices", "StateSpaceModel",
           "build_model", "noise_cross"]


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


def noise_cross(mats):
    """The noise cross-covariance S (s,) of `mats` (u^2), or None for five-term matrices
    (:class:`StateSpaceMatrices`, no S)."""
    return getattr(mats, "S", None)


@dataclasses.dataclass(frozen=True)
class StateSpaceModel:
    """Static configuration (hashable): which components, dt, the flicker basis.

    Parameters are separate (a NoiseParams pytree, traced); :meth:`matrices` maps them to the
    state-space matrices. State order: Q ``(e[k+1], e[k])``, K ``(w_k, u_k)``, B (J GM
    states), then the ``extra`` terms in their order
    (:data:`noisefit.statespace_extra.EXTRA_STATES`). The bias (always) and the drift (when
    R is a component) are the regression.

    ``extra``: the static description of the terms beyond eq. (14), one ``(KIND, L)`` pair
    per term (``L`` the MovingAverage length, else None), as
    :func:`noisefit.statespace_extra.extra_spec` gives it; their parameter values are passed
    to :meth:`matrices` (traced).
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
                + sum(extra_states(kind, L) for kind, L in self.extra))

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
        and then the result is a :class:`CorrelatedStateSpaceMatrices` (module docstring of
        :mod:`noisefit.statespace_extra`).
        """
        f64 = jnp.float64
        blocks = self._five_term_blocks(params)
        n_plain = sum(b[0].shape[0] for b in blocks)
        cross, r_extra = [], None
        if self.extra:
            more, cross, r_extra = self._extra_blocks(params, extra)
            blocks += more
        elif extra:
            raise ValueError("extra terms given, but this model has none: build it with "
                             "build_model(..., extra=terms)")
        if trend_variance is not None:
            blocks.append(_trend_block(self.dt, float(trend_variance)))
        if not blocks:
            raise ValueError(f"components={''.join(self.components)!r} has no stochastic term: "
                             "add N, Q, B or K")
        A = jax.scipy.linalg.block_diag(*[b[0] for b in blocks])
        Qs = jax.scipy.linalg.block_diag(*[b[1] for b in blocks])
        P0 = jax.scipy.linalg.block_diag(*[b[2] for b in blocks])
        H = jnp.concatenate([b[3] for b in blocks])
        if r_extra is None:
            return StateSpaceMatrices(A=A, H=H, Qs=Qs, r=self._white_variance(params), P0=P0)
        r = r_extra
        if "N" in self.components and not any(is_filter(kind) for kind, _ in self.extra):
            r = r + self._white_variance(params)
        tail = A.shape[0] - n_plain - sum(c.shape[0] for c in cross)
        S = jnp.concatenate([jnp.zeros(n_plain, f64), *cross, jnp.zeros(tail, f64)])
        return CorrelatedStateSpaceMatrices(A=A, H=H, Qs=Qs, r=r, P0=P0, S=S)

    def _white_variance(self, params: NoiseParams):
        """The white measurement-noise variance N^2/dt (u^2); zero without N."""
        return (jnp.asarray(params.N, jnp.float64) ** 2 / self.dt if "N" in self.components
                else jnp.zeros((), jnp.float64))

    def _five_term_blocks(self, params: NoiseParams) -> list:
        """(A, Qs, P0, H) blocks of Q, K and B, in the state order (module docstring)."""
        dt = self.dt
        f64 = jnp.float64
        blocks = []
        if "Q" in self.components:
            q2 = jnp.asarray(params.Q, f64) ** 2
            blocks.append((jnp.array([[0.0, 0.0], [1.0, 0.0]]),
                           jnp.array([[1.0, 0.0], [0.0, 0.0]]) * q2,
                           jnp.eye(2) * q2,
                           jnp.array([1.0 / dt, -1.0 / dt])))
        if "K" in self.components:
            k2 = jnp.asarray(params.K, f64) ** 2 * dt
            blocks.append((jnp.array([[1.0, 1.5], [0.0, 0.0]]),
                           jnp.diag(jnp.array([0.25, 1.0 / 3.0])) * k2,
                           jnp.diag(jnp.array([0.0, 1.0 / 3.0])) * k2,
                           jnp.ones(2)))
        if "B" in self.components:
            b2 = jnp.asarray(params.B, f64) ** 2
            T = np.asarray(self.flicker.T)
            v = np.asarray(self.flicker.variance)
            blocks.append((jnp.diag(jnp.asarray(np.exp(-1.0 / T))),
                           jnp.diag(jnp.asarray(-np.expm1(-2.0 / T) * v)) * b2,
                           jnp.diag(jnp.asarray(v)) * b2,
                           jnp.ones(len(T))))
        return blocks

    def _extra_blocks(self, params: NoiseParams, extra) -> tuple[list, list, Any]:
        """The extra terms at their values `extra`: their (A, Qs, P0, H) blocks, their
        cross-covariances S, and the sum of their measurement-noise variances (u^2)."""
        terms = check_extra_values(extra, self.extra)
        nvar = self._white_variance(params)
        r_extra = jnp.zeros((), jnp.float64)
        blocks, cross = [], []
        for term in terms:
            A, Qs, H, P0, r, S = extra_block(term, self.dt, nvar)
            r_extra = r_extra + r
            blocks.append((A, Qs, P0, H))
            cross.append(S)
        return blocks, cross, r_extra

    def regressors(self, n: int) -> np.ndarray:
        """(n, p) regression columns: 1 and, with R, the scaled time ``((k + 1/2) - n/2) / n``
        (interval midpoints; the scaling only conditions the numbers, the REML value does not
        depend on the basis)."""
        cols = [np.ones(n)]
        if "R" in self.components:
            cols.append((np.arange(n) + 0.5 - 0.5 * n) / n)
        return np.stack(cols, axis=1)


def _trend_block(dt: float, kappa: float) -> tuple:
    """(A, Qs, P0, H) of the bias level c and drift slope b as states, ``c[k+1] = c[k] + dt b``,
    prior variance `kappa` (u^2, and (u/s)^2 for b)."""
    return (jnp.array([[1.0, dt], [0.0, 1.0]]), jnp.zeros((2, 2)), jnp.eye(2) * kappa,
            jnp.array([1.0, 0.0]))


@functools.lru_cache(maxsize=64)
def _build_model(components="QNBKR", dt: float = 1.0, n: int = 1024, *,
                 flicker_per_decade: float = 2.0, extra: tuple = (),
                 averaged: int = 1) -> StateSpaceModel:
    comps = parse_components(components)
    dt = check_dt(dt)
    if any(is_filter(kind) for kind, _ in extra) and "N" not in comps:
        raise ValueError("a filter (MovingAverage, LowPass) acts on the white rate noise N: "
                         "add N to components")
    basis = (flicker_basis(flicker_span(n), float(flicker_per_decade), int(averaged))
             if "B" in comps else None)
    return StateSpaceModel(components=comps, dt=dt, flicker=basis, n_span=flicker_span(n),
                           extra=extra)


def build_model(components="QNBKR", dt: float = 1.0, n: int = 1024, *,
                flicker_per_decade: float = 2.0, extra=(), averaged: int = 1) -> StateSpaceModel:
    """The StateSpaceModel for `components`, sample interval `dt` (s) and a record of `n`
    samples (the flicker basis spans ``flicker_span(n)`` samples; `averaged` > 1: each
    sample is a block mean of that many process samples, :func:`flicker_basis`). Cached.

    `extra`: terms beyond eq. (14) (noisefit.theory GaussMarkov, Sinusoid, and at most one
    filter MovingAverage / LowPass on N), or their :func:`extra_spec`; only their kinds and
    the MovingAverage L are part of the model, their values go to :meth:`StateSpaceModel.matrices`."""
    return _build_model(components, dt, n, flicker_per_decade=flicker_per_decade,
                        extra=extra_spec(extra) if extra else (), averaged=int(averaged))
