"""Likelihood of an empirical Allan variance curve: exact covariance and a gamma copula.

The overlapping (NIST SP 1065 eq. (11)) or non-overlapping (eq. (7)) AVAR estimates of ``n``
Gaussian rate samples at ``tau_i = m_i dt`` have the exact mean ``mu_i = theory.avar(theta,
tau_i, dt)`` (:func:`unit_curves`, per unit squared parameter) and the exact covariance

    V = sum_{c,d} theta_c^2 theta_d^2 T[:, :, c, d],

a quadratic form in the squared parameters (Q, N, B, K, R) with a tensor T computed once per
(tau grid, n, dt). The pieces live in their own modules:

* :mod:`noisefit.avar_lagcov`: the generalised covariances G_c of the five terms (flicker's
  exact table and asymptotic series, Siraya 2020 eq. (7)) and the per-lag covariance
  ``C^c_ij(lag)`` of the second differences;
* :mod:`noisefit.avar_tensor`: the overlapping tensor, by exact sums near the breakpoints and
  Gauss-Legendre with an Euler-Maclaurin correction elsewhere (``covariance_tensor``), and the
  brute-force double sum it is tested against (``covariance_bruteforce``);
* :mod:`noisefit.avar_tensor_nonoverlapping`: the non-overlapping tensor, with the closed-form
  pair counts (``covariance_tensor_nonoverlapping``);
* :mod:`noisefit.avar_gaps`: the tensor of a record with gaps (``build(..., mask=...)``);
* :mod:`noisefit.gamma_copula`: the density itself.

The likelihood (issue 4) is a Gaussian copula of gamma marginals: marginal i is gamma with
the exact mean ``mu_i`` and variance ``V_ii``, and the normal scores ``z_i = Phi^-1(F_i(avar_i))``
are jointly N(0, R) with R the exact correlation matrix of V:

    log L = log N(z; 0, R) + sum_i z_i^2 / 2 + sum_i log gamma_pdf(avar_i; mu_i, V_ii).

``z_i`` uses ``ndtri(gammainc)`` in the lower tail and ``-ndtri(gammaincc)`` in the upper one;
for shape > 50 the Barndorff-Nielsen r* normal score of the gamma (a saddlepoint
approximation, |z error| < 3e-5 there) replaces the incomplete gamma, which is slow for large
shapes in JAX. Everything is JAX (float64), jit-compiled once per shape and vmapped over
walkers; a non-finite value becomes -inf, and :meth:`AvarLikelihood.debug` evaluates the
pieces in NumPy/SciPy to say why.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy.special
import scipy.stats

from noisefit import gamma_copula
from noisefit.avar_lagcov import (  # noqa: F401  (public name kept at its old path)
    C_IDX,
    averaging_factors,
    flicker_gcov,
    flicker_gcov_exact,
    lag_covariance,
)
from noisefit.avar_tensor import (  # noqa: F401  (public name kept at its old path)
    covariance_bruteforce,
    covariance_tensor,
)
from noisefit.avar_tensor_nonoverlapping import (  # noqa: F401  (public name kept at its old path)
    covariance_tensor_nonoverlapping,
)
from noisefit.gamma_copula import SHAPE_EXACT
from noisefit.params import NAMES, NoiseParams

__all__ = ["AvarLikelihood", "covariance_tensor", "covariance_tensor_nonoverlapping",
           "unit_curves", "flicker_gcov", "SHAPE_EXACT"]


def unit_curves(tau, dt: float) -> np.ndarray:
    """(n_tau, 5) exact discrete AVAR per unit squared parameter (NAMES order), u^2."""
    from noisefit import theory

    comp = theory.component_avar(NoiseParams(1.0, 1.0, 1.0, 1.0, 1.0), np.asarray(tau, float),
                                 dt=dt)
    return np.stack([np.asarray(comp[n], dtype=float) for n in NAMES], axis=1)


# ------------------------------------------------------------------------------------------
# The gamma-copula likelihood (JAX)
# ------------------------------------------------------------------------------------------

def _moments(v, T, U):
    """Mean (n,) and covariance (n, n) of the AVAR estimates for squared parameters v (5,)."""
    mu = U @ v
    V = jnp.einsum("ijcd,c,d->ij", T, v, v)
    return mu, V


def _loglik_one(x, T, U, avar, P, ex_idx):
    v = (10.0 ** (2.0 * x)) @ P
    mu, V = _moments(v, T, U)
    return gamma_copula.copula_loglik(mu, V, avar, ex_idx)


@jax.jit
def _loglik_batch(x, T, U, avar, P, ex_idx):
    return jax.vmap(_loglik_one, in_axes=(0, None, None, None, None, None))(x, T, U, avar, P,
                                                                            ex_idx)


_value_and_grad = jax.jit(jax.value_and_grad(_loglik_one))



@functools.lru_cache(maxsize=8)
def _gap_free_tensor(m: tuple, n_samples: int, dt: float, overlapping: bool) -> np.ndarray:
    """The covariance tensor of a gap-free record, once per (averaging factors, record length,
    dt, estimator): it does not depend on the data, so the channels of a file and the units of
    a lot of equal length share it (a fleet worker pays it once, not once per unit). Read-only."""
    m = np.array(m, dtype=np.int64)
    T = (covariance_tensor(m, n_samples, dt) if overlapping
         else covariance_tensor_nonoverlapping(m, n_samples, dt))
    T.flags.writeable = False
    return T

@dataclasses.dataclass(frozen=True, eq=False)
class AvarLikelihood:
    """Gamma-copula likelihood of an AVAR curve (see the module docstring).

    Fields: ``tau`` (n_tau,) s, ``m`` averaging factors, ``n_samples``, ``dt`` (s), ``T`` the
    covariance tensor (n_tau, n_tau, 5, 5), ``U`` (n_tau, 5) unit curves (u^2 per unit^2),
    ``avar`` the observed AVAR (u^2) or None (a model for predictive draws only), ``names``
    the sampled parameters (their log10 values are the likelihood's argument; the other
    components are fixed at zero).
    """

    tau: np.ndarray
    m: np.ndarray
    n_samples: int
    dt: float
    T: np.ndarray
    U: np.ndarray
    avar: np.ndarray | None
    names: tuple
    overlapping: bool = True
    _dev: Any = dataclasses.field(default=None, repr=False)

    @classmethod
    def build(cls, tau, n_samples: int, dt: float, *, avar=None, names=NAMES,
              overlapping: bool = True, mask=None) -> AvarLikelihood:
        """Tensor and unit curves for taus `tau` (s, multiples of `dt`) of `n_samples` samples,
        for the overlapping (default) or the non-overlapping estimator. `mask`: None (no gaps)
        or the (n_samples,) boolean sample mask of a gapped record (True where present): the
        tensor then counts the surviving windows (:mod:`noisefit.avar_gaps`)."""
        tau = np.asarray(tau, dtype=float).ravel()
        dt = float(dt)
        m = averaging_factors(tau, dt, rtol=1e-8)
        names = tuple(names)
        bad = [n for n in names if n not in NAMES]
        if bad:
            raise ValueError(f"names {bad} are not noise parameters; use letters of 'QNBKR'")
        if avar is not None:
            avar = np.asarray(avar, dtype=float).ravel()
            if avar.shape != tau.shape:
                raise ValueError(f"avar has shape {avar.shape}; it must match tau {tau.shape}")
            if not np.all(np.isfinite(avar) & (avar > 0)):
                raise ValueError("avar must be positive and finite at every tau")
        overlapping = bool(overlapping)
        if mask is not None:
            from noisefit.avar_gaps import covariance_tensor_gapped

            mask = np.asarray(mask, dtype=bool).ravel()
            if mask.size != int(n_samples):
                raise ValueError(f"mask has {mask.size} samples; n_samples is {n_samples}")
            T = covariance_tensor_gapped(m, mask, dt, overlapping=overlapping)
        else:
            T = _gap_free_tensor(tuple(int(x) for x in m), int(n_samples), dt, overlapping)
        U = unit_curves(m * dt, dt)  # the same mean for both estimators
        return cls(tau=m * dt, m=m, n_samples=int(n_samples), dt=dt, T=T, U=U, avar=avar,
                   names=names, overlapping=overlapping)

    @classmethod
    def from_av(cls, av, names=NAMES) -> AvarLikelihood:
        """The likelihood of a one-channel AllanVariance `av` (overlapping or not, as
        ``av.overlapping`` says)."""
        if np.ndim(av.avar) != 1:
            raise ValueError("AvarLikelihood.from_av: av has several channels; pass av.channel(i)")
        from noisefit.avar_gaps import gap_mask  # gaps: count the surviving windows

        return cls.build(av.tau, av.n_samples, av.dt, avar=av.avar, names=names,
                         overlapping=getattr(av, "overlapping", True), mask=gap_mask(av))

    def subset(self, names) -> AvarLikelihood:
        """The same likelihood sampling only `names` (the tensor covers all five terms, so it
        is reused, not rebuilt)."""
        names = tuple(names)
        bad = [n for n in names if n not in NAMES]
        if bad:
            raise ValueError(f"names {bad} are not noise parameters; use letters of 'QNBKR'")
        return dataclasses.replace(self, names=names, _dev=None)

    # ---- JAX side ----------------------------------------------------------------------
    @property
    def _placement(self) -> np.ndarray:
        P = np.zeros((len(self.names), 5))
        for r, n in enumerate(self.names):
            P[r, NAMES.index(n)] = 1.0
        return P

    def _device(self):
        if self._dev is None:
            if self.avar is None:
                raise ValueError("this AvarLikelihood has no observed avar (a predictive model); "
                                 "build it with avar=...")
            dev = tuple(jnp.asarray(a) for a in (self.T, self.U, self.avar, self._placement))
            dev = dev + (jnp.asarray(self._exact_columns(), dtype=jnp.int32),)
            object.__setattr__(self, "_dev", dev)
        return self._dev

    def _exact_columns(self) -> np.ndarray:
        """Taus whose gamma shape can fall below SHAPE_EXACT: the smallest shape over the
        pure components (each alone), with a x2 margin."""
        idx = [NAMES.index(n) for n in self.names if n != "R"]  # R alone has no spread
        if not idx:
            return np.arange(0)
        shapes = []
        for c in idx:
            v = np.zeros(5)
            v[c] = 1.0
            mu = self.U @ v
            var = np.einsum("iicd,c,d->i", self.T, v, v)
            shapes.append(mu * mu / var)
        kmin = np.min(shapes, axis=0)
        return np.flatnonzero(kmin <= 2 * SHAPE_EXACT)

    def log_likelihood(self, x) -> np.ndarray:
        """log L at log10 parameters `x` (shape (W, d) or (d,), order :attr:`names`) ->
        (W,) NumPy array (or a float). -inf where it cannot be evaluated, never NaN."""
        x = np.asarray(x, dtype=float)
        one = x.ndim == 1
        xb = np.atleast_2d(x)
        if xb.shape[1] != len(self.names):
            raise ValueError(f"x has {xb.shape[1]} columns; expected {len(self.names)} "
                             f"({self.names})")
        out = np.asarray(_loglik_batch(jnp.asarray(xb), *self._device()))
        return float(out[0]) if one else out

    def __call__(self, x) -> np.ndarray:
        return self.log_likelihood(x)

    def batch(self, x) -> np.ndarray:
        """The vectorised log-likelihood without argument checks: (W, d) float64 NumPy array
        of log10 parameters -> (W,) NumPy array (what the sampler calls every step)."""
        return np.asarray(_loglik_batch(x, *self._device()))

    def value_and_grad(self, x) -> tuple[float, np.ndarray]:
        """log L and its gradient (JAX autodiff) at one log10 point `x` (d,)."""
        dev = self._device()
        v, g = _value_and_grad(jnp.asarray(np.asarray(x, dtype=float)), *dev)
        return float(v), np.asarray(g)

    def log_likelihood_params(self, params: NoiseParams) -> float:
        """log L at NoiseParams (the sampled names must be > 0)."""
        vals = np.array([getattr(params.filled(), n) for n in self.names], dtype=float)
        if np.any(vals <= 0):
            raise ValueError(f"parameters {self.names} must be > 0 (the likelihood is over log10)")
        return self.log_likelihood(np.log10(vals))

    # ---- NumPy side --------------------------------------------------------------------
    def _v(self, theta) -> np.ndarray:
        """Squared parameters (S, 5) from linear parameters theta (S, 5) NAMES order."""
        return np.atleast_2d(np.asarray(theta, dtype=float)) ** 2

    def moments(self, theta):
        """Mean (S, n) and covariance (S, n, n) of the AVAR estimates (u^2, u^4) at linear
        parameters `theta` (S, 5) in NAMES order."""
        v = self._v(theta)
        mu = v @ self.U.T
        V = np.einsum("ijcd,sc,sd->sij", self.T, v, v)
        return mu, V

    def marginal_cdf(self, theta, obs) -> np.ndarray:
        """(S, n) gamma-marginal cdf P(avar_i <= obs_i | theta_s)."""
        return gamma_copula.marginal_cdf(*self.moments(theta), obs)

    def replicate(self, theta, seed=None) -> np.ndarray:
        """(S, n) replicated AVAR curves: one draw of the gamma-copula per row of `theta`
        (linear parameters (S, 5), NAMES order)."""
        from noisefit.validation import as_generator

        rng = as_generator(seed)
        return gamma_copula.replicate(*self.moments(theta), rng)

    def debug(self, x) -> dict:
        """Evaluate the likelihood's pieces at one log10 point `x` in NumPy/SciPy and say
        which one is not finite (``reason``)."""
        x = np.asarray(x, dtype=float).ravel()
        theta = np.zeros(5)
        for r, n in enumerate(self.names):
            theta[NAMES.index(n)] = 10.0 ** x[r]
        mu, V = (a[0] for a in self.moments(theta[None]))
        out: dict[str, Any] = {"theta": dict(zip(NAMES, theta)), "mean": mu, "cov": V}
        var = np.diag(V)
        out["var"] = var
        reason = []
        if not np.all(np.isfinite(mu) & (mu > 0)):
            reason.append("mean not finite/positive (all sampled terms zero or overflow?)")
        if not np.all(np.isfinite(var) & (var > 0)):
            reason.append("variance not finite/positive")
        with np.errstate(all="ignore"):
            k = mu * mu / var
            scale = var / mu
            xs = self.avar / scale
            p = scipy.special.gammainc(k, xs)
            q = scipy.special.gammaincc(k, xs)
            z = np.where(p < 0.5, scipy.special.ndtri(p), -scipy.special.ndtri(q))
            log_pdf = scipy.stats.gamma.logpdf(self.avar, k, scale=scale)
        out.update(shape=k, scale=scale, u=p, z=z, log_pdf=log_pdf)
        if not np.all(np.isfinite(z)):
            bad = np.flatnonzero(~np.isfinite(z))
            reason.append(f"normal score infinite at tau = {self.tau[bad]} (observed AVAR "
                          "beyond ~37 sigma of the model)")
        try:
            sdv = np.sqrt(var)
            Rm = V / np.outer(sdv, sdv)
            Lc = np.linalg.cholesky(Rm)
            y = np.linalg.solve(Lc, z)
            out["log_copula"] = float(-0.5 * y @ y - np.sum(np.log(np.diag(Lc))) + 0.5 * z @ z)
        except np.linalg.LinAlgError:
            reason.append("correlation matrix not positive definite")
            out["log_copula"] = -np.inf
        out["log_likelihood"] = float(out["log_copula"] + np.sum(log_pdf))
        out["jax_log_likelihood"] = self.log_likelihood(x) if self.avar is not None else None
        out["reason"] = "; ".join(reason) if reason else "finite"
        return out
