"""Where the AVAR curve cannot tell a small quantization term Q or a small flicker term B from
none: the equal-weight average of the posteriors with and without each such term (issues 11,
16.3).

At the shortest taus Q and N trade off: ``AVAR(m dt) = 3 Q^2 / (m dt)^2 + N^2 / (m dt) + ...``,
and at m = 1-2 the curve alone fixes a combination of the two; B's flat ``(2 ln 2 / pi) B^2``
trades with N at the taus above. When such a term is an upper limit
(:func:`noisefit.posterior.upper_limits_from_avar`: its lower tail adds less than one standard
error of the AVAR estimate at every tau), the data do not decide whether the sensor has the
term, yet that choice moves N by one to two of its standard errors:

* the posterior with the term (the default prior is uniform in its square below the knee)
  puts it near its detection level even when it is absent, and N's interval then lies below
  the truth;
* the posterior without it puts its share into N where it is present but small, and N's
  interval then lies above it.

Measured for Q on the 279 one-hour sensors of ``benchmarks/calibration_shares.py`` (default
prior, N's 90% coverage): with Q 0.770 where Q is absent (87) and 0.966 where Q is present
but unresolved (29); without Q 0.920 and 0.552. The Bayes factor of the two models (the
Savage-Dickey ratio at Q^2 = 0) does not help: under the default prior's wide slab it is
about 1000 : 1 for "no Q" in both groups (Lindley's paradox), which is the posterior without
Q. The two models are therefore averaged with equal weights, the data being silent on
which one holds: N's coverage 0.931 in both groups, 0.900 over all 271 sensors where N is
more than 25% of the AVAR (0.852 with Q alone); B, K and R are unchanged to 0.01. On 280
fresh sensors (seeds 18, 19 --focus Q and 20) with Q averaged: N 0.887 and 0.900 in the two
averaged groups, but 0.846 over all, because N also misses where Q is detected (0.845 of 148,
the fit with Q alone) (benchmarks/README.md, calibration_shares.py).

B: on the ten-minute records of ``benchmarks/study_real_sensors.py`` B is an upper limit in
every dataset, present (7.2 deg/h) or not, and with Q averaged alone N's interval missed in
37 of 220 datasets, 33 of them below the truth (an N-only dataset, seed 2250, MA(11): N alone
[0.009906, 0.010020], with B [0.009864, 0.010004], truth 0.01). With every unresolved term of
``AVERAGED`` averaged, equal weights over each subset of them present or absent (Q and B
unresolved: four fits), on the same 220 datasets: N 0.832 -> 0.855 (N-only scenarios 82 ->
86 of 100, mixed 101 -> 102 of 120), bias-instability verdicts unchanged claim for claim,
0 of 1,360 wrong confident verdicts. On the 58 one-hour sensors of calibration_shares.py
(seeds 18 and 20) where B is an upper limit, the same datasets and seeds: N 0.759 -> 0.776,
K 0.862 -> 0.897, B 0.931 and Q 0.893 unchanged; over all 220 of them N > 25% 0.850 -> 0.855,
K > 25% 0.873 -> 0.892 (benchmarks/README.md). K and R are not averaged: on seed 2250 the fits
N + K and N + R give N alone's interval.

Every model averages under the default prior: eq. (14) alone, the filtered start, "auto"
and given extra terms (:func:`noisefit.avar_model.fit_posterior`, where the reduced models
keep the chosen extra terms), and the Kalman path (:func:`noisefit.kalman_posterior`, R
drawn in every fit); a prior of the caller's says what is known about the terms, and does
not.

An averaged term's reported upper limit is its bound over the draws where it is present
(:meth:`noisefit.Posterior.interval`, :meth:`noisefit.Posterior.present`): the mixture's
quantile would sit at "no term". A datasheet claim about it (:func:`noisefit.check_datasheet`)
takes p over the whole average, the term 0 where absent, since the data cannot say whether
the sensor has it: ``B <= c`` is consistent where c is at or above that upper limit (p >= (1 +
0.90) / 2), and never inconsistent.

The averaged posterior's draws are those of every run, the same number from each; in the
draws of a model without a term, the term sits at its prior's lower bound (1e-2 base_c: 1e-4
of the AVAR at its most constraining tau, far below one standard error), so every draw is a
valid parameter vector of eq. (14) and the term remains an upper limit.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from noisefit.posterior import Posterior, samples_from_chains

__all__ = ["AVERAGED", "unresolved_terms", "reduced_names", "average_fits", "describe"]

AVERAGED = ("Q", "B")  # the terms whose presence, where unresolved, moves N


def unresolved_terms(names, upper_limits: dict) -> tuple[str, ...]:
    """The terms of :data:`AVERAGED` among the sampled `names` that `upper_limits` (name ->
    bool, as :func:`noisefit.posterior.upper_limits_from_avar` gives) call upper limits;
    empty unless N is sampled too."""
    if "N" not in names:
        return ()
    return tuple(n for n in AVERAGED if n in names and bool(upper_limits.get(n, False)))


def reduced_names(names, terms) -> list[tuple[str, ...]]:
    """`names` without each non-empty subset of `terms`, smallest subsets first: the models
    averaged with the full one (("Q", "B"): without Q, without B, without both)."""
    drops = [set(c) for k in range(1, len(terms) + 1) for c in itertools.combinations(terms, k)]
    return [tuple(n for n in names if n not in d) for d in drops]


def average_fits(full: Posterior, reduced) -> Posterior:
    """The equal-weight mixture of `full` and the posteriors `reduced` (each samples `full`'s
    names less some, the same prior otherwise): the last ``t`` draws of every walker of each,
    ``t`` the shortest run's, stacked along the walkers; a term a run lacks sits at its
    prior's lower bound in that run's draws, and ``lp`` stays each run's own log posterior
    (of a model without the term: not comparable across runs). Upper limits and the
    predictive are left to the caller (they are computed from the mixed draws)."""
    names = tuple(full.names)
    t = min(p.chains.shape[1] for p in (full, *reduced))
    # a term a run lacks sits at its prior's lower bound (R, drawn outside the prior in the
    # Kalman path, is in every run)
    bounds = full.prior.bounds
    floor = np.log10([bounds[n][0] if n in bounds else np.nan for n in names])
    blocks, lps = [full.chains[:, -t:]], [None if full.lp is None else full.lp[:, -t:]]
    for p in reduced:
        sub = tuple(p.names)
        if sub != tuple(n for n in names if n in sub) or not set(names) - set(sub) <= set(AVERAGED):
            raise ValueError(f"a reduced posterior samples {sub}; expected {names} less some of "
                             f"{AVERAGED}")
        block = np.broadcast_to(floor, (p.chains.shape[0], t, len(names))).copy()
        block[:, :, [names.index(n) for n in sub]] = p.chains[:, -t:]
        blocks.append(block)
        lps.append(None if p.lp is None else p.lp[:, -t:])
    chains = np.concatenate(blocks, axis=0)
    lp = None if any(v is None for v in lps) else np.concatenate(lps, axis=0)
    info = full.diagnostics
    for p in reduced:
        info = _joint_info(info, p.diagnostics, tuple(n for n in names if n not in p.names))
    if info is not None:
        info = info._replace(n_draws=chains.shape[0] * chains.shape[1])
    return dataclasses.replace(full, samples=samples_from_chains(chains, names), chains=chains,
                               lp=lp, diagnostics=info)


def describe(terms) -> str:
    """The line printed for a posterior whose draws average over `terms` (``fit.averaged``)."""
    what = " and ".join(terms)
    return (f"{what} unresolved (upper limit{'s' if len(terms) > 1 else ''}): the draws average "
            f"the fits with and without {'each' if len(terms) > 1 else 'it'}, equal weights "
            f"(the curve does not decide whether the sensor has {'them' if len(terms) > 1 else 'it'}, "
            "which moves N)")


def _joint_info(a, b, dropped):
    """The SamplerInfo of two runs together: converged where both are, the effective sample
    sizes added, the times and steps of both."""
    if a is None or b is None:
        return a
    msg = b.message and f"the fit without {'+'.join(dropped)}: {b.message}"
    return a._replace(converged=bool(a.converged and b.converged),
                      ess={n: a.ess.get(n, 0.0) + b.ess.get(n, 0.0) for n in a.ess},
                      n_steps=a.n_steps + b.n_steps, seconds=a.seconds + b.seconds,
                      message="; ".join(m for m in (a.message, msg) if m))
