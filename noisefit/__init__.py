"""noisefit: Bayesian estimation of sensor noise models from Allan variance and raw series.

Importing noisefit turns on JAX's float64 mode (``jax_enable_x64``): the theory curves, the
likelihoods and the Kalman filter need it, and this is the one place where it is set.

Public names are loaded on first use (PEP 562), so ``import noisefit`` stays quick and does
not import matplotlib or emcee until they are needed.
"""

from __future__ import annotations

import importlib

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

# The modules noisefit.simulate and noisefit.compare share their names with their main
# functions: bind the functions now, so that importing a submodule later (from anywhere)
# cannot shadow ``nf.simulate`` or ``nf.compare``.
from noisefit.compare import compare  # noqa: E402, F401  (re-exported)
from noisefit.simulate import simulate  # noqa: E402, F401  (re-exported)

_EXPORTS = {
    "NoiseParams": "noisefit.params",
    "AllanVariance": "noisefit.avar",
    "allan_variance": "noisefit.avar",
    "Estimate": "noisefit.classic",
    "slope_fit": "noisefit.classic",
    "lsq_fit": "noisefit.classic",
    "Posterior": "noisefit.bayes",
    "LogUniformPrior": "noisefit.bayes",
    "avar_posterior": "noisefit.bayes",
    "kalman_loglik": "noisefit.statespace",
    "kalman_posterior": "noisefit.kalman",
    "load": "noisefit.io",
    "check_datasheet": "noisefit.datasheet",
}
_SUBMODULES = ("theory", "plot", "units", "params", "statespace", "io", "datasheet", "report")

__all__ = sorted([*_EXPORTS, *_SUBMODULES, "simulate", "compare"])


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"noisefit.{name}")
    raise AttributeError(f"module 'noisefit' has no attribute {name!r}")


def __dir__():
    return __all__
