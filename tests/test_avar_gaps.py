"""Allan variance of records with missing (NaN) samples, against independent oracles.

Oracles: a plain NaN-window computation written here with numpy (every window of 2m samples,
kept where none is missing: obviously the definition), allantools' ``gradev`` (gap-resistant
ADEV of phase data, which keeps a second difference where its three phase points are present:
the same windows as ours when every run of missing phase points is at least m long, and always
at m = 1), and Monte Carlo for the edf of the gapped estimate.
"""

from __future__ import annotations

import allantools
import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from noisefit.avar import AllanVariance, allan_variance, greenhall_edf, noise_alpha

EXACT = 1e-10  # two float64 implementations of the same sums (see tests/test_avar.py)


def naive_avar(y: np.ndarray, m: int, overlapping: bool) -> tuple[float, int]:
    """AVAR at factor m from the windows of 2m samples without a NaN, and their number."""
    w = sliding_window_view(y, 2 * m)[:: 1 if overlapping else m]
    keep = ~np.isnan(w).any(axis=1)
    d = w[keep, m:].mean(axis=1) - w[keep, :m].mean(axis=1)
    return float(np.mean(d**2) / 2) if keep.any() else np.nan, int(keep.sum())


def with_gaps(y: np.ndarray, spans) -> np.ndarray:
    out = np.array(y, dtype=float)
    for a, b in spans:
        out[a:b] = np.nan
    return out


def series(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal(n) + 0.05 * np.cumsum(rng.standard_normal(n)) + 3.0


PATTERNS = {
    "one long gap": [(1100, 1700)],
    "many short": [(k, k + 1 + k % 4) for k in range(37, 2950, 173)],
    "edges": [(0, 5), (2990, 3000)],
    "single": [(1500, 1501)],
}


@pytest.mark.parametrize("overlapping", [True, False])
@pytest.mark.parametrize("pattern", sorted(PATTERNS))
def test_matches_naive_nan_windows(pattern, overlapping):
    y = with_gaps(series(), PATTERNS[pattern])
    av = allan_variance(y, 0.5, taus="octave", overlapping=overlapping, alpha=0)
    assert av.missing == int(np.isnan(y).sum())
    for m, a, nt in zip(av.m, av.avar, av.n_terms):
        ref, count = naive_avar(y, int(m), overlapping)
        assert nt == count, (m, nt, count)
        np.testing.assert_allclose(a, ref, rtol=EXACT, err_msg=f"m = {m}")
    assert np.all(av.n_terms >= 2)


def test_multichannel_gaps_each_channel_its_own():
    base = series(2000)
    cols = [with_gaps(base, []), with_gaps(base[::-1], [(100, 400)]),
            with_gaps(2 * base, [(k, k + 2) for k in range(50, 1950, 97)])]
    y = np.column_stack(cols)
    av = allan_variance(y, 1.0, alpha=0, taus=[1.0, 3.0, 10.0, 50.0])
    np.testing.assert_array_equal(av.missing, [0, 300, 2 * 20])
    for j, col in enumerate(cols):
        ch = av.channel(j)
        assert ch.missing == int(np.isnan(col).sum())
        for m, a, nt in zip(ch.m, ch.avar, ch.n_terms):
            ref, count = naive_avar(col, int(m), True)
            assert nt == count
            np.testing.assert_allclose(a, ref, rtol=EXACT)
    one = allan_variance(cols[1], 1.0, alpha=0, taus=[1.0, 3.0, 10.0, 50.0])
    np.testing.assert_allclose(av.channel(1).avar, one.avar, rtol=EXACT)
    np.testing.assert_allclose(av.channel(1).edf, one.edf, rtol=1e-12)


def test_gap_free_path_unchanged():
    """A NaN after the last sample drops no window of the taus that the record without it has:
    the gapped computation equals the gap-free one there."""
    y = series(2001)
    free = allan_variance(y, 1.0, taus="all", alpha=0)
    gapped = allan_variance(np.append(y, np.nan), 1.0, taus=free.tau, alpha=0)
    np.testing.assert_allclose(gapped.avar, free.avar, rtol=EXACT)
    np.testing.assert_array_equal(gapped.n_terms, free.n_terms)
    assert free.missing == 0 and gapped.missing == 1


@pytest.mark.parametrize("gap_len", [64, 100])
def test_matches_allantools_gradev_phase(gap_len):
    """Phase data with runs of missing phase points at least m long: our rate windows are
    gradev's windows, and the values agree."""
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.standard_normal(6001)) * 1e-9 + np.cumsum(np.cumsum(rng.standard_normal(6001))) * 1e-12
    xg = x.copy()
    for a in (700, 2500, 4100):
        xg[a:a + gap_len] = np.nan
    y = np.diff(xg)  # rate = phase difference / tau0 (tau0 = 1 s): NaN next to a missing point
    m = np.array([1, 2, 4, 8, 16, 32, 64])
    av = allan_variance(y, 1.0, taus=m.astype(float), alpha=0)
    t, dev, _, ns = allantools.gradev(xg, rate=1.0, data_type="phase", taus=m.astype(float))
    np.testing.assert_allclose(t, m)
    np.testing.assert_array_equal(av.n_terms, ns)
    np.testing.assert_allclose(av.adev, dev, rtol=EXACT)


