"""Where the AVAR curve cannot tell a small quantization term from none: the equal-weight
average of the eq. (14) posteriors with Q and without it (issue 16.3).

At the shortest taus Q and N trade off: ``AVAR(m dt) = 3 Q^2 / (m dt)^2 + N^2 / (m dt) + ...``,
and at m = 1-2 the curve alone fixes a combination of the two. When Q is an upper limit
(:func:`noisefit.posterior.upper_limits_from_avar`: its lower tail adds less than one standard
error of the AVAR estimate at every tau), the data do not decide whether the sensor has a
quantization term, yet that choice moves N by one to two of its standard errors:

* the posterior with Q (the default prior is uniform in Q^2 below its knee) puts Q near its
  detection level even when Q is absent, and N's interval then lies below the truth;
* the posterior without Q puts Q's share into N where Q is present but small, and N's
  interval then lies above it.

Measured on the 279 one-hour sensors of ``benchmarks/calibration_shares.py`` (default
prior, N's 90% coverage): with Q 0.770 where Q is absent (87) and 0.966 where Q is present
but unresolved (29); without Q 0.920 and 0.552. The Bayes factor of the two models (the
Savage-Dickey ratio at Q^2 = 0) does not help: under the default prior's wide slab it is
about 1000 : 1 for "no Q" in both groups (Lindley's paradox), which is the posterior without
Q. The two models are therefore averaged with equal weights, the data being silent on
which one holds: N's coverage 0.931 in both groups, 0.900 over all 271 sensors where N is
more than 25% of the AVAR (0.852 with Q alone); B, K and R are unchanged to 0.01. On 280
fresh sensors (seeds 18, 19 --focus Q and 20) with this module: N 0.887 and 0.900 in the two
averaged groups, but 0.846 over all, because N also misses where Q is detected (0.845 of 148,
the fit with Q alone) (benchmarks/README.md, calibration_shares.py).

Every model averages under the default prior: eq. (14) alone, the filtered start, "auto"
and given extra terms (:func:`noisefit.avar_model.fit_posterior`, where the model without Q
keeps the chosen extra terms); a prior of the caller's says what is known about Q, and does
not. Before the model path averaged, ``components="auto"`` (the default of ``noisefit
analyze``) left N's 90% interval under the truth where Q is absent: on the N-only scenarios of
``benchmarks/study_real_sensors.py`` (repetitions 20-29) N covered in 35 of 50, every miss
below; with the average, 41 of 50. Most of the misses left are the same pull from an
unresolved flicker term B, which is not averaged (benchmarks/README.md, the study's rerun).

Q's reported upper limit is its bound in the fit with Q (:meth:`noisefit.Posterior.interval`
reads an upper limit over the draws where the term is present), a 95% bound of the average.

The averaged posterior's draws are those of both runs, the same number from each; in the
draws of the model without Q, Q sits at its prior's lower bound (1e-2 base_c: 1e-4 of the
AVAR at its most constraining tau, far below one standard error), so every draw is a valid
parameter vector of eq. (14) and Q remains an upper limit.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from noisefit.posterior import Posterior, samples_from_chains

__all__ = ["q_unresolved", "average_with_q_free"]


def q_unresolved(names, upper_limits: dict) -> bool:
    """True where the sampled `names` hold Q and N and `upper_limits` (name -> bool, as
    :func:`noisefit.posterior.upper_limits_from_avar` gives) call Q an upper limit."""
    return "Q" in names and "N" in names and bool(upper_limits.get("Q", False))


def average_with_q_free(with_q: Posterior, without_q: Posterior) -> Posterior:
    """The equal-weight mixture of `with_q` (names including Q) and `without_q` (the same
    names without Q, the same prior otherwise): the last ``t`` draws of every walker of both,
    ``t`` the shorter run's, stacked along the walkers; Q at its prior's lower bound in the
    draws of `without_q`. Upper limits and the predictive are left to the caller (they are
    computed from the mixed draws)."""
    names = tuple(with_q.names)
    k = names.index("Q")
    if tuple(n for n in names if n != "Q") != tuple(without_q.names):
        raise ValueError(f"the posterior without Q samples {without_q.names}; expected "
                         f"{tuple(n for n in names if n != 'Q')}")
    t = min(with_q.chains.shape[1], without_q.chains.shape[1])
    c1, c0 = with_q.chains[:, -t:], without_q.chains[:, -t:]
    q_floor = np.log10(with_q.prior.bounds["Q"][0])
    c0 = np.insert(c0, k, q_floor, axis=2)
    chains = np.concatenate([c1, c0], axis=0)
    lp = None
    if with_q.lp is not None and without_q.lp is not None:
        lp = np.concatenate([with_q.lp[:, -t:], without_q.lp[:, -t:]], axis=0)
    samples = samples_from_chains(chains, names)
    return dataclasses.replace(with_q, samples=samples, chains=chains, lp=lp,
                               diagnostics=_joint_info(with_q.diagnostics, without_q.diagnostics,
                                                       chains.shape[0] * chains.shape[1]))


def _joint_info(a, b, n_draws: int):
    """The SamplerInfo of the mixture: converged where both runs are, the effective sample
    sizes added, the times and steps of both."""
    if a is None or b is None:
        return a
    return a._replace(converged=bool(a.converged and b.converged),
                      ess={n: a.ess.get(n, 0.0) + b.ess.get(n, 0.0) for n in a.ess},
                      n_steps=a.n_steps + b.n_steps, seconds=a.seconds + b.seconds,
                      n_draws=n_draws,
                      message="; ".join(m for m in (a.message, b.message and
                                                   f"the fit without Q: {b.message}") if m))
