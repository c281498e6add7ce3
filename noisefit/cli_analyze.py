"""``noisefit analyze FILE``: each channel of a recording through the Allan variance and the
requested fits (slope reading, least squares, the AVAR and Kalman posteriors), its datasheet
claims checked, the report written; the pipeline :func:`fit_channel` is shared with ``demo``.

Exit status 0 (done), 2 (a user error: nothing written) or 3 (some channels could not be
analysed: each named with its reason on stderr and in the report; the others are written).
The numerics are imported inside the functions, after the arguments are parsed.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from noisefit.cli_args import EXIT_CHANNEL_FAILED, EXIT_OK, UsageError, claim_applies, parse_methods

__all__ = ["StatusLog", "fit_channel", "mask_reach", "model_notes", "unusable", "print_channel",
           "claims_table", "check_out", "prepare_out", "cmd_analyze"]


class StatusLog:
    """Status lines on stderr with the seconds since the start (nothing when `quiet`)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, text: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {text}", file=sys.stderr, flush=True)


def fit_channel(name, y, dt, units, methods, *, components, seed, quick, progress, log, claims,
                truth=None, data_type="rate", deviations=(), outliers="report"):
    """AVAR and every requested method for one channel -> ChannelReport. `claims`: the list of
    :func:`noisefit.cli_args.parse_claims`; those that do not fit the channel's units are noted,
    not checked."""
    import noisefit as nf
    from noisefit.report import ChannelReport

    notes = []
    found = None
    if data_type == "rate" and outliers in ("report", "mask"):
        y, found = _outliers(y, dt, outliers, notes)
    log(f"{name}: Allan variance of {y.shape[0]} samples")
    if data_type == "rate":
        av = nf.allan_variance(y, dt, units=units)
        reach = mask_reach(av) if found is not None and found.count and outliers == "mask" else None
        if reach:
            notes.append(reach)
    else:  # load gave s or fractional frequency
        av = nf.allan_variance(y, dt, data_type=data_type)
        units = av.units
    tables = _deviation_tables(name, y, dt, data_type, deviations, log, notes) if deviations else []
    results = _run_methods(name, av, y, dt, units, methods, components=components, seed=seed,
                           quick=quick, progress=progress, log=log, data_type=data_type)
    checks = _check_claims(name, results, units, claims, notes) if claims else []
    notes.extend(model_notes(results))
    return ChannelReport(name=name, av=av, results=tuple(results), truth=truth, checks=tuple(checks),
                         notes=tuple(notes), deviations=tuple(tables),
                         outliers=None if found is None else (found, outliers == "mask"))


def _outliers(y, dt, outliers: str, notes: list):
    """The spike detector (:func:`noisefit.outliers.detect_outliers`) on `y`: ``(y, found)``
    with the spikes set to NaN gaps for ``outliers="mask"``, `found` None when it cannot run;
    its summary appended to `notes`."""
    from noisefit.outliers import detect_outliers, mask_outliers

    try:
        found = detect_outliers(y, dt)
    except ValueError as err:
        notes.append(f"outlier detection not run: {err}")
        return y, None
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
    return y, found


def mask_reach(av) -> str | None:
    """The note where masked samples end the Allan variance `av` well before a record of its
    length would (under half the longest octave tau of the gap-free grid,
    :func:`noisefit.avar_grid.averaging_factors`): a window holding a masked sample is
    skipped, so spikes scattered every few hundred samples leave no window at the long taus
    (the MTi-G gyro, 699 spikes in 500,000 samples: 20.5 s instead of 1311 s). None where the
    curve reaches that far."""
    from noisefit.avar_grid import averaging_factors

    n = int(av.n_samples)
    m = averaging_factors("octave", n, av.dt, overlapping=av.overlapping)
    full = float(av.dt) * float(m[-1])
    last = float(av.tau[-1])
    if last >= full / 2:
        return None
    return (f"the masked samples end the Allan variance at tau = {last:.4g} s (a record of "
            f"{n} samples reaches {full:.4g} s): a window holding a masked sample is skipped, "
            "and at longer taus none is left, so the taus up to there decide B, K and R "
            "(the Kalman path, --methods kalman, keeps the long taus: it takes the masked "
            "samples as gaps)")