def test_matches_gradev_at_m1_any_gaps():
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.standard_normal(3001))
    xg = x.copy()
    xg[rng.choice(3001, 60, replace=False)] = np.nan
    av = allan_variance(np.diff(xg), 1.0, taus=[1.0], alpha=0)
    _, dev, _, ns = allantools.gradev(xg, rate=1.0, data_type="phase", taus=[1.0])
    assert av.n_terms[0] == ns[0]
    np.testing.assert_allclose(av.adev, dev, rtol=EXACT)


def test_grid_stops_and_explicit_taus_raise():
    y = with_gaps(series(1000), [(300, 301), (600, 601)])  # runs of 300, 299, 399 samples
    av = allan_variance(y, 1.0)
    # the octave grid of 1000 samples reaches m = 256; m = 256 needs 512 present samples in a row
    assert av.m[-1] == 128 and np.all(av.n_terms >= 2)
    with pytest.raises(ValueError, match=r"taus: tau = 256\.0 s \(m = 256\) has 0 averaging "
                                         r"window\(s\) without a missing sample in y"):
        allan_variance(y, 1.0, taus=[1.0, 256.0])
    with pytest.raises(ValueError, match=r"longest tau with two is 199\.0 s"):
        allan_variance(y, 1.0, taus=[1.0, 200.0])
    two = np.column_stack([series(1000), y])
    with pytest.raises(ValueError, match="in channel 1"):
        allan_variance(two, 1.0, taus=[256.0])
    assert allan_variance(two, 1.0).m[-1] == 128  # the grid is common: the gapped channel sets it
    sparse = series(100)
    sparse[1::2] = np.nan  # no two samples in a row
    with pytest.raises(ValueError, match="too many gaps"):
        allan_variance(sparse, 1.0)
    with pytest.raises(ValueError, match="all NaN"):
        allan_variance(np.full(100, np.nan), 1.0)
    with pytest.raises(ValueError, match=r"channel\(s\) \[1\] are all NaN"):
        allan_variance(np.column_stack([series(100), np.full(100, np.nan)]), 1.0)


def test_result_fields_follow_views():
    y = with_gaps(series(2000), [(500, 520)])
    two = np.column_stack([series(2000), y])
    av = allan_variance(two, 1.0)
    assert av.n_terms.shape == av.avar.shape
    assert av.missing.tolist() == [0, 20]
    ch = av.channel(1)
    assert ch.missing == 20 and ch.n_terms.shape == ch.avar.shape
    sel = ch.select(2.0, 64.0)
    np.testing.assert_array_equal(sel.n_terms, ch.n_terms[(ch.tau >= 2) & (ch.tau <= 64)])
    assert sel.missing == 20
    # the interval follows the smaller edf of the gapped channel
    assert np.all(av.edf[:, 1] <= av.edf[:, 0] * (1 + 1e-12))
    # gap-free default n_terms, and from_curve
    free = AllanVariance.from_curve([1.0, 2.0], [1.0, 0.5], 100, 1.0)
    np.testing.assert_array_equal(free.n_terms, [99, 97])
    assert free.missing == 0


def test_noise_id_with_gaps():
    """5% missing in short bursts: the identified alpha is the gap-free one at every tau the
    lag-1 method can decide (|continuous alpha - rounding boundary| is not checked here: the
    noises are chosen far from boundaries)."""
    rng = np.random.default_rng(11)
    n = 20000
    cases = {0: rng.standard_normal(n), -2: np.cumsum(rng.standard_normal(n)),
             2: np.diff(rng.standard_normal(n + 1))}
    spans = [(k, k + 1 + k % 9) for k in rng.choice(n - 10, 200, replace=False)]
    m = np.array([1, 2, 4, 8, 16, 32, 64])
    for truth, y in cases.items():
        yg = with_gaps(y, spans)
        assert 0.02 < np.isnan(yg).mean() < 0.06
        ours = noise_alpha(yg, m)
        np.testing.assert_array_equal(ours, noise_alpha(y, m), err_msg=str(truth))
        np.testing.assert_array_equal(ours, truth)
        assert np.array_equal(allan_variance(yg, 1.0, taus=m.astype(float)).alpha, ours)


