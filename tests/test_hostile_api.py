"""Property tests of the public numerical API on hostile arrays (issue 12): random shapes,
dtypes, NaN and inf placements, magnitudes from 1e-300 to 1e300, constant and nearly constant
series, lengths near the minimum. Every case must give finite results or the documented
ValueError / TypeError: no NaN leaking out, no other exception type, no traceback from inside
numba or JAX."""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import noisefit as nf

DTYPES = ["float64", "float32", "float16", "int16", "int64", "bool", "complex128", "object"]

_SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.too_slow])


@st.composite
def hostile_arrays(draw):
    n = draw(st.sampled_from([1, 2, 3, 4, 7, 64, 257]))
    c = draw(st.sampled_from([None, 1, 3]))
    scale = 10.0 ** draw(st.sampled_from([-300, -160, -100, -8, 0, 8, 100, 160, 300]))
    kind = draw(st.sampled_from(["noise", "constant", "nearly_constant", "ramp"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    shape = (n,) if c is None else (n, c)
    if kind == "noise":
        y = rng.standard_normal(shape) * scale
    elif kind == "constant":
        y = np.full(shape, scale)
    elif kind == "nearly_constant":
        y = scale + 1e-12 * scale * rng.standard_normal(shape)
    else:
        y = np.broadcast_to(np.arange(n, dtype=float).reshape((n,) + (1,) * (len(shape) - 1)),
                            shape) * scale
    y = np.array(y)
    bad = draw(st.sampled_from([None, "nan", "inf", "all_nan"]))
    if bad == "nan" and n > 2:
        y.flat[rng.integers(y.size)] = np.nan
    elif bad == "inf" and n > 2:
        y.flat[rng.integers(y.size)] = np.inf
    elif bad == "all_nan":
        y[...] = np.nan
    dtype = draw(st.sampled_from(DTYPES))
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the test's own casts (inf to int, ...), not noisefit's
        y = y.astype(dtype)
    return y


@_SETTINGS
@given(y=hostile_arrays(), overlapping=st.booleans())
def test_allan_variance_finite_or_documented_error(y, overlapping):
    try:
        av = nf.allan_variance(y, 0.01, overlapping=overlapping)
    except (ValueError, TypeError):
        return
    assert np.all(np.isfinite(av.avar)) and np.all(av.avar >= 0)
    assert np.all(np.isfinite(av.edf)) and np.all(av.edf > 0)
    lo, hi = av.ci(0.683)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)


@_SETTINGS
@given(y=hostile_arrays())
def test_classic_fits_finite_or_documented_error(y):
    try:
        av = nf.allan_variance(y, 0.01)
        av = av.channel(0) if np.ndim(av.avar) == 2 else av
        estimates = [nf.slope_fit(av), nf.lsq_fit(av, components="NK")]
    except (ValueError, TypeError):
        return
    for est in estimates:
        for name, v in est.params.as_dict().items():
            assert v is None or np.isfinite(v), (est.method, name, v)


@_SETTINGS
@given(y=hostile_arrays())
def test_kalman_loglik_finite_or_documented_error(y):
    p = nf.NoiseParams(N=1.0, K=0.01)
    try:
        value = float(nf.kalman_loglik(p, y, 0.01, components="NK"))
    except (ValueError, TypeError):
        return
    # -inf is the documented value where the likelihood cannot be evaluated; never NaN
    assert not np.isnan(value)


@pytest.mark.parametrize("dt", [0.0, -1.0, np.nan, np.inf, "0.01", True, None, [0.01]])
def test_bad_dt_is_named(dt):
    y = np.random.default_rng(0).standard_normal(256)
    for call in (lambda: nf.allan_variance(y, dt),
                 lambda: nf.kalman_loglik(nf.NoiseParams(N=1.0), y, dt, components="N"),
                 lambda: nf.simulate(nf.NoiseParams(N=1.0), 256, dt, seed=0)):
        with pytest.raises((ValueError, TypeError), match="dt"):
            call()
