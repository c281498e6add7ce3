"""Empirical Allan variance against independent oracles.

Oracles: allantools (oadev/adev with data_type="freq", edf_greenhall, autocorr_noise_id), the
NIST SP 1065 NBS14 published values, and the Stable32 tables in ../shared/data/stable32
(skipped when that folder is absent). Tolerances are derived in comments at each assertion.
"""

from __future__ import annotations

import gzip

import allantools
import numpy as np
import pytest
import scipy.stats
from allantools import ci as at_ci

from noisefit.avar import (
    ALPHAS,
    AllanVariance,
    allan_variance,
    averaging_factors,
    greenhall_edf,
    noise_alpha,
)

# Two implementations of the same sum in float64 differ by rounding only: a few 1e-16 per term,
# growing at most like sqrt(n) in the sums; 1e-10 leaves orders of magnitude of margin.
EXACT = 1e-10


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def nbs14_1000() -> np.ndarray:
    """The NBS14 1000-point set from its generator (NIST SP 1065; data/nbs14/README.md)."""
    n = 1234567890
    out = np.empty(1000)
    for i in range(1000):
        out[i] = n / (2**31 - 1)
        n = (16807 * n) % (2**31 - 1)
    return out


def read_stable32(path) -> dict[str, np.ndarray]:
    """Columns AF, Tau, #, Alpha, Min Sigma, Sigma, Max Sigma of a Stable32 table."""
    rows = [line.split()[:7] for line in open(path) if line.strip() and not line.startswith("#")]
    arr = np.array(rows, dtype=float)
    return {"m": arr[:, 0].astype(np.int64), "tau": arr[:, 1], "n": arr[:, 2].astype(np.int64),
            "alpha": arr[:, 3].astype(np.int64), "lo": arr[:, 4], "dev": arr[:, 5], "hi": arr[:, 6]}


def five_digit_tol(ref: np.ndarray) -> np.ndarray:
    """Half a unit in the 5th significant digit of each printed value, relative, widened by 10%
    for values on a rounding boundary (AF 1471 of cs5071a adev_all: we get 6.0333501e-13, printed
    6.0333e-13, so Stable32's own value was a hair below ours)."""
    mant = ref / 10.0 ** np.floor(np.log10(ref))
    return 0.55e-4 / mant


@pytest.fixture(scope="module")
def cs5071a(shared_data):
    """Caesium 5071A phase (s) -> fractional frequency y = diff(x) / tau0, tau0 = 1 s."""
    with gzip.open(shared_data / "stable32" / "cs5071a" / "5071A_phase.txt.gz", "rt") as fh:
        x = np.loadtxt(fh)
    return np.diff(x) / 1.0, shared_data / "stable32" / "cs5071a"


@pytest.fixture(scope="module")
def ocxo(shared_data):
    """10 MHz OCXO frequency (Hz) -> fractional frequency (f - 1e7) / 1e7, tau0 = 1 s."""
    folder = shared_data / "stable32" / "ocxo"
    return (np.loadtxt(folder / "ocxo_frequency.txt") - 1e7) / 1e7, folder


@pytest.fixture(scope="module")
def phasedat(shared_data):
    """Stable32's PHASE.DAT (the NBS14 set integrated) -> frequency diff(x), tau0 = 1 s."""
    folder = shared_data / "stable32" / "phasedat"
    return np.diff(np.loadtxt(folder / "PHASE.DAT", comments="#")), folder