# --------------------------------------------------------------------------------------------
# edf with gaps: Monte Carlo
# --------------------------------------------------------------------------------------------

MC_N = 1024
MC_R = 1000
MC_GAPS = {  # gaps and the taus (m) they leave
    "one long gap": ([(300, 620)], [1, 4, 16, 64, 128]),  # 31% missing: stretches of 300, 404
    "many short": ([(k, k + 1 + (k // 7) % 6) for k in range(13, 1000, 41)],  # 8% missing,
                   [1, 2, 4, 8, 16]),                                     # stretches <= 40
}


def _mc(kind: str, pattern: str | None, seed: int, m=None):
    """MC_R channels of MC_N samples with the gaps of `pattern` (None: none)."""
    gaps, m0 = MC_GAPS[pattern] if pattern else ([], None)
    m = m0 if m is None else m
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((MC_N, MC_R))
    y = e if kind == "white" else np.cumsum(e, axis=0)
    alpha = 0 if kind == "white" else -2
    for a, b in gaps:
        y[a:b] = np.nan
    av = allan_variance(y, 1.0, taus=np.array(m, dtype=float), alpha=alpha)
    z = av.avar / av.avar.mean(axis=1, keepdims=True)  # the estimator is unbiased: MC mean = truth
    rv = z.var(axis=1, ddof=1)  # relative variance of the AVAR estimate, 2 / edf in theory
    dev = z - z.mean(axis=1, keepdims=True)
    se = np.sqrt((np.mean(dev**4, axis=1) - rv**2) / MC_R)  # standard error of rv
    return av, rv, se, alpha


@pytest.mark.parametrize("kind", ["white", "random walk"])
@pytest.mark.parametrize("pattern", sorted(MC_GAPS))
def test_gapped_edf_monte_carlo(kind, pattern):
    """The relative variance of the gapped AVAR is 2 / edf within 4 Monte Carlo standard
    errors at every tau (fixed seeds), relative to Greenhall's own accuracy for these discrete
    processes: at m = 1-2 his continuous-time model is off by up to 20% even without gaps
    (white: MC edf 668 against 801 at m = 1, n = 1024; random walk: 926 against 781), so the
    gapped MC is compared with ``q 2 / edf_gap``, q = rv edf / 2 of a gap-free MC. The gap-free
    edf of the span, which ignores the gaps, is rejected by the same test for the long gap (the
    test can fail)."""
    seed = {"white": 1, "random walk": 2}[kind] * 10 + sorted(MC_GAPS).index(pattern)
    av, rv, se, alpha = _mc(kind, pattern, seed=seed)
    free, rv0, se0, _ = _mc(kind, None, seed=seed + 100, m=av.m)
    edf, edf0 = av.edf[:, 0], free.edf[:, 0]
    assert np.all(av.edf == edf[:, None])  # same gaps in every channel: one edf
    q = rv0 * edf0 / 2  # Greenhall's model error without gaps (1 if exact)
    tol = 4 * np.hypot(se, se0 * edf0 / edf)
    np.testing.assert_array_less(np.abs(rv - q * 2 / edf), tol,
                                 err_msg=f"rv {rv}, q 2/edf {q * 2 / edf}, tol {tol}")
    if pattern == "one long gap":
        naive = np.array([greenhall_edf(alpha, int(m), MC_N) for m in av.m])
        assert np.any(np.abs(rv - q * 2 / naive) > tol)


def test_gapped_interval_coverage_monte_carlo():
    """68.3% chi-square intervals of the gapped ADEV cover the truth at the nominal rate
    (binomial standard error over the channels, 4 sigma), at m >= 4 where Greenhall's edf
    holds for discrete white noise (see above)."""
    av, *_ = _mc("white", "many short", seed=5)
    av = av.select(4.0)
    truth = 1.0 / av.m  # white rate noise of unit sd, dt = 1: AVAR = 1 / m exactly
    lo, hi = av.ci(0.683)
    cover = np.mean((lo <= np.sqrt(truth)[:, None]) & (np.sqrt(truth)[:, None] <= hi), axis=1)
    se = np.sqrt(0.683 * 0.317 / MC_R)
    np.testing.assert_array_less(np.abs(cover - 0.683), 4 * se)