def _deviation_tables(name, y, dt, data_type, deviations, log, notes: list) -> list:
    """The Stable32 tables (octave taus) of the `deviations` of `y`; none, with a note, when
    the record has gaps."""
    import numpy as np

    from noisefit.deviations import deviation

    if not np.all(np.isfinite(y)):
        notes.append(f"deviations {', '.join(deviations)} not computed: the record has gaps")
        return []
    log(f"{name}: deviations {', '.join(deviations)}")
    kind_of = "freq" if data_type == "rate" else data_type
    return [deviation(y, dt, kind=k, data_type=kind_of, taus="octave") for k in deviations]


def _run_methods(name, av, y, dt, units, methods, *, components, seed, quick, progress, log,
                 data_type="rate") -> list:
    """The results of `methods` in order. ``components="auto"`` reaches the AVAR posterior's
    model choice; slope, lsq and kalman then fit QNBKR, and avar+mdev (clock data) QNBKR with
    flicker PM."""
    import noisefit as nf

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
        elif m == "avar+mdev":
            from noisefit import clock

            log(f"{name}: joint ADEV + MDEV posterior (the joint covariance tensor first)")
            results.append(clock.posterior(y, dt, data_type=data_type,
                                           **{**post_kw, "components": five}))
    return results


def _check_claims(name, results, units, claims, notes: list) -> list:
    """check_datasheet tables (one per result) of the claims that apply to data in `units`;
    each claim that does not is noted in `notes`."""
    if units is None:
        raise UsageError("--claims needs the data's units: pass --units (e.g. --units deg/s)")
    import pandas as pd

    from noisefit.datasheet import check_datasheet
    from noisefit.units import rate_kind

    applicable = []
    for key, claim, text in claims:
        if claim_applies(key, claim, units):
            applicable.append((key, claim))
        else:
            notes.append(f"claim {text} does not apply to {rate_kind(units)} data in {units}: not "
                         f"checked on {name}")
    checks = []
    if applicable:
        for r in results:  # one claim a call: claims on one quantity must not collide
            checks.append(pd.concat([check_datasheet(r, **{key: claim}) for key, claim in applicable]))
    return checks


def model_notes(results) -> list[str]:
    """One line per result: the model it fitted (and why, for "auto"), why a parameter is not
    assessable where a stand-in or a filter's shape decides it (``fit.stand_ins``), and the
    taus where its predictive check flags misfit; printed and shown in the report."""
    from noisefit.avar_model import is_model_fit

    out = []
    for r in results:
        fit = getattr(r, "fit", None)
        if is_model_fit(fit):
            why = "; ".join(f"{s.model}: {s.reason}" for s in fit.selection if s.accepted)
            out.append(f"{r.method}: model {fit.model}" + (f" (chosen: {why})" if why else ""))
        if getattr(fit, "averaged", ()):
            from noisefit.avar_term_average import describe

            out.append(f"{r.method}: " + describe(fit.averaged))
        for name, reason in getattr(fit, "stand_ins", ()) or ():   # the (!) marks' reasons
            out.append(f"{r.method}: {name} not assessable: {reason}")
        if getattr(r, "predictive", None) is None:
            continue
        chk = r.predictive.check()
        bad = chk[chk["misfit"].astype(bool)]
        if "curve" in chk:   # a joint posterior's check: each curve's rows (noisefit.joint_posterior)
            where = "; ".join(f"{c} " + ", ".join(f"{t:.4g}" for t in g["tau"]) + " s"
                              for c, g in bad.groupby("curve", sort=False))
        else:
            where = ", ".join(f"{t:.4g}" for t in bad["tau"]) + " s"
        out.append(f"{r.method}: predictive check " + ("passes at every tau" if bad.empty else
                   f"MISFIT at {len(bad)} of {len(chk)} taus: {where}"))
    return out


def unusable(y) -> str | None:
    """Why a channel cannot be analysed before any numerics run, or None."""
    import numpy as np

    finite = y[np.isfinite(y)]
    if finite.size < 3:
        return f"only {finite.size} finite samples"
    lo, hi = float(finite.min()), float(finite.max())
    if lo == hi:
        return f"constant: every sample is {lo:g} (a stuck or disconnected sensor?)"
    return None


def print_channel(ch, truth=None) -> None:
    """Print a ChannelReport's comparison table (and for clock data its power-law
    coefficients), claims, Stable32 tables and notes on stdout."""
    import pandas as pd

    from noisefit.report import (
        H_NOTE,
        datasheet_table,
        h_table,
        has_datasheet_units,
        rate_table,
        table_footnote,
    )

    table = (datasheet_table(ch.results, truth=truth, units=ch.units) if has_datasheet_units(ch.units)
             else rate_table(ch.results, truth=truth))
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.max_colwidth", 40):
        print(f"\n== {ch.name} ({ch.units or 'units not given'}) ==")
        print(table.to_string())
        note = table_footnote(table)
        if note:
            print(note)
        if ch.units == "1":
            print(f"\npower-law coefficients. {H_NOTE}")
            print(h_table(ch.results).to_string())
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


