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
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import numpy as np

from noisefit.joint_likelihood import JointLikelihood
from noisefit.priors import LogUniformPrior

__all__ = ["JointFit", "adev_mdev_posterior"]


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
    :class:`JointFit` and ``av`` the AVAR curve; for clock data :func:`noisefit.clock.h_frame`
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
        x0, how = am.fit_max(av, model, prior).x, "maximum of the ADEV likelihood"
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
    return dataclasses.replace(post, fit=fit, av=av)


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
