"""The emcee driver: initialisation, moves, the stopping rule; state and info as NamedTuples.

The middle layer of style.md's three: it knows a vectorised log-likelihood over log10
parameters and a :class:`~noisefit.priors.LogUniformPrior`, nothing of AVAR or Kalman
filters. :func:`sample` returns :class:`Draws`; :func:`noisefit.posterior.sample_posterior`
wraps them in a :class:`~noisefit.posterior.Posterior`.

Moves: differential evolution (ter Braak 2006; 80%, emcee's DEMove) and its snooker variant
(ter Braak & Vrugt 2008; 20%, :class:`noisefit._snooker.SnookerMove`, because emcee's
DESnookerMove does not keep its target): on the AVAR posteriors (degenerate pairs such as
K-R and B-K in log space) they give autocorrelation times 2-3x shorter than the default
stretch move.

``proposal="independence"`` (the Kalman path's default, where one likelihood call filters
10^5-10^6 samples): an independence Metropolis-Hastings move (:mod:`noisefit._independence`,
a mixture of multivariate t's fitted to the posterior) 60%, DEMove 30%, snooker 10%. The
mixture starts as a t at the Laplace approximation and is refitted to all draws of
``PILOT_STAGES`` pilot stages of ``PILOT_STAGE_STEPS`` steps, always with a broad defensive
component and components toward the floor of each term the data may not need; the pilot
is discarded and the chain goes on from its last state with the proposal fixed (so the
chain is Markov, and every move keeps the target). Near-Gaussian posteriors then have
autocorrelation times of about 3 steps instead of 20-60 (a term pressed against its prior
floor: 10-40), and the stopping rule below starts with chunks of FIRST_CHUNK_INDEPENDENCE.

Stopping (emcee's guideline, Goodman & Weare 2010; Foreman-Mackey et al. 2013): the chain is
extended in chunks until it is at least ``N_TAU = 50`` integrated autocorrelation times long
and the estimate is stable, or ``max_steps``; a :class:`ConvergenceWarning` says when it is
shorter. Burn-in of 3 tau is discarded and the chain thinned by tau / 2.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from noisefit._batching import in_batches
from noisefit.priors import LogUniformPrior
from noisefit.validation import as_generator, check_bool, check_int

__all__ = ["sample", "Draws", "SamplerInfo", "StartInfo", "ConvergenceWarning", "N_TAU"]

# The chain must be this many integrated autocorrelation times long (emcee's guideline).
N_TAU = 50
BURN_TAU = 3.0  # burn-in discarded: BURN_TAU autocorrelation times
THIN_TAU = 0.5  # thinning: every THIN_TAU * tau steps
TAU_STABLE = 0.1  # ... and the tau estimate changed by less than 10% since the last check
FIRST_CHUNK = 500  # steps before the first autocorrelation estimate (DE moves)
FIRST_CHUNK_INDEPENDENCE = 100  # ... with the independence move (tau of a few steps)
PILOT_STAGES = 3  # pilot stages that fit the independence proposal (discarded)
PILOT_STAGE_STEPS = 20
PILOT_COMPONENTS = 4  # t components fitted to the pilot's draws (fewer with few draws)
DEFENSIVE_SHARE = 0.2  # ... plus a broad component of this weight
DEFENSIVE_INFLATE = 4.0  # ... with the draws' covariance x this
FLOOR_SHARE = 0.2  # ... and components toward a term's floor (_independence.floor_components)
FLOOR_DROP = 10.0  # ... for terms whose log posterior at the floor is within this of the mode
PROPOSALS = ("de", "independence")


class ConvergenceWarning(UserWarning):
    """The sampler stopped before the chain was N_TAU autocorrelation times long."""


class StartInfo(NamedTuple):
    """How the ensemble was started.

    ``init`` "laplace" or "ball"; ``map`` (d,) log10 mode found (the start point for "ball");
    ``laplace_sd`` (d,) sd of the Laplace approximation (None for "ball");
    ``optimizer_evaluations``; ``fallback``: "" or what was used instead and why (the
    optimiser failed, the Hessian was not negative definite, ...); ``proposal``: the moves
    (module docstring); ``pilot_steps``: steps of the discarded pilot (0 for "de")."""

    init: str
    map: np.ndarray
    laplace_sd: np.ndarray | None
    optimizer_evaluations: int
    fallback: str
    proposal: str = "de"
    pilot_steps: int = 0


class SamplerInfo(NamedTuple):
    """Diagnostics of one run (per-parameter entries are dicts name -> value)."""

    acceptance_fraction: float
    autocorr_time: dict
    n_steps: int
    burn: int
    thin: int
    ess: dict
    converged: bool
    message: str
    walkers: int
    seconds: float
    n_draws: int
    start: StartInfo


class Draws(NamedTuple):
    """``chains`` (walkers, draws, d) log10 parameters after burn-in and thinning, ``lp``
    (walkers, draws) log posterior, ``names`` (d,), ``info`` :class:`SamplerInfo`;
    ``blobs`` (walkers, draws, b): what the likelihood returned beside its value at each
    kept draw (None when it returns the value only)."""

    chains: np.ndarray
    lp: np.ndarray
    names: tuple
    info: SamplerInfo
    blobs: np.ndarray | None = None


def _log_prob(log_likelihood, prior: LogUniformPrior, walkers: int, pad: bool = True):
    """emcee's vectorised log-probability: rows outside the prior box are clipped into it
    for the call and get -inf; with `pad` every call is padded to `walkers` rows, so a jitted
    likelihood compiles exactly once. A likelihood that returns (k, 1 + b) columns (its value,
    then b blobs) gives (k, 1 + b): the log posterior, then the blobs (emcee keeps them)."""
    lb = prior.log10_bounds
    lo_b, hi_b = lb[:, 0], lb[:, 1]

    def log_prob(x):
        k = x.shape[0]
        inside = np.all((x >= lo_b) & (x <= hi_b), axis=1)
        xc = np.clip(x, lo_b, hi_b)
        if pad and k < walkers:
            xc = np.concatenate([xc, np.repeat(xc[:1], walkers - k, axis=0)])
        out = np.asarray(log_likelihood(xc), dtype=float)[:k]
        ll = out if out.ndim == 1 else out[:, 0]
        lp = np.where(inside & ~np.isnan(ll), ll + prior.logpdf(xc[:k]), -np.inf)
        return lp if out.ndim == 1 else np.column_stack([lp, out[:, 1:]])

    return log_prob


def _value(v: np.ndarray) -> np.ndarray:
    """The log posterior column of what :func:`_log_prob` returns."""
    return v if v.ndim == 1 else v[:, 0]


def _state(coords, v):
    """An emcee State at `coords` from what the target returned there (`v`: the log
    posterior, then any blobs)."""
    import emcee

    return emcee.State(coords, log_prob=_value(v), blobs=None if v.ndim == 1 else v[:, 1:])


def _check_args(prior, x0, walkers, steps):
    if not isinstance(prior, LogUniformPrior):
        raise TypeError(f"prior must be a LogUniformPrior, not {type(prior).__name__}")
    d = len(prior.names)
    walkers = check_int(walkers, "walkers", minimum=2 * d,
                        fix=f"emcee needs at least 2 * d = {2 * d} walkers for {d} parameters "
                            "(32 is a good default)")
    if walkers % 2:
        raise ValueError(f"walkers={walkers}: use an even number (emcee splits the ensemble)")
    if steps is not None:
        check_int(steps, "steps", minimum=1, fix="give a positive number of steps, or None to "
                  "run until 50 autocorrelation times")
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.shape != (d,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be {d} finite log10 values (order {prior.names}), got {x0}")
    return walkers, x0


def sample(log_likelihood: Callable[[np.ndarray], np.ndarray], prior: LogUniformPrior, x0, *,
           walkers: int = 32, steps: int | None = None, max_steps: int = 20000, seed=0,
           progress: bool = False, desc: str = "posterior", init: str = "laplace",
           ball: float = 1e-3, proposal: str = "de", pad: bool = True) -> Draws:
    """Sample ``prior + log_likelihood`` over log10 parameters (order ``prior.names``).

    `log_likelihood`: vectorised callable, (W, d) log10 array -> (W,), or (W, 1 + b): the
    value, then b blobs kept at each draw (``Draws.blobs``); -inf (not NaN) where it cannot
    be evaluated; with `pad` (default) always called with W = `walkers` rows, else with the
    rows to evaluate (for a likelihood that batches itself). `x0`: (d,) log10 start.
    ``init="laplace"`` (default): the posterior mode is found from x0 (L-BFGS-B inside the
    prior box, central-difference gradients as one batch) and the walkers are drawn from the
    Laplace approximation there, so the ensemble starts at the posterior's scale (one started
    in a tiny ball expands slowly along weakly identified directions while its
    autocorrelation time looks short, and stops too early). ``init="ball"``: a ball of
    `ball` decades around x0. ``steps=None``: run until 50 autocorrelation times (module
    docstring), at most `max_steps`; an int: exactly that many. `progress`: a tqdm bar whose
    total follows the current estimate of the steps needed. `proposal`: "de" (DE and snooker
    moves) or "independence" (a t proposal fitted to the posterior, mixed with DE; needs
    ``init="laplace"``; module docstring).
    """
    import emcee

    from noisefit._snooker import SnookerMove

    walkers, x0 = _check_args(prior, x0, walkers, steps)
    max_steps = check_int(max_steps, "max_steps", minimum=1)
    progress = check_bool(progress, "progress")
    if init not in ("laplace", "ball"):
        raise ValueError(f"init={init!r}: use 'laplace' (default) or 'ball'")
    if proposal not in PROPOSALS:
        raise ValueError(f"proposal={proposal!r}: use 'de' (default) or 'independence'")
    if proposal == "independence" and init != "laplace":
        raise ValueError("proposal='independence' starts from the Laplace approximation: use "
                         "init='laplace'")
    names, d = tuple(prior.names), len(prior.names)
    rng = as_generator(seed)
    target = _log_prob(log_likelihood, prior, walkers, check_bool(pad, "pad"))

    def log_prob(x):
        return _value(target(x))

    x0 = prior.clip(x0, margin=ball)
    if progress:
        from tqdm.auto import tqdm

        tqdm.write(f"{desc}: finding the posterior mode and starting {walkers} walkers "
                   "(the first call compiles the likelihood)")
    cov = None
    if init == "laplace":
        start, start_info, cov = _laplace_start(log_prob, x0, prior, walkers, rng)
    else:
        start = prior.clip(x0 + ball * rng.standard_normal((walkers, d)), margin=ball)
        start_info = StartInfo("ball", x0, None, 0, "")
    start, v_start = _repair_start(target, start, x0, prior, ball, rng)

    t0 = time.perf_counter()
    state = _state(start, v_start)
    moves = [(emcee.moves.DEMove(), 0.8), (SnookerMove(), 0.2)]
    first_chunk = FIRST_CHUNK
    if proposal == "independence":
        moves, state, start_info = _pilot(target, state, start_info, cov, prior, rng)
        first_chunk = FIRST_CHUNK_INDEPENDENCE
    sampler = _ensemble(walkers, d, target, moves, rng)
    n_done, tau = _run(sampler, state, steps, max_steps, progress, desc, first_chunk)
    info = _info(sampler, names, tau, n_done, walkers, time.perf_counter() - t0, start_info, desc)
    return _draws(sampler, names, info)


def _draws(sampler, names, info: SamplerInfo) -> Draws:
    """The kept draws (after burn-in and thinning) as walkers-first arrays."""
    def walkers_first(a):
        return None if a is None else np.ascontiguousarray(np.swapaxes(a, 0, 1))

    chains = walkers_first(sampler.get_chain(discard=info.burn, thin=info.thin))
    lp = walkers_first(sampler.get_log_prob(discard=info.burn, thin=info.thin))
    blobs = walkers_first(sampler.get_blobs(discard=info.burn, thin=info.thin))
    return Draws(chains=chains, lp=lp, names=names, blobs=blobs,
                 info=info._replace(n_draws=int(chains.shape[0] * chains.shape[1])))


def _ensemble(walkers: int, d: int, log_prob, moves, rng):
    """An emcee EnsembleSampler (vectorised) whose legacy RandomState is seeded from `rng`."""
    import emcee

    sampler = emcee.EnsembleSampler(walkers, d, log_prob, vectorize=True, moves=moves)
    # emcee draws its moves from a legacy RandomState; seed it from `seed` for reproducibility
    sampler.random_state = np.random.RandomState(int(rng.integers(2**31 - 1))).get_state()  # noqa: NPY002
    return sampler


def _independence_moves(mixture):
    import emcee

    from noisefit._independence import IndependenceMove
    from noisefit._snooker import SnookerMove

    return [(IndependenceMove(mixture), 0.6), (emcee.moves.DEMove(), 0.3), (SnookerMove(), 0.1)]


def _pilot(target, state, start_info: StartInfo, cov, prior, rng):
    """The independence proposal (module docstring): PILOT_STAGES pilot runs of
    PILOT_STAGE_STEPS steps, the first with a t at the Laplace approximation, each next one
    with a mixture of at most PILOT_COMPONENTS t's fitted to all pilot draws so far; always
    with a defensive component (DEFENSIVE_SHARE of the weight, the draws' covariance x
    DEFENSIVE_INFLATE) and the components toward a term's floor
    (:func:`noisefit._independence.floor_components`, FLOOR_SHARE of the weight).
    Returns the production moves, the pilot's last state and the StartInfo that says so."""
    from noisefit import _independence as ind

    walkers, d = state.coords.shape
    f_means, f_covs = ind.floor_components(lambda x: _value(target(x)), start_info.map, cov,
                                           prior, FLOOR_DROP)

    def widen(mix, x):
        mix = ind.with_components(mix, f_means, f_covs, FLOOR_SHARE)
        return ind.with_defensive(mix, x, DEFENSIVE_SHARE, DEFENSIVE_INFLATE)

    mix = widen(ind.Mixture.single(start_info.map, cov), state.coords)
    accept, pts = [], []
    for _ in range(PILOT_STAGES):
        pilot = _ensemble(walkers, d, target, _independence_moves(mix), rng)
        state = pilot.run_mcmc(state, PILOT_STAGE_STEPS, progress=False)
        accept.append(float(np.mean(pilot.acceptance_fraction)))
        pts.append(pilot.get_chain(flat=True))
        x = np.concatenate(pts)
        try:
            mix = widen(ind.fit_mixture(x, PILOT_COMPONENTS, rng), x)
        except np.linalg.LinAlgError:   # draws that did not move along some direction
            continue
    steps = PILOT_STAGES * PILOT_STAGE_STEPS
    text = (f"independence: a mixture of {mix.weights.size} t5's ({len(f_means)} toward a "
            f"term's floor) fitted to the draws of {PILOT_STAGES} pilot stages of "
            f"{PILOT_STAGE_STEPS} steps (acceptance " + ", ".join(f"{a:.2f}" for a in accept)
            + ") 60%, DE 30%, snooker 10%")
    return (_independence_moves(mix), state,
            start_info._replace(proposal=text, pilot_steps=steps))


