"""Datasheet quantities: one home for the mapping between eq. (14)'s parameters and the numbers
a datasheet prints, and for their conversion factors.

For rate data in units ``u`` (deg/s, rad/s, m/s^2, g, ...) the parameters are in the units of
:func:`noisefit.units.param_unit` (Q u s, N u s^1/2, B u, K u s^-1/2, R u s^-1). A datasheet
quotes them as

    quantity          parameter  gyro (angular u)   accelerometer (linear u)
    quantization      Q          arcsec             m/s
    arw / vrw         N          deg/sqrt(h)        m/s/sqrt(h)
    noise_density     N          deg/s/sqrt(Hz)     ug/sqrt(Hz)
    bias_instability  B          deg/h              ug
    rrw               K          deg/h/sqrt(h)      m/s/h/sqrt(h)
    rate_ramp         R          deg/h^2            m/s^2/h

Datasheets usually quote the bias instability as the minimum of the ADEV curve, which for pure
flicker noise is ``BI_FACTOR * B = sqrt(2 ln2 / pi) B = 0.664 B`` (IEEE Std 952-1997 C.1.3).
Every conversion takes ``bias_convention``: ``"adev_floor"`` (that habit, the default) or
``"coefficient"`` (B itself), so the factor is never applied silently. Every conversion is a
pure scale factor.
"""

from __future__ import annotations

import math

from noisefit import units as _units

__all__ = ["BI_FACTOR", "BIAS_CONVENTIONS", "DATASHEET", "bias_factor", "default_unit",
           "has_datasheet",
           "datasheet_factor", "datasheet_values", "quantities_for", "quantity_of"]

BI_FACTOR = math.sqrt(2 * math.log(2) / math.pi)  # ADEV floor of flicker noise / B = 0.6643
BIAS_CONVENTIONS = ("adev_floor", "coefficient")

#: quantity -> (parameter, default unit for angular data, for linear data); None: not used
DATASHEET = {
    "quantization": ("Q", "arcsec", "m/s"),
    "arw": ("N", "deg/sqrt(h)", None),
    "vrw": ("N", None, "m/s/sqrt(h)"),
    "noise_density": ("N", "deg/s/sqrt(Hz)", "ug/sqrt(Hz)"),
    "bias_instability": ("B", "deg/h", "ug"),
    "rrw": ("K", "deg/h/sqrt(h)", "m/s/h/sqrt(h)"),
    "rate_ramp": ("R", "deg/h^2", "m/s^2/h"),
}


def bias_factor(bias_convention: str) -> float:
    """Datasheet bias instability / B: 0.664 for ``"adev_floor"``, 1 for ``"coefficient"``."""
    if bias_convention == "adev_floor":
        return BI_FACTOR
    if bias_convention == "coefficient":
        return 1.0
    raise ValueError(f"bias_convention={bias_convention!r}: use 'adev_floor' (the ADEV minimum, "
                     f"{BI_FACTOR:.4f} B, as datasheets quote it) or 'coefficient' (B itself)")


def default_unit(quantity: str, rate_unit: str) -> str:
    """The datasheet unit of `quantity` for data in `rate_unit` (table above)."""
    if quantity not in DATASHEET:
        raise ValueError(f"unknown datasheet quantity {quantity!r}; use one of {', '.join(DATASHEET)}")
    _, ang, lin = DATASHEET[quantity]
    kind = _units.rate_kind(rate_unit)
    unit = ang if kind == "angular" else lin
    if unit is None:
        other = "vrw" if quantity == "arw" else "arw"
        raise ValueError(f"{quantity} does not apply to {kind} data in {rate_unit}: use {other} "
                         f"(or noise_density)")
    return unit


def datasheet_factor(quantity: str, rate_unit: str, unit: str | None = None, *,
                     bias_convention: str = "adev_floor") -> tuple[str, float]:
    """``(parameter name, factor)`` with ``datasheet value in unit = factor * parameter``.

    `unit` defaults to the quantity's datasheet unit; for ``bias_instability`` the factor
    includes ``BI_FACTOR`` with ``bias_convention="adev_floor"``.
    Example: ``datasheet_factor("arw", "deg/s") == ("N", 60.0)``.
    """
    if quantity not in DATASHEET:
        raise ValueError(f"unknown datasheet quantity {quantity!r}; use one of {', '.join(DATASHEET)}")
    target = default_unit(quantity, rate_unit) if unit is None else unit
    name = DATASHEET[quantity][0]
    factor = float(_units.convert(1.0, _units.param_unit(name, rate_unit), target))
    if name == "B":
        factor *= bias_factor(bias_convention)
    return name, factor


def has_datasheet(units) -> bool:
    """True for gyro or accelerometer rate units, the ones with datasheet quantities; False
    for None and for clock data (fractional frequency, units "1")."""
    if units is None:
        return False
    try:
        _units.rate_kind(units)
    except ValueError:
        return False
    return True


def quantities_for(rate_unit: str) -> list[str]:
    """The datasheet quantities that apply to data in `rate_unit`, in parameter order."""
    kind = _units.rate_kind(rate_unit)
    return [q for q, (_, ang, lin) in DATASHEET.items() if (ang if kind == "angular" else lin)]


def quantity_of(name: str, rate_unit: str) -> str:
    """The one datasheet quantity a table shows for parameter `name` (N: arw or vrw)."""
    kind = _units.rate_kind(rate_unit)
    for q, (n, ang, lin) in DATASHEET.items():
        if n == name and q != "noise_density" and (ang if kind == "angular" else lin):
            return q
    raise ValueError(f"unknown parameter {name!r}; expected one of Q, N, B, K, R")


def datasheet_values(name: str, value, lo, hi, units: str, *, bias_convention: str = "adev_floor"):
    """(quantity, value, lo, hi, unit) of parameter `name` as a datasheet writes it, for data
    in rate `units`. ``None`` and NaN stay ``None``."""
    quantity = quantity_of(name, units)
    _, factor = datasheet_factor(quantity, units, bias_convention=bias_convention)

    def conv(v):
        if v is None or not math.isfinite(float(v)):
            return None
        return float(v) * factor

    return quantity, conv(value), conv(lo), conv(hi), default_unit(quantity, units)
