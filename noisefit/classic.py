"""Classic estimates of the noise parameters from an Allan variance curve.

Two estimators, both on an :class:`noisefit.AllanVariance` of rate data in units ``u``:

* :func:`slope_fit`, the slope reading of IEEE Std 952-1997 Annex C (C.1, figure C.10): on
  the log-log ADEV plot each term of eq. (14) of Siraya 2020,

      AVAR(tau) = 3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2,

  is a straight line of ADEV slope -1 (Q), -1/2 (N), 0 (B), +1/2 (K), +1 (R). Where one term
  dominates, a line of that fixed slope is fitted and read at the standard tau: Q at
  sqrt(3) s, N at 1 s, K at 3 s, R at sqrt(2) s; B is the flat floor divided by
  ``sqrt(2 ln2/pi) = 0.664`` (:data:`noisefit.params.BI_FACTOR`).
* :func:`lsq_fit`, non-negative least squares of eq. (14) on the AVAR values (the common
  practice of the allan-variance package, ``weights="relative"``), or weighted by the
  chi-square variance of each AVAR estimate (``weights="edf"``, the default).

Both return an :class:`Estimate`. Neither models the strong correlation between the AVAR
at neighbouring taus (design.md, "Numerical notes"); their intervals are classic error
bars, not posterior intervals, and ``benchmarks/bench_estimators.py`` measures how often they
cover the truth.

The slope reading lives in :mod:`noisefit.slope`, the least squares in :mod:`noisefit.lsq`
(their input checks in :mod:`noisefit.classic_input`); this module keeps their public names.
"""

from __future__ import annotations

from noisefit.lsq import (  # noqa: F401  (public names kept at their old path)
    REJECT_P,
    WEIGHTS,
    LsqDiagnostics,
    ModelRejectedWarning,
    lsq_fit,
    lsq_params,
)
from noisefit.quantities import datasheet_values  # noqa: F401  (its old home, for one release)
from noisefit.results import Estimate  # noqa: F401  (public name kept at its old path)
from noisefit.slope import (  # noqa: F401  (public names kept at their old path)
    READ_TAU,
    SLOPES,
    SlopeDiagnostics,
    slope_fit,
)

__all__ = ["Estimate", "slope_fit", "lsq_fit", "lsq_params", "SLOPES", "READ_TAU",
           "SlopeDiagnostics", "LsqDiagnostics", "ModelRejectedWarning"]
