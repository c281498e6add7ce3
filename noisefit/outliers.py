"""Outliers (spikes) in rate samples: a robust detector and a masking helper.

Real recordings carry spikes that eq. (14) and its extra terms do not model (the MTi-G gyro:
1,954 samples beyond 10 robust sigma). A few hundred of them move the ADEV at every tau
(clipping them lowers the MTi-G ADEV by about 19%), so they must be found and reported, and
masked only on request: :func:`detect_outliers` never changes the data, :func:`mask_outliers`
returns a copy with NaN at the flagged samples (NaN marks a gap for ``allan_variance`` and the
Kalman path).

The sample test (a median-absolute-deviation test on the first differences)
----------------------------------------------------------------------------

With ``d[k] = y[k+1] - y[k]``, the robust sigma is

    sigma = 1.4826 * median(|d - median(d)|) / sqrt(2)                [u]

the robust ADEV at tau = dt (``AVAR(dt) = E d^2 / 2``; for white noise the sample sd). First
differences remove every slow term (bias, ramp, random walk, flicker, Gauss-Markov with
Tc >> dt), and the median ignores the spikes themselves (each spike spoils two differences).
Sample ``k`` is a spike when it stands out from *both* neighbours in the same direction:

    a = y[k] - y[k-1],  b = y[k] - y[k+1],  a b > 0,  z = sign(a) min(|a|, |b|) / sigma,
    flagged when |z| > threshold

A step of the rate moves one difference only, so it is not a spike, and the neighbours of
a spike are not flagged with it. The test is repeated (up to ``max_passes``) on a working
copy where the flagged samples are replaced by the linear interpolation of their
neighbours, which finds a smaller spike next to a larger one; within a pass only samples
whose score is at least their neighbours' are flagged (a clean sample between two spikes
scores high too, but less than the larger spike, and is clean once that is replaced).

Runs of ``r = 2 .. max_run`` adjacent spikes (two similar spikes side by side have a small
difference between them) are tested the same way once the single-spike test flags nothing
new (so clean samples between two spikes are not a "run"): the run ``k .. k+r-1`` is flagged
when ``min(y[run]) - max(y[k-1], y[k+r])`` (or the mirror image for a downward run) exceeds
``threshold * sigma``. For white noise the runs add under 1e-10 false alarms per sample at
t = 6 (each of four differences must pass; at t = 3.5 they add about 4% to the count).
Samples with one neighbour (the first and the last, and those next to a NaN) are tested on
their one side, ``z = (y[k] - y[k+-1]) / sigma``, last (so the neighbour of a spike is not
flagged through it).

False alarms on clean data: for white Gaussian noise ``a/sigma`` and ``b/sigma`` are
N(0, 2) with correlation 1/2, so an interior sample is flagged with probability

    p = 2 P(Z1 > t/sqrt(2), Z2 > t/sqrt(2)),  (Z1, Z2) standard bivariate normal, rho = 1/2

(``t`` the threshold; p = 2.3e-7 at t = 6, 1.2e-11 at t = 8), and an edge sample with
``2 Phi(-t/sqrt(2))``. Other stationary-increment Gaussian noise has the same marginals
(``Var a = 2 sigma^2`` by the definition of sigma) and another correlation
``rho = -Corr(d[k-1], d[k])``: 2/3 for quantization noise (Q), below 1/2 where random walk or
flicker matter at tau = dt, and p grows with rho (at t = 6: 2.3e-7 for 1/2, 1.0e-6 for 2/3).
:attr:`Outliers.expected_false` is the count for the record with rho measured on the data
(the lag-1 correlation of the differences, winsorised at 5 robust sigma so the spikes do not
set it). Spikes of ``s`` sigma (the units of
``simulate(..., outliers=)``) are missed with probability about ``2 Phi((t - s)/sqrt(2))``
(0.5% for s = 10 at t = 6).

The block test (bursts)
-----------------------

Runs of moderate spikes (two equal neighbours, a burst of a few samples of 3-5 sigma) escape
the sample test. The same spike test is applied to the means of consecutive blocks of
``block`` samples (after the sample test's replacements), with the robust sigma of the block
means' differences: a flagged block mean stands out from both neighbouring blocks. Flagged
blocks are reported (``block_starts``) and masked only with ``mask_outliers(...,
blocks=True)``. A slow term (a sinusoid, a Gauss-Markov hump) changes block means smoothly and
is absorbed by the robust sigma; a sinusoid of period near two blocks gives at most
|z| of about 1.4.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np
import scipy.integrate
import scipy.special

from noisefit.validation import check_dt, check_int, check_series

__all__ = ["MAD_TO_SIGMA", "Outliers", "detect_outliers", "false_alarm_probability",
           "mask_outliers"]

MAD_TO_SIGMA = 1.482602218505602
"""1 / Phi^-1(3/4): the median absolute deviation of a Gaussian times this is its sd."""


@dataclasses.dataclass(frozen=True)
class Outliers:
    """What :func:`detect_outliers` found (the data are not changed).

    Attributes
    ----------
    indices : int64 array
        Flagged samples, increasing.
    times : float array, s
        Their times ``indices * dt`` (start of each sample's interval, from the first sample).
    scores : float array
        Their signed scores ``z`` in robust sigmas (positive: the spike points up), from the
        pass that flagged them.
    threshold : float
        The threshold on ``|z|``, in robust sigmas.
    sigma : float, u
        The robust sigma of the samples (robust ADEV at tau = dt, see the module docstring).
    n_samples, dt : int, float
        The record.
    passes : int
        Passes of the sample test that flagged something new.
    rho : float
        ``-Corr(d[k-1], d[k])`` of the first differences (winsorised): 1/2 for white noise.
    expected_false : float
        Expected number of clean samples over the threshold for Gaussian noise of this length
        and this rho (the module docstring's formula).
    block : int or None
        Block length of the block test (None: not run).
    block_starts : int64 array
        First sample of each flagged block (each spans ``block`` samples).
    block_scores : float array
        Their signed scores in robust sigmas of the block means.
    block_sigma : float, u
        Robust sigma of the block means.
    expected_false_blocks : float
        Expected number of clean blocks over the threshold (white noise).
    """

    indices: np.ndarray
    times: np.ndarray
    scores: np.ndarray
    threshold: float
    sigma: float
    n_samples: int
    dt: float
    passes: int
    rho: float
    expected_false: float
    block: int | None
    block_starts: np.ndarray
    block_scores: np.ndarray
    block_sigma: float
    expected_false_blocks: float

    @property
    def count(self) -> int:
        """Number of flagged samples."""
        return int(self.indices.size)

    @property
    def block_count(self) -> int:
        """Number of flagged blocks."""
        return int(self.block_starts.size)

    @property
    def fraction(self) -> float:
        """Flagged samples / samples."""
        return self.count / self.n_samples

    def beyond(self, level: float) -> int:
        """Number of flagged samples with ``|score| > level`` robust sigmas (level >= threshold
        gives the count beyond it; the issue's "samples beyond 10 robust sigma")."""
        return int(np.sum(np.abs(self.scores) > float(level)))

    def summary(self) -> str:
        """One line for a printed report."""
        s = (f"{self.count} outlier sample(s) beyond {self.threshold:g} robust sigma "
             f"(sigma = {self.sigma:.4g}; {self.fraction:.2%} of {self.n_samples}; "
             f"{self.expected_false:.2g} expected by chance)")
        if self.count:
            s += f", first at t = {self.times[0]:.6g} s, largest |z| = {np.max(np.abs(self.scores)):.3g}"
        if self.block is not None:
            s += (f"; {self.block_count} burst block(s) of {self.block} samples "
                  f"({self.expected_false_blocks:.2g} expected by chance)")
        return s

    def as_dict(self) -> dict:
        """JSON-ready: counts, threshold, sigma and the index / time / score lists."""
        return {
            "count": self.count, "threshold": self.threshold, "sigma": self.sigma,
            "n_samples": self.n_samples, "dt": self.dt, "passes": self.passes,
            "rho": self.rho, "expected_false": self.expected_false,
            "indices": self.indices.tolist(), "times": self.times.tolist(),
            "scores": self.scores.tolist(),
            "block": self.block, "block_count": self.block_count,
            "block_starts": self.block_starts.tolist(), "block_scores": self.block_scores.tolist(),
            "block_sigma": self.block_sigma, "expected_false_blocks": self.expected_false_blocks,
        }


def detect_outliers(y, dt: float, *, threshold: float = 6.0, block: int | None = 32,
                    max_run: int = 3, max_passes: int = 10) -> Outliers:
    """Find spikes in one channel of rate samples (the module docstring gives the tests).

    Parameters
    ----------
    y : array (n,), u
        Rate samples; NaN marks missing samples (not tested on their side). n >= 3.
    dt : float, s
        Sample interval.
    threshold : float
        Flag ``|z|`` above this many robust sigmas (> 0; default 6: about 1.3e-7 false alarms
        per white-noise sample, spikes of 10 sigma found with probability 0.995).
    block : int or None
        Block length (>= 2) of the burst test on block means; None skips it.
    max_run : int
        Longest run of adjacent spikes tested as one (>= 1).
    max_passes : int
        Repetitions of the sample test (>= 1).

    Returns
    -------
    Outliers
    """
    arr, dt, t, max_run, passes_max, block = _check_args(y, dt, threshold, block, max_run,
                                                         max_passes)
    n = arr.size
    sigma = _robust_sigma(np.diff(arr), "y")
    rho = _adjacent_rho(np.diff(arr), sigma)
    flagged, scores, passes, work = _sample_test(arr, sigma, t, max_run, passes_max)
    idx = np.flatnonzero(flagged)
    block, b_starts, b_scores, b_sigma, b_expected = _block_test(work, block, t)
    return Outliers(indices=idx.astype(np.int64), times=idx * dt, scores=scores[idx],
                    threshold=t, sigma=float(sigma), n_samples=n, dt=dt, passes=passes,
                    rho=rho, expected_false=_expected_false(n, t, rho), block=block,
                    block_starts=b_starts,
                    block_scores=b_scores, block_sigma=float(b_sigma),
                    expected_false_blocks=b_expected)


def _check_args(y, dt, threshold, block, max_run, max_passes):
    """detect_outliers' arguments checked in order: (samples, dt in s, threshold in robust
    sigmas, max_run, max_passes, block or None); ValueError for fewer than 3 samples or
    only NaN."""
    arr = check_series(y, "y", allow_nan=True)
    dt = check_dt(dt)
    t = _check_threshold(threshold)
    passes_max = check_int(max_passes, "max_passes", minimum=1)
    max_run = check_int(max_run, "max_run", minimum=1)
    if block is not None:
        block = check_int(block, "block", minimum=2, fix="or None to skip the burst test")
    n = arr.size
    if n < 3:
        raise ValueError(f"y has {n} samples; the spike test needs at least 3")
    if np.all(np.isnan(arr)):
        raise ValueError("y holds only NaN samples: nothing to test")
    return arr, dt, t, max_run, passes_max, block


def _sample_test(arr, sigma, t, max_run, passes_max):
    """The sample test (module docstring): (flagged mask, signed scores in robust sigmas,
    passes that flagged something new, the working copy with the flagged samples replaced by
    the linear interpolation of their neighbours)."""
    n = arr.size
    work = arr.copy()
    flagged = np.zeros(n, dtype=bool)
    scores = np.zeros(n)
    passes = 0
    for _ in range(passes_max):
        # single spikes first, then runs, then one-sided samples, each on the copy where
        # everything flagged so far is replaced
        for stage in ("single", "runs", "one-sided"):
            if stage == "runs" and max_run < 2:
                continue
            two, one = _spike_scores(work, (1, 1) if stage == "single" else (2, max_run))
            z = (one if stage == "one-sided" else two) / sigma
            new = (np.abs(z) > t) & ~flagged
            if stage == "single":
                new &= _local_max(np.abs(z))
            if new.any():
                break
        if not new.any():
            break
        passes += 1
        scores[new] = z[new]
        flagged |= new
        work = _interpolate(arr, flagged)
    return flagged, scores, passes, work


def _block_test(work, block, t):
    """The block test (module docstring) on the means of consecutive `block` samples of
    `work`: (block, or None where it did not run (fewer than 3 blocks), first sample of each
    flagged block, their signed scores, the robust sigma of the block means (u), the expected
    number of clean blocks over the threshold)."""
    b_starts = np.zeros(0, dtype=np.int64)
    b_scores = np.zeros(0)
    b_sigma = math.nan
    b_expected = 0.0
    n = work.size
    if block is None or n // block < 3:
        return None, b_starts, b_scores, b_sigma, b_expected
    nb = n // block
    blocks = work[: nb * block].reshape(nb, block)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(blocks).sum(axis=1)
        means = np.where(ok > 0, np.nansum(blocks, axis=1) / np.maximum(ok, 1), np.nan)
    d = np.diff(means)
    if np.sum(np.isfinite(d)) >= 2:
        b_sigma = _robust_sigma(d, "the block means", allow_zero=True)
    if b_sigma > 0:
        two, one = _spike_scores(means, (1, 1))
        zb = np.where(two != 0, two, one) / b_sigma
        hit = np.flatnonzero(np.abs(zb) > t)
        b_starts = (hit * block).astype(np.int64)
        b_scores = zb[hit]
    b_expected = _expected_false(nb, t, 0.5)
    return block, b_starts, b_scores, b_sigma, b_expected


def mask_outliers(y, outliers: Outliers, *, blocks: bool = False) -> np.ndarray:
    """A float64 copy of `y` with NaN at the flagged samples (and, with ``blocks=True``, at
    every sample of the flagged blocks); `y` itself is not changed. NaN marks a missing
    sample for ``allan_variance`` (gap-tolerant) and the Kalman path. The AVAR skips every
    window that holds one, so spikes scattered every few hundred samples end its curve early
    (the MTi-G gyro: 699 masked samples of 500,000, the curve stops at 20.5 s instead of 1311
    s; ``noisefit analyze --outliers mask`` says so), while the Kalman path keeps every tau."""
    if not isinstance(outliers, Outliers):
        raise TypeError(f"outliers must be the result of detect_outliers, not "
                        f"{type(outliers).__name__}")
    arr = np.array(check_series(y, "y", allow_nan=True), dtype=np.float64, copy=True)
    if arr.size != outliers.n_samples:
        raise ValueError(f"y has {arr.size} samples but the outliers were found on "
                         f"{outliers.n_samples}: pass the same series")
    if not isinstance(blocks, (bool, np.bool_)):
        raise TypeError(f"blocks must be True or False, not {blocks!r}")
    arr[outliers.indices] = np.nan
    if blocks and outliers.block is not None:
        for s in outliers.block_starts:
            arr[s:s + outliers.block] = np.nan
    return arr


def false_alarm_probability(threshold: float, rho: float = 0.5) -> float:
    """Probability that an interior sample of clean Gaussian noise is flagged at `threshold`
    robust sigmas: ``2 P(Z1 > h, Z2 > h)``, ``h = threshold / sqrt(2)``, (Z1, Z2) standard
    bivariate normal with correlation `rho` (1/2 for white noise; the module docstring), as a
    one-dimensional integral (quad, ~1e-12 relative)."""
    t = _check_threshold(threshold)
    h = t / math.sqrt(2.0)
    if isinstance(rho, (bool, np.bool_)) or not isinstance(rho, numbers.Real) or not -1 < rho < 1:
        raise ValueError(f"rho = {rho!r} must be a correlation in (-1, 1)")
    rho = float(rho)
    s = math.sqrt(1.0 - rho * rho)
    f = lambda z: math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi) * float(
        scipy.special.ndtr(-(h - rho * z) / s))
    val, _ = scipy.integrate.quad(f, h, h + 40.0, epsabs=0.0, epsrel=1e-12, limit=200)
    return 2.0 * val


# ----------------------------------------------------------------------------- internals


def _expected_false(n: int, t: float, rho: float) -> float:
    edge = 2.0 * float(scipy.special.ndtr(-t / math.sqrt(2.0)))
    return max(n - 2, 0) * false_alarm_probability(t, rho) + 2 * edge


def _adjacent_rho(d: np.ndarray, sigma: float) -> float:
    """-Corr(d[k-1], d[k]) of the differences winsorised at 5 robust sigma (of d), clipped to
    [-0.99, 0.99]; 0.5 when it cannot be measured."""
    s_d = math.sqrt(2.0) * sigma
    dc = np.clip(d - np.nanmedian(d), -5 * s_d, 5 * s_d)
    pair = dc[:-1] * dc[1:]
    ok = np.isfinite(pair)
    den = float(np.nansum(dc * dc)) * ok.sum() / max(np.isfinite(dc).sum(), 1)
    if ok.sum() < 10 or den <= 0:
        return 0.5
    return float(np.clip(-np.sum(pair[ok]) / den, -0.99, 0.99))


def _local_max(a: np.ndarray) -> np.ndarray:
    """a[k] >= both neighbours (a clean sample between two spikes scores like a spike, but
    lower than the larger of them: it waits for the next pass, after they are replaced)."""
    pad = np.concatenate([[-np.inf], a, [-np.inf]])
    return (a >= pad[:-2]) & (a >= pad[2:])


def _spike_scores(x: np.ndarray, runs: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Unscaled signed scores per sample (two-sided, one-sided). Two-sided: over the runs
    k..k+r-1 (r from runs[0] to runs[1]) that hold the sample, the largest in size of
    ``min(x[run]) - max(x[k-1], x[k+r])`` (up) or ``-(min(x[k-1], x[k+r]) - max(x[run]))``
    (down) where positive (r = 1: sign(a) min(|a|, |b|) for same-sign differences a, b to the
    neighbours); 0 where nothing is positive or a NaN is involved. One-sided: the one present
    difference for samples with one neighbour (the edges, next to a NaN), else 0."""
    n = x.size
    two = np.zeros(n)
    with np.errstate(invalid="ignore"):
        for r in range(runs[0], min(runs[1], n - 2) + 1):
            win = np.lib.stride_tricks.sliding_window_view(x, r)   # win[j] = x[j .. j+r-1]
            lo, hi = win.min(axis=1)[1:n - r], win.max(axis=1)[1:n - r]   # runs k = 1..n-r-1
            left, right = x[:n - r - 1], x[r + 1:]
            up = lo - np.maximum(left, right)
            down = np.minimum(left, right) - hi
            score = np.where(up > 0, up, np.where(down > 0, -down, 0.0))
            score = np.where(np.isfinite(score), score, 0.0)
            for j in range(r):                                   # spread over the run
                seg = two[1 + j:n - r + j]
                np.copyto(seg, score, where=np.abs(score) > np.abs(seg))
    nan = np.full(1, np.nan)
    left = x - np.concatenate([nan, x[:-1]])      # x[k] - x[k-1]
    right = x - np.concatenate([x[1:], nan])      # x[k] - x[k+1]
    fl, fr = np.isfinite(left), np.isfinite(right)
    one = np.where(fl & ~fr, left, np.where(fr & ~fl, right, 0.0))
    one = np.where(np.isfinite(x), one, 0.0)
    return two, one


def _robust_sigma(d: np.ndarray, what: str, *, allow_zero: bool = False) -> float:
    d = d[np.isfinite(d)]
    if d.size == 0:
        raise ValueError(f"{what}: no two consecutive samples are present; nothing to test")
    med = np.median(d)
    mad = np.median(np.abs(d - med))
    sigma = MAD_TO_SIGMA * mad / math.sqrt(2.0)
    if sigma == 0.0:
        # more than half the differences are equal (a quantized, nearly constant output):
        # the mean absolute deviation (x sqrt(pi/2) for a Gaussian) still measures the spread
        sigma = math.sqrt(math.pi / 2.0) * float(np.mean(np.abs(d - med))) / math.sqrt(2.0)
    if sigma == 0.0 and not allow_zero:
        raise ValueError(f"{what} is constant: there is no noise scale to test spikes against")
    return float(sigma)


def _interpolate(arr: np.ndarray, flagged: np.ndarray) -> np.ndarray:
    """arr with the flagged samples replaced by the linear interpolation of the nearest good
    (unflagged, non-NaN) samples; NaN stays NaN."""
    good = ~flagged & np.isfinite(arr)
    out = arr.copy()
    if good.sum() >= 1:
        k = np.flatnonzero(flagged)
        out[k] = np.interp(k, np.flatnonzero(good), arr[good])
    return out


def _check_threshold(threshold) -> float:
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(threshold, numbers.Real):
        raise TypeError(f"threshold must be a number of robust sigmas (e.g. 6), not "
                        f"{type(threshold).__name__} ({threshold!r})")
    t = float(threshold)
    if not math.isfinite(t) or t <= 0:
        raise ValueError(f"threshold = {threshold!r} must be a positive number of robust sigmas "
                         "(e.g. 6)")
    return t
