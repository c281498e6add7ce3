"""The gamma-copula likelihood of an ADEV curve with MDEV and/or HDEV curves of the same
record, jointly.

The data are the overlapping AVAR estimates at taus ``tau_a``, the overlapping MVAR
estimates at taus ``tau_m`` and the overlapping HVAR estimates at ``tau_h`` (NIST SP 1065
eqs. (11), (14), (18)) of one record of n rate samples (n + 1 phase points), stacked into one
vector of k = len(tau_a) + len(tau_m) + len(tau_h) estimates. Their
exact mean is ``mu = U v`` and their exact covariance (cross-covariance between the two curves
included) ``V = sum_cd v_c v_d T[:, :, c, d]``, with the squared amplitudes

    v = (Q^2, N^2, B^2, K^2, R^2, h1)     (rate units and seconds; h1 in u^2 s^2)

of the five terms of eq. (14) and flicker PM (:class:`noisefit.theory.FlickerPM`, f_h the
Nyquist frequency 1/(2 dt)); ``U`` holds the exact unit curves (AVAR:
:func:`noisefit.avar_likelihood.unit_curves` and
:func:`noisefit.theory_flicker_pm.flicker_pm_unit_avar`; MVAR:
:func:`noisefit.clock.component_mvar`; HVAR: :func:`noisefit.clock.component_hvar`, where
the ramp R is 0), T is :func:`noisefit.mvar_tensor.joint_tensor`.
The density is the AVAR likelihood's (:func:`noisefit.gamma_copula.copula_loglik`): gamma
marginals with the exact mean and variance of each estimate, joined by the Gaussian copula
of the exact correlation matrix of V. The sampled parameters are log10 values: of Q, N, B,
K, R (rate units), and of h1 itself for ``"FlickerPM.h1"`` (as in
:mod:`noisefit.avar_model_likelihood`).

For clock data (fractional frequency, units "1") the map to the h-coefficients is
:func:`noisefit.clock.params_to_h`: MDEV's different response to white PM (its 1/m extra
fall, SP 1065 Table 5) against flicker PM is what separates h2 from h1, which ADEV alone
nearly confounds.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from noisefit import gamma_copula
from noisefit.avar_lagcov import averaging_factors
from noisefit.mvar_tensor import joint_tensor
from noisefit.params import NAMES, NoiseParams

__all__ = ["JOINT_NAMES", "JointLikelihood", "joint_unit_curves"]

JOINT_NAMES = (*NAMES, "FlickerPM.h1")
"""The slots of v, the joint model's squared amplitudes (h1 itself for flicker PM)."""


def joint_unit_curves(tau_a, tau_m, dt: float, tau_h=()) -> np.ndarray:
    """(k, 6) exact expected AVAR (rows of `tau_a`, s), then MVAR (rows of `tau_m`), then HVAR
    (rows of `tau_h`) per unit of each slot of :data:`JOINT_NAMES` (u^2 per unit^2; per unit
    h1 for flicker PM, f_h = 1/(2 dt)), for interval-mean rate samples at `dt` (s)."""
    from noisefit.avar_likelihood import unit_curves
    from noisefit.clock import component_hvar, component_mvar
    from noisefit.theory_extra import FlickerPM
    from noisefit.theory_flicker_pm import flicker_pm_unit_avar

    f_h = 0.5 / float(dt)
    rows = []
    tau_a = np.asarray(tau_a, dtype=float).ravel()
    if tau_a.size:
        rows.append(np.concatenate([unit_curves(tau_a, dt),
                                    flicker_pm_unit_avar(tau_a, f_h)[:, None]], axis=1))
    for fn, tau in ((component_mvar, tau_m), (component_hvar, tau_h)):
        tau = np.asarray(tau, dtype=float).ravel()
        if tau.size:
            comp = fn(NoiseParams(1.0, 1.0, 1.0, 1.0, 1.0), tau, dt=dt,
                      extra=(FlickerPM(1.0, f_h=f_h),))
            rows.append(np.stack([np.asarray(comp[n], dtype=float)
                                  for n in (*NAMES, "FlickerPM")], axis=1))
    return np.concatenate(rows, axis=0) if rows else np.zeros((0, 6))