def random_series(n=5000, seed=0):
    """White plus random-walk rate noise with a drift: exercises every tau range."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal(n) + 0.02 * np.cumsum(rng.standard_normal(n))
            + 1e-4 * np.arange(n))


# --------------------------------------------------------------------------------------------
# allantools on the same data
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("overlapping", [True, False])
@pytest.mark.parametrize("grid", ["octave", "decade", "dense", "all", "explicit"])
def test_matches_allantools(grid, overlapping):
    y = random_series(3001)
    dt = 0.01
    taus = np.array([1, 3, 7, 50, 333, 999]) * dt if grid == "explicit" else grid
    av = allan_variance(y, dt, taus=taus, overlapping=overlapping, alpha=0)
    peer = allantools.oadev if overlapping else allantools.adev
    t, dev, _, ns = peer(y, rate=1 / dt, data_type="freq", taus=av.tau)
    np.testing.assert_allclose(t, av.tau, rtol=1e-12)  # allantools kept every tau we produced
    np.testing.assert_array_equal(ns, av.n_terms)
    np.testing.assert_allclose(av.avar, dev**2, rtol=EXACT)
    np.testing.assert_allclose(av.adev, dev, rtol=EXACT)


def test_grids():
    n = 10_000
    assert list(averaging_factors("octave", n, 1.0)) == [2**k for k in range(13)]  # 2*4096 < n
    assert averaging_factors("octave", n, 1.0, overlapping=False)[-1] == 2048  # 3 * 2048 <= n
    assert list(averaging_factors("decade", n, 1.0)) == [1, 2, 4, 10, 20, 40, 100, 200, 400, 1000,
                                                          2000, 4000]
    dense = averaging_factors("dense", n, 1.0)
    assert np.all(np.diff(dense) > 0) and dense[0] == 1 and dense[-1] <= 4999
    per_decade = np.histogram(np.log10(dense), bins=[1, 2, 3])[0]
    assert np.all((per_decade >= 9) & (per_decade <= 11))  # "about 10 per decade"
    assert list(averaging_factors("all", 9, 1.0)) == [1, 2, 3, 4]  # n >= 2m + 1
    assert list(averaging_factors("all", 9, 1.0, overlapping=False)) == [1, 2, 3]  # n >= 3m
    # the longest tau of each estimator still matches allantools (two terms)
    y = random_series(9)
    for ov, peer in ((True, allantools.oadev), (False, allantools.adev)):
        av = allan_variance(y, 1.0, taus="all", overlapping=ov, alpha=0)
        _, dev, _, ns = peer(y, data_type="freq", taus=av.tau)
        assert av.n_terms[-1] == 2 and ns[-1] == 2
        np.testing.assert_allclose(av.adev, dev, rtol=EXACT)


def test_explicit_taus_kept_exactly():
    y = random_series(1000)
    dt = 0.1
    taus = np.array([0.1, 0.3, 2.0, 49.9])
    av = allan_variance(y, dt, taus=taus)
    np.testing.assert_array_equal(av.m, [1, 3, 20, 499])
    np.testing.assert_allclose(av.tau, taus, rtol=1e-12)
    # a product with rounding error (3 * 0.1 = 0.30000000000000004) is still accepted
    assert allan_variance(y, dt, taus=[3 * 0.1]).m[0] == 3


# --------------------------------------------------------------------------------------------
# NBS14 (NIST SP 1065 table of published values)
# --------------------------------------------------------------------------------------------

NBS14 = {  # tau -> (ADEV non-overlapping, OADEV), NIST SP 1065
    1: (2.922319e-1, 2.922319e-1),
    10: (9.965736e-2, 9.159953e-2),
    100: (3.897804e-2, 3.241343e-2),
}


def _check_nbs14(y):
    taus = np.array(sorted(NBS14), dtype=float)
    adev = allan_variance(y, 1.0, taus=taus, overlapping=False).adev
    oadev = allan_variance(y, 1.0, taus=taus).adev
    for i, tau in enumerate(taus):
        # the published values have 7 significant digits: ours, rounded to 7, must equal them
        assert float(f"{adev[i]:.6e}") == NBS14[tau][0]
        assert float(f"{oadev[i]:.6e}") == NBS14[tau][1]


def test_nbs14_generated():
    _check_nbs14(nbs14_1000())


def test_nbs14_shared_file(shared_data):
    y = np.loadtxt(shared_data / "nbs14" / "nbs14_1000.txt")
    np.testing.assert_allclose(y, nbs14_1000(), rtol=1e-15)  # the generator is the file
    _check_nbs14(y)


# --------------------------------------------------------------------------------------------
# Stable32 tables (real clock data)
# --------------------------------------------------------------------------------------------


def _check_stable32_table(y, table, overlapping, ci=True, sigma_rtol=None):
    # taus from the AF column: the Tau column is printed to 5 digits (1.2067e+05 for AF 120667)
    av = allan_variance(y, 1.0, taus=table["m"] * 1.0, overlapping=overlapping, alpha=table["alpha"])
    np.testing.assert_array_equal(av.n_terms, table["n"])
    if sigma_rtol is None:
        # Sigma printed to 5 significant digits: agree within half a unit of the last digit
        excess = np.abs(av.adev - table["dev"]) / (five_digit_tol(table["dev"]) * table["dev"])
        assert np.all(excess <= 1), (table["m"][excess > 1], av.adev[excess > 1], table["dev"][excess > 1])
    else:
        np.testing.assert_allclose(av.adev, table["dev"], rtol=sigma_rtol)
    if ci:
        # Min/Max Sigma from Greenhall's edf with the table's Alpha, to 1e-3 relative (the issue's
        # bar; the printed digits contribute 1e-4, the rest is Stable32's own edf arithmetic).
        # The interval's width relative to Sigma depends on the edf alone: compare it too, so
        # that a table computed from another copy of the data still checks the edf.
        lo, hi = av.ci(0.683)
        np.testing.assert_allclose(lo / av.adev, table["lo"] / table["dev"], rtol=1e-3)
        np.testing.assert_allclose(hi / av.adev, table["hi"] / table["dev"], rtol=1e-3)
        if sigma_rtol is None:
            np.testing.assert_allclose(lo, table["lo"], rtol=1e-3)
            np.testing.assert_allclose(hi, table["hi"], rtol=1e-3)
    return av


@pytest.mark.parametrize("name, overlapping", [("adev", False), ("oadev", True)])
def test_stable32_cs5071a_decade(cs5071a, name, overlapping):
    y, folder = cs5071a
    table = read_stable32(folder / f"{name}_decade.txt")
    _check_stable32_table(y, table, overlapping)


@pytest.mark.parametrize("name, overlapping", [("adev", False), ("oadev", True)])
def test_stable32_cs5071a_all_taus(cs5071a, name, overlapping):
    y, folder = cs5071a
    _check_stable32_table(y, read_stable32(folder / f"{name}_all.txt"), overlapping, ci=False)


@pytest.mark.parametrize("name, overlapping", [("adev", False), ("oadev", True)])
def test_stable32_ocxo_all_taus(ocxo, name, overlapping):
    y, folder = ocxo
    _check_stable32_table(y, read_stable32(folder / f"stable32_{name}_alltau.txt"), overlapping,
                          ci=False)


@pytest.mark.parametrize("name, overlapping", [("adev", False), ("oadev", True)])
def test_stable32_ocxo_octave(ocxo, name, overlapping):
    """The ocxo octave tables (the only ones with Min/Max Sigma for this clock) were computed from
    another copy of the data ("ocxo_frequency.001", normalised to 1.0, against ".003" for the
    every-tau tables that we match to 5 digits): at tau = 1 s the two octave tables disagree with
    each other by 5e-4 although ADEV and OADEV are the same estimator at m = 1, and allantools'
    own test accepts them at 2e-3 only. So: Sigma to 2e-3, and the interval relative to Sigma,
    which depends on the edf alone, to 1e-3."""
    y, folder = ocxo
    table = read_stable32(folder / f"{name}_octave.txt")
    other = read_stable32(folder / ("oadev_octave.txt" if name == "adev" else "adev_octave.txt"))
    assert abs(table["dev"][0] / other["dev"][0] - 1) > 4e-4  # the inconsistency described above
    _check_stable32_table(y, table, overlapping, sigma_rtol=2e-3)


@pytest.mark.parametrize("name, overlapping", [("adev", False), ("oadev", True)])
def test_stable32_phasedat_octave(phasedat, name, overlapping):
    y, folder = phasedat
    _check_stable32_table(y, read_stable32(folder / f"phase_dat_{name}_octave.txt"), overlapping)


def _agreeing_alpha(y, table):
    """Our identified alpha where the series is long enough (>= 30 averaged points)."""
    m = table["m"]
    long_enough = len(y) // m >= 30
    ident = noise_alpha(y, m)
    return ident[long_enough], table["alpha"][long_enough]


def test_noise_id_matches_stable32_octave_decade(cs5071a, ocxo, phasedat):
    cases = [(cs5071a, "adev_decade.txt"), (cs5071a, "oadev_decade.txt"),
             (ocxo, "adev_octave.txt"), (ocxo, "oadev_octave.txt"),
             (phasedat, "phase_dat_oadev_octave.txt")]
    checked = 0
    for (y, folder), fname in cases:
        ours, theirs = _agreeing_alpha(y, read_stable32(folder / fname))
        np.testing.assert_array_equal(ours, theirs, err_msg=fname)
        checked += ours.size
    assert checked >= 40


def test_noise_id_matches_stable32_all_taus(cs5071a, ocxo):
    """Every-tau tables: exact agreement wherever our continuous estimate is clear of a rounding
    boundary, and at least 97% overall (lag-1 estimates near a half-integer can round either
    way on one record; the few cases seen are within 0.1 of one)."""
    total = agree = 0
    for (y, folder), fname in ((cs5071a, "oadev_all.txt"), (ocxo, "stable32_oadev_alltau.txt")):
        table = read_stable32(folder / fname)
        m = table["m"][len(y) // table["m"] >= 30]
        ours, theirs = _agreeing_alpha(y, table)
        total += ours.size
        agree += int(np.sum(ours == theirs))
        cont = np.array([_continuous_alpha(y, int(k)) for k in m[ours != theirs]])
        assert np.all(np.abs(cont - np.round(cont - 0.5) - 0.5) < 0.1), (fname, m[ours != theirs], cont)
    assert agree / total >= 0.97


def _continuous_alpha(y, m):
    return at_ci.autocorr_noise_id(y, m, data_type="freq")[1]


def test_noise_id_matches_allantools():
    rng = np.random.default_rng(7)
    n = 4000
    series = {
        0: rng.standard_normal(n),                       # white FM
        -2: np.cumsum(rng.standard_normal(n)),           # random-walk FM
        2: np.diff(rng.standard_normal(n + 1)),          # white PM
        # white FM under a ramp of 5e4 noise sd over the record: the line is removed first,
        # so nothing cancels (sums of raw products would lose about 8 digits here)
        "ramp": rng.standard_normal(n) + 5e4 * np.arange(n) / n,
    }
    m = np.array([1, 2, 4, 8, 16, 32, 64])
    for truth, y in series.items():
        ours = noise_alpha(y, m)
        ref = [int(np.clip(at_ci.autocorr_noise_id(y, int(k), data_type="freq")[0], -2, 2)) for k in m]
        np.testing.assert_array_equal(ours, ref)
        assert np.mean(ours == (0 if truth == "ramp" else truth)) >= 0.8  # and mostly the truth


def test_noise_id_any_order_and_too_long_taus():
    # the compiled moments sweep is sized by the smallest m and skips taus with < 30 groups:
    # m in any order, with a tau of one group first, gives allantools' alpha at the others
    y = np.cumsum(np.random.default_rng(11).standard_normal(3000)) + 20 * np.random.default_rng(12).standard_normal(3000)
    m = np.array([2000, 64, 2, 1, 16, 8])
    ours = noise_alpha(y, m)
    for i in np.flatnonzero(m != 2000):
        ref = int(np.clip(at_ci.autocorr_noise_id(y, int(m[i]), data_type="freq")[0], -2, 2))
        assert ours[i] == ref, (m[i], ours[i], ref)


def test_noise_id_fallback_for_long_taus():
    y = np.cumsum(np.random.default_rng(1).standard_normal(600))
    av = allan_variance(y, 1.0, taus="octave")
    few = 600 // av.m < 30
    assert few.any()
    # taus with too few averaged points take the alpha of the longest identified tau
    assert np.all(av.alpha[few] == av.alpha[~few][-1])


# --------------------------------------------------------------------------------------------
# edf and confidence intervals
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("overlapping", [True, False])
def test_edf_matches_allantools(overlapping):
    worst = 0.0
    for n in (64, 1000, 19982, 556989):
        for alpha in ALPHAS:
            for m in (1, 2, 3, 8, 33, 34, 100, 1000, 10000):
                if m > (n - 1) // 2 or (not overlapping and m > n // 3):
                    continue
                try:
                    ref = allantools.edf_greenhall(alpha=alpha, d=2, m=m, N=n + 1,
                                                   overlapping=overlapping, modified=False)
                except NotImplementedError:  # allantools lacks case 4 with ceil(r) <= d
                    continue
                rel = abs(greenhall_edf(alpha, m, n, overlapping=overlapping) / ref - 1)
                if alpha == 1 and not overlapping and m >= 1000:
                    # allantools evaluates eq. (8) with step 1/m directly: its roundoff is about
                    # eps m^2 |t^2 ln t| (<= 1e-16 m^2 * 20); we use the series (next test)
                    assert rel < 20 * 2.2e-16 * m * m
                    continue
                worst = max(worst, rel)
    assert worst < 1e-12  # same algorithm, same float operations up to reassociation


def test_edf_flicker_pm_long_tau_precise():
    """Non-overlapping flicker PM at long taus (case 3.1 with F = m up to 3e6): against the same
    formulas evaluated with 40-digit decimals, where the direct float evaluation is off by 5e-5."""
    from decimal import Decimal, localcontext

    def edf_decimal(m, n):
        with localcontext() as ctx:
            ctx.prec = 40
            F = Decimal(m)
            h = 1 / F

            def sw(t):
                return Decimal(0) if t == 0 else t * t * abs(t).ln()

            def sx(t):
                return F * F * (2 * sw(t) - sw(t - h) - sw(t + h))

            def sz(t):
                t = Decimal(t)
                return 6 * sx(t) - 4 * sx(t - 1) - 4 * sx(t + 1) + sx(t - 2) + sx(t + 2)

            N = n + 1
            M = 1 + (N - 1 - 2 * m) // m
            J = min(M, 3)
            basic = sz(0) ** 2 + (1 - Decimal(J) / M) * sz(J) ** 2
            basic += sum(2 * (1 - Decimal(j) / M) * sz(j) ** 2 for j in range(1, J))
            return float(sz(0) ** 2 * M / basic)

    for m in (999, 1000, 10**5, 10**6, 3 * 10**6):
        assert greenhall_edf(1, m, 10**7, overlapping=False) == pytest.approx(edf_decimal(m, 10**7),
                                                                                rel=1e-10)


def test_edf_white_pm_short_record_exact():
    """Case 4 with ceil(r) <= d (allantools raises): check against the exact edf of white phase
    noise, 2 E[V]^2 / Var[V] from the covariance of the second differences."""
    for n, m, overlapping in ((49, 16, True), (100, 33, True), (100, 33, False), (50, 16, False)):
        x_cov_terms = _white_pm_edf_brute(n, m, overlapping)
        assert greenhall_edf(2, m, n, overlapping=overlapping) == pytest.approx(x_cov_terms, rel=1e-12)


def _white_pm_edf_brute(n, m, overlapping):
    N = n + 1  # phase points, white
    starts = np.arange(0, N - 2 * m) if overlapping else np.arange(0, N - 2 * m, m)
    A = np.zeros((starts.size, N))
    for i, k in enumerate(starts):
        A[i, k], A[i, k + m], A[i, k + 2 * m] = 1, -2, 1
    C = A @ A.T  # covariance of the second differences for unit white phase
    return starts.size**2 * np.mean(np.diag(C)) ** 2 / np.sum(C**2)


def test_ci_formula_and_levels():
    av = allan_variance(random_series(2000), 1.0)
    lo, hi = av.ci(0.683)
    alo, ahi = av.avar_ci(0.683)
    np.testing.assert_allclose(lo**2, alo, rtol=1e-14)
    np.testing.assert_allclose(alo, av.avar * av.edf / scipy.stats.chi2.ppf(0.8415, av.edf), rtol=1e-14)
    np.testing.assert_allclose(ahi, av.avar * av.edf / scipy.stats.chi2.ppf(0.1585, av.edf), rtol=1e-14)
    assert np.all(lo < av.adev) and np.all(av.adev < hi)
    lo95, hi95 = av.ci(0.95)
    assert np.all(lo95 < lo) and np.all(hi95 > hi)


def test_ci_coverage_monte_carlo():
    """68.3% intervals of white-noise AVAR at m = 32 cover the true 1/m about 68.3% of the time.
    400 replicates: binomial sd of the coverage sqrt(.683 * .317 / 400) = 0.023; 3 sd = 0.07
    (an edf off by a factor 2 moves the coverage to about 0.5 or 0.84)."""
    rng = np.random.default_rng(11)
    m, n, reps = 32, 2048, 400
    y = rng.standard_normal((n, reps))
    av = allan_variance(y, 1.0, taus=[float(m)], alpha=0)
    lo, hi = av.avar_ci(0.683)
    coverage = np.mean((lo[0] <= 1 / m) & (1 / m <= hi[0]))
    assert abs(coverage - 0.683) < 0.07


# --------------------------------------------------------------------------------------------
# channels, offsets, the result type
# --------------------------------------------------------------------------------------------


def test_multichannel_equals_per_channel():
    rng = np.random.default_rng(5)
    y = np.column_stack([rng.standard_normal(3000), np.cumsum(rng.standard_normal(3000)),
                         3.0 + 0.1 * rng.standard_normal(3000)])
    for ov in (True, False):
        av = allan_variance(y, 0.01, taus="dense", overlapping=ov, units="deg/s")
        assert av.avar.shape == (av.tau.size, 3) and av.n_channels == 3
        for i in range(3):
            one = allan_variance(y[:, i], 0.01, taus="dense", overlapping=ov, units="deg/s")
            ch = av.channel(i)
            # the same kernel on the same numbers; only the summation order of the mean differs
            # (a strided column against a contiguous one), a few ulp
            np.testing.assert_allclose(ch.avar, one.avar, rtol=1e-13)
            np.testing.assert_array_equal(ch.alpha, one.alpha)
            np.testing.assert_allclose(ch.edf, one.edf, rtol=1e-15)
            assert ch.units == "deg/s" and ch.n_channels == 1
    # Fortran-ordered and integer input give the same numbers
    np.testing.assert_allclose(allan_variance(np.asfortranarray(y), 0.01).avar,
                               allan_variance(y, 0.01).avar, rtol=1e-15)
    yi = rng.integers(-50, 50, size=2000)
    np.testing.assert_allclose(allan_variance(yi, 1.0).avar, allan_variance(yi.astype(float), 1.0).avar,
                               rtol=1e-15)


def test_large_offset_costs_no_digits():
    """An accelerometer at rest: 1 g offset on 1e-3 m/s^2 noise. Adding 9.80665 rounds each
    sample by at most 2**-50 (about 9e-16 m/s^2, 1e-12 of the noise), so the AVAR may move by a
    few 1e-12 relative; a cumulative sum without mean removal would lose about 7 digits."""
    rng = np.random.default_rng(2)
    noise = 1e-3 * (rng.standard_normal(200_000) + 0.01 * np.cumsum(rng.standard_normal(200_000)))
    base = allan_variance(noise, 0.01, alpha=0)
    shifted = allan_variance(noise + 9.80665, 0.01, alpha=0)
    np.testing.assert_allclose(shifted.avar, base.avar, rtol=EXACT)
    # and on a 2-D input with different offsets per channel
    y = np.column_stack([noise, noise]) + np.array([0.0, 9.80665])
    av = allan_variance(y, 0.01, alpha=0)
    np.testing.assert_allclose(av.avar[:, 1], av.avar[:, 0], rtol=EXACT)


def test_result_type():
    y = random_series(4000)
    av = allan_variance(y, 0.5, taus="decade", units="deg/s")
    assert isinstance(av, AllanVariance)
    np.testing.assert_allclose(av.tau, av.m * 0.5)
    np.testing.assert_allclose(av.adev, np.sqrt(av.avar))
    assert av.n_samples == 4000 and av.dt == 0.5 and av.overlapping and av.units == "deg/s"
    assert av.alpha.dtype.kind == "i" and set(av.alpha) <= set(ALPHAS)
    assert av.channel(0) is av and av.channel(-1) is av
    with pytest.raises(AttributeError):
        av.dt = 1.0  # frozen
    with pytest.raises(ValueError):
        av.avar[0] = 1.0  # read-only arrays
    sub = av.select(1.0, 100.0)
    assert sub.tau[0] >= 1.0 and sub.tau[-1] <= 100.0
    np.testing.assert_array_equal(sub.avar, av.avar[(av.tau >= 1) & (av.tau <= 100)])
    assert av.select(tau_min=av.tau[2]).tau[0] == av.tau[2]  # bounds are inclusive
    assert av.select().tau.size == av.tau.size


def test_from_curve():
    y = random_series(5000)
    av = allan_variance(y, 0.1, alpha=0)
    rebuilt = AllanVariance.from_curve(av.tau, av.avar, 5000, 0.1, units="deg/s")
    np.testing.assert_array_equal(rebuilt.avar, av.avar)
    np.testing.assert_array_equal(rebuilt.edf, av.edf)  # alpha defaults to 0, as av's
    assert rebuilt.alpha.tolist() == [0] * av.tau.size and rebuilt.units == "deg/s"
    given = AllanVariance.from_curve(av.tau, av.avar, 5000, 0.1, edf=7.0, alpha=-1)
    assert np.all(given.edf == 7.0) and np.all(given.alpha == -1)
    two = AllanVariance.from_curve(av.tau, np.column_stack([av.avar, 2 * av.avar]), 5000, 0.1,
                                   alpha=-2)
    assert two.n_channels == 2
    np.testing.assert_allclose(two.edf[:, 0], [greenhall_edf(-2, k, 5000) for k in av.m])
    with pytest.raises(ValueError, match="avar"):
        AllanVariance.from_curve(av.tau, -av.avar, 5000, 0.1)
    with pytest.raises(ValueError, match="tau: tau = "):
        AllanVariance.from_curve(av.tau * 1.5, av.avar, 5000, 0.1)
    with pytest.raises(ValueError, match="longest tau"):
        AllanVariance.from_curve(av.tau, av.avar, 100, 0.1)


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------


def test_bad_samples():
    y = random_series(1000)
    bad = y.copy()
    bad[[17, 40, 41]] = [np.nan, np.inf, -np.inf]
    # NaN marks a missing sample (tests/test_avar_gaps.py); infinities are refused
    with pytest.raises(ValueError, match=r"2 infinite sample\(s\), the first at index 40"):
        allan_variance(bad, 1.0)
    two = np.column_stack([y, y])
    two[5, 1] = np.inf
    with pytest.raises(ValueError, match="row 5, channel 1"):
        allan_variance(two, 1.0)
    with pytest.raises(ValueError, match=r"shape \(10, 10, 10\)"):
        allan_variance(np.zeros((10, 10, 10)), 1.0)
    with pytest.raises(ValueError, match="empty"):
        allan_variance(np.array([]), 1.0)
    with pytest.raises(ValueError, match="empty"):
        allan_variance(np.zeros((10, 0)), 1.0)
    with pytest.raises(ValueError, match="at least 3"):
        allan_variance(np.ones(2), 1.0)
    with pytest.raises(TypeError, match="dtype <U"):
        allan_variance(np.array(["a", "b", "c"]), 1.0)
    with pytest.raises(TypeError, match="boolean"):
        allan_variance(np.ones(10, dtype=bool), 1.0)
    with pytest.raises(TypeError, match="complex"):
        allan_variance(np.ones(10, dtype=complex), 1.0)
    with pytest.raises(TypeError, match="object"):
        allan_variance(np.array([1.0, None, 2.0]), 1.0)


@pytest.mark.parametrize("dt", [0.0, -1.0, np.nan, np.inf])
def test_bad_dt_value(dt):
    with pytest.raises(ValueError, match="dt"):
        allan_variance(random_series(100), dt)


@pytest.mark.parametrize("dt", ["1", None, True, [1.0]])
def test_bad_dt_type(dt):
    with pytest.raises(TypeError, match="dt"):
        allan_variance(random_series(100), dt)


def test_bad_taus():
    y = random_series(1000)
    with pytest.raises(ValueError, match=r"taus: tau = 0\.15 s is not a positive integer multiple of dt"):
        allan_variance(y, 0.1, taus=[0.1, 0.15])
    with pytest.raises(ValueError, match="multiple of dt"):
        allan_variance(y, 0.1, taus=[0.1 * (1 + 1e-8)])  # beyond 1e-9 relative
    with pytest.raises(ValueError, match="positive"):
        allan_variance(y, 1.0, taus=[0.0, 1.0])
    with pytest.raises(ValueError, match="positive"):
        allan_variance(y, 1.0, taus=[np.nan])
    with pytest.raises(ValueError, match="increasing"):
        allan_variance(y, 1.0, taus=[4.0, 2.0])
    with pytest.raises(ValueError, match="non-empty"):
        allan_variance(y, 1.0, taus=[])
    with pytest.raises(ValueError, match="grid name"):
        allan_variance(y, 1.0, taus="octaves")
    with pytest.raises(TypeError, match="taus"):
        allan_variance(y, 1.0, taus=["1", "2"])
    # too long: never dropped silently, the message gives the longest tau possible
    with pytest.raises(ValueError, match=r"longest tau possible is 499\.0 s \(m = 499\)"):
        allan_variance(y, 1.0, taus=[1.0, 500.0])
    with pytest.raises(ValueError, match=r"non-overlapping.*longest tau possible is 333\.0 s"):
        allan_variance(y, 1.0, taus=[334.0], overlapping=False)
    allan_variance(y, 1.0, taus=[499.0])  # the longest itself works
    allan_variance(y, 1.0, taus=[333.0], overlapping=False)


def test_bad_other_arguments():
    y = random_series(1000)
    with pytest.raises(ValueError, match="alpha"):
        allan_variance(y, 1.0, alpha=3)
    with pytest.raises(ValueError, match="alpha"):
        allan_variance(y, 1.0, alpha=0.5)
    with pytest.raises(ValueError, match="alpha has shape"):
        allan_variance(y, 1.0, taus=[1.0, 2.0], alpha=[0, 0, 0])
    with pytest.raises(TypeError, match="overlapping"):
        allan_variance(y, 1.0, overlapping="yes")
    with pytest.raises(TypeError, match="units"):
        allan_variance(y, 1.0, units=3)
    av = allan_variance(y, 1.0)
    for level in (0, 1, 1.5, -0.1):
        with pytest.raises(ValueError, match="level"):
            av.ci(level)
    with pytest.raises(TypeError, match="level"):  # a string is the wrong kind, not a bad value
        av.ci("0.9")
    with pytest.raises(ValueError, match="channel"):
        av.channel(1)
    with pytest.raises(TypeError, match="channel"):
        av.channel(0.0)
    with pytest.raises(ValueError, match="no tau"):
        av.select(1e6, 2e6)
    with pytest.raises(ValueError, match="alpha"):
        greenhall_edf(-3, 1, 100)


# --------------------------------------------------------------------------------------------
# hostile input (issue 12): constant channels, transposed arrays, extreme magnitudes, dtypes
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("y", [np.full(10000, 3.0), np.zeros(10000),
                               1e6 + 1e-12 * np.random.default_rng(0).standard_normal(10000)],
                         ids=["threes", "zeros", "offset-below-ulp"])
def test_constant_channel_clear_error(y):
    from noisefit.avar import ConstantChannelError

    for _ in range(2):  # the same answer every call (it used to change between calls)
        with pytest.raises(ConstantChannelError, match="y is constant") as info:
            allan_variance(y, 0.01)
        assert info.value.channels == (0,)
    with pytest.raises(ValueError, match="constant"):  # a ValueError for callers that catch those
        allan_variance(np.where(np.arange(y.size) % 7 == 0, np.nan, y), 0.01)


def test_constant_channel_in_multichannel_names_every_one():
    from noisefit.avar import ConstantChannelError

    y = random_series(5000)
    three = np.column_stack([y, np.full(5000, 3.0), y[::-1], np.zeros(5000)])
    with pytest.raises(ConstantChannelError, match=r"channels \[1, 3\] are constant") as info:
        allan_variance(three, 0.01)
    assert info.value.channels == (1, 3)
    rest = allan_variance(np.delete(three, info.value.channels, axis=1), 0.01)  # as the message says
    np.testing.assert_allclose(rest.channel(0).avar, allan_variance(y, 0.01).avar, rtol=1e-12)


def test_nearly_constant_and_degenerate_series_are_finite():
    # a step of one ulp, a pure ramp (no residual after the line: lag-1 0/0), a period-2 signal
    rng = np.random.default_rng(1)
    cases = [1e6 + 1e-10 * rng.standard_normal(4000),  # a few representable levels
             np.arange(4000.0), np.tile([1.0, -1.0], 2000)]
    for y in cases:
        av = allan_variance(y, 1.0, taus="all")
        assert np.all(np.isfinite(av.avar)) and np.all(av.avar >= 0)
        assert np.all(np.isfinite(av.edf)) and np.isin(av.alpha, ALPHAS).all()


def test_transposed_array_refused():
    y = random_series(3000).reshape(3, 1000)
    with pytest.raises(ValueError, match=r"shape \(3, 1000\).*pass y\.T"):
        allan_variance(y, 1.0)
    allan_variance(y.T, 1.0)  # 1000 samples of 3 channels


@pytest.mark.parametrize("scale", [1e-150, 1e-100, 1e-20, 1e20, 1e100, 1e150])
def test_scale_covariant(scale):
    """AVAR(c y) = c^2 AVAR(y); alpha and edf unchanged. Scaling is by a power of two
    internally, so only the user's multiplication by c rounds: 1e-14 relative."""
    y = random_series(4000)
    ref = allan_variance(y, 0.1)
    av = allan_variance(scale * y, 0.1)
    np.testing.assert_allclose(av.avar / scale**2, ref.avar, rtol=1e-13)
    np.testing.assert_array_equal(av.alpha, ref.alpha)
    np.testing.assert_allclose(av.edf, ref.edf, rtol=1e-12)


