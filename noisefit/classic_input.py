"""Input checks shared by the classic fits (:mod:`noisefit.slope`, :mod:`noisefit.lsq`).

Both read one channel of an :class:`noisefit.AllanVariance` (AVAR in ``u^2`` at taus in s),
optionally restricted to ``tau_min <= tau <= tau_max``; the AVAR must be positive and finite
at every tau, since both work with its logarithm or its relative error.
"""

from __future__ import annotations

import numpy as np

__all__ = ["select_taus", "check_curve"]


def select_taus(av, tau_min, tau_max):
    """`av` restricted to ``tau_min <= tau <= tau_max`` (s; None: no limit), or `av` itself
    when neither is given or `av` is not an AllanVariance (:func:`check_curve` names it)."""
    if tau_min is None and tau_max is None:
        return av
    if not hasattr(av, "select"):
        return av  # check_curve names the type
    return av.select(tau_min=tau_min, tau_max=tau_max)


def check_curve(av, func: str, *, min_taus: int):
    """`av` if it is a one-channel AllanVariance with at least `min_taus` taus and positive,
    finite AVAR; else a TypeError / ValueError that names `func` and the fix."""
    from noisefit.avar import AllanVariance

    if not isinstance(av, AllanVariance):
        raise TypeError(f"{func}: av must be a noisefit.AllanVariance (from "
                        f"noisefit.allan_variance(y, dt) or AllanVariance.from_curve), not "
                        f"{type(av).__name__}")
    if av.avar.ndim != 1:
        raise ValueError(f"{func}: av has {av.n_channels} channels; fit one at a time with "
                         "av.channel(i)")
    if av.tau.size < min_taus:
        raise ValueError(f"{func}: av has {av.tau.size} tau(s); this fit needs at least {min_taus} "
                         "(use a longer record or a denser grid, e.g. taus='octave' or 'dense')")
    bad = ~(np.isfinite(av.avar) & (av.avar > 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{func}: av.avar must be positive and finite; {int(bad.sum())} value(s) "
                         f"are not (first at tau = {av.tau[i]:g} s): is the signal constant?")
    return av