def _repair_start(target, start, x0, prior, ball, rng):
    """The start ensemble and what `target` returns there (log posterior, then any blobs),
    after walkers with -inf probability are moved to random draws near x0 (growing balls)."""
    d = start.shape[1]
    v = target(start)
    for k in range(10):
        bad = ~np.isfinite(_value(v))
        if not bad.any():
            return start, v
        wide = ball * 10.0 ** (k + 1)
        start[bad] = prior.clip(x0 + wide * rng.standard_normal((bad.sum(), d)), margin=ball)
        v = target(start)
    lp_start = _value(v)
    if not np.all(np.isfinite(lp_start)):
        raise ValueError(f"the log-likelihood is -inf around the start point x0 = {x0} "
                         f"({prior.names}, log10) for {np.sum(~np.isfinite(lp_start))} of "
                         f"{start.shape[0]} walkers: check the data and the prior bounds")
    return start, v


def _run(sampler, state, steps, max_steps, progress, desc, first_chunk=FIRST_CHUNK):
    """Advance the chain in chunks until the stopping rule holds; (steps done, tau)."""
    d = sampler.ndim
    target = int(steps) if steps is not None else max_steps
    chunk = min(target, first_chunk)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=chunk if steps is None else target, desc=desc, unit="step")
    tau = np.full(d, np.inf)
    n_done = 0
    while n_done < target:
        n = min(chunk, target - n_done)
        for new_state in sampler.sample(state, iterations=n):
            state = new_state
            if bar is not None:
                bar.update(1)
        n_done += n
        tau_prev, tau = tau, _autocorr(sampler)
        if steps is None:
            need = N_TAU * np.max(tau)
            if n_done >= need and np.all(np.abs(tau - tau_prev) <= TAU_STABLE * tau):
                break
            # next chunk: what the current estimate says is missing, at least 20% more
            chunk = int(min(max(need - n_done, 0.2 * n_done, 0.4 * first_chunk),
                            target - n_done) + 1)
            if bar is not None:
                bar.total = min(target, n_done + chunk)
                bar.refresh()
    if bar is not None:
        bar.total = n_done
        bar.close()
    return n_done, tau