@pytest.mark.parametrize("scale", [1e-160, 1e300])
def test_magnitude_beyond_float64_clear_error(scale):
    y = scale * random_series(4000)
    with pytest.raises(ValueError, match="leaves the float64 range.*other units"):
        allan_variance(y, 0.1)


def test_dtypes():
    """Real numbers are converted to float64 (int16 counts, float16/32); complex, boolean,
    object and datetime data raise TypeError."""
    rng = np.random.default_rng(2)
    counts = rng.integers(-3000, 3000, 3000)
    ref = allan_variance(counts.astype(np.float64), 1.0)
    for dt in (np.int16, np.int32, np.int64, np.float16, np.float32):
        y = counts.astype(dt)
        np.testing.assert_allclose(allan_variance(y, 1.0).avar,
                                   allan_variance(y.astype(np.float64), 1.0).avar, rtol=1e-14)
    np.testing.assert_allclose(allan_variance(counts.astype(np.int16), 1.0).avar, ref.avar,
                               rtol=1e-14)
    np.testing.assert_allclose(allan_variance(list(counts.astype(float)), 1.0).avar, ref.avar,
                               rtol=1e-14)
    for bad, word in [(counts.astype(complex), "y.real"), (counts > 0, "boolean"),
                      (counts.astype(object), "object"),
                      (np.arange(3000).astype("datetime64[s]"), "timestamps")]:
        with pytest.raises(TypeError, match=word):
            allan_variance(bad, 1.0)


