"""Preparing a record for the Kalman likelihood (:mod:`noisefit.statespace`), and its checks.

The data convention of design.md: ``y[k]`` is the mean rate (u) over ``[k dt, (k+1) dt]``,
NaN a missing sample. Here: the runs of samples between gaps (:func:`runs`), the regression
columns of the bias and drift within a run (:func:`regression_columns`), block means (again
interval means, of ``m dt``: :func:`block_means`) and the longest gap-free stretch
(:func:`longest_run`); the checks made in Python before any tracing: of the parameters
(:func:`check_params`) and of the data's scale (:func:`check_scale`: the filter squares the
data and the parameters, so beyond 1e-100 .. 1e100 float64 would overflow or underflow).
"""

from __future__ import annotations

from collections.abc import Iterable

import jax
import jax.numpy as jnp
import numpy as np

from noisefit.params import NAMES, NoiseParams
from noisefit.statespace_model import StateSpaceModel

__all__ = ["block_means", "check_params", "check_scale", "longest_run", "regression_columns",
           "runs"]


def block_means(y, m: int) -> np.ndarray:
    """Means of consecutive blocks of `m` samples (the tail that does not fill a block is
    dropped; a block with any NaN is NaN, a gap). The block means are again interval means,
    of length m dt, so the same model applies with ``dt -> m dt``: exactly for Q, N, K, R,
    and for B with its basis refitted. Taus below m dt are then no longer seen."""
    y = np.asarray(y, dtype=np.float64)
    m = int(m)
    if m < 1:
        raise ValueError(f"m={m}: the block length must be a positive integer")
    nb = y.shape[0] // m
    return y[: nb * m].reshape(nb, m).mean(axis=1)


def longest_run(y) -> np.ndarray:
    """The longest stretch of `y` without a NaN (all of `y` when there is none)."""
    y = np.asarray(y, dtype=np.float64)
    ok = ~np.isnan(y)
    if ok.all():
        return y
    if not ok.any():
        raise ValueError("y has no sample that is not NaN")
    starts, lengths, _ = runs(ok)
    k = int(np.argmax(lengths))
    return y[starts[k]:starts[k] + lengths[k]]


def regression_columns(model: StateSpaceModel, n: int, k0: int) -> tuple:
    """Regression columns in a run starting at sample k0, as ``c0 + c1 j`` (j = k - k0):
    the constant (1, 0) and, with R, the scaled time ((k0 + 1/2 - n/2)/n, 1/n)."""
    c0, c1 = [1.0], [0.0]
    if "R" in model.components:
        c0.append((k0 + 0.5 - 0.5 * n) / n)
        c1.append(1.0 / n)
    return tuple(c0), tuple(c1)


def runs(ok: np.ndarray):
    """Starts and lengths of runs of True in the bool array `ok` (samples), and the number
    of False before each run (the gap before it), as three lists of ints."""
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    lengths = ends - starts
    prev_end = np.concatenate([[0], ends[:-1]])
    gaps = starts - prev_end
    return [int(v) for v in starts], [int(v) for v in lengths], [int(v) for v in gaps]


def check_params(params, components: Iterable[str]) -> NoiseParams:
    """`params` for the Kalman path: a NoiseParams with a scalar (or traced) value for every
    component in `components` except R, the others (and R, a regression) set to 0; every
    field a float64 JAX scalar, so that Python floats and arrays share one trace."""
    if not isinstance(params, NoiseParams):
        raise TypeError(f"params must be a NoiseParams, not {type(params).__name__}")
    vals = {}
    for name in NAMES:
        v = getattr(params, name)
        if name not in components or name == "R":
            vals[name] = 0.0
            continue
        if v is None:
            raise ValueError(f"params.{name} is None but {name} is in components: give a number "
                             f"or drop {name} from components")
        if not isinstance(v, jax.core.Tracer) and np.ndim(v) != 0:
            raise ValueError(f"params.{name} has shape {np.shape(v)}: kalman_loglik takes scalar "
                             "parameters; use jax.vmap over a batch")
        vals[name] = v
    # one dtype for every call (strong float64): Python floats and arrays share a trace
    return NoiseParams(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in vals.items()})


# the filter squares the data and the parameters: beyond these scales float64 overflows or
# underflows in the innovations' variances, and the likelihood would come out -inf
_SCALE_RANGE = (1e-100, 1e100)


def check_scale(y: np.ndarray) -> None:
    """Refuse data `y` (u) whose sample-to-sample scale leaves the range where the filter's
    squares stay inside float64, or that is constant, with the fix (other units), instead of
    returning -inf (ValueError)."""
    d = np.diff(y[np.isfinite(y)])
    scale = float(np.max(np.abs(d))) if d.size else 0.0
    if d.size and scale == 0.0:
        raise ValueError("y is constant (a stuck sensor?): its noise cannot be estimated")
    if d.size and not (_SCALE_RANGE[0] <= scale <= _SCALE_RANGE[1]):
        raise ValueError(f"y changes by up to {scale:.3g} from sample to sample: the Kalman "
                         "likelihood squares the data and its parameters, which leaves float64 "
                         f"outside {_SCALE_RANGE[0]:g} .. {_SCALE_RANGE[1]:g}; express y in other "
                         "units (e.g. deg/h instead of deg/s) and scale the parameters alike")
