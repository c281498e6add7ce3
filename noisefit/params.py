"""The five-term noise model of eq. (14) (Siraya 2020; IEEE Std 952-1997 Annex C).

    AVAR(tau) = 3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2

For rate data in units ``u`` (deg/s, rad/s, m/s^2, g, ...) and time in seconds the parameters
have the units

    Q  quantization           u s          (angle or velocity)
    N  angle random walk      u s^(1/2)    (= noise density, u/sqrt(Hz))
    B  bias instability       u            (flicker coefficient, NOT the ADEV floor)
    K  rate random walk       u s^(-1/2)
    R  rate ramp              u s^(-1)

Datasheets usually quote the bias instability as the minimum of the ADEV curve, which for
pure flicker noise is ``BI_FACTOR * B = sqrt(2 ln2/pi) B = 0.664 B``. Every conversion here
takes a ``bias_convention`` keyword (``"adev_floor"``, the datasheet habit and the default,
or ``"coefficient"``, B itself) so the factor is never applied silently.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any

import jax
import numpy as np

from noisefit import units as _units
from noisefit.quantities import BI_FACTOR, BIAS_CONVENTIONS, DATASHEET, bias_factor  # noqa: F401

NAMES = ("Q", "N", "B", "K", "R")
LONG_NAMES = {
    "Q": "quantization",
    "N": "angle random walk",
    "B": "bias instability",
    "K": "rate random walk",
    "R": "rate ramp",
}


def parse_components(components: str | Iterable[str]) -> tuple[str, ...]:
    """Normalise a component selection (``"QNBKR"``, ``"NK"``, ``["N", "K"]``) to NAMES order."""
    if isinstance(components, str):
        letters = list(components.replace(",", "").replace(" ", ""))
    else:
        try:
            letters = list(components)
        except TypeError:
            raise TypeError("components must be a string such as 'QNBKR' or a list of names") from None
    bad = [c for c in letters if c not in NAMES]
    if bad:
        raise ValueError(f"unknown component(s) {bad} in components={components!r}; "
                         "use letters of 'QNBKR' (Q quantization, N angle random walk, "
                         "B bias instability, K rate random walk, R rate ramp)")
    if not letters:
        raise ValueError("components is empty: give at least one of 'QNBKR'")
    return tuple(n for n in NAMES if n in letters)


@dataclasses.dataclass(frozen=True)
class NoiseParams:
    """Parameters of eq. (14), in the data's rate units ``u`` and seconds (see module docs).

    Frozen and registered as a JAX pytree (the five fields are leaves), so a NoiseParams
    can be passed through ``jax.jit``, ``jax.grad`` and ``jax.vmap``. A field may be ``None``
    for "not identified" (slope reading); :meth:`filled` replaces those with a number.
    """

    Q: Any = 0.0
    N: Any = 0.0
    B: Any = 0.0
    K: Any = 0.0
    R: Any = 0.0

    NAMES = NAMES  # class attribute, not a field

    def __post_init__(self):
        for name in NAMES:
            v = getattr(self, name)
            if isinstance(v, (str, bytes, bool, np.bool_, Mapping, set, frozenset)):
                raise TypeError(f"NoiseParams.{name} must be a number (in the data's rate units "
                                f"and seconds) or None, not {type(v).__name__} ({v!r})")
            if not isinstance(v, (int, float, np.number, np.ndarray, list, tuple, jax.Array)) \
                    or isinstance(v, jax.core.Tracer):
                # None (not identified), tracers, and the placeholders JAX puts in leaves when
                # it rebuilds a pytree (jit lowering, tree_map over abstract values)
                continue
            arr = np.asarray(v)
            if not np.issubdtype(arr.dtype, np.number):
                raise TypeError(f"NoiseParams.{name} must be a number, not {type(v).__name__}")
            if arr.size and not np.all(np.isfinite(arr)):
                raise ValueError(f"NoiseParams.{name} = {v!r} is not finite")
            if arr.size and np.any(arr < 0):
                raise ValueError(f"NoiseParams.{name} = {v!r} is negative: parameters are "
                                 "amplitudes (>= 0), never squared or signed")

    def as_dict(self) -> dict[str, Any]:
        """``{"Q": ..., "N": ..., "B": ..., "K": ..., "R": ...}``."""
        return {n: getattr(self, n) for n in NAMES}

    def replace(self, **changes) -> NoiseParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def filled(self, value: float = 0.0) -> NoiseParams:
        """A copy with every ``None`` (not identified) replaced by `value`."""
        return NoiseParams(**{n: value if v is None else v for n, v in self.as_dict().items()})

    def to_datasheet(self, units: str = "deg/s", *,
                     bias_convention: str = "adev_floor") -> dict[str, tuple[float | None, str]]:
        """The parameters as a datasheet writes them, for data in rate `units`.

        Returns ``{quantity: (value, unit)}``. Gyro (angular `units`): quantization [arcsec],
        arw [deg/sqrt(h)] = 60 N for deg/s, noise_density [deg/s/sqrt(Hz)] = N,
        bias_instability [deg/h], rrw [deg/h/sqrt(h)] = 216000 K for deg/s,
        rate_ramp [deg/h^2] = 3600^2 R for deg/s. Accelerometer (m/s^2, g, mg): quantization
        [m/s], vrw [m/s/sqrt(h)], noise_density [ug/sqrt(Hz)], bias_instability [ug],
        rrw [m/s/h/sqrt(h)], rate_ramp [m/s^2/h].

        `bias_convention`: ``"adev_floor"`` reports the ADEV minimum 0.664 B (what datasheets
        quote), ``"coefficient"`` reports B itself.
        """
        from noisefit.quantities import datasheet_factor, default_unit, quantities_for

        bias_factor(bias_convention)
        out = {}
        for key in quantities_for(units):
            name, factor = datasheet_factor(key, units, bias_convention=bias_convention)
            v = getattr(self, name)
            out[key] = (None if v is None else float(v) * factor, default_unit(key, units))
        return out

    @classmethod
    def from_datasheet(cls, units: str = "deg/s", *, bias_convention: str = "adev_floor",
                       **quantities) -> NoiseParams:
        """Build NoiseParams in rate `units` from datasheet quantities.

        Each quantity is a number in the default unit of :meth:`to_datasheet`, a
        ``(value, unit)`` tuple, or a string ``"0.15 deg/sqrt(h)"``. Keys: quantization,
        arw (or vrw), noise_density, bias_instability, rrw, rate_ramp. A bias instability is
        read as the ADEV floor (0.664 B) unless ``bias_convention="coefficient"``.

        >>> NoiseParams.from_datasheet("deg/s", arw=0.15).N     # 0.15/60 deg/s/sqrt(Hz)
        0.0025
        """
        from noisefit.quantities import datasheet_factor

        bias_factor(bias_convention)
        values: dict[str, float] = {}
        for key, q in quantities.items():
            if key not in DATASHEET:
                raise ValueError(f"unknown datasheet quantity {key!r}; use one of "
                                 f"{', '.join(DATASHEET)}")
            name, ang, lin = DATASHEET[key]
            default = ang if _units.rate_kind(units) == "angular" else lin
            value, unit = _quantity(q, default, key)
            _, factor = datasheet_factor(key, units, unit, bias_convention=bias_convention)
            v = value / factor
            if name in values and not math.isclose(values[name], v, rel_tol=1e-9):
                raise ValueError(f"{key}={q!r} disagrees with another quantity given for {name}")
            values[name] = v
        return cls(**values)


def _quantity(q, default_unit: str | None, key: str) -> tuple[float, str]:
    """Read a number, ``(value, unit)`` or ``"value unit"`` into (value, unit)."""
    if isinstance(q, str):
        parts = q.strip().split(None, 1)
        try:
            value = float(parts[0])
        except (ValueError, IndexError):
            raise ValueError(f"{key}={q!r}: write a number and a unit, e.g. '0.15 deg/sqrt(h)'") from None
        unit = parts[1] if len(parts) > 1 else default_unit
    elif isinstance(q, tuple) and len(q) == 2:
        value, unit = float(q[0]), q[1]
    else:
        value, unit = float(q), default_unit
    if unit is None:
        raise ValueError(f"{key} needs a unit for these data (e.g. ({q}, 'm/s/sqrt(h)'))")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{key}={q!r} must be a finite non-negative number")
    return value, unit


jax.tree_util.register_dataclass(NoiseParams, data_fields=list(NAMES), meta_fields=[])
