"""The AVAR likelihood of a model beyond eq. (14), and the choice of its terms ("auto").

A model is eq. (14)'s sampled components (letters of "QNBKR") plus extra terms of
:mod:`noisefit.theory` (design.md, "Real sensors are not eq. (14)"):

* ``GaussMarkov(sigma, Tc)`` (IEEE 952 C.1.7), parameters ``GaussMarkov.sigma`` [u] and
  ``GaussMarkov.Tc`` [s];
* ``Sinusoid(A, f0)`` (IEEE 952 C.1.6, random phase), ``Sinusoid.A`` [u], ``Sinusoid.f0`` [Hz];
* the sensor's filter on the white (N) part: ``LowPass(a)``, parameter ``LowPass.a`` (1), or
  ``MovingAverage(L)`` with L given (an integer, not sampled).

Every parameter is sampled as its log10 (the same transform as the five) and named in results
by these dotted names (``Posterior.names``, ``samples``, ``summary``, ``to_frame``,
results.json).

The mean is the exact expected AVAR of every term at ``tau = m dt`` (:func:`noisefit.theory.avar`
with ``dt`` and ``extra``); the covariance of the Gaussian terms is the exact tensor of their
generalised covariances, built at plug-in shapes and scaled by the terms' means between
rebuilds; a random-phase sinusoid enters as a deterministic mean with an inflation and its own
phase scatter; the density is the gamma copula of :mod:`noisefit.avar_likelihood`. The pieces,
each with its formulas and sources:

* :mod:`noisefit.avar_model_terms`: :class:`AvarModel`, the static description of a model;
* :mod:`noisefit.avar_model_tensor`: the extra terms' covariance columns and
  :func:`model_tensor` (tested against the Toeplitz form ``2 tr(A S A S)``);
* :mod:`noisefit.avar_model_likelihood`: :class:`ModelLikelihood` (JAX), the sinusoid's
  treatment;
* :mod:`noisefit.avar_model_fit`: the priors (:func:`model_prior`), the grid start and the
  likelihood maximum (:func:`fit_max`);
* :mod:`noisefit.avar_model_select`: the forward selection by BIC (:func:`choose_model`,
  ``AUTO_DELTA_BIC = 10``) and :func:`assessability`;
* :mod:`noisefit.avar_filter_shapes`: Sinusoid and GaussMarkov terms chosen inside the
  filter's taus, which make Q and N not assessable (:func:`limit_filter_shapes`);
* :mod:`noisefit.avar_model_posterior`: the Posterior of a model (:func:`fit_posterior`,
  :class:`ModelPredictive`, :class:`AvarModelFit`).

Every public name of those modules stays importable from here.
"""

from __future__ import annotations

from noisefit.avar_filter_shapes import limit_filter_shapes, shape_terms  # noqa: F401  (public name kept at its old path)
from noisefit.avar_model_fit import ModelMax, fit_max, model_prior  # noqa: F401  (public name kept at its old path)
from noisefit.avar_model_likelihood import ModelLikelihood  # noqa: F401  (public name kept at its old path)
from noisefit.avar_model_posterior import (  # noqa: F401  (public name kept at its old path)
    AvarModelFit,
    ModelPredictive,
    extra_summary_rows,
    fit_posterior,
    is_model_fit,
)
from noisefit.avar_model_select import (  # noqa: F401  (public name kept at its old path)
    AUTO_CANDIDATES,
    AUTO_DELTA_BIC,
    AUTO_MAX_TERMS,
    STAND_INS,
    Selection,
    assessability,
    choose_model,
    informing_taus,
    limit_stand_ins,
    stand_in_limits,
)
from noisefit.avar_model_tensor import model_tensor, toeplitz_covariance  # noqa: F401  (public name kept at its old path)
from noisefit.avar_model_terms import (  # noqa: F401  (public name kept at its old path)
    EXTRA_PARAMS,
    GM_PEAK,
    MA_MAX_L,
    SIN_PEAK,
    AvarModel,
    param_unit,
)

__all__ = ["AvarModel", "ModelLikelihood", "ModelPredictive", "AvarModelFit", "Selection",
           "choose_model", "model_tensor", "EXTRA_PARAMS", "AUTO_DELTA_BIC", "AUTO_CANDIDATES",
           "AUTO_MAX_TERMS", "param_unit"]
