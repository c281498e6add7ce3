"""The ``noisefit`` command line.

    noisefit demo [--kalman] [--out DIR] [--seed S] [--quick] [--quiet]
    noisefit analyze FILE [--column C ...] [--rate HZ | --dt S | --time-column T] [--units U]
                     [--time-units s|ms|us|ns] [--gaps error|nan]
                     [--data-type rate|phase|freq] [--tau0 S] [--nominal-hz F]
                     [--deviations adev,mdev,tdev,hdev,totdev]
                     [--method slope,lsq,avar,kalman] [--claim CLAIM ...] [--out DIR] [--seed S]
    noisefit simulate [--params P] --rate HZ --duration S --out FILE [--units U] [--seed S]

Exit status:

* 0: done;
* 2: a user error (a missing file, an unknown column, no sampling rate, a malformed claim, a
  simulation too large for this machine): one line on stderr, ``noisefit <command>: error:
  ...``, no traceback, nothing analysed or written;
* 3: ``analyze`` of several channels where some could not be analysed (a constant channel,
  too few samples): each is named with its reason on stderr, the others are analysed and
  written (the report lists the failures); 3 also when none could be analysed (then nothing
  is written);
* 130: interrupted (Ctrl-C); 1: an internal error (a traceback: please report it).

Claims: ``--claim CLAIM`` (repeat it) is the form that cannot swallow the file name;
``--claims CLAIM [CLAIM ...]`` is kept, and when FILE is not given before it, the last of its
values without a comparison operator (every claim has one) is taken as FILE. Each claim is checked by
:func:`noisefit.datasheet.parse_claim` while the arguments are read, before anything runs;
claims on one quantity in different units (``bias_instability<=25 deg/h`` for the gyros,
``bias_instability<=0.2 mg`` for the accelerometers) are all kept, each applied to the
channels whose units it fits.

Clock data: ``--data-type phase`` (a time error in s, or ``--units ns``/``ps``) or ``freq``
(fractional frequency, or ``--units ppm``/``ppb``, or ``--units Hz --nominal-hz 10e6``), with
``--tau0`` (the same as ``--dt``). The Allan variance is then that of the fractional frequency
(it equals Stable32's overlapping ADEV on the phase) and the fits are in fractional frequency
("1"); ``--deviations`` adds the Stable32 tables (tau, N, alpha, sigma, min, max at 68.3%) of
the named deviations (default adev for clock data) to the report and results.json.

Output files are written atomically (:mod:`noisefit._files`); earlier results in ``--out``
and a symbolic link in the way (replaced by a plain file, its target untouched) are stated
on stderr. Progress (status lines and the sampler's bar) is shown unless ``--quiet``.

The numerics (numpy, JAX, numba, pandas, matplotlib) are imported inside the commands, after
the arguments are parsed, so ``noisefit --help`` answers at once.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
import warnings
from pathlib import Path

__all__ = ["main", "DEMO_TRUTH", "demo_truth"]

# The embedded demo sensor: a consumer MEMS gyro, datasheet values (gyro units deg/s).
DEMO_TRUTH = dict(arw=0.3, bias_instability=5.0, rrw=10.0, quantization=1.0)
DEMO_UNITS = "deg/s"
DEMO_RATE = 100.0
DEMO_DURATION = 3600.0
QUICK_DURATION = 900.0
METHODS = ("slope", "lsq", "avar", "kalman")
EXIT_OK, EXIT_USAGE, EXIT_CHANNEL_FAILED, EXIT_INTERRUPTED = 0, 2, 3, 130
# simulate: bytes of working memory per output sample (the (c, n) float64 build array, one
# component's draws, the flicker FFT batch and the transposed result)
_SIM_BYTES_PER_SAMPLE = 4 * 8


class UsageError(Exception):
    """A mistake in what the user asked for: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (argparse's own convention)
        raise UsageError(f"{message} (see '{self.prog} --help')")


def demo_truth():
    """The demo sensor's NoiseParams in deg/s (ARW 0.3 deg/sqrt(h), BI 5 deg/h as the ADEV floor,
    RRW 10 deg/h/sqrt(h), quantization 1 arcsec, no ramp)."""
    from noisefit.params import NoiseParams

    return NoiseParams.from_datasheet(DEMO_UNITS, **DEMO_TRUTH)


# ----------------------------------------------------------------------------------------------
# argument parsing helpers

_CLAIM_ARG = re.compile(r"^\s*([A-Za-z_]+)\s*(<=|>=|=<|=>|≤|≥|<|>|=)\s*(.+?)\s*$")
_CLAIM_OPS = set("<>=≤≥")
# rate units tried for a claim when the data's units are not known yet: one of each kind
_KIND_UNITS = ("deg/s", "m/s^2")


def _parse_claims(items, units=None) -> list[tuple[str, str, str]]:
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


def _claim_applies(key: str, claim: str, units: str | None) -> bool:
    from noisefit.datasheet import parse_claim

    if units is None:
        return False
    try:
        parse_claim(key, claim, units)
    except (ValueError, TypeError):
        return False
    return True


def _parse_params(text: str | None, units: str):
    """``--params`` for simulate: rate-unit letters (``N=0.005,K=1e-5``) and/or datasheet
    quantities with optional units (``arw=0.3,bias_instability=5 deg/h``)."""
    from noisefit.params import NAMES, NoiseParams
    from noisefit.quantities import DATASHEET as _DATASHEET

    if text is None:
        return NoiseParams.from_datasheet(units, **DEMO_TRUTH) if units == DEMO_UNITS else None
    letters, sheet = {}, {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep:
            raise UsageError(f"--params {part!r}: write NAME=VALUE, e.g. 'N=0.005' or 'arw=0.3'")
        if key in NAMES:
            try:
                letters[key] = float(value)
            except ValueError:
                raise UsageError(f"--params {part!r}: {value!r} is not a number (rate units)") from None
        elif key.lower() in _DATASHEET:
            sheet[key.lower()] = value.strip()
        else:
            raise UsageError(f"--params {part!r}: unknown name {key!r}; use Q, N, B, K, R (rate units) "
                             f"or {', '.join(_DATASHEET)}")
    params = NoiseParams.from_datasheet(units, **sheet) if sheet else NoiseParams()
    clash = [k for k in letters if getattr(params, k)]
    if clash:
        raise UsageError(f"--params gives {clash} twice (as a letter and as a datasheet quantity)")
    return params.replace(**letters)


def _methods(text: str) -> list[str]:
    out = []
    for m in filter(None, (p.strip().lower() for p in text.split(","))):
        if m not in METHODS:
            raise UsageError(f"--method {m!r}: use a comma-separated list of {', '.join(METHODS)}")
        out.append(m)
    if not out:
        raise UsageError("--method is empty: give e.g. slope,lsq,avar")
    return out


# ----------------------------------------------------------------------------------------------
# the pipeline shared by demo and analyze

class _Log:
    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, text: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {text}", file=sys.stderr, flush=True)


def _fit_channel(name, y, dt, units, methods, *, components, seed, quick, progress, log, claims,
                 truth=None, data_type="rate", deviations=(), outliers="report"):
    """AVAR and every requested method for one channel -> ChannelReport. `claims`: the list of
    :func:`_parse_claims`; those that do not fit the channel's units are noted, not checked."""
    import numpy as np

    import noisefit as nf
    from noisefit.report import ChannelReport

    tables, notes = [], []
    found = None
    if data_type == "rate" and outliers in ("report", "mask"):
        from noisefit.outliers import detect_outliers, mask_outliers

        try:
            found = detect_outliers(y, dt)
        except ValueError as err:
            notes.append(f"outlier detection not run: {err}")
        if found is not None:
            text = "outliers: " + found.summary()
            if found.count:
                shown = ", ".join(f"{t:.6g}" for t in found.times[:8])
                text += f"; times (s) {shown}{' ...' if found.count > 8 else ''}"
                if outliers == "mask":
                    y = mask_outliers(y, found)
                    text += (f"; MASKED: {found.count} samples set to NaN gaps (--outliers mask), "
                             "windows holding one are skipped by allan_variance")
                else:
                    text += "; kept in the data (--outliers mask masks them as NaN gaps)"
            notes.append(text)
    log(f"{name}: Allan variance of {y.shape[0]} samples")
    if data_type == "rate":
        av = nf.allan_variance(y, dt, units=units)
    else:  # load gave s or fractional frequency
        av = nf.allan_variance(y, dt, data_type=data_type)
        units = av.units
    if deviations:
        from noisefit.deviations import deviation

        if not np.all(np.isfinite(y)):
            notes.append(f"deviations {', '.join(deviations)} not computed: the record has gaps")
        else:
            log(f"{name}: deviations {', '.join(deviations)}")
            kind_of = "freq" if data_type == "rate" else data_type
            for k in deviations:
                tables.append(deviation(y, dt, kind=k, data_type=kind_of, taus="octave"))
    results = []
    auto = str(components).strip().lower() == "auto"
    five = "QNBKR" if auto else components
    post_kw = dict(seed=seed, progress=progress, components=components)
    if quick:
        post_kw["max_steps"] = 3000
    for m in methods:
        if m == "slope":
            log(f"{name}: slope reading")
            results.append(nf.slope_fit(av, components=five))
        elif m == "lsq":
            log(f"{name}: least squares")
            results.append(nf.lsq_fit(av, components=five))
        elif m == "avar":
            log(f"{name}: AVAR posterior: optimisation and JIT compilation first (tens of seconds on "
                "first use), then sampling")
            results.append(nf.avar_posterior(av, **post_kw))
        elif m == "kalman":
            log(f"{name}: Kalman posterior: optimisation and JIT compilation first (tens of seconds "
                "on first use), then sampling")
            results.append(nf.kalman_posterior(y, dt, units=units, **{**post_kw, "components": five}))
    checks = []
    if claims:
        if units is None:
            raise UsageError("--claims needs the data's units: pass --units (e.g. --units deg/s)")
        import pandas as pd

        from noisefit.datasheet import check_datasheet

        applicable = []
        for key, claim, text in claims:
            if _claim_applies(key, claim, units):
                applicable.append((key, claim))
            else:
                kind = nf.units.rate_kind(units)
                notes.append(f"claim {text} does not apply to {kind} data in {units}: not checked on {name}")
        if applicable:
            for r in results:  # one claim a call: claims on one quantity must not collide
                checks.append(pd.concat([check_datasheet(r, **{key: claim}) for key, claim in applicable]))
    notes.extend(_model_notes(results))
    return ChannelReport(name=name, av=av, results=tuple(results), truth=truth, checks=tuple(checks),
                         notes=tuple(notes), deviations=tuple(tables),
                         outliers=None if found is None else (found, outliers == "mask"))


def _model_notes(results) -> list[str]:
    """One line per result: the model it fitted (and why, for "auto") and the taus where its
    predictive check flags misfit; printed and shown in the report."""
    from noisefit.avar_model import is_model_fit
    from noisefit.results import misfit_taus

    out = []
    for r in results:
        fit = getattr(r, "fit", None)
        if is_model_fit(fit):
            why = "; ".join(f"{s.model}: {s.reason}" for s in fit.selection if s.accepted)
            out.append(f"{r.method}: model {fit.model}" + (f" (chosen: {why})" if why else ""))
        if getattr(r, "predictive", None) is None:
            continue
        bad = misfit_taus(r)
        n = len(r.predictive.check())
        out.append(f"{r.method}: predictive check " + ("passes at every tau" if bad.size == 0 else
                   f"MISFIT at {bad.size} of {n} taus: " + ", ".join(f"{t:.4g}" for t in bad) + " s"))
    return out


def _unusable(y) -> str | None:
    """Why a channel cannot be analysed before any numerics run, or None."""
    import numpy as np

    finite = y[np.isfinite(y)]
    if finite.size < 3:
        return f"only {finite.size} finite samples"
    lo, hi = float(finite.min()), float(finite.max())
    if lo == hi:
        return f"constant: every sample is {lo:g} (a stuck or disconnected sensor?)"
    return None


def _print_channel(ch, truth=None) -> None:
    import pandas as pd

    from noisefit.report import datasheet_table, has_datasheet_units, rate_table

    table = (datasheet_table(ch.results, truth=truth, units=ch.units) if has_datasheet_units(ch.units)
             else rate_table(ch.results, truth=truth))
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.max_colwidth", 40):
        print(f"\n== {ch.name} ({ch.units or 'units not given'}) ==")
        print(table.to_string())
        if ch.checks:
            print("\ndatasheet claims (posteriors: p = P(claim holds | data), consistent if p >= 0.95, "
                  "inconsistent if p <= 0.05; classic fits: from their intervals)")
            print(claims_table(ch.checks).to_string())
        for d in ch.deviations:
            print(f"\n{d.kind} (Stable32 table, {d.units}, min/max at 68.3%)")
            print(d.to_frame().to_string(index=False, float_format=lambda v: f"{v:.4e}"))
        for note in ch.notes:
            print(f"note: {note}")


def claims_table(checks):
    """check_datasheet tables of several results side by side: one row per claim (claims on one
    quantity in different units are separate rows), one column per method with the verdict
    (and p for posteriors)."""
    import pandas as pd

    rows: dict[tuple, dict] = {}
    for check in checks:
        for quantity, r in check.iterrows():
            row = rows.setdefault((quantity, str(r["claim"])), {"claim": r["claim"]})
            p = r["p_holds"]
            row[r["method"]] = r["verdict"] + ("" if pd.isna(p) else f" (p={p:.2f})")
    frame = pd.DataFrame(list(rows.values()), index=[q for q, _ in rows])
    frame.index.name = "quantity"
    return frame


def _check_out(out: Path) -> Path:
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    return out


_REPORT_FILES = ("report.html", "results.json", "imu.yaml")
_REPORT_GLOBS = ("adev_*.png", "corner_*.png")


def _prepare_out(out: Path) -> None:
    """Before the report is written into `out`: say on stderr that earlier results are
    overwritten, and replace symbolic links among the report's file names by nothing (the
    report then writes plain files; the links' targets are left untouched), saying so."""
    if not out.is_dir():
        return
    found = [out / n for n in _REPORT_FILES if (out / n).exists() or (out / n).is_symlink()]
    for pattern in _REPORT_GLOBS:
        found.extend(sorted(out.glob(pattern)))
    if not found:
        return
    for p in found:
        if p.is_symlink():
            target = os.readlink(p)
            p.unlink()
            print(f"noisefit: note: {p} was a symbolic link to {target}: it is replaced by a plain file, "
                  "the target is untouched", file=sys.stderr)
    shown = ", ".join(p.name for p in found[:4]) + (f" and {len(found) - 4} more" if len(found) > 4 else "")
    print(f"noisefit: note: --out {out} holds earlier results ({shown}): overwriting them",
          file=sys.stderr)


# ----------------------------------------------------------------------------------------------
# commands

def _cmd_demo(args) -> int:
    import noisefit as nf
    from noisefit.report import write_report

    log = _Log(args.quiet)
    out = _check_out(Path(args.out))
    truth = demo_truth()
    duration = QUICK_DURATION if args.quick else DEMO_DURATION
    n = int(round(duration * DEMO_RATE))
    dt = 1.0 / DEMO_RATE
    log(f"simulating {duration / 3600:g} h of a {DEMO_RATE:g} Hz MEMS gyro (seed {args.seed}): "
        + ", ".join(f"{k} {v:g}" for k, v in DEMO_TRUTH.items()))
    y = nf.simulate(truth, n, dt, seed=args.seed)
    methods = ["slope", "lsq", "avar"] + (["kalman"] if args.kalman else [])
    claims = [("arw", "<= 0.35 deg/sqrt(h)", "arw<=0.35 deg/sqrt(h)"),
              ("bias_instability", "<= 4 deg/h", "bias_instability<=4 deg/h")]
    ch = _fit_channel("gyro", y, dt, DEMO_UNITS, methods, components="QNBKR", seed=args.seed,
                      quick=args.quick, progress=args.progress, log=log, claims=claims, truth=truth)
    meta = {"command": "noisefit " + " ".join(args.argv),
            "data": f"simulated, {n} samples at {DEMO_RATE:g} Hz",
            "truth": ", ".join(f"{k} = {v:g}" for k, v in DEMO_TRUTH.items()) + " (datasheet units)",
            "seed": args.seed}
    _prepare_out(out)
    path = write_report(out, [ch], title="noisefit demo: a simulated MEMS gyro", meta=meta)
    _print_channel(ch, truth)
    print(f"\nreport: {path}  ({time.perf_counter() - log.t0:.0f} s)")
    return 0


def _cmd_analyze(args) -> int:
    import noisefit as nf
    from noisefit.report import write_report

    log = _Log(args.quiet)
    methods = _methods(args.method)
    units = args.units
    if units is not None and "," in units:
        units = [u.strip() for u in units.split(",")]
    claims = args.parsed_claims
    out = _check_out(Path(args.out))
    columns = None
    if args.column:
        columns = [c for item in args.column for c in item.split(",") if c.strip()]
        columns = [int(c) if c.strip().lstrip("-").isdigit() else c.strip() for c in columns]
    log(f"reading {args.file}")
    clock = args.data_type != "rate"
    if clock and isinstance(units, list):
        raise UsageError("--units for --data-type phase/freq is one unit for every column")
    try:
        rec = nf.load(args.file, column=columns, rate=args.rate, dt=args.dt, time_column=args.time_column,
                      units=units, topic=args.topic, nonuniform=args.nonuniform, time_units=args.time_units,
                      gaps=args.gaps, data_type=args.data_type, nominal_hz=args.nominal_hz)
    except TypeError as err:  # load's documented TypeError: a column of complex or object data
        raise UsageError(str(err)) from None
    y = rec.y[:, None] if rec.y.ndim == 1 else rec.y
    meta = {"command": "noisefit " + " ".join(args.argv), "data": str(rec.source),
            "columns": ", ".join(rec.columns), "dt": f"{rec.dt:g} s", "seed": args.seed}
    if rec.n_missing:
        longest = max(length for _, length in rec.gaps)
        text = (f"{rec.n_missing} of {rec.n_samples} samples missing in {len(rec.gaps)} gaps "
                f"(longest {longest} samples, first at index {rec.gaps[0][0]})")
        log(text)
        meta["missing samples"] = text
    if claims:
        missing = [c for c, u in zip(rec.columns, rec.column_units) if u is None]
        if missing:
            raise UsageError(f"--claims needs the units of columns {missing}: pass --units (e.g. deg/s)")
        for key, claim, text in claims:  # before any analysis: a claim no channel can check
            if not any(_claim_applies(key, claim, u) for u in rec.column_units):
                raise UsageError(f"--claims {text!r} applies to none of the channels (units "
                                 f"{sorted(set(map(str, rec.column_units)))})")
    channels, failed = [], []
    for i, name in enumerate(rec.columns):
        reason = _unusable(y[:, i])
        if reason is None:
            try:
                channels.append(_fit_channel(name, y[:, i], rec.dt, rec.column_units[i], methods,
                                             components=args.components, seed=args.seed, quick=args.quick,
                                             progress=args.progress, log=log, claims=claims,
                                             data_type=rec.data_type, deviations=args.deviation_kinds,
                                             outliers=args.outliers))
                continue
            except ValueError as err:  # the documented error of a series that cannot be fitted
                if type(err).__name__ == "LinAlgError" and err.__class__.__module__.startswith("numpy"):
                    reason = f"numerical failure ({err})"
                else:
                    reason = " ".join(str(err).split()) or type(err).__name__
        failed.append((name, reason))
        print(f"noisefit analyze: error: channel {name!r} not analysed: {reason}", file=sys.stderr)
    if not channels:
        print(f"noisefit analyze: error: no channel could be analysed; nothing written to {out}",
              file=sys.stderr)
        return EXIT_CHANNEL_FAILED
    if failed:
        meta["channels not analysed"] = "; ".join(f"{n}: {r}" for n, r in failed)
    _prepare_out(out)
    path = write_report(out, channels, title=f"noisefit: {Path(args.file).name}", meta=meta)
    for ch in channels:
        _print_channel(ch)
    print(f"\nreport: {path}  ({time.perf_counter() - log.t0:.0f} s)")
    if failed:
        print(f"noisefit analyze: error: {len(failed)} of {len(rec.columns)} channels not analysed "
              f"({', '.join(n for n, _ in failed)}); the others are in {path}", file=sys.stderr)
        return EXIT_CHANNEL_FAILED
    return EXIT_OK


def _available_memory() -> int | None:
    """Bytes of memory available now (Linux MemAvailable), else the physical memory, else None."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _size(nbytes: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if nbytes < 1024 or unit == "PiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    return f"{nbytes:.3g} PiB"


_SERIES_SUFFIXES = (".csv", ".csv.gz", ".tsv", ".txt", ".parquet", ".npz", ".npy")


def _cmd_simulate(args) -> int:
    from noisefit import units as _units

    try:
        _units.rate_kind(args.units)
    except ValueError as err:
        raise UsageError(f"--units: {err}") from None
    params = _parse_params(args.params, args.units)
    if params is None:
        raise UsageError(f"--params is needed for units {args.units!r} (the default sensor is a deg/s gyro)")
    if not (args.rate > 0 and math.isfinite(args.rate)):
        raise UsageError(f"--rate {args.rate}: give a positive rate in Hz")
    if not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration {args.duration}: give a positive duration in s")
    if args.channels is not None and args.channels < 1:
        raise UsageError(f"--channels {args.channels}: give 1 or more")
    out = Path(args.out)
    suffix = "".join(out.suffixes[-2:]).lower()
    if not suffix.endswith(_SERIES_SUFFIXES):
        raise UsageError(f"--out {out}: use .csv, .csv.gz, .tsv, .txt, .npz, .npy or .parquet")
    if not out.parent.exists():
        raise UsageError(f"--out {out}: the folder {out.parent} does not exist")
    dt = 1.0 / args.rate
    n = int(round(args.duration * args.rate))
    if n < 3:
        raise UsageError(f"--duration {args.duration} s at {args.rate} Hz gives {n} samples: too few")
    c = args.channels or 1
    need = n * c * _SIM_BYTES_PER_SAMPLE
    avail = _available_memory()
    if avail is not None and need > 0.8 * avail:
        most = int(0.8 * avail // (c * _SIM_BYTES_PER_SAMPLE))
        raise UsageError(f"--rate {args.rate:g} Hz for --duration {args.duration:g} s is {n:.4g} samples"
                         + (f" x {c} channels" if c > 1 else "") + f": simulating them needs about "
                         f"{_size(need)} of memory ({_SIM_BYTES_PER_SAMPLE} bytes a sample) and this "
                         f"machine has {_size(avail)} available; lower --rate or --duration (at most "
                         f"about {most:.3g} samples here, e.g. --duration {most / args.rate / c:.4g})")
    import noisefit as nf

    y = nf.simulate(params, n, dt, seed=args.seed, channels=args.channels)
    _write_series(out, y, dt, args.units)
    if not args.quiet:
        print(f"wrote {out}: {n} samples at {args.rate:g} Hz in {args.units}, "
              + ", ".join(f"{k}={v:.4g}" for k, v in params.as_dict().items() if v), file=sys.stderr)
    return EXIT_OK


def _announce_replace(path: Path) -> None:
    from noisefit._files import Replaced, existing

    before = existing(path)
    if before is Replaced.SYMLINK:
        print(f"noisefit: note: {path} is a symbolic link to {os.readlink(path)}: replacing the link by a "
              "plain file, the target is untouched", file=sys.stderr)
    elif before is Replaced.FILE:
        print(f"noisefit: note: overwriting {path}", file=sys.stderr)


def _write_series(path: Path, y, dt: float, units: str) -> None:
    """Write simulated samples so that ``noisefit.load(path)`` reads them back with dt and units;
    atomically (:func:`noisefit._files.atomic_open`), never through a symbolic link."""
    import numpy as np

    from noisefit._files import atomic_open

    ycols = y[:, None] if y.ndim == 1 else y
    names = ["y"] if ycols.shape[1] == 1 else [f"y{i}" for i in range(ycols.shape[1])]
    suffix = "".join(path.suffixes[-2:]).lower()
    if not path.parent.exists():
        raise UsageError(f"--out {path}: the folder {path.parent} does not exist")
    if not suffix.endswith(_SERIES_SUFFIXES):
        raise UsageError(f"--out {path}: use .csv, .csv.gz, .tsv, .txt, .npz, .npy or .parquet")
    _announce_replace(path)
    with atomic_open(path, "wb") as fh:
        if suffix.endswith(".npz"):
            np.savez(fh, y=y, dt=dt, units=units)
        elif suffix.endswith(".npy"):
            np.save(fh, y)
        else:
            import pandas as pd

            frame = pd.DataFrame({"t_s": np.arange(ycols.shape[0]) * dt})
            for i, name in enumerate(names):
                frame[f"{name} [{units}]"] = ycols[:, i]
            if suffix.endswith(".parquet"):
                frame.to_parquet(fh, index=False)
            else:
                frame.to_csv(fh, index=False, sep="\t" if suffix.endswith(".tsv") else ",",
                             float_format="%.10g", compression="gzip" if suffix.endswith(".gz") else None)
    if suffix.endswith(".npy"):
        print(f"note: {path.name} holds only the samples: load it with rate={1 / dt:g} units={units!r}",
              file=sys.stderr)


# ----------------------------------------------------------------------------------------------

def _build_parser() -> argparse.ArgumentParser:
    from noisefit._version import __version__

    p = _Parser(prog="noisefit", description="Bayesian noise-model estimation for gyros, accelerometers "
                "and oscillators (Allan variance, eq. (14): Q N B K R).")
    p.add_argument("--version", action="version", version=f"noisefit {__version__}")
    sub = p.add_subparsers(dest="command", metavar="{demo,analyze,simulate}", parser_class=_Parser)

    def common(sp, out_default):
        sp.add_argument("--out", default=out_default, help=f"output folder (default {out_default})")
        sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
        sp.add_argument("--quick", action="store_true", help="shorter runs (for a first look and tests)")
        sp.add_argument("--quiet", action="store_true", help="no progress bars or status lines")

    d = sub.add_parser("demo", help="simulate a MEMS gyro with known noise and analyse it",
                       description="Simulate one hour of a 100 Hz MEMS gyro (ARW 0.3 deg/sqrt(h), BI 5 "
                       "deg/h, RRW 10 deg/h/sqrt(h), quantization 1 arcsec), run slope reading, least "
                       "squares and the AVAR posterior (and the Kalman posterior with --kalman), write a "
                       "report and print the comparison with the truth.")
    d.add_argument("--kalman", action="store_true", help="also run the Kalman-likelihood posterior")
    common(d, "noisefit-demo")

    a = sub.add_parser("analyze", help="analyse a recording", description="Fit the noise model to each "
                       "channel of a recording and write a report (one section per channel). Exit "
                       "status 0: done; 2: a user error, nothing written; 3: some channels could not "
                       "be analysed (named on stderr and in the report), the others are written.")
    a.add_argument("file", nargs="?", metavar="FILE", help="CSV/TSV (.gz), .npy, .npz, .parquet or ROS bag")
    a.add_argument("--column", action="append", metavar="C",
                   help="column name or index (repeat, or comma-separate, for several)")
    g = a.add_mutually_exclusive_group()
    g.add_argument("--rate", type=float, help="sampling rate in Hz")
    g.add_argument("--dt", "--tau0", dest="dt", type=float,
                   help="sampling interval in s (--tau0 for clock data)")
    g.add_argument("--time-column", dest="time_column", metavar="T", help="column of time stamps")
    a.add_argument("--time-units", dest="time_units", choices=("s", "ms", "us", "ns"),
                   help="unit of the time stamps (default: from the column name, else s)")
    a.add_argument("--units", help="rate units of the data, e.g. deg/s, rad/s, deg/h, m/s^2, g, mg "
                   "(comma-separated: one per column)")
    a.add_argument("--data-type", dest="data_type", choices=("rate", "phase", "freq"), default="rate",
                   help="rate (sensor rate data, default), phase (a clock's time error; --units s, "
                   "ns, ps) or freq (fractional frequency; --units 1, ppm, ppb, or Hz with "
                   "--nominal-hz)")
    a.add_argument("--nominal-hz", dest="nominal_hz", type=float, metavar="F",
                   help="nominal frequency in Hz of --data-type freq --units Hz data")
    a.add_argument("--deviations", metavar="LIST", default=None,
                   help="Stable32 tables to add: comma-separated subset of adev,mdev,tdev,hdev,totdev "
                   "(default adev for clock data, none for rate data)")
    a.add_argument("--gaps", choices=("error", "nan"), default="error",
                   help="missing or non-numeric samples and dropped time stamps: stop (default) or "
                   "read them as NaN gaps")
    a.add_argument("--method", default="slope,lsq,avar", help="comma-separated subset of "
                   "slope,lsq,avar,kalman (default slope,lsq,avar)")
    a.add_argument("--components", default="auto",
                   help="noise terms to fit: letters of QNBKR, or 'auto' (default: eq. (14), then "
                        "the filter, sinusoid and Gauss-Markov terms the data need, for the AVAR "
                        "posterior; slope, lsq and kalman fit QNBKR)")
    a.add_argument("--outliers", choices=("report", "mask", "off"), default="report",
                   help="spike detector (noisefit.outliers): 'report' counts and times in the "
                        "summary (default), 'mask' also sets them to NaN gaps before the AVAR, "
                        "'off' skips it. Data are never changed without 'mask'.")
    a.add_argument("--claim", action="append", metavar="CLAIM",
                   help="a datasheet claim, e.g. 'arw<=2 deg/sqrt(h)'; repeat for several (claims on "
                   "one quantity in different units are all kept)")
    a.add_argument("--claims", nargs="+", metavar="CLAIM",
                   help="several claims at once, e.g. 'arw<=2 deg/sqrt(h)' 'bias_instability<=25 deg/h'")
    a.add_argument("--topic", help="Imu topic of a ROS bag with several")
    a.add_argument("--nonuniform", choices=("raise", "warn"), default="raise",
                   help="non-uniform time stamps: stop (default) or warn and use the median dt")
    common(a, "noisefit-report")
    a.set_defaults(quiet=False)

    s = sub.add_parser("simulate", help="write a simulated recording",
                       description="Simulate the noise model and write it to a file that "
                       "'noisefit analyze' reads back (csv/tsv/txt with t_s and 'y [units]' columns, "
                       "npz with y, dt, units).")
    s.add_argument("--params", help="Q,N,B,K,R in rate units (N=0.005,K=1e-5) and/or datasheet quantities "
                   "(arw=0.3,bias_instability=5 deg/h,rrw=10); default: the demo gyro")
    s.add_argument("--rate", type=float, required=True, help="sampling rate in Hz")
    s.add_argument("--duration", type=float, required=True, help="record length in s")
    s.add_argument("--out", required=True, help="output file (.csv, .csv.gz, .tsv, .npz, .npy, .parquet)")
    s.add_argument("--units", default=DEMO_UNITS, help="rate units (default deg/s)")
    s.add_argument("--channels", type=int, default=None, help="number of independent channels")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--quiet", action="store_true", help="no status line")
    __import__("noisefit.fleet_cli", fromlist=["add_cli"]).add_cli(sub)  # noisefit fleet (issue 14)
    return p


def _showwarning(message, category, filename, lineno, file=None, line=None):
    print(f"noisefit: warning: {message}", file=sys.stderr)


def _finish_analyze_args(args) -> None:
    """FILE, taken back from --claims if argparse gave it to them, and the claims, parsed and
    checked now (before any analysis)."""
    claims = list(args.claims or [])
    if args.file is None:
        # 'analyze --claims A B file.csv': nargs='+' took the file. Every claim has an operator
        # (<, >, =, ≤, ≥), so the last value without one is the file
        for i in range(len(claims) - 1, -1, -1):
            item = claims[i]
            if not (_CLAIM_OPS & set(item)):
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
    args.parsed_claims = _parse_claims(claims + list(args.claim or []), units)


def _is_numpy_linalg_error(err) -> bool:
    numpy = sys.modules.get("numpy")
    return numpy is not None and isinstance(err, numpy.linalg.LinAlgError)


def main(argv=None) -> int:
    """Entry point of the ``noisefit`` console script; returns the exit status (module docs)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _build_parser()
    prog = "noisefit"
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        prog = f"noisefit {args.command}"
        args.argv = argv
        args.progress = not getattr(args, "quiet", False)
        if args.command == "analyze":
            _finish_analyze_args(args)
        import matplotlib

        matplotlib.use("Agg")
        handler = getattr(args, "handler", None) or {"demo": _cmd_demo, "analyze": _cmd_analyze,
                                                      "simulate": _cmd_simulate}[args.command]
        with warnings.catch_warnings():
            warnings.showwarning = _showwarning
            return handler(args)
    except UsageError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError, ImportError) as err:
        if _is_numpy_linalg_error(err):  # a numerical failure inside, not the user's input
            raise
        text = " ".join(str(err).split()) or type(err).__name__
        print(f"{prog}: error: {text}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