def check_out(out: Path) -> Path:
    """`out` for ``--out``: a UsageError when it exists and is not a folder."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    return out


_REPORT_FILES = ("report.html", "results.json", "imu.yaml")
_REPORT_GLOBS = ("adev_*.png", "corner_*.png")


def prepare_out(out: Path) -> None:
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
# the command

def cmd_analyze(args) -> int:
    """``noisefit analyze``: read FILE, fit each channel, write the report into ``--out``."""
    from noisefit.report import write_report

    log = StatusLog(args.quiet)
    methods = parse_methods(args.method)
    claims = args.parsed_claims
    out = check_out(Path(args.out))
    rec = _read_recording(args, log)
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
        _check_claims_apply(rec, claims)
    channels, failed = _fit_channels(rec, y, methods, claims, args, log)
    if not channels:
        print(f"noisefit analyze: error: no channel could be analysed; nothing written to {out}",
              file=sys.stderr)
        return EXIT_CHANNEL_FAILED
    if failed:
        meta["channels not analysed"] = "; ".join(f"{n}: {r}" for n, r in failed)
    prepare_out(out)
    path = write_report(out, channels, title=f"noisefit: {Path(args.file).name}", meta=meta)
    for ch in channels:
        print_channel(ch)
    print(f"\nreport: {path}  ({time.perf_counter() - log.t0:.0f} s)")
    if failed:
        print(f"noisefit analyze: error: {len(failed)} of {len(rec.columns)} channels not analysed "
              f"({', '.join(n for n, _ in failed)}); the others are in {path}", file=sys.stderr)
        return EXIT_CHANNEL_FAILED
    return EXIT_OK


def _read_recording(args, log):
    """The Recording that ``--column``, ``--rate``/``--dt``/``--time-column``, ``--units``,
    ``--gaps``, ``--data-type``, ... select (:func:`noisefit.io.load`)."""
    import noisefit as nf

    units = args.units
    if units is not None and "," in units:
        units = [u.strip() for u in units.split(",")]
    columns = None
    if args.column:
        columns = [c for item in args.column for c in item.split(",") if c.strip()]
        columns = [int(c) if c.strip().lstrip("-").isdigit() else c.strip() for c in columns]
    log(f"reading {args.file}")
    clock = args.data_type != "rate"
    if clock and isinstance(units, list):
        raise UsageError("--units for --data-type phase/freq is one unit for every column")
    try:
        return nf.load(args.file, column=columns, rate=args.rate, dt=args.dt, time_column=args.time_column,
                       units=units, topic=args.topic, nonuniform=args.nonuniform, time_units=args.time_units,
                       gaps=args.gaps, data_type=args.data_type, nominal_hz=args.nominal_hz)
    except TypeError as err:  # load's documented TypeError: a column of complex or object data
        raise UsageError(str(err)) from None


def _check_claims_apply(rec, claims) -> None:
    """Before any analysis: every column has units, and each claim applies to some channel."""
    missing = [c for c, u in zip(rec.columns, rec.column_units) if u is None]
    if missing:
        raise UsageError(f"--claims needs the units of columns {missing}: pass --units (e.g. deg/s)")
    for key, claim, text in claims:  # before any analysis: a claim no channel can check
        if not any(claim_applies(key, claim, u) for u in rec.column_units):
            raise UsageError(f"--claims {text!r} applies to none of the channels (units "
                             f"{sorted(set(map(str, rec.column_units)))})")


def _fit_channels(rec, y, methods, claims, args, log) -> tuple[list, list]:
    """(ChannelReports, [(name, reason)] of the channels that could not be analysed), the
    failures also named on stderr as they happen."""
    channels, failed = [], []
    for i, name in enumerate(rec.columns):
        reason = unusable(y[:, i])
        if reason is None:
            try:
                channels.append(fit_channel(name, y[:, i], rec.dt, rec.column_units[i], methods,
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
            except (RuntimeError, FloatingPointError) as err:
                # an iterative solver that did not converge (scipy's nnls, an optimiser) on
                # this channel: recorded as its reason, the other channels go on
                reason = f"numerical failure in {type(err).__name__}: {err}"
        failed.append((name, reason))
        print(f"noisefit analyze: error: channel {name!r} not analysed: {reason}", file=sys.stderr)
    return channels, failed
