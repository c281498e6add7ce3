"""The gamma-copula likelihood of an AVAR curve under a model with extra terms (JAX).

Mean. The exact expected AVAR of every term at ``tau = m dt`` (:func:`noisefit.theory.avar`
with ``dt`` and ``extra``), differentiable in every parameter. Flicker PM (``FlickerPM.h1``,
sampled as log10 h1; its f_h fixed) is h1 times its unit curve, linear in h1, and its tensor
column (per unit h1) sits in the last slot of the generic layout.

Covariance, Gaussian terms: the tensor of :func:`noisefit.avar_model_tensor.model_tensor`,
whose columns are built once at a *plug-in* shape (the start, then rebuilt once at the
maximum of the likelihood); between, the columns are scaled per tau by ``w_ci =
mu_ci(theta) / mu_ci(plug-in)``, the ratio of the term's mean to the mean the tensor was built
for (exact for the five, whose shape is fixed, and at the plug-in shape). On a record with
gaps the tensor sums the same columns over the windows that survive the gap mask
(:func:`noisefit.avar_gaps.covariance_tensor_gapped`); eq. (14) alone then has exactly the
covariance of :class:`noisefit.avar_likelihood.AvarLikelihood` on that mask.

Covariance, the sinusoid. A random-phase sinusoid is not Gaussian: given its phase it is a
deterministic signal, and the AVAR estimate converges to its curve as the record grows (the
Gaussian formula would give it O(1) relative scatter at any length). The likelihood treats it
as a deterministic mean: (i) it adds its exact AVAR ``A^2 sin^4(pi f0 tau)/(pi f0 tau)^2`` to
the mean; (ii) its cross term with the Gaussian noise, ``4 s^T A_i S A_j s``, is approximated
by inflating the Gaussian covariance as if the sinusoid's share were white at that tau,
``V_ij <- V_ij sqrt((1 + 2 r_i)(1 + 2 r_j))`` with ``r_i = mu_sin,i / mu_gauss,i`` (exact for
white noise under a flat second-difference response; an approximation otherwise); (iii) its
own phase scatter, ``Var = mu_sin,i^2 |sum_k exp(2 i w k)|^2 / (2 M_i^2)`` over the M_i
windows k that the AVAR averages, ``w = 2 pi f0 dt`` (``(sin(M_i w) / (M_i sin w))^2`` for
the M_i = n - 2 m_i + 1 windows of a record without gaps; with gaps summed in closed form over
the runs of valid windows; tests/test_avar_gaps_model.py checks it by Monte Carlo), is added
on the diagonal before the inflation of (ii), which scales it too.
Calibration of this treatment is measured by simulation (benchmarks/study_real_sensors.py,
tests/test_avar_model.py).

The density is :func:`noisefit.gamma_copula.copula_loglik`. Every model shares one compiled
function per number of taus: the model is placed in one generic layout of all terms.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from noisefit import gamma_copula, theory
from noisefit.avar_model_tensor import model_tensor
from noisefit.avar_model_terms import AvarModel
from noisefit.gamma_copula import copula_loglik
from noisefit.params import NAMES, NoiseParams
from noisefit.theory_extra import low_pass_unit, moving_average_unit
from noisefit.theory_kernels import gm_continuous_unit

__all__ = ["ModelLikelihood"]


# One generic layout, so that the likelihood compiles once per number of taus whatever the
# model: the five, LowPass.a, two GaussMarkov (sigma, Tc), two Sinusoid (A, f0).
_FULL = ("Q", "N", "B", "K", "R", "LowPass.a", "GaussMarkov.sigma", "GaussMarkov.Tc",
         "GaussMarkov_2.sigma", "GaussMarkov_2.Tc", "Sinusoid.A", "Sinusoid.f0",
         "Sinusoid_2.A", "Sinusoid_2.f0", "FlickerPM.h1")
_MAX_GM = 2
_MAX_SIN = 2


def _layout(model: AvarModel, tau, dt):
    """Arrays that place a model in the generic layout: P (d, 14) placement of the sampled
    log10 values, xfix (14,) log10 defaults, on (14,) amplitude switches, filt (0 none, 1
    LowPass, 2 MovingAverage), ma_unit (n_tau,) the MovingAverage N curve per N^2."""
    names = model.names
    if sum(isinstance(t, theory.GaussMarkov) for t in model.extra) > _MAX_GM or \
            sum(isinstance(t, theory.Sinusoid) for t in model.extra) > _MAX_SIN:
        raise ValueError(f"at most {_MAX_GM} GaussMarkov and {_MAX_SIN} Sinusoid terms")
    P = np.zeros((len(names), len(_FULL)))
    for r, n in enumerate(names):
        P[r, _FULL.index(n)] = 1.0
    xfix = np.zeros(len(_FULL))
    xfix[_FULL.index("LowPass.a")] = math.log10(0.5)
    for n in ("GaussMarkov.Tc", "GaussMarkov_2.Tc"):
        xfix[_FULL.index(n)] = math.log10(10 * dt)
    for n in ("Sinusoid.f0", "Sinusoid_2.f0"):
        xfix[_FULL.index(n)] = math.log10(0.1 / dt)
    xfix = xfix * (1.0 - P.sum(axis=0))
    on = np.zeros(len(_FULL))
    for n in model.components:
        on[NAMES.index(n)] = 1.0
    filt = 0.0
    m = np.rint(np.asarray(tau) / dt).astype(np.int64)
    ma_unit = 1.0 / (m * dt)
    for k, t in zip(model.keys, model.extra):
        if isinstance(t, theory.LowPass):
            filt = 1.0
        elif isinstance(t, theory.MovingAverage):
            filt = 2.0
            ma_unit = moving_average_unit(m, t.L) / dt
        elif isinstance(t, theory.GaussMarkov):
            on[_FULL.index(f"{k}.sigma")] = 1.0
        elif isinstance(t, theory.Sinusoid):
            on[_FULL.index(f"{k}.A")] = 1.0
        elif isinstance(t, theory.FlickerPM):
            on[_FULL.index("FlickerPM.h1")] = 1.0
    return P, xfix, on, filt, np.asarray(ma_unit, dtype=float)


def _place_tensor(T, model: AvarModel, n_tau: int) -> np.ndarray:
    """The model's tensor (Q N B K R, its g GaussMarkov, then FlickerPM if any) in the generic
    layout: (n_tau, n_tau, 5 + _MAX_GM + 1), flicker PM in the last slot, zeros elsewhere."""
    ncomp = 5 + _MAX_GM + 1
    src = list(range(T.shape[2]))
    dst = src.copy()
    if any(isinstance(t, theory.FlickerPM) for t in model.extra):
        dst[-1] = ncomp - 1
    T0 = np.zeros((n_tau, n_tau, ncomp, ncomp))
    T0[np.ix_(range(n_tau), range(n_tau), dst, dst)] = T[np.ix_(range(n_tau), range(n_tau),
                                                                src, src)]
    return T0


def _fpm_unit(model: AvarModel, tau) -> np.ndarray:
    """Flicker PM's AVAR per unit h1 at `tau` (s), ones without the term (switched off)."""
    from noisefit.theory_flicker_pm import flicker_pm_unit_avar

    for t in model.extra:
        if isinstance(t, theory.FlickerPM):
            return flicker_pm_unit_avar(tau, float(t.f_h))
    return np.ones(np.size(tau))


