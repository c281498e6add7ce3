"""The values of the ``noisefit`` command line's arguments: claims, methods, the analyze
arguments argparse cannot check alone; the user error and the exit statuses.

A mistake in what the user asked for is a :class:`UsageError`: one line on stderr, exit status
2 (:data:`EXIT_USAGE`), nothing run or written (the exit statuses are listed in
:mod:`noisefit.cli`). Claims are checked with :func:`noisefit.datasheet.parse_claim` while the
arguments are read, before anything runs. Numerics are imported inside the functions.
"""

from __future__ import annotations

import argparse
import re

__all__ = ["UsageError", "Parser", "METHODS", "EXIT_OK", "EXIT_USAGE", "EXIT_CHANNEL_FAILED",
           "EXIT_INTERRUPTED", "CLAIM_OPS", "parse_claims", "claim_applies", "parse_methods",
           "finish_analyze_args"]

METHODS = ("slope", "lsq", "avar", "kalman", "avar+mdev")
EXIT_OK, EXIT_USAGE, EXIT_CHANNEL_FAILED, EXIT_INTERRUPTED = 0, 2, 3, 130


class UsageError(Exception):
    """A mistake in what the user asked for: reported in one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are :class:`UsageError` (one line, exit status 2)."""

    def error(self, message):  # one line, exit status 2 (argparse's own convention)
        raise UsageError(f"{message} (see '{self.prog} --help')")


_CLAIM_ARG = re.compile(r"^\s*([A-Za-z_]+)\s*(<=|>=|=<|=>|≤|≥|<|>|=)\s*(.+?)\s*$")
#: The comparison characters of a claim (a value without one is not a claim).
CLAIM_OPS = set("<>=≤≥")
# rate units tried for a claim when the data's units are not known yet: one of each kind
_KIND_UNITS = ("deg/s", "m/s^2")


def parse_claims(items, units=None) -> list[tuple[str, str, str]]:
    """``["arw<=2 deg/sqrt(h)", "bias_instability <= 25 deg/h"]`` -> ``[(quantity, claim, text)]``
    in order, duplicates of a quantity kept (claim: the part after the quantity, for
    :func:`noisefit.datasheet.parse_claim`; text: as the user wrote it).

    ``quantity=VALUE UNIT`` means ``<=``. Several claims may share one argument, split by ';'.
    Each is checked now with ``parse_claim`` against `units` (the ``--units`` list) or, when the
    units come from the file later, against each kind of rate unit the quantity applies to; a
    claim that fits none fails with parse_claim's own message.
    """
    from noisefit.datasheet import parse_claim

    candidates = list(dict.fromkeys(units)) if units else list(_KIND_UNITS)
    claims: list[tuple[str, str, str]] = []
    for item in items or []:
        for part in filter(None, (p.strip() for p in item.split(";"))):
            mt = _CLAIM_ARG.match(part)
            if mt is None:
                raise UsageError(f"--claims {part!r}: write QUANTITY<=VALUE UNIT, e.g. 'arw<=2 deg/sqrt(h)'")
            key, op, rest = mt.group(1).lower(), mt.group(2), mt.group(3)
            claim = rest if op == "=" else f"{op} {rest}"
            kinds, first = [], None
            for u in candidates:  # does the quantity apply to data in u at all?
                try:
                    parse_claim(key, 1.0, u)
                    kinds.append(u)
                except ValueError as err:
                    first = first or err
            if not kinds:
                raise UsageError(f"--claims {part!r}: {first}")
            errors = []
            for u in kinds:
                try:
                    parse_claim(key, claim, u)
                    break
                except (ValueError, TypeError) as err:
                    errors.append(err)
            else:
                raise UsageError(f"--claims {part!r}: {errors[0]}")
            claims.append((key, claim, part))
    return claims


def claim_applies(key: str, claim: str, units: str | None) -> bool:
    """Whether the claim ``key claim`` (see :func:`parse_claims`) can be checked on data in `units`."""
    from noisefit.datasheet import parse_claim

    if units is None:
        return False
    try:
        parse_claim(key, claim, units)
    except (ValueError, TypeError):
        return False
    return True


def parse_methods(text: str) -> list[str]:
    """``--method slope,lsq`` -> ``["slope", "lsq"]``, each one of :data:`METHODS`."""
    out = []
    for m in filter(None, (p.strip().lower() for p in text.split(","))):
        if m not in METHODS:
            raise UsageError(f"--method {m!r}: use a comma-separated list of {', '.join(METHODS)}")
        out.append(m)
    if not out:
        raise UsageError("--method is empty: give e.g. slope,lsq,avar")
    return out



def finish_analyze_args(args) -> None:
    """FILE, taken back from --claims if argparse gave it to them, and the claims, parsed and
    checked now (before any analysis)."""
    claims = list(args.claims or [])
    if args.file is None:
        # 'analyze --claims A B file.csv': nargs='+' took the file. Every claim has an operator
        # (<, >, =, ≤, ≥), so the last value without one is the file
        for i in range(len(claims) - 1, -1, -1):
            item = claims[i]
            if not (CLAIM_OPS & set(item)):
                args.file = claims.pop(i)
                break
    if args.file is None:
        raise UsageError("the following arguments are required: FILE (see 'noisefit analyze --help')")
    units = None
    if args.nominal_hz is not None and not (args.data_type == "freq" and args.units == "Hz"):
        raise UsageError("--nominal-hz is for --data-type freq --units Hz")
    kinds = ("adev", "mdev", "tdev", "hdev", "totdev")
    if args.deviations is None:
        args.deviation_kinds = ("adev",) if args.data_type != "rate" else ()
    else:
        args.deviation_kinds = tuple(k.strip().lower() for k in args.deviations.split(",") if k.strip())
        bad = [k for k in args.deviation_kinds if k not in kinds]
        if bad:
            raise UsageError(f"--deviations {bad[0]!r}: use a comma-separated subset of {','.join(kinds)}")
    if args.data_type == "rate" and "avar+mdev" in parse_methods(args.method):
        raise UsageError("--method avar+mdev (the joint ADEV + MDEV posterior) is for clock data: "
                         "add --data-type phase or --data-type freq, or use avar")
    if args.data_type != "rate":
        from noisefit.deviations import FREQ_UNITS, PHASE_UNITS

        table = PHASE_UNITS if args.data_type == "phase" else FREQ_UNITS
        if args.units is not None and args.units not in table:
            raise UsageError(f"--units {args.units!r} is not a {args.data_type} unit; use one of "
                             f"{', '.join(table)}")
        if args.units == "Hz" and args.nominal_hz is None:
            raise UsageError("--units Hz needs --nominal-hz F (the nominal frequency, e.g. 10e6)")
        if claims or args.claim:
            raise UsageError("--claim checks datasheet quantities of gyros and accelerometers; it does "
                             "not apply to --data-type phase/freq")
    elif args.units is not None:
        units = [u.strip() for u in args.units.split(",") if u.strip()]
        from noisefit import units as _units

        for u in units:
            try:
                _units.rate_kind(u)
            except ValueError as err:
                raise UsageError(f"--units {u!r}: {err}") from None
    args.parsed_claims = parse_claims(claims + list(args.claim or []), units)
