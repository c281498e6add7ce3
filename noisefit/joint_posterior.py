"""The posterior of the noise parameters from an ADEV curve and an MDEV (and/or HDEV) curve
jointly.

:func:`adev_mdev_posterior` samples the prior of the AVAR path for the same model
(:func:`noisefit.avar_model_fit.model_prior`: the five's data-derived bounds and knees, and
``FlickerPM.h1`` on ``[1e-4, 100] x min avar / u_h1``) times the joint gamma-copula
likelihood of :class:`noisefit.joint_likelihood.JointLikelihood`, from the maximum of the
ADEV likelihood (:func:`noisefit.avar_model_fit.fit_max`), with the emcee driver of
:func:`noisefit.posterior.sample_posterior`. So the ADEV-alone posterior of the same model,
``avar_posterior(av, components=..., extra=("FlickerPM",))``, and this one differ only by
the MDEV curve and its cross-covariance with the ADEV curve.

The result carries what the ADEV path's does:

* ``predictive``, a :class:`JointPredictive`: its ``check()`` judges every estimate of the
  joint likelihood (ADEV, MDEV and HDEV rows, column ``curve``), each by its exact gamma
  marginal averaged over the posterior draws (the rule of
  :class:`noisefit.predictive.AvarPredictive`); ``band()`` is the ADEV curve's;
* ``upper_limits``, by the precision rule of :func:`noisefit.posterior.upper_limits_from_avar`
  on every estimate of the joint vector, with each estimate's relative standard error taken
  from its exact variance at the posterior median: a term is an upper limit when the lower
  end (5% quantile) of its largest share-to-precision ratio over the ADEV *and* MDEV/HDEV
  estimates is below 1. MDEV resolves white PM beside flicker PM where ADEV alone does not,
  so a term detected by either curve is reported as a value.
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import numpy as np

from noisefit import gamma_copula
from noisefit.avar_model_posterior import ModelPredictive
from noisefit.joint_likelihood import JOINT_NAMES, JointLikelihood
from noisefit.predictive import check_frame
from noisefit.priors import LogUniformPrior

__all__ = ["JointFit", "JointPredictive", "adev_mdev_posterior"]


class JointFit(NamedTuple):
    """What the joint path did (``Posterior.fit``): ``tau_adev``, ``tau_mdev``, ``tau_hdev``
    (s, the taus of each curve in the likelihood), ``likelihood_build_seconds`` (the joint
    tensor), ``start`` (how the start point was found), ``model`` (label, e.g.
    ``QN + FlickerPM``)."""

    tau_adev: tuple
    tau_mdev: tuple
    likelihood_build_seconds: float
    start: str
    model: str
    tau_hdev: tuple = ()


@dataclasses.dataclass(frozen=True, eq=False)
class JointPredictive(ModelPredictive):
    """Posterior predictive of a joint posterior (module docstring): ``band()`` and
    ``components()`` on the ADEV curve (``likelihood``, the ADEV model's); ``check()`` on
    every estimate of ``joint`` (the :class:`JointLikelihood` that was sampled)."""

    joint: JointLikelihood | None = None

    def check(self, *, draws: int = 1000, seed=0):
        """Per estimate of the joint vector: ``curve`` ("adev", "mdev", "hdev"), tau (s),
        ``avar`` (the observed AVAR, MVAR or HVAR, u^2), lo / hi (5% / 95% of the replicated
        estimate), p_lower, p_value, misfit (p_value < MISFIT_P), direction, used_in_fit."""
        from noisefit.validation import as_generator

        key = ("joint check", int(draws), int(seed))
        if key not in self._cache:
            rng = as_generator(seed)
            theta = self._draw(draws, rng)
            lik = self.joint
            mu, V = lik.moments(theta)
            p_lower = gamma_copula.marginal_cdf(mu, V, lik.obs).mean(axis=0)
            s = min(len(theta), 400)
            rep = gamma_copula.replicate(mu[:s], V[:s], rng)
            lo, hi = np.quantile(rep, [0.05, 0.95], axis=0)
            tau, curve = _stacked_taus(lik)
            frame = check_frame(tau, lik.obs, lo, hi, p_lower, np.ones(tau.size, bool))
            frame.insert(0, "curve", curve)
            self._cache[key] = frame
        return self._cache[key].copy()


def adev_mdev_posterior(av, md=None, *, hd=None, components="QN", flicker_pm: bool = True,
                        prior: LogUniformPrior | None = None, walkers: int = 32,
                        steps: int | None = None, max_steps: int = 20000, seed=0,
                        progress: bool = False, level: float = 0.9, likelihood=None, x0=None):
    """Posterior of the noise parameters from the overlapping AVAR curve `av` (one channel,
    no gaps; :func:`noisefit.allan_variance`) and the MDEV curve `md` of the same record
    (:func:`noisefit.deviations.deviation` with ``kind="mdev"``), jointly; with `hd` (its
    ``kind="hdev"`` curve) the HDEV curve too, or in place of MDEV (``md=None``).

    `components`: letters of "QNBKR" sampled (the others fixed at 0); `flicker_pm`: add
    flicker PM (``FlickerPM.h1``, f_h = 1/(2 dt)). `prior`: a LogUniformPrior naming every
    sampled parameter, or None (the AVAR path's prior of the same model, module docstring).
    `walkers`, `steps`, `max_steps`, `seed`, `progress`, `level`: as
    :func:`noisefit.avar_posterior`. `likelihood`: a prebuilt :class:`JointLikelihood` of
    the same taus and record (its observed curves are replaced by `av`, `md`, `hd`), to
    reuse the tensor over many records of one design. `x0`: the start (log10 values in
    ``Posterior.names`` order, e.g. an ADEV posterior's median), or None (the maximum of the
    ADEV likelihood, :func:`noisefit.avar_model_fit.fit_max`).

    Returns a Posterior (method "avar+mdev", "avar+hdev" or "avar+mdev+hdev") with ``fit`` a
    :class:`JointFit`, ``av`` the AVAR curve, ``predictive`` a :class:`JointPredictive` (its
    check covers every curve) and ``upper_limits`` by the joint precision rule
    (:func:`upper_limits`); for clock data :func:`noisefit.clock.h_frame`
    gives the h-coefficients.
    """
    from noisefit import avar_model as am
    from noisefit.posterior import sample_posterior

    model = am.AvarModel.make(components, ("FlickerPM",) if flicker_pm else (), av.dt)
    if prior is None:
        prior = am.model_prior(av, model)
    elif not isinstance(prior, LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    else:
        prior = prior.subset(model.names)
    t0 = time.perf_counter()
    if likelihood is None:
        lik = JointLikelihood.from_curves(av, md, names=model.names, hd=hd)
    else:
        lik = dataclasses.replace(likelihood, obs=_observed(likelihood, av, md, hd,
                                                            model.names), _dev=None)
    t_build = time.perf_counter() - t0
    how = "given x0"
    if x0 is None:
        mm = am.fit_max(av, model, prior)
        x0, how, lik_a = mm.x, "maximum of the ADEV likelihood", mm.likelihood
    else:
        lik_a = am.ModelLikelihood.from_av(model, av)
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (len(model.names),):
        raise ValueError(f"x0 has shape {x0.shape}; give one log10 value per parameter "
                         f"{model.names}")
    post = sample_posterior(lik.batch, model.names, prior, x0, walkers=walkers,
                            steps=steps, max_steps=max_steps, seed=seed, progress=progress,
                            method="+".join(["avar"] + (["mdev"] if md is not None else [])
                                            + (["hdev"] if hd is not None else [])),
                            units=av.units, level=level)
    fit = JointFit(tuple(float(t) for t in lik.tau_a), tuple(float(t) for t in lik.tau_m),
                   t_build, how, model.label(),
                   tuple(float(t) for t in lik.tau_h))
    theta = np.stack([np.asarray(post.samples[n], dtype=float) for n in model.names], axis=1)
    pred = JointPredictive(av=av, theta=theta, likelihood=lik_a,
                           tau_range=(float(av.tau[0]), float(av.tau[-1])), joint=lik)
    return dataclasses.replace(post, fit=fit, av=av, predictive=pred,
                               upper_limits=upper_limits(theta, lik))


def upper_limits(theta: np.ndarray, lik: JointLikelihood, draws: int = 1000) -> dict:
    """name -> bool for each sampled parameter of `lik` (module docstring): `theta` (S, d)
    linear draws in ``lik.names`` order (h1 itself for flicker PM). The share of term c in
    estimate i at a draw is ``U[i, c] v_c / (U v)_i`` (v the squared amplitudes, h1 itself);
    its precision ``sqrt(V_ii) / mu_i`` at the posterior median."""
    from noisefit.posterior import precision_upper_limits

    theta = np.asarray(theta, dtype=float)
    idx = np.linspace(0, theta.shape[0] - 1, min(draws, theta.shape[0])).astype(int)
    v = theta[idx] ** np.array([1.0 if n == "FlickerPM.h1" else 2.0 for n in lik.names])
    comp = {n: v[:, j, None] * lik.U[None, :, JOINT_NAMES.index(n)]     # (S, k) each
            for j, n in enumerate(lik.names)}
    mu, V = lik.moments(np.median(theta, axis=0)[None])
    rel_sd = np.sqrt(np.diagonal(V[0])) / mu[0]                          # (k,)
    return precision_upper_limits(comp, sum(comp.values()), rel_sd)


def _stacked_taus(lik: JointLikelihood):
    """The taus (s) of the joint vector's estimates and the curve of each."""
    parts = (("adev", lik.tau_a), ("mdev", lik.tau_m), ("hdev", lik.tau_h))
    tau = np.concatenate([np.asarray(t, dtype=float) for _, t in parts])
    return tau, [k for k, t in parts for _ in range(np.size(t))]


def _observed(lik: JointLikelihood, av, md, hd, names) -> np.ndarray:
    """The observed AVAR, MVAR and HVAR of `av`, `md`, `hd` at the taus of the prebuilt
    `lik`; ValueError unless `lik` has `av`'s taus, record and `names`, and `md`, `hd` hold
    its MVAR and HVAR taus."""
    ok = (tuple(lik.names) == tuple(names) and lik.n_samples == int(av.n_samples)
          and np.isclose(lik.dt, av.dt) and np.shape(lik.tau_a) == np.shape(av.tau)
          and np.allclose(lik.tau_a, av.tau))
    parts = [np.asarray(av.avar, float)]
    for d, tau in ((md, lik.tau_m), (hd, lik.tau_h)):
        if d is None:
            ok = ok and np.size(tau) == 0
            continue
        taus = np.asarray(d.tau, dtype=float)
        idx = np.minimum(np.searchsorted(taus, tau), taus.size - 1)
        ok = ok and bool(np.allclose(taus[idx], tau))
        parts.append(np.asarray(d.var, float)[idx])
    if not ok:
        raise ValueError("likelihood was built for other taus, record length or names than "
                         "av, md, hd and components; build it with JointLikelihood.from_curves")
    return np.concatenate(parts)