def _phase_runs(m, n_samples: int, present) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sinusoid's phase-scatter sums per tau: M (n_tau,) valid windows, and the centres and
    lengths (n_tau, R) of their runs (one run of n - 2m + 1 without gaps; with gaps from
    :func:`noisefit.avar_gaps.window_runs`, R padded to a power of two with empty runs so that
    few gap patterns need their own compilation)."""
    m = np.asarray(m, dtype=np.int64)
    if present is None:
        M = (int(n_samples) - 2 * m + 1).astype(float)
        return M, (M[:, None] - 1.0) / 2.0, M[:, None]
    from noisefit.avar_gaps import window_runs

    runs = window_runs(present, m)
    R = 1 << max(0, int(max(s.size for s, _ in runs)) - 1).bit_length()
    centre, length = np.zeros((m.size, R)), np.zeros((m.size, R))
    for i, (s, ln) in enumerate(runs):
        centre[i, : s.size] = s + (ln - 1) / 2.0
        length[i, : s.size] = ln
    return length.sum(axis=1), centre, length


def _phase_ratio2(wdt, runs):
    """``|sum_k exp(2 i wdt k)|^2 / (M sin wdt)^2`` over the valid windows k (the runs of
    :func:`_phase_runs`): a run of L windows centred at c gives ``exp(2 i wdt c) sin(wdt L) /
    sin(wdt)``; 1 where sin(wdt) vanishes (every window in phase). Without gaps
    ``(sin(M wdt) / (M sin wdt))^2``."""
    M, centre, length = runs
    sw = jnp.sin(wdt)
    ok = jnp.abs(sw) > 1e-9
    amp = jnp.sin(wdt * length)
    re = jnp.sum(jnp.cos(2.0 * wdt * centre) * amp, axis=1)
    im = jnp.sum(jnp.sin(2.0 * wdt * centre) * amp, axis=1)
    return jnp.where(ok, (re**2 + im**2) / (M * jnp.where(ok, sw, 1.0)) ** 2, 1.0)


def _moments_jax(xf, on, filt, ma_unit, tau, m, bunit, dt, runs, U0, T0):
    p10 = 10.0 ** xf
    v = on * p10**2
    white = 1.0 / tau
    lp = low_pass_unit(p10[5], m) / dt
    n_unit = jnp.where(filt == 1.0, lp, jnp.where(filt == 2.0, ma_unit, white))
    mus = [v[0] * 3.0 / tau**2, v[1] * n_unit, v[2] * bunit, v[3] * tau / 3.0,
           v[4] * tau**2 / 2.0]
    for j in range(_MAX_GM):
        mus.append(v[6 + 2 * j] * gm_continuous_unit(tau / p10[7 + 2 * j]))
    mus.append(on[14] * p10[14] * U0[:, 5 + _MAX_GM])   # flicker PM: h1 times its unit curve
    mu_g = jnp.stack(mus, axis=1)
    w = mu_g / U0
    V = jnp.einsum("ijcd,ic,jd->ij", T0, w, w)
    mean_g = jnp.sum(mu_g, axis=1)
    ms = jnp.zeros_like(mean_g)
    for j in range(_MAX_SIN):
        A2, f0 = v[10 + 2 * j], p10[11 + 2 * j]
        xx = math.pi * f0 * tau
        s = A2 * jnp.sin(xx) ** 4 / xx**2
        # the run sums cost n_tau x R (R ~ the number of gaps): skipped for a slot not in the
        # model (`on` is not batched, so this stays a branch under vmap)
        phase = jax.lax.cond(on[10 + 2 * j] > 0,
                             lambda sf: 0.5 * sf[0]**2 * _phase_ratio2(2.0 * math.pi * sf[1] * dt,
                                                                       runs),
                             lambda sf: jnp.zeros_like(sf[0]), (s, f0))
        V = V + jnp.diag(phase)
        ms = ms + s
    infl = jnp.sqrt(1.0 + 2.0 * ms / mean_g)
    V = V * infl[:, None] * infl[None, :]
    return mean_g + ms, V


def _loglik(x, avar, ex_idx, *args):
    mu, V = _moments_jax(x, *args)
    return copula_loglik(mu, V, avar, ex_idx)


_batch = jax.jit(jax.vmap(_loglik, in_axes=(0,) + (None,) * 12))
_value_grad = jax.jit(jax.value_and_grad(_loglik))
_moments_batch = jax.jit(jax.vmap(_moments_jax, in_axes=(0,) + (None,) * 10))


@dataclasses.dataclass(frozen=True, eq=False)
class ModelLikelihood:
    """Gamma-copula likelihood of an AVAR curve under an :class:`AvarModel` (module
    docstring). ``names`` the sampled parameters (log10 values are the argument). Every model
    shares one compiled function per number of taus (a generic layout of all terms)."""

    model: AvarModel
    tau: np.ndarray
    m: np.ndarray
    n_samples: int
    dt: float
    T0: np.ndarray
    U0: np.ndarray
    avar: np.ndarray | None
    present: np.ndarray | None = None
    _dev: Any = dataclasses.field(default=None, repr=False)

    @property
    def names(self) -> tuple:
        return self.model.names

    @classmethod
    def build(cls, model: AvarModel, tau, n_samples: int, dt: float, avar=None, *,
              present=None) -> ModelLikelihood:
        """The likelihood of `model` at taus `tau` (s) of `n_samples` samples at `dt` (s),
        observed AVAR `avar` (u^2; None: predictive draws only). `present`: None (no gaps)
        or the (n_samples,) boolean sample mask of a record with gaps: the Gaussian tensor then
        counts the windows that survive them (:func:`model_tensor`), and so does the
        sinusoid's phase scatter (module docstring)."""
        tau = np.asarray(tau, dtype=float).ravel()
        m = np.rint(tau / dt).astype(np.int64)
        T = model_tensor(m, n_samples, dt, model, present=present)
        ncomp = 5 + _MAX_GM
        T0 = _place_tensor(T, model, m.size)
        p1 = NoiseParams(1.0, 1.0, 1.0, 1.0, 1.0)
        filt = [t for t in model.extra if t.IS_FILTER]
        comp = theory.component_avar(p1, m * dt, dt=dt, extra=tuple(filt))
        cols = [np.asarray(comp[n], dtype=float) for n in NAMES]
        for t in model.extra:
            if isinstance(t, theory.GaussMarkov):
                cols.append(np.asarray(theory.extra_avar(theory.GaussMarkov(1.0, float(t.Tc)),
                                                         m * dt, dt=dt), dtype=float))
        while len(cols) < ncomp:
            cols.append(np.ones(m.size))
        cols.append(_fpm_unit(model, m * dt))
        U0 = np.stack(cols, axis=1)
        if avar is not None:
            avar = np.asarray(avar, dtype=float).ravel()
        return cls(model, m * dt, m, int(n_samples), float(dt), T0, U0, avar,
                   None if present is None else np.asarray(present, dtype=bool))

    @classmethod
    def from_av(cls, model: AvarModel, av) -> ModelLikelihood:
        """The likelihood of `model` on a one-channel AllanVariance `av` (its taus, record and
        gap mask: :func:`noisefit.avar_gaps.gap_mask`)."""
        from noisefit.avar_gaps import gap_mask

        return cls.build(model, av.tau, av.n_samples, av.dt, av.avar, present=gap_mask(av))

    def at_tau(self, tau) -> ModelLikelihood:
        """The same model, record and gap mask at other taus `tau` (s), for predictive draws
        (no observed AVAR)."""
        return self.build(self.model, tau, self.n_samples, self.dt, None, present=self.present)

    def _args(self):
        if self._dev is None:
            P, xfix, on, filt, ma = _layout(self.model, self.tau, self.dt)
            runs = tuple(jnp.asarray(a) for a in _phase_runs(self.m, self.n_samples,
                                                              self.present))
            object.__setattr__(self, "_place", (P, xfix))
            args = (jnp.asarray(on), jnp.asarray(filt),
                    jnp.asarray(ma), jnp.asarray(self.tau), jnp.asarray(self.m, dtype=jnp.float64),
                    jnp.asarray(theory.flicker_unit(self.m)), float(self.dt), runs,
                    jnp.asarray(self.U0), jnp.asarray(self.T0))
            obs = None if self.avar is None else jnp.asarray(self.avar)
            object.__setattr__(self, "_dev", (obs, jnp.arange(self.tau.size, dtype=jnp.int32),
                                              args))
        return self._dev

    def _full(self, x):
        P, xfix = self._place
        return np.asarray(x, dtype=float) @ P + xfix

    def batch(self, x) -> np.ndarray:
        """(W, d) log10 parameters -> (W,) log L (-inf where not finite)."""
        obs, ex, args = self._args()
        return np.asarray(_batch(jnp.asarray(self._full(x)), obs, ex, *args))

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return float(self.batch(x[None])[0]) if x.ndim == 1 else self.batch(x)

    def value_and_grad(self, x):
        obs, ex, args = self._args()
        v, g = _value_grad(jnp.asarray(self._full(x)), obs, ex, *args)
        return float(v), self._place[0] @ np.asarray(g)

    # ---- NumPy side, linear parameters theta (S, d) in names order ---------------------
    def moments(self, theta):
        """Mean (S, n_tau) and covariance (S, n_tau, n_tau) at linear parameters (S, d)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        _, _, args = self._args()
        x = self._full(np.log10(np.maximum(theta, 1e-300)))
        mu, V = _moments_batch(jnp.asarray(x), *args)
        return np.asarray(mu), np.asarray(V)

    def marginal_cdf(self, theta, obs):
        """(S, n_tau) gamma-marginal cdf P(avar_i <= obs_i | theta_s)."""
        return gamma_copula.marginal_cdf(*self.moments(theta), obs)

    def replicate(self, theta, seed=None):
        """(S, n_tau) replicated AVAR curves: one gamma-copula draw per row of `theta`."""
        from noisefit.validation import as_generator

        return gamma_copula.replicate(*self.moments(theta), as_generator(seed))

    def components(self, theta_row, tau=None) -> dict:
        """Each term's AVAR at one linear parameter row (names order): name -> (n_tau,)."""
        vals = dict(zip(self.names, np.asarray(theta_row, dtype=float)))
        p = NoiseParams(**{n: vals.get(n, 0.0) for n in NAMES})
        terms = self.model.terms_at(vals)
        tau = self.tau if tau is None else np.asarray(tau, dtype=float)
        comp = theory.component_avar(p, tau, dt=self.dt, extra=terms)
        return {k: np.asarray(v, dtype=float) for k, v in comp.items()}

