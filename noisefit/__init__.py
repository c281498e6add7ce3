"""noisefit: Bayesian estimation of sensor noise models from Allan variance and raw series.

Importing noisefit turns on JAX's float64 mode (``jax_enable_x64``): the theory curves, the
likelihoods and the Kalman filter need it, and this is the one place where it is set. JAX
itself is not imported here: when it is not loaded yet, ``JAX_ENABLE_X64=1`` is put in the
environment, which JAX reads when it is first imported (by noisefit or by you); when it is
loaded already, its config is updated. So ``import noisefit`` and ``noisefit --help`` stay
quick.

Public names are loaded on first use (PEP 562), so ``import noisefit`` stays quick and loads
no pandas, matplotlib, arviz or emcee until they are needed. The data flow of design.md, by
module:

    empirical curve   avar (allan_variance, AllanVariance)
    model             params, quantities, units, theory, simulate
    likelihoods       avar_likelihood, statespace
    fits              classic (slope_fit, lsq_fit); priors, sampler, posterior,
                      avar_path, avar_model, kalman (the Bayesian paths); results, predictive
    front door        comparison, datasheet, plot, report, io, cli
"""

from __future__ import annotations

import importlib
import os
import sys

from noisefit._version import __version__  # noqa: F401  (the one version string)

if "jax" in sys.modules:
    sys.modules["jax"].config.update("jax_enable_x64", True)
else:
    os.environ["JAX_ENABLE_X64"] = "1"

_EXPORTS = {
    "NoiseParams": "noisefit.params",
    "AllanVariance": "noisefit.avar",
    "allan_variance": "noisefit.avar",
    "Estimate": "noisefit.results",
    "Result": "noisefit.results",
    "slope_fit": "noisefit.classic",
    "lsq_fit": "noisefit.classic",
    "Posterior": "noisefit.posterior",
    "LogUniformPrior": "noisefit.priors",
    "avar_posterior": "noisefit.avar_path",
    "kalman_loglik": "noisefit.statespace",
    "kalman_posterior": "noisefit.kalman",
    "load": "noisefit.io",
    "check_datasheet": "noisefit.datasheet",
    "compare": "noisefit.comparison",
    "simulate": "noisefit.simulation",
}
_SUBMODULES = ("theory", "plot", "units", "params", "quantities", "statespace", "io", "datasheet",
               "report", "results", "priors", "sampler", "posterior", "predictive", "validation",
               "classic", "avar", "kalman", "comparison", "simulation", "clock", "deviations",
               "avar_path", "avar_model", "outliers", "fleet", "population")

__all__ = sorted([*_EXPORTS, *_SUBMODULES, "__version__"])


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value  # bound once: a submodule imported later cannot shadow it
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f"noisefit.{name}")
    raise AttributeError(f"module 'noisefit' has no attribute {name!r}")


def __dir__():
    return __all__
