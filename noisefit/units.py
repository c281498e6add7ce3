"""Unit strings as users write them, and conversions between them.

A unit string is parsed into a scale factor to SI and a dimension vector over
(angle, length, time). Rate data are in a rate unit ``u`` such as ``deg/s``, ``rad/s``,
``m/s^2``, ``g`` or ``mg``; the noise parameters then carry the units of
:func:`param_unit` (Q u*s, N u*sqrt(s), B u, K u/sqrt(s), R u/s), and any datasheet unit of
the same dimension converts with :func:`convert`::

    >>> convert(0.15, "deg/sqrt(h)", "deg/s/sqrt(Hz)")      # ARW -> noise density
    0.0025

Grammar: products and quotients of base units (``*``, ``/``, left to right), powers
(``^`` or ``**``, also ``^-1``, ``^1.5``), ``sqrt(...)`` or ``rt``, and parentheses.
Acceleration in units of standard gravity (``g``, ``mg``, ``ug``) uses g0 = 9.80665 m/s^2.
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple

G0 = 9.80665  # standard gravity, m/s^2 (CGPM 1901)

# base name -> (SI scale, (angle, length, time) exponents)
_BASE = {
    "rad": (1.0, (1, 0, 0)),
    "mrad": (1e-3, (1, 0, 0)),
    "urad": (1e-6, (1, 0, 0)),
    "deg": (math.pi / 180, (1, 0, 0)),
    "arcmin": (math.pi / 180 / 60, (1, 0, 0)),
    "arcsec": (math.pi / 180 / 3600, (1, 0, 0)),
    "mdeg": (math.pi / 180e3, (1, 0, 0)),
    "m": (1.0, (0, 1, 0)),
    "cm": (1e-2, (0, 1, 0)),
    "mm": (1e-3, (0, 1, 0)),
    "um": (1e-6, (0, 1, 0)),
    "g": (G0, (0, 1, -2)),
    "mg": (G0 * 1e-3, (0, 1, -2)),
    "ug": (G0 * 1e-6, (0, 1, -2)),
    "s": (1.0, (0, 0, 1)),
    "ms": (1e-3, (0, 0, 1)),
    "min": (60.0, (0, 0, 1)),
    "h": (3600.0, (0, 0, 1)),
    "hz": (1.0, (0, 0, -1)),
}
_ALIASES = {
    "°": "deg", "degree": "deg", "degrees": "deg", "radian": "rad", "radians": "rad",
    "sec": "s", "second": "s", "seconds": "s", "hr": "h", "hour": "h", "hours": "h",
    "µg": "ug", "μg": "ug", "micro-g": "ug", "milli-g": "mg", "µrad": "urad", "μrad": "urad",
    "µm": "um", "μm": "um", "''": "arcsec", '"': "arcsec",
}
_SHORTHAND = {"dps": "deg/s", "rps": "rad/s", "dph": "deg/h"}

_TOKEN = re.compile(r"\s*(sqrt|rt|\*\*|[()*/^]|[-+]?\d+(?:\.\d*)?|[A-Za-z°µμ'\"-]+)")


class Unit(NamedTuple):
    """A parsed unit: ``value_in_SI = value * scale``; ``dims`` = (angle, length, time) powers."""

    scale: float
    dims: tuple[float, float, float]
    text: str

    def __mul__(self, other: Unit) -> Unit:  # type: ignore[override]
        return Unit(self.scale * other.scale,
                    tuple(a + b for a, b in zip(self.dims, other.dims)),
                    f"{self.text}*{other.text}")

    def __truediv__(self, other: Unit) -> Unit:
        return Unit(self.scale / other.scale,
                    tuple(a - b for a, b in zip(self.dims, other.dims)),
                    f"{self.text}/{other.text}")

    def __pow__(self, p: float) -> Unit:  # type: ignore[override]
        return Unit(self.scale**p, tuple(a * p for a in self.dims), f"({self.text})^{p:g}")


def parse(text: str) -> Unit:
    """Parse a unit string such as ``"deg/h/sqrt(h)"`` or ``"ug/sqrt(Hz)"``.

    Raises ``ValueError`` naming the unit and the unknown piece.
    """
    if not isinstance(text, str):
        raise TypeError(f"a unit must be a string such as 'deg/s', not {type(text).__name__}")
    src = _SHORTHAND.get(text.strip().lower(), text.strip())
    src = src.replace("√", "sqrt").replace("²", "^2").replace("³", "^3")
    tokens = []
    pos = 0
    while pos < len(src):
        mt = _TOKEN.match(src, pos)
        if mt is None:
            raise ValueError(f"cannot read unit {text!r} at {src[pos:]!r}; write e.g. 'deg/s', "
                             "'deg/sqrt(h)', 'm/s^2', 'ug/sqrt(Hz)'")
        tokens.append(mt.group(1))
        pos = mt.end()
    tokens = ["^" if t == "**" else t for t in tokens]
    unit, rest = _expr(tokens, text)
    if rest:
        raise ValueError(f"cannot read unit {text!r}: unexpected {''.join(rest)!r}")
    return Unit(unit.scale, unit.dims, text)


def _expr(tokens: list[str], text: str) -> tuple[Unit, list[str]]:
    unit, tokens = _power(tokens, text)
    while tokens and tokens[0] in "*/":
        op, tokens = tokens[0], tokens[1:]
        rhs, tokens = _power(tokens, text)
        unit = unit * rhs if op == "*" else unit / rhs
    return unit, tokens


def _power(tokens: list[str], text: str) -> tuple[Unit, list[str]]:
    unit, tokens = _atom(tokens, text)
    if tokens and tokens[0] == "^":
        if len(tokens) < 2:
            raise ValueError(f"cannot read unit {text!r}: '^' needs a number after it")
        try:
            p = float(tokens[1])
        except ValueError:
            raise ValueError(f"cannot read unit {text!r}: power {tokens[1]!r} is not a number") from None
        unit, tokens = unit**p, tokens[2:]
    return unit, tokens


def _atom(tokens: list[str], text: str) -> tuple[Unit, list[str]]:
    if not tokens:
        raise ValueError(f"cannot read unit {text!r}: it ends where a unit was expected")
    tok, tokens = tokens[0], tokens[1:]
    if tok in ("sqrt", "rt"):
        if tokens and tokens[0] == "(":
            inner, tokens = _group(tokens, text)
        else:
            inner, tokens = _atom(tokens, text)
        return inner**0.5, tokens
    if tok == "(":
        return _group(["("] + tokens, text)
    if tok == "1":
        return Unit(1.0, (0, 0, 0), "1"), tokens
    name = _ALIASES.get(tok, tok)
    key = name if name in _BASE else name.lower()
    if key == "hz" or key in _BASE:
        scale, dims = _BASE[key]
        return Unit(scale, dims, tok), tokens
    raise ValueError(f"unknown unit {tok!r} in {text!r}; known: {', '.join(sorted(_BASE))}")


def _group(tokens: list[str], text: str) -> tuple[Unit, list[str]]:
    unit, tokens = _expr(tokens[1:], text)
    if not tokens or tokens[0] != ")":
        raise ValueError(f"cannot read unit {text!r}: a '(' is not closed")
    return unit, tokens[1:]


def convert(value, from_unit: str, to_unit: str):
    """Convert `value` from `from_unit` to `to_unit`; ``ValueError`` if their dimensions differ."""
    a, b = parse(from_unit), parse(to_unit)
    if not all(math.isclose(x, y, abs_tol=1e-12) for x, y in zip(a.dims, b.dims)):
        raise ValueError(f"cannot convert {from_unit!r} to {to_unit!r}: they measure different "
                         f"things (dimensions {_dims_text(a.dims)} and {_dims_text(b.dims)})")
    return value * (a.scale / b.scale)


def _dims_text(dims) -> str:
    names = ("angle", "length", "time")
    parts = [f"{n}^{d:g}" for n, d in zip(names, dims) if abs(d) > 1e-12]
    return "*".join(parts) or "1"


def rate_kind(rate_unit: str) -> str:
    """``"angular"`` for deg/s-like units, ``"linear"`` for m/s^2-like units.

    Raises ``ValueError`` for a unit that is not a rate of angle or an acceleration.
    """
    u = parse(rate_unit)
    if _same(u.dims, (1, 0, -1)):
        return "angular"
    if _same(u.dims, (0, 1, -2)):
        return "linear"
    raise ValueError(f"units={rate_unit!r} is not a rate unit: use an angular rate such as 'deg/s', "
                     "'rad/s', 'deg/h' or an acceleration such as 'm/s^2', 'g', 'mg'")


def _same(a, b) -> bool:
    return all(math.isclose(x, y, abs_tol=1e-12) for x, y in zip(a, b))


_PARAM_SUFFIX = {"Q": "*s", "N": "*sqrt(s)", "B": "", "K": "/sqrt(s)", "R": "/s"}


def _extra_field_unit(field: str, u: str) -> str:
    """Unit of a field of a term beyond eq. (14) (``GaussMarkov.sigma`` u, ``.Tc`` s,
    ``Sinusoid.A`` u, ``.f0`` Hz, ``LowPass.a`` 1, ``FlickerPM.h1`` u^2 s^2)."""
    return {"sigma": u, "A": u, "Tc": "s", "f0": "Hz", "a": "1",
            "h1": f"({u})^2 s^2"}.get(field, "")


def param_unit(name: str, rate_unit: str) -> str:
    """The unit of parameter `name` for data in `rate_unit`: Q, N, B, K, R (e.g.
    ``'(deg/s)*sqrt(s)'`` for N), or a dotted parameter of a term beyond eq. (14) such as
    ``'GaussMarkov.Tc'`` (``'s'``; "" for a field without a unit table entry)."""
    if "." in name:
        return _extra_field_unit(name.split(".", 1)[1], rate_unit)
    if name not in _PARAM_SUFFIX:
        raise ValueError(f"unknown parameter {name!r}; expected one of Q, N, B, K, R or a "
                         "term's dotted parameter such as 'GaussMarkov.Tc'")
    suffix = _PARAM_SUFFIX[name]
    return f"({rate_unit}){suffix}" if suffix else rate_unit
