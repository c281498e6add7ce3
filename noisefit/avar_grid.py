"""The tau grid of the Allan variance: averaging factors m (tau = m dt) and term counts.

A tau is possible when the record holds at least two second differences: ``n >= 2m + 1``
samples for the overlapping estimator (NIST SP 1065 eq. (11): ``n - 2m + 1`` terms) and
``n >= 3m`` for the non-overlapping one (eq. (7): ``floor(n/m) - 1`` terms). Named grids
("octave", "decade", "dense", "all") stop at the longest possible tau; explicit taus must be
positive integer multiples of dt (within 1e-9 relative) and possible.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TAU_GRIDS", "averaging_factors", "grid_factors", "count_terms", "explicit_factors",
           "max_factor"]

#: Named tau grids accepted by `allan_variance` and `averaging_factors`.
TAU_GRIDS = ("octave", "decade", "dense", "all")

_REL_TAU_TOL = 1e-9  # an explicit tau must be within this relative distance of m * dt


def grid_factors(name: str, m_max: int) -> np.ndarray:
    """Averaging factors m <= `m_max` (int64, increasing) of the named tau grid: "octave"
    (powers of 2), "decade" (1, 2, 4 per decade), "dense" (10 per decade), "all" (every m).
    Shared by the Allan variance and the clock deviations."""
    if name == "octave":
        m = 2 ** np.arange(int(math.log2(m_max)) + 1, dtype=np.int64)
    elif name == "decade":
        dec = 10 ** np.arange(int(math.log10(m_max)) + 1, dtype=np.int64)
        m = (dec[:, None] * np.array([1, 2, 4], dtype=np.int64)).ravel()
    elif name == "dense":
        k = np.arange(int(10 * math.log10(m_max)) + 2)
        m = np.unique(np.round(10.0 ** (k / 10)).astype(np.int64))
    elif name == "all":
        m = np.arange(1, m_max + 1, dtype=np.int64)
    else:
        raise ValueError(f"taus = {name!r} is not a grid name; use one of {TAU_GRIDS} or an "
                         "array of taus in s")
    return m[m <= m_max]


def averaging_factors(taus, n_samples: int, dt: float, *, overlapping: bool = True) -> np.ndarray:
    """Averaging factors m (int64, increasing) of a tau grid for ``n_samples`` rate samples.

    ``taus`` is a grid name (see `allan_variance`) or an array of taus in s. Raises
    ValueError if the record is too short for any tau, or for an explicit tau.
    """
    n_samples = int(n_samples)
    m_max = max_factor(n_samples, overlapping)
    if m_max < 1:
        need = 3
        raise ValueError(f"y has {n_samples} samples; the Allan variance needs at least {need} "
                         "(two second differences at tau = dt)")
    if isinstance(taus, str):
        return grid_factors(taus, m_max)
    return explicit_factors(taus, n_samples, dt, overlapping)


def max_factor(n: int, overlapping: bool) -> int:
    """Largest m with at least two second differences."""
    return (n - 1) // 2 if overlapping else n // 3


def count_terms(n: int, m: np.ndarray, overlapping: bool) -> np.ndarray:
    """Number of second differences at each factor m of a gap-free record of n samples:
    ``n - 2m + 1`` overlapping (NIST SP 1065 eq. (11)), ``n // m - 1`` non-overlapping (eq. (7))."""
    m = np.asarray(m, dtype=np.int64)
    return n - 2 * m + 1 if overlapping else n // m - 1


def explicit_factors(taus, n: int, dt: float, overlapping: bool, name: str = "taus") -> np.ndarray:
    """Averaging factors m (int64) of explicit taus in s: each a positive integer multiple of
    dt (within 1e-9 relative), strictly increasing and possible for n samples; ValueError or
    TypeError naming the fix otherwise (``name`` is the argument named in the messages)."""
    if isinstance(taus, str):
        raise ValueError(f"{name} = {taus!r} is not a grid name; use one of {TAU_GRIDS}")
    tau = np.asarray(taus)
    if tau.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a grid name {TAU_GRIDS} or an array of taus in s, not dtype "
                        f"{tau.dtype}")
    tau = np.atleast_1d(tau.astype(np.float64))
    if tau.ndim != 1 or tau.size == 0:
        raise ValueError(f"{name} has shape {tau.shape}; pass a non-empty 1-D array of taus in s")
    if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
        raise ValueError(f"{name} must be positive and finite (in s); got "
                         f"{tau[~(np.isfinite(tau) & (tau > 0))][:3]}")
    ratio = tau / dt
    m = np.round(ratio).astype(np.int64)
    off = (m < 1) | (np.abs(ratio - m) > _REL_TAU_TOL * np.maximum(ratio, 1.0))
    if off.any():
        bad = float(tau[off][0])
        raise ValueError(f"{name}: tau = {bad!r} s is not a positive integer multiple of dt = {dt!r} s; "
                         "use taus = m * dt with integer m >= 1 (e.g. np.array([1, 2, 5, 10]) * dt)")
    if np.any(np.diff(m) <= 0):
        raise ValueError(f"{name} must be strictly increasing with distinct multiples of dt; "
                         f"sort them and drop duplicates (np.unique({name}))")
    m_max = max_factor(n, overlapping)
    if m[-1] > m_max:
        last = int(m[-1])
        need = 2 * last + 1 if overlapping else 3 * last
        kind = "overlapping" if overlapping else "non-overlapping"
        longest = f"{m_max * dt!r} s (m = {m_max})" if m_max >= 1 else "none"
        raise ValueError(f"{name}: tau = {last * dt!r} s (m = {last}) needs at least {need} samples "
                         f"for the {kind} estimator but the record has {n}; the longest tau "
                         f"possible is {longest}")
    return m
