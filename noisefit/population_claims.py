"""Datasheet claims about a population of units: the statistic after the quantity.

The forms:

    "arw:typ<=0.3 deg/sqrt(h)"   the population median                   (typ)
    "arw:max<=0.5 deg/sqrt(h)"   the population max_quantile, default 0.95 (max)
    "arw:q99<=0.6 deg/sqrt(h)"   a stated quantile (q99, q95, p99.9, ...)
    "arw:all<=0.5 deg/sqrt(h)"   every unit of this lot
    "arw:new<=0.5 deg/sqrt(h)"   a new unit from the population

``p_holds`` is the posterior probability that the claim holds; the verdict
(:meth:`noisefit.population.PopulationFit.check`) is ``consistent`` if ``p_holds >= level``,
``inconsistent`` if ``p_holds <= 1 - level``, else ``undecided`` (the rule of
:func:`noisefit.check_datasheet`). Each row also gives ``p_new_unit`` (P(a new unit meets the
bound)) and ``fraction_units`` (expected fraction of this lot's units that meet it, with its
interval).
"""

from __future__ import annotations

import operator
import re
from typing import NamedTuple

__all__ = ["PopulationClaim", "parse_population_claim", "claim_quantile", "CLAIM_OPS"]

#: the comparison of a claim's operator, for one unit's claims (noisefit.datasheet) and these
CLAIM_OPS = {"<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt}


class PopulationClaim(NamedTuple):
    """``quantity:stat op value unit``; stat "typ", "max", "q<percent>", "all" or "new"."""

    quantity: str
    stat: str
    text: str  # "op value unit", read by noisefit.datasheet.parse_claim

    def __str__(self) -> str:
        return f"{self.quantity}:{self.stat} {self.text}"


_PCLAIM = re.compile(r"^\s*([A-Za-z_]+)\s*:\s*(typ|max|all|new|[qp]\d+(?:\.\d+)?)\s*(.*)$")


def parse_population_claim(text: str) -> PopulationClaim:
    """Read ``"arw:typ<=0.3 deg/sqrt(h)"`` (the statistics: module docs)."""
    if isinstance(text, PopulationClaim):
        return text
    m = _PCLAIM.match(str(text))
    if m is None:
        raise ValueError(f"population claim {text!r}: write quantity:stat<=value unit, e.g. "
                         "'arw:typ<=0.3 deg/sqrt(h)' (stat typ, max, q99, all or new)")
    return PopulationClaim(m.group(1), m.group(2), m.group(3))


def claim_quantile(stat: str, max_quantile: float) -> float | None:
    """The population quantile a claim statistic is about: typ 0.5, max `max_quantile`, q99
    0.99, ...; None for "all" and "new"."""
    if stat == "typ":
        return 0.5
    if stat == "max":
        return max_quantile
    if stat[0] in "qp":
        q = float(stat[1:]) / 100
        if not 0 < q < 1:
            raise ValueError(f"claim statistic {stat!r}: a percentile in (0, 100)")
        return q
    return None