def _info(sampler, names, tau, n_done, walkers, seconds, start_info, desc) -> SamplerInfo:
    tau_max = float(np.max(tau))
    converged = bool(n_done >= N_TAU * tau_max)
    message = ""
    if not converged:
        message = (f"{desc}: the chain ran {n_done} steps, which is "
                   f"{n_done / tau_max:.1f} integrated autocorrelation times (tau = "
                   + ", ".join(f"{n}: {t:.0f}" for n, t in zip(names, tau))
                   + f" steps); at least {N_TAU} are needed ({int(np.ceil(N_TAU * tau_max))} "
                   "steps). Intervals may be unreliable: raise max_steps (or steps).")
        warnings.warn(message, ConvergenceWarning, stacklevel=3)
    finite = np.isfinite(tau_max)
    burn = int(min(np.ceil(BURN_TAU * tau_max), n_done // 2)) if finite else n_done // 2
    thin = max(1, int(THIN_TAU * tau_max)) if finite else 1
    ess = {n: float(walkers * (n_done - burn) / t) if np.isfinite(t) and t > 0 else 0.0
           for n, t in zip(names, tau)}
    return SamplerInfo(acceptance_fraction=float(np.mean(sampler.acceptance_fraction)),
                       autocorr_time={n: float(t) for n, t in zip(names, tau)},
                       n_steps=int(n_done), burn=burn, thin=thin, ess=ess,
                       converged=converged, message=message, walkers=walkers,
                       seconds=float(seconds), n_draws=0, start=start_info)


def _laplace_start(log_prob, x0, prior, walkers, rng, h: float = 1e-3):
    """Mode (L-BFGS-B in the prior box) and Laplace draws for the initial ensemble."""
    lb = prior.log10_bounds
    x_map, n_eval, fallback = _mode(log_prob, x0, lb, walkers, h)
    cov, why = _laplace_cov(lambda X: in_batches(log_prob, X, walkers)[0], x_map, lb, h)
    fallback = "; ".join(f for f in (fallback, why) if f)
    start = _draw_inside(x_map, cov, lb, walkers, prior, rng)
    return start, StartInfo("laplace", x_map, np.sqrt(np.diag(cov)), n_eval, fallback), cov


def _mode(log_prob, x0, lb, walkers, h):
    """L-BFGS-B from x0 with central-difference gradients (one batch per evaluation)."""
    from noisefit._lbfgsb import minimize_bounded

    d = x0.size
    eye = np.eye(d) * h

    def f(x):
        return in_batches(log_prob, x, walkers)[0]

    def fun(x):
        v = f(np.concatenate([x[None], x + eye, x - eye]))
        if not np.all(np.isfinite(v)):
            return 1e300, np.zeros(d)
        return -v[0], -(v[1:d + 1] - v[d + 1:]) / (2 * h)

    bounds = [(lo + 2 * h, hi - 2 * h) for lo, hi in lb]
    fallback = ""
    try:
        res = minimize_bounded(fun, x0, bounds, maxiter=200)
        n_eval = int(res.nfev)
        if np.isfinite(res.fun) and res.fun < -f(x0[None])[0] + 1e-9:
            x_map = res.x
        else:
            x_map, fallback = x0, "the optimiser did not improve on the start; started there"
    except (ValueError, np.linalg.LinAlgError) as err:
        x_map, n_eval = x0, 0
        fallback = f"the optimiser failed ({err}); started at x0"
    return np.clip(x_map, lb[:, 0] + 2 * h, lb[:, 1] - 2 * h), n_eval, fallback


def _laplace_cov(f, x_map, lb, h):
    """Inverse of minus the central-difference Hessian at the mode (all points in one batch);
    the diagonal where that is not positive definite. Returns (cov, fallback note)."""
    d = x_map.size
    eye = np.eye(d) * h
    pairs = [(a, b) for a in range(d) for b in range(a, d)]
    pts = [x_map] + [x_map + sa * eye[a] + sb * eye[b] for a, b in pairs
                     for sa, sb in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    v = f(np.array(pts))
    H = np.zeros((d, d))
    for k, (a, b) in enumerate(pairs):
        pp, pm, mp, mm = v[1 + 4 * k: 5 + 4 * k]
        H[a, b] = H[b, a] = (pp - pm - mp + mm) / (4 * h * h)
    width = lb[:, 1] - lb[:, 0]
    if np.all(np.isfinite(H)):
        try:
            cov = np.linalg.inv(-H)
            np.linalg.cholesky(cov)
            if np.all(np.isfinite(cov)):
                return cov, ""
        except np.linalg.LinAlgError:
            pass
    hd = np.diag(H)
    good = np.isfinite(hd) & (hd < 0)
    var = np.where(good, -1.0 / np.where(good, hd, -1.0), width**2)
    return (np.diag(np.clip(var, 1e-12, width**2)),
            "the Hessian at the mode is not negative definite: independent widths from its "
            "diagonal (the box width where the data leave a direction flat)")


def _draw_inside(x_map, cov, lb, walkers, prior, rng):
    """`walkers` Gaussian draws around the mode, redrawn until inside the prior box; uniform
    in the box where that fails (a direction the data leave flat)."""
    d = x_map.size
    L = np.linalg.cholesky(cov)
    start = np.empty((walkers, d))
    filled = np.zeros(walkers, bool)
    for _ in range(20):
        need = ~filled
        if not need.any():
            break
        cand = x_map + rng.standard_normal((need.sum(), d)) @ L.T
        ok = np.all((cand > lb[:, 0]) & (cand < lb[:, 1]), axis=1)
        idx = np.flatnonzero(need)[ok]
        start[idx] = cand[ok]
        filled[idx] = True
    if not filled.all():
        k = (~filled).sum()
        start[~filled] = prior.clip(x_map + rng.uniform(-0.5, 0.5, (k, d)) * (lb[:, 1] - lb[:, 0]))
    return start


def _autocorr(sampler) -> np.ndarray:
    """Integrated autocorrelation time per parameter (emcee, tol=0); inf where the chain is
    degenerate (every walker stuck: emcee then raises AutocorrError or divides by zero)."""
    import emcee

    chain = sampler.get_chain()
    with np.errstate(divide="ignore", invalid="ignore"):
        try:
            tau = emcee.autocorr.integrated_time(chain, tol=0)
        except emcee.autocorr.AutocorrError:  # too short a chain: no estimate yet
            return np.full(chain.shape[2], np.inf)
    return np.where(np.isfinite(tau) & (tau > 0), tau, np.inf)
