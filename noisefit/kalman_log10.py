"""The Kalman likelihood as the samplers see it: a function of log10 parameters.

:class:`Log10Kalman` wraps a :class:`noisefit.statespace.KalmanLikelihood` for the emcee
driver and the maximum-likelihood search of :mod:`noisefit.kalman`: batched log-likelihoods
over walkers (one compiled shape), the value and JAX gradient at one point, and the GLS drift
slope (u/s) at each row. The parameters are log10 of the components (Q u s, N u s^1/2, B u,
K u s^-1/2; :func:`noisefit.priors.to_params`) and of the extra terms' float fields
(:func:`noisefit.statespace_extra.extra_param_names`); the compiled functions are those of
:func:`noisefit.kalman_reml.compiled_likelihood`, one jit cache per record structure.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from noisefit.kalman_reml import compiled_likelihood
from noisefit.statespace_extra import check_extra_values, terms_from_log10

if TYPE_CHECKING:
    from noisefit.statespace import KalmanLikelihood

__all__ = ["Log10Kalman"]


@dataclasses.dataclass(frozen=True, eq=False)
class Log10Kalman:
    """The Kalman likelihood as the samplers see it: a function of log10 parameters.

    ``batch(X)``: (W, d) -> (W,) log-likelihoods, evaluated in chunks of exactly
    ``batch_size`` rows (one compiled shape), -inf where not finite; ``batch_with_drift(X)``:
    the same with the GLS drift slope and sd beside it; ``value_and_grad(x)``:
    log L and its JAX gradient at one point; ``drift(X)``: the GLS drift slope (u/s) and its
    sd at each row. One jit cache per record structure
    (:func:`noisefit.kalman_reml.compiled_likelihood`). `names` may include the extra terms'
    parameters (:func:`noisefit.statespace_extra.extra_param_names`, log10 like the others;
    a field not named keeps the likelihood's build-time value); :meth:`extra_terms` maps
    a point back to terms.
    """

    likelihood: KalmanLikelihood
    names: tuple
    batch_size: int = 16

    def _fns(self) -> dict:
        return compiled_likelihood(self.likelihood.structure, self.names)

    def extra_terms(self, x) -> tuple:
        """The likelihood's extra terms at log10 point `x` (order :attr:`names`): concrete
        noisefit.theory terms, the sampled fields set from `x` (``()`` without extra terms)."""
        base = self.likelihood.extra
        if not base:
            return ()
        vals = terms_from_log10(np.asarray(x, dtype=np.float64), self.names, base)
        return tuple(type(t)(**{f.name: (getattr(t, f.name) if f.name == "L"
                                         else float(getattr(t, f.name)))
                                for f in dataclasses.fields(t)}) for t in vals)

    def _args(self) -> tuple:
        lik = self.likelihood
        if not lik.model.extra:
            return (lik.data,)
        return (lik.data, check_extra_values(lik.extra, lik.model.extra))

    def batch(self, X) -> np.ndarray:
        from noisefit._batching import in_batches

        fn, args = self._fns()["batch"], self._args()
        out = in_batches(lambda c: fn(jnp.asarray(c), *args), X, self.batch_size)[0]
        return np.where(np.isnan(out), -np.inf, out)

    def batch_with_drift(self, X) -> np.ndarray:
        """(W, 3): the log-likelihood (as :meth:`batch`), the GLS drift slope (u/s) and its
        sd (u/s) at each row, from one filter pass (a model with R)."""
        from noisefit._batching import in_batches

        fn, args = self._fns()["batch_drift"], self._args()
        ll, drift, sd = in_batches(lambda c: fn(jnp.asarray(c), *args), X, self.batch_size)
        return np.column_stack([np.where(np.isnan(ll), -np.inf, ll), drift, sd])

    def value_and_grad(self, x) -> tuple[float, np.ndarray]:
        v, g = self._fns()["value_grad"](jnp.asarray(x, dtype=jnp.float64), *self._args())
        return -float(v), -np.asarray(g, dtype=np.float64)

    def drift(self, X) -> tuple[np.ndarray, np.ndarray]:
        """The GLS drift slope (u/s) and its sd at each row (a model with R): the last two
        columns of :meth:`batch_with_drift`."""
        out = self.batch_with_drift(X)
        return out[:, 1], out[:, 2]
