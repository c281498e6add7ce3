"""Property tests over `noisefit.load` and the command line with hostile input (issue 12).

Whatever the file holds (random shapes, NaN and inf anywhere, magnitudes from 1e-300 to
1e300, constant columns, text cells, random text or bytes, odd dtypes in .npy), `load` either
returns finite samples (NaN only where ``gaps="nan"`` asked for them) or raises the
documented ValueError / TypeError with a one-line message: no other exception, no hang. The
command line answers such files with exit status 0, 2 or 3 and never a traceback.

Hypothesis settings are small (tens of examples, a deadline per example) so that the file
runs in a few seconds; the corpus of hand-made bad files is in tests/test_io.py.
"""

import contextlib
import io
import os
import tempfile
import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit.cli import main  # noqa: E402

FAST = settings(max_examples=40, deadline=2000, suppress_health_check=[HealthCheck.too_slow],
                derandomize=True)

magnitudes = st.sampled_from([1e-300, 1e-160, 1e-12, 1.0, 1e6, 1e160, 1e300])
cells = st.one_of(
    st.builds(lambda m, u: repr(float(m * u)), magnitudes, st.floats(-1, 1, allow_nan=False)),
    st.sampled_from(["nan", "NaN", "inf", "-inf", "", "ERR", "--", "1,5", "0x10", "1e999", "  3  "]),
)


@contextlib.contextmanager
def _file(name: str, content: bytes):
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, name)
        with open(path, "wb") as fh:
            fh.write(content)
        yield path


def _check_loaded(rec, gaps):
    y = np.asarray(rec.y)
    assert y.dtype == np.float64 and y.ndim in (1, 2) and y.shape[0] >= 3
    assert not np.isinf(y).any()
    if gaps == "error":
        assert np.isfinite(y).all()
    else:
        rows = np.isnan(y) if y.ndim == 1 else np.isnan(y).any(axis=1)
        assert rec.n_missing == int(rows.sum()) and not np.isnan(y).all(axis=0).any()
        assert sum(length for _, length in rec.gaps) == rec.n_missing
    assert np.isfinite(rec.dt) and rec.dt > 0


def _load_or_documented_error(path, **kw):
    """load's result, or None after the documented ValueError/TypeError (one line)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TimeUnitWarning / NonUniformSamplingWarning are fine
        try:
            return nf.load(path, **kw)
        except (ValueError, TypeError) as err:
            assert "\n" not in str(err) and str(err), repr(err)
            return None


@st.composite
def tables(draw):
    n = draw(st.integers(0, 30))
    c = draw(st.integers(1, 4))
    constant = draw(st.lists(st.booleans(), min_size=c, max_size=c))
    rows = []
    fill = [draw(cells) for _ in range(c)]
    for _ in range(n):
        rows.append([fill[j] if constant[j] else draw(cells) for j in range(c)])
    sep = draw(st.sampled_from([",", ";", "\t", " "]))
    header = draw(st.booleans())
    lines = ([sep.join(f"c{j}" for j in range(c))] if header else []) + [sep.join(r) for r in rows]
    return "\n".join(lines) + ("\n" if draw(st.booleans()) else "")


@FAST
@given(text=tables(), gaps=st.sampled_from(["error", "nan"]), with_time=st.booleans())
def test_load_random_tables(text, gaps, with_time):
    if with_time:  # a time column in front (stamps 0.1 s apart)
        lines = text.split("\n")
        sep = "," if "," in text else ";" if ";" in text else "\t" if "\t" in text else " "
        head = lines[0].startswith("c0")
        out = []
        for i, line in enumerate(lines):
            if not line:
                out.append(line)
                continue
            stamp = "t_s" if head and i == 0 else repr((i - head) * 0.1)
            out.append(stamp + sep + line)
        text = "\n".join(out)
    with _file("t.csv", text.encode()) as path:
        rec = _load_or_documented_error(path, gaps=gaps, **({} if with_time else {"rate": 10.0}))
        if rec is not None:
            _check_loaded(rec, gaps)


@FAST
@given(text=st.text(max_size=300))
def test_load_random_text(text):
    with _file("r.txt", text.encode("utf-8", errors="replace")) as path:
        rec = _load_or_documented_error(path, rate=1.0)
        if rec is not None:
            _check_loaded(rec, "error")


@FAST
@given(data=st.binary(max_size=300), name=st.sampled_from(["b.csv", "b.csv.gz", "b.npy", "b.npz", "b.dat"]))
def test_load_random_bytes(data, name):
    with _file(name, data) as path:
        rec = _load_or_documented_error(path, rate=1.0)
        if rec is not None:
            _check_loaded(rec, "error")


@FAST
@given(dtype=st.sampled_from(["int16", "float32", "float16", "float64", "complex128", "bool", "uint8"]),
       shape=st.sampled_from([(0,), (2,), (5,), (40,), (40, 1), (40, 3), (3, 40), (2, 2, 2)]),
       scale=magnitudes, special=st.sampled_from([None, np.nan, np.inf, 0.0]))
def test_load_npy_dtypes(dtype, shape, scale, special):
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # overflow casting 1e300 to float16 is the point
        arr = (rng.normal(size=shape) * scale).astype(dtype)
        if special is not None and arr.size and arr.dtype.kind in "fc":
            arr.flat[arr.size // 2] = special
    buf = io.BytesIO()
    np.save(buf, arr)
    with _file("a.npy", buf.getvalue()) as path:
        rec = _load_or_documented_error(path, rate=100.0, gaps="nan")
        if rec is not None:
            _check_loaded(rec, "nan")
            assert dtype != "complex128"  # complex data are refused, never cast


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(text=tables())
def test_cli_random_tables_exit_status(text):
    with _file("t.csv", text.encode()) as path:
        out = os.path.join(os.path.dirname(path), "rep")
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
            rc = main(["analyze", path, "--rate", "10", "--method", "slope", "--out", out, "--quiet"])
        assert rc in (0, 2, 3), err.getvalue()
        assert "Traceback" not in err.getvalue()
        if rc == 2:
            assert err.getvalue().count("\n") == 1 and ": error: " in err.getvalue()
