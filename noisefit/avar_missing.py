"""Missing samples (NaN) in the Allan variance: usable windows, tau grid, pooled edf, runs.

A NaN marks a missing sample. Only the averaging windows that hold no missing sample are used:
the second difference at ``k`` needs ``y[k .. k + 2m - 1]`` all present (overlapping; the same
at ``k = 0, m, 2m, ...`` non-overlapping), and the AVAR is the mean over those windows. A
named grid stops before the first tau with fewer than two windows in some channel; an
explicit tau with fewer raises.

edf (an approximation, checked by Monte Carlo in tests/test_avar_gaps.py): the surviving
windows fall into clusters of consecutive windows (one per gap-free stretch); each cluster of
``c`` windows is taken as an independent gap-free estimate with Greenhall's edf ``e_c`` for
the record that gives ``c`` windows (edf 1 for a single window), and the clusters pool as a
count-weighted mean ``edf = (sum c)^2 / sum(c^2 / e_c)``, capped at the gap-free edf of the
whole span (see `noisefit.avar`'s module docstring). The gapped covariance of the likelihood
is elsewhere (:mod:`noisefit.avar_gaps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from noisefit.avar_edf import edf_lookup
from noisefit.avar_grid import max_factor
from noisefit.avar_kernels import balanced_bins, gapped_binned

__all__ = ["Gaps", "gapped_grid", "gapped_edf", "gapped_sums", "runs_of"]


@dataclass(frozen=True)
class Gaps:
    """The present stretches of one channel: start index and length of each run of samples
    without NaN."""

    starts: np.ndarray
    lengths: np.ndarray

    @classmethod
    def of(cls, y2, j) -> Gaps:
        ok = ~np.isnan(y2[:, j])
        edges = np.diff(np.concatenate(([0], ok.view(np.int8), [0])))
        starts = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1)
        return cls(starts=starts.astype(np.int64), lengths=(ends - starts).astype(np.int64))

    def clusters(self, m: int, overlapping: bool) -> np.ndarray:
        """Sizes of the clusters of consecutive windows without a missing sample at factor m
        (one per present stretch that holds a window)."""
        if overlapping:
            c = self.lengths - 2 * m + 1
        else:
            ends = self.starts + self.lengths
            c = ends // m - 2 - (self.starts + m - 1) // m + 1
        return c[c > 0]

    def counts(self, m: np.ndarray, overlapping: bool) -> np.ndarray:
        return np.array([int(self.clusters(int(k), overlapping).sum()) for k in m], dtype=np.int64)


def gapped_grid(m, gaps, n, dt, overlapping, *, explicit, one_d):
    """The factors m that every gapped channel supports (>= 2 windows): a named grid stops
    before the first one that fails; an explicit tau that fails raises."""
    ok = np.ones(m.size, dtype=bool)
    first_bad = {}
    for j, g in gaps.items():
        cnt = g.counts(m, overlapping)
        bad = cnt < 2
        if bad.any():
            first_bad[j] = (int(np.argmax(bad)), cnt)
        ok &= ~bad
    if ok.all():
        return m
    i = min(i for i, _ in first_bad.values())
    j = next(j for j, (k, _) in first_bad.items() if k == i)
    cnt = first_bad[j][1]
    who = "y" if one_d else f"channel {j}"
    top = min(_longest_factor(g, max_factor(n, overlapping), overlapping) for g in gaps.values())
    longest = (f"the longest tau with two is {float(top * dt)!r} s (m = {top})" if top
               else "no tau has two: the record has too many gaps")
    msg = (f"tau = {float(m[i] * dt)!r} s (m = {m[i]}) has {cnt[i]} averaging window(s) without "
           f"a missing sample in {who} (at least 2 are needed; {longest})")
    if explicit or not ok[0]:
        raise ValueError(("taus: " if explicit else "") + msg)
    return m[: int(np.argmin(ok))]


def _longest_factor(g: Gaps, m_max: int, overlapping: bool) -> int:
    """Largest m with at least two windows (bisection: the count falls with m; exactly so for
    the overlapping estimator), 0 if none."""
    def enough(k):
        return g.clusters(k, overlapping).sum() >= 2
    if m_max < 1 or not enough(1):
        return 0
    lo, hi = 1, m_max + 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if enough(mid) else (lo, mid)
    return lo


def gapped_sums(x, cnt, m, overlapping):
    """Sums of squared second differences over the windows without a missing sample at every
    m, and their number (`noisefit.avar_kernels.gapped_binned`); x the centered cumulative sum
    and cnt the present-sample counts of the channel."""
    n = x.shape[0] - 1
    work = (n - 2 * m + 1) if overlapping else n // m
    bins, nb = balanced_bins(work.astype(np.float64))
    return gapped_binned(x, cnt, m, overlapping, bins, nb)


def gapped_edf(alpha: np.ndarray, m: np.ndarray, n: int, overlapping: bool, g: Gaps) -> np.ndarray:
    """Pooled edf over the clusters of consecutive windows (module docstring), capped at the
    gap-free edf of the span."""
    clusters = [g.clusters(int(k), overlapping) for k in m]
    rows = []
    for a, k, cl in zip(alpha, m, clusters):
        big = cl[cl >= 2]
        n_eff = big + 2 * k - 1 if overlapping else (big + 1) * k
        rows.append(np.stack([np.full(big.size, a), np.full(big.size, k), n_eff], axis=1))
        rows.append(np.array([[a, k, n]]))
    table = edf_lookup(np.concatenate(rows), overlapping)
    out = np.empty(m.size)
    for i, (a, k, cl) in enumerate(zip(alpha, m, clusters)):
        a, k = int(a), int(k)
        e = np.ones(cl.size)
        for t, c in enumerate(cl):
            if c >= 2:
                e[t] = table[(a, k, int(c + 2 * k - 1 if overlapping else (c + 1) * k))]
        c = cl.astype(np.float64)
        pooled = c.sum() ** 2 / np.sum(c * c / e)
        out[i] = min(pooled, table[(a, k, n)])
    return out


def runs_of(gaps: dict, c: int, one_d: bool):
    """AllanVariance.runs from the per-channel Gaps (None when nothing is missing)."""
    if not gaps:
        return None
    runs = tuple(np.stack([gaps[j].starts, gaps[j].lengths], axis=1) if j in gaps else None
                 for j in range(c))
    return runs[0] if one_d else runs
