"""One home for the checks of public arguments: dt, level, seed, flags, units, series, AVAR.

Every public function validates its input here before any numba or JAX code runs (style.md:
"validate in Python, flag inside JIT"), so that one argument gets one behaviour everywhere:
a ``TypeError`` when the argument has the wrong kind (a string for a number, a complex
series), a ``ValueError`` when it has the right kind and an impossible value (dt <= 0, a
level of 1.5, a NaN sample). Each message names the argument and says what to pass instead.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = ["as_generator", "check_dt", "check_level", "check_bool", "check_units", "check_int",
           "check_series", "check_one_channel", "is_tracer"]


def is_tracer(x) -> bool:
    """True for a JAX tracer (a value inside jit/grad/vmap); imports nothing when JAX is not
    loaded yet."""
    import sys

    jax = sys.modules.get("jax")
    return jax is not None and isinstance(x, jax.core.Tracer)


def as_generator(seed) -> np.random.Generator:
    """A ``numpy.random.Generator`` for `seed`: an int, a Generator (used as is), or None
    (fresh entropy). Every random function of noisefit takes its randomness through this."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)):
        return np.random.default_rng(seed)
    raise TypeError(f"seed must be an int, a numpy.random.Generator or None, not "
                    f"{type(seed).__name__}")


def check_dt(dt, name: str = "dt") -> float:
    """The sample interval in s as a positive finite float."""
    if is_tracer(dt):
        raise TypeError(f"{name} must be a concrete number of seconds, not a traced value")
    if isinstance(dt, (bool, np.bool_, str, bytes)) or not isinstance(dt, (numbers.Real, np.ndarray)):
        raise TypeError(f"{name} must be a number of seconds (the sample interval, e.g. "
                        f"1 / rate_hz), not {type(dt).__name__} ({dt!r})")
    try:
        f = float(dt)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a single number of seconds, not {dt!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise ValueError(f"{name} = {dt!r} must be a positive, finite sample interval in s "
                         "(e.g. dt = 1 / rate_hz)")
    return f


def check_level(level, name: str = "level", *, closed: bool = False) -> float:
    """A probability strictly inside (0, 1) (``closed=True``: [0, 1], for quantile levels)."""
    if isinstance(level, (bool, np.bool_)) or not isinstance(level, numbers.Real):
        raise TypeError(f"{name} must be a number in (0, 1), e.g. 0.9, not "
                        f"{type(level).__name__} ({level!r})")
    f = float(level)
    ok = (0 <= f <= 1) if closed else (0 < f < 1)
    if not ok:
        span = "[0, 1]" if closed else "(0, 1)"
        raise ValueError(f"{name} = {level!r} must be a probability in {span} (e.g. 0.683 for "
                         "one sigma, 0.9, 0.95)")
    return f


def check_bool(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, not {value!r}")
    return bool(value)


def check_units(units, name: str = "units") -> str | None:
    if units is not None and not isinstance(units, str):
        raise TypeError(f"{name} must be a string such as 'deg/s' or None, not "
                        f"{type(units).__name__}")
    return units


def check_int(value, name: str, *, minimum: int, fix: str = "") -> int:
    """An integer >= `minimum` (bools and floats refused: 1000.0 steps is a typo's sign)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, not {type(value).__name__} ({value!r}); "
                        f"pass int({name})")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name} = {v} must be >= {minimum}" + (f": {fix}" if fix else ""))
    return v


def check_series(y, name: str = "y", *, allow_nan: bool = True) -> np.ndarray:
    """One channel of samples as a 1-D float64 array ((n, 1) is accepted).

    Complex, boolean and object data are refused (a cast would silently drop the imaginary
    part or turn a mask into numbers); infinities are refused; NaN marks a missing sample
    where ``allow_nan`` (the Kalman path skips them), and is refused otherwise.
    """
    if is_tracer(y):
        raise TypeError(f"{name} must be a concrete array (numpy), not a traced value: build the "
                        "likelihood once from the data and trace the parameters")
    arr = np.asarray(y)
    if arr.dtype.kind not in "iuf":
        hint = {"c": " (complex: pass the real part explicitly, y.real)",
                "b": " (a boolean mask?)"}.get(arr.dtype.kind, "")
        raise TypeError(f"{name} must hold real numbers (float or int), not dtype "
                        f"{arr.dtype}{hint}")
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise ValueError(f"{name} has shape {arr.shape}: this is per channel; pass a 1-D series "
                         f"(for several channels: {name}[:, i] for each i)")
    bad = np.isinf(arr) if allow_nan else ~np.isfinite(arr)
    if bad.any():
        where = np.flatnonzero(bad)[:5].tolist()
        what = "infinite" if allow_nan else "NaN or infinite"
        fix = "remove them or replace them by NaN to mark gaps" if allow_nan else \
            "remove or interpolate them"
        raise ValueError(f"{name} has {int(bad.sum())} {what} samples (first at indices "
                         f"{where}); {fix}")
    return arr


def check_one_channel(av, who: str) -> tuple[np.ndarray, np.ndarray]:
    """(tau, avar) of a one-channel AllanVariance whose AVAR is finite and positive."""
    avar = np.asarray(av.avar, dtype=float)
    if avar.ndim != 1:
        raise ValueError(f"{who}: av has {avar.shape[1]} channels; this is per channel: pass "
                         "av.channel(i) for each channel i")
    bad = ~(np.isfinite(avar) & (avar > 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{who}: av.avar must be finite and positive; {int(bad.sum())} value(s) "
                         f"are not (first at tau = {float(av.tau[i]):g} s): is the signal "
                         "constant or stuck?")
    return np.asarray(av.tau, dtype=float), avar
