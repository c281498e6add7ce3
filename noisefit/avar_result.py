"""The Allan variance result: `AllanVariance`, a curve with its counts, edf and intervals.

An immutable record of ``tau``, ``m``, ``avar`` (units^2, one column per channel), the number
of windows averaged, the noise types and Greenhall & Riley's (2003) equivalent degrees of
freedom, with the chi-square interval of NIST SP 1065 eq. (45) (`AllanVariance.ci`, like
Stable32's Min/Max Sigma) and `AllanVariance.from_curve` for curves computed elsewhere.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
import scipy.stats

from noisefit.avar_edf import check_alpha, edf_array
from noisefit.avar_grid import count_terms, explicit_factors
from noisefit.validation import check_bool, check_dt, check_level, check_units

__all__ = ["AllanVariance"]


@dataclass(frozen=True, eq=False)
class AllanVariance:
    """An Allan variance curve with what is needed to judge it.

    Attributes
    ----------
    tau : (n_tau,) float array, averaging times in s (``m * dt``), increasing.
    m : (n_tau,) int array, averaging factors.
    avar : (n_tau,) or (n_tau, c) float array, Allan variance in ``units**2``.
    n_samples : int, number of rate samples the curve was computed from (the span of the
        record, missing samples included).
    dt : float, sample interval in s.
    edf : array shaped like ``avar``, equivalent degrees of freedom (Greenhall & Riley 2003;
        with gaps, pooled over the gap-free stretches: see :mod:`noisefit.avar`).
    alpha : int array shaped like ``avar``, power-law noise type used for ``edf`` (identified
        by the lag-1 ACF, capped at the long taus by :func:`noisefit.avar_noise_id.edf_alpha`)
        (2 white PM, 1 flicker PM, 0 white FM = N, -1 flicker FM = B, -2 random-walk FM = K).
    overlapping : bool, overlapping (True) or non-overlapping estimator.
    units : str or None, rate units of the data (e.g. ``"deg/s"``); AVAR is in units squared.
    n_terms : int array shaped like ``avar``, number of second differences (averaging windows
        without a missing sample) averaged at each tau and channel (Stable32's "#" column;
        ``n - 2m + 1`` overlapping, ``n // m - 1`` non-overlapping without gaps). Default: the
        gap-free counts.
    missing : int (1-D curve) or (c,) int array, number of missing (NaN) samples per channel.
    runs : None, or the present stretches behind a gapped curve: for a 1-D curve an (r, 2) int
        array of (start, length) of the runs of samples without NaN; for several channels a
        tuple with one such array (None for a gap-free channel) per channel. None: no gaps
        (or unknown). Used by the gapped covariance (:mod:`noisefit.avar_gaps`).
    """

    tau: np.ndarray
    m: np.ndarray
    avar: np.ndarray
    n_samples: int
    dt: float
    edf: np.ndarray
    alpha: np.ndarray
    overlapping: bool = True
    units: str | None = None
    n_terms: np.ndarray | None = None
    missing: int | np.ndarray = 0
    runs: object = None

    def __post_init__(self):
        tau = np.array(self.tau, dtype=np.float64)
        m = np.array(self.m, dtype=np.int64)
        avar = np.array(self.avar, dtype=np.float64)
        edf = np.array(np.broadcast_to(self.edf, avar.shape), dtype=np.float64)
        alpha = np.array(np.broadcast_to(self.alpha, avar.shape), dtype=np.int64)
        if tau.ndim != 1 or m.shape != tau.shape or avar.shape[:1] != tau.shape or avar.ndim > 2:
            raise ValueError(
                f"AllanVariance: tau {tau.shape}, m {m.shape} and avar {avar.shape} must be "
                "(n_tau,), (n_tau,) and (n_tau,) or (n_tau, channels)"
            )
        n_samples = int(self.n_samples)
        overlapping = bool(self.overlapping)
        if self.n_terms is None:
            full = count_terms(n_samples, m, overlapping)
            n_terms = np.array(full if avar.ndim == 1 else np.broadcast_to(full[:, None], avar.shape))
        else:
            n_terms = np.array(np.broadcast_to(self.n_terms, avar.shape), dtype=np.int64)
        missing = np.array(np.broadcast_to(self.missing, avar.shape[1:]), dtype=np.int64)
        for name, arr in (("tau", tau), ("m", m), ("avar", avar), ("edf", edf), ("alpha", alpha),
                          ("n_terms", n_terms.astype(np.int64, copy=False)), ("missing", missing)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if avar.ndim == 1:
            object.__setattr__(self, "missing", int(missing))
        object.__setattr__(self, "n_samples", n_samples)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "overlapping", overlapping)

    # --- views -----------------------------------------------------------------------------

    @property
    def adev(self) -> np.ndarray:
        """Allan deviation ``sqrt(avar)`` in ``units``."""
        return np.sqrt(self.avar)

    @property
    def n_channels(self) -> int:
        """Number of channels: 1 for a 1-D curve, ``c`` for ``avar`` of shape (n_tau, c)."""
        return 1 if self.avar.ndim == 1 else self.avar.shape[1]

    def channel(self, i: int) -> AllanVariance:
        """The 1-D curve of channel ``i`` (a 1-D curve has the single channel 0)."""
        if not isinstance(i, numbers.Integral) or isinstance(i, bool):
            raise TypeError(f"channel: i must be an int, not {type(i).__name__}")
        c = self.n_channels
        if not -c <= i < c:
            raise ValueError(f"channel: i = {i} is out of range for {c} channel(s); use 0..{c - 1}")
        if self.avar.ndim == 1:
            return self
        return AllanVariance(
            tau=self.tau, m=self.m, avar=self.avar[:, i], n_samples=self.n_samples, dt=self.dt,
            edf=self.edf[:, i], alpha=self.alpha[:, i], overlapping=self.overlapping,
            units=self.units, n_terms=self.n_terms[:, i], missing=int(self.missing[i]),
            runs=None if self.runs is None else self.runs[i],
        )

    def select(self, tau_min: float | None = None, tau_max: float | None = None) -> AllanVariance:
        """The curve restricted to ``tau_min <= tau <= tau_max`` (s; None means no bound)."""
        lo = -np.inf if tau_min is None else float(tau_min)
        hi = np.inf if tau_max is None else float(tau_max)
        # a bound given as k * dt should keep that tau despite rounding in the caller's product
        keep = (self.tau >= lo * (1 - 1e-12)) & (self.tau <= hi * (1 + 1e-12))
        if not keep.any():
            raise ValueError(
                f"select: no tau in [{tau_min}, {tau_max}] s; this curve spans "
                f"{self.tau[0]:g} .. {self.tau[-1]:g} s"
            )
        return AllanVariance(
            tau=self.tau[keep], m=self.m[keep], avar=self.avar[keep], n_samples=self.n_samples,
            dt=self.dt, edf=self.edf[keep], alpha=self.alpha[keep], overlapping=self.overlapping,
            units=self.units, n_terms=self.n_terms[keep], missing=self.missing, runs=self.runs,
        )

    # --- uncertainty -----------------------------------------------------------------------

    def avar_ci(self, level: float = 0.683) -> tuple[np.ndarray, np.ndarray]:
        """Two-sided chi-square interval of the AVAR at confidence ``level`` (units^2).

        ``lo = avar edf / chi2.ppf((1 + level)/2, edf)``, ``hi = avar edf / chi2.ppf((1 - level)/2, edf)``
        (NIST SP 1065 eq. (45)); ``level=0.683`` is Stable32's default confidence factor.
        """
        level = check_level(level)
        lo = self.avar * self.edf / scipy.stats.chi2.ppf(0.5 * (1 + level), self.edf)
        hi = self.avar * self.edf / scipy.stats.chi2.ppf(0.5 * (1 - level), self.edf)
        return lo, hi

    def ci(self, level: float = 0.683) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (lo, hi) of the Allan deviation at confidence ``level`` (units), like
        Stable32's Min Sigma / Max Sigma columns: the square roots of `avar_ci`."""
        lo, hi = self.avar_ci(level)
        return np.sqrt(lo), np.sqrt(hi)

    # --- construction from elsewhere -------------------------------------------------------

    @classmethod
    def from_curve(cls, tau, avar, n_samples: int, dt: float, *, alpha=None, edf=None,
                   overlapping: bool = True, units: str | None = None) -> AllanVariance:
        """Build an `AllanVariance` from a curve computed elsewhere (Stable32, MATLAB, ...).

        tau: (n_tau,) in s, positive multiples of ``dt``, increasing; avar: (n_tau,) or
        (n_tau, c) in units^2, positive; n_samples: number of rate samples behind the curve;
        dt: sample interval in s. ``edf`` if given is used as is; otherwise it is Greenhall's edf
        for ``alpha`` (an int or an array like ``avar``; default 0, white rate noise).
        """
        dt = check_dt(dt)
        overlapping = check_bool(overlapping, "overlapping")
        units = check_units(units)
        if not isinstance(n_samples, numbers.Integral) or isinstance(n_samples, bool):
            raise TypeError(f"n_samples must be an int (the number of rate samples), not "
                            f"{type(n_samples).__name__}")
        n_samples = int(n_samples)
        m = explicit_factors(tau, n_samples, dt, overlapping, name="tau")
        avar = _as_float_array(avar, "avar")
        if avar.ndim not in (1, 2) or avar.shape[0] != m.size:
            raise ValueError(f"avar has shape {avar.shape}; it must be ({m.size},) or ({m.size}, "
                             "channels), one row per tau")
        bad = ~np.isfinite(avar) | (avar <= 0)
        if bad.any():
            raise ValueError(f"avar must be positive and finite; {int(bad.sum())} value(s) are not "
                             f"(first at row {int(np.argwhere(bad)[0][0])})")
        if edf is not None:
            edf = _as_float_array(edf, "edf")
            try:
                edf = np.broadcast_to(edf, avar.shape)
            except ValueError:
                raise ValueError(f"edf has shape {edf.shape}; it must broadcast to avar's "
                                 f"{avar.shape}") from None
            if not np.all(np.isfinite(edf) & (edf > 0)):
                raise ValueError("edf must be positive and finite")
            alpha = check_alpha(0 if alpha is None else alpha, avar.shape)
        else:
            alpha = check_alpha(0 if alpha is None else alpha, avar.shape)
            edf = edf_array(alpha, m, n_samples, overlapping)
        return cls(tau=m * dt, m=m, avar=avar, n_samples=n_samples, dt=dt, edf=edf, alpha=alpha,
                   overlapping=overlapping, units=units)


def _as_float_array(values, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers (float or int), not dtype {arr.dtype}; "
                        f"convert it with np.asarray({name}, dtype=float)")
    return arr.astype(np.float64, copy=False)
