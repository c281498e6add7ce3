"""Deprecated (one release): the old home of the Bayesian layer, now in

* :mod:`noisefit.priors` (LogUniformPrior, default_prior, the log10 transform),
* :mod:`noisefit.sampler` (the emcee driver, ConvergenceWarning),
* :mod:`noisefit.posterior` (Posterior, sample_posterior, the upper-limit rule),
* :mod:`noisefit.avar_path` (avar_posterior, default_tau_range).

Import from those; these names are aliases.
"""

from noisefit.avar_path import avar_posterior, default_tau_range  # noqa: F401
from noisefit.posterior import Posterior, sample_posterior  # noqa: F401
from noisefit.priors import KNEE, PRIOR_HI, PRIOR_LO, LogUniformPrior, default_prior  # noqa: F401
from noisefit.results import PredictiveAVAR  # noqa: F401
from noisefit.sampler import ConvergenceWarning  # noqa: F401