def _moments(x, T, U, P, power):
    v = (10.0 ** (power * x)) @ P
    return U @ v, jnp.einsum("ijcd,c,d->ij", T, v, v)


def _loglik_one(x, T, U, obs, P, power, ex_idx):
    mu, V = _moments(x, T, U, P, power)
    return gamma_copula.copula_loglik(mu, V, obs, ex_idx)


_loglik_batch = jax.jit(jax.vmap(_loglik_one, in_axes=(0,) + (None,) * 6))
_moments_batch = jax.jit(jax.vmap(_moments, in_axes=(0, None, None, None, None)))


@dataclasses.dataclass(frozen=True, eq=False)
class JointLikelihood:
    """Gamma-copula likelihood of AVAR and MVAR curves of one record (module docstring).

    Fields: ``tau_a``, ``tau_m`` (s), ``n_samples``, ``dt`` (s), ``T`` (k, k, 6, 6) the joint
    tensor, ``U`` (k, 6) unit curves, ``obs`` (k,) the observed AVAR, MVAR, HVAR (u^2) or
    None, ``names`` the sampled parameters (log10 values are the argument; the other slots are
    0), ``tau_h`` (s) the HVAR taus.
    """

    tau_a: np.ndarray
    tau_m: np.ndarray
    n_samples: int
    dt: float
    T: np.ndarray
    U: np.ndarray
    obs: np.ndarray | None
    names: tuple
    tau_h: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    _dev: Any = dataclasses.field(default=None, repr=False)

    @classmethod
    def build(cls, tau_a, tau_m, n_samples: int, dt: float, *, tau_h=(), avar=None, mvar=None,
              hvar=None, names=("Q", "N", "FlickerPM.h1")) -> JointLikelihood:
        """Tensor and unit curves at AVAR taus `tau_a`, MVAR taus `tau_m` and HVAR taus
        `tau_h` (s, multiples of `dt`) of `n_samples` rate samples; the observed `avar`,
        `mvar`, `hvar` (u^2, matching their taus; None for an empty one) or all None (moments
        only). Flicker FM's every-lag sums are computed only where "B" is in `names`."""
        names = tuple(names)
        bad = [n for n in names if n not in JOINT_NAMES]
        if bad or len(set(names)) != len(names):
            raise ValueError(f"names {names}: give distinct names of {JOINT_NAMES}")
        dt = float(dt)
        ms = [averaging_factors(np.atleast_1d(np.asarray(t, dtype=float)), dt, rtol=1e-8)
              if np.size(t) else np.zeros(0, np.int64) for t in (tau_a, tau_m, tau_h)]
        obs = _observed(ms, avar, mvar, hvar)
        comps = "".join(c for c in "QNBK" if c in names) or "N"
        f_h = 0.5 / dt if "FlickerPM.h1" in names else None
        k = sum(m.size for m in ms)
        T6 = np.zeros((k, k, 6, 6))
        T = joint_tensor(ms[0], ms[1], n_samples, dt, m_hvar=ms[2], f_h=f_h, components=comps)
        T6[:, :, : T.shape[2], : T.shape[3]] = T
        U = joint_unit_curves(ms[0] * dt, ms[1] * dt, dt, ms[2] * dt)
        return cls(ms[0] * dt, ms[1] * dt, int(n_samples), dt, T6, U, obs, names, ms[2] * dt)

    @classmethod
    def from_curves(cls, av, md=None, names=("Q", "N", "FlickerPM.h1"), *,
                    hd=None) -> JointLikelihood:
        """The likelihood of a one-channel overlapping AllanVariance `av` (no gaps) with the
        MDEV `md` and/or the HDEV `hd` (:func:`noisefit.deviations.deviation`, ``kind="mdev"``,
        ``"hdev"``) of the same record (``n_phase = av.n_samples + 1`` phase points, ``tau0 =
        av.dt``). MDEV at m = 1 is the ADEV at m = 1 (the same estimator: a singular joint
        covariance) and is left out where `av` has that tau."""
        if np.ndim(av.avar) != 1:
            raise ValueError("JointLikelihood.from_curves: av has several channels; pass "
                             "av.channel(i)")
        if not getattr(av, "overlapping", True) or np.any(np.asarray(av.missing) > 0):
            raise ValueError("the joint likelihood needs the overlapping AVAR of a record "
                             "without gaps (allan_variance(..., overlapping=True))")
        if md is None and hd is None:
            raise ValueError("give md (an MDEV curve) and/or hd (an HDEV curve)")
        for d, kind, arg in ((md, "mdev", "md"), (hd, "hdev", "hd")):
            if d is not None:
                _check_curve(av, d, kind, arg)
        tau_m, mvar = (), None
        if md is not None:
            keep = ~((np.asarray(md.m) == 1) & np.any(np.isclose(np.asarray(av.tau), av.dt)))
            tau_m, mvar = np.asarray(md.tau)[keep], np.asarray(md.var)[keep]
        tau_h, hvar = ((), None) if hd is None else (hd.tau, hd.var)
        return cls.build(av.tau, tau_m, av.n_samples, av.dt, tau_h=tau_h, avar=av.avar,
                         mvar=mvar, hvar=hvar, names=names)

    def _placement(self):
        P = np.zeros((len(self.names), 6))
        for r, n in enumerate(self.names):
            P[r, JOINT_NAMES.index(n)] = 1.0
        power = np.array([1.0 if n == "FlickerPM.h1" else 2.0 for n in self.names])
        return P, power

    def _device(self):
        if self._dev is None:
            P, power = self._placement()
            obs = None if self.obs is None else jnp.asarray(self.obs)
            dev = (jnp.asarray(self.T), jnp.asarray(self.U), obs, jnp.asarray(P),
                   jnp.asarray(power), jnp.arange(self.U.shape[0], dtype=jnp.int32))
            object.__setattr__(self, "_dev", dev)
        return self._dev

    def batch(self, x) -> np.ndarray:
        """(W, d) log10 parameters (names order) -> (W,) log L (-inf where not finite)."""
        T, U, obs, P, power, ex = self._device()
        if obs is None:
            raise ValueError("this JointLikelihood has no observed curves; build it with "
                             "avar=..., mvar=...")
        return np.asarray(_loglik_batch(jnp.asarray(np.atleast_2d(x), dtype=jnp.float64),
                                        T, U, obs, P, power, ex))

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return float(self.batch(x[None])[0]) if x.ndim == 1 else self.batch(x)

    def moments(self, theta):
        """Mean (S, k) and covariance (S, k, k) of the stacked estimates at linear
        parameters `theta` (S, d) (names order; h1 itself for flicker PM)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        T, U, _, P, power, _ = self._device()
        mu, V = _moments_batch(jnp.asarray(np.log10(np.maximum(theta, 1e-300))), T, U, P, power)
        return np.asarray(mu), np.asarray(V)


def _observed(ms, avar, mvar, hvar):
    """The stacked observed curves (k,) for the factors `ms` (AVAR, MVAR, HVAR), or None."""
    given = [c is not None for c in (avar, mvar, hvar)]
    if not any(given):
        return None
    parts = []
    for m, c, name in zip(ms, (avar, mvar, hvar), ("avar", "mvar", "hvar")):
        c = np.zeros(0) if c is None else np.asarray(c, dtype=float).ravel()
        if c.size != m.size:
            raise ValueError(f"{name} has {c.size} values for {m.size} taus; give one per tau")
        parts.append(c)
    obs = np.concatenate(parts)
    if not np.all(np.isfinite(obs) & (obs > 0)):
        raise ValueError("the observed curves must be positive and finite at every tau")
    return obs


def _check_curve(av, d, kind, arg):
    """ValueError unless the Deviation `d` is a `kind` curve of `av`'s record."""
    if getattr(d, "kind", None) != kind:
        raise ValueError(f"{arg} must be an {kind.upper()} curve: deviation(phase, tau0, "
                         f"kind={kind!r})")
    if int(d.n_phase) != int(av.n_samples) + 1 or not np.isclose(d.tau0, av.dt):
        raise ValueError(f"{arg} ({d.n_phase} phase points at tau0 = {d.tau0} s) is not of "
                         f"av's record ({av.n_samples} rate samples, {av.n_samples + 1} "
                         f"phase points, dt = {av.dt} s)")