def test_edf_at_long_taus_is_not_overconfident():
    # Oracle: a Monte Carlo of 400 white-noise records (n = 65,536), whose AVAR spread at each
    # tau gives the true edf = 2 mean^2 / var (se of that about 7.5% from 400 records). The
    # lag-1 ACF reads the type with only 8-64 averaged points at m = 1024..8192 and misreads
    # white noise as flicker PM in about 1 record in 4, which (uncapped) gave edf 440 against
    # 47; with the cap of edf_alpha the reported edf stays within 1.5x (> 5 se) of the truth
    # in at least 95% of the records at every tau.
    from noisefit.params import NoiseParams
    from noisefit.simulation import simulate

    y = simulate(NoiseParams(N=1.0), 2**16, 1.0, seed=21, channels=400)
    av = allan_variance(y, 1.0)
    mc_edf = 2.0 * av.avar.mean(axis=1) ** 2 / av.avar.var(axis=1, ddof=1)
    long = av.m >= 1024
    ratio = av.edf[long] / mc_edf[long, None]
    assert np.all(np.mean(ratio <= 1.5, axis=1) >= 0.95), np.mean(ratio <= 1.5, axis=1)
    # where >= 100 points remain the identification is kept as it is
    keep = av.n_samples // av.m >= 100
    for j in range(5):
        np.testing.assert_array_equal(av.alpha[keep, j], noise_alpha(y[:, j], av.m[keep]))
