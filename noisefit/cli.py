"""The ``noisefit`` command line.

    noisefit demo [--kalman] [--out DIR] [--seed S] [--quick] [--quiet]
    noisefit analyze FILE [--column C ...] [--rate HZ | --dt S | --time-column T] [--units U]
                     [--method slope,lsq,avar,kalman] [--claims CLAIM ...] [--out DIR] [--seed S]
    noisefit simulate [--params P] --rate HZ --duration S --out FILE [--units U] [--seed S]

User errors (a missing file, an unknown column, no sampling rate, a bad claim) end with one
line on stderr, ``noisefit <command>: error: ...``, and exit status 2; no traceback.
Progress bars are shown on a terminal unless ``--quiet``.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
import warnings
from pathlib import Path

import numpy as np

__all__ = ["main", "DEMO_TRUTH", "demo_truth"]

# The embedded demo sensor: a consumer MEMS gyro, datasheet values (gyro units deg/s).
DEMO_TRUTH = dict(arw=0.3, bias_instability=5.0, rrw=10.0, quantization=1.0)
DEMO_UNITS = "deg/s"
DEMO_RATE = 100.0
DEMO_DURATION = 3600.0
QUICK_DURATION = 900.0
METHODS = ("slope", "lsq", "avar", "kalman")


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


def _parse_claims(items) -> dict[str, str]:
    """``["arw<=2 deg/sqrt(h)", "bias_instability <= 25 deg/h"]`` -> ``{quantity: claim}``.

    ``quantity=VALUE UNIT`` means ``<=``. Several claims may share one argument, split by ';'.
    """
    from noisefit.params import _DATASHEET

    claims: dict[str, str] = {}
    for item in items or []:
        for part in filter(None, (p.strip() for p in item.split(";"))):
            mt = _CLAIM_ARG.match(part)
            if mt is None:
                raise UsageError(f"--claims {part!r}: write QUANTITY<=VALUE UNIT, e.g. 'arw<=2 deg/sqrt(h)'")
            key, op, rest = mt.group(1).lower(), mt.group(2), mt.group(3)
            if key not in _DATASHEET:
                raise UsageError(f"--claims {part!r}: unknown quantity {key!r}; "
                                 f"use one of {', '.join(_DATASHEET)}")
            claims[key] = rest if op == "=" else f"{op} {rest}"
    return claims


def _parse_params(text: str | None, units: str):
    """``--params`` for simulate: rate-unit letters (``N=0.005,K=1e-5``) and/or datasheet
    quantities with optional units (``arw=0.3,bias_instability=5 deg/h``)."""
    from noisefit.params import _DATASHEET, NAMES, NoiseParams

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
                 truth=None):
    """AVAR and every requested method for one channel -> ChannelReport."""
    import noisefit as nf
    from noisefit.report import ChannelReport

    log(f"{name}: Allan variance of {y.shape[0]} samples")
    av = nf.allan_variance(y, dt, units=units)
    results = []
    post_kw = dict(seed=seed, progress=progress, components=components)
    if quick:
        post_kw["max_steps"] = 3000
    for m in methods:
        log(f"{name}: {m}")
        if m == "slope":
            results.append(nf.slope_fit(av, components=components))
        elif m == "lsq":
            results.append(nf.lsq_fit(av, components=components))
        elif m == "avar":
            results.append(nf.avar_posterior(av, **post_kw))
        elif m == "kalman":
            results.append(nf.kalman_posterior(y, dt, units=units, **post_kw))
    checks, notes = [], []
    if claims:
        if units is None:
            raise UsageError("--claims needs the data's units: pass --units (e.g. --units deg/s)")
        from noisefit.datasheet import check_datasheet, parse_claim

        applicable = {}
        for key, claim in claims.items():
            try:
                parse_claim(key, claim, units)
                applicable[key] = claim
            except ValueError:
                kind = nf.units.rate_kind(units)
                notes.append(f"claim {key} {claim} does not apply to {kind} data in {units}: "
                             f"not checked on {name}")
        if applicable:
            for r in results:
                checks.append(check_datasheet(r, **applicable))
    return ChannelReport(name=name, av=av, results=tuple(results), truth=truth, checks=tuple(checks),
                         notes=tuple(notes))


def _print_channel(ch, truth=None) -> None:
    import pandas as pd

    from noisefit.report import datasheet_table, rate_table

    table = (datasheet_table(ch.results, truth=truth, units=ch.units) if ch.units is not None
             else rate_table(ch.results, truth=truth))
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.max_colwidth", 40):
        print(f"\n== {ch.name} ({ch.units or 'units not given'}) ==")
        print(table.to_string())
        if ch.checks:
            print("\ndatasheet claims (posteriors: p = P(claim holds | data), consistent if p >= 0.95, "
                  "inconsistent if p <= 0.05; classic fits: from their intervals)")
            print(claims_table(ch.checks).to_string())
        for note in ch.notes:
            print(f"note: {note}")


def claims_table(checks):
    """check_datasheet tables of several results side by side: one row per claim, one column per
    method with the verdict (and p for posteriors)."""
    import pandas as pd

    rows = {}
    for check in checks:
        for quantity, r in check.iterrows():
            row = rows.setdefault(quantity, {"claim": r["claim"]})
            p = r["p_holds"]
            row[r["method"]] = r["verdict"] + ("" if pd.isna(p) else f" (p={p:.2f})")
    frame = pd.DataFrame.from_dict(rows, orient="index")
    frame.index.name = "quantity"
    return frame


def _check_out(out: Path) -> Path:
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    return out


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
    claims = {"arw": "<= 0.35 deg/sqrt(h)", "bias_instability": "<= 4 deg/h"}
    ch = _fit_channel("gyro", y, dt, DEMO_UNITS, methods, components="QNBKR", seed=args.seed,
                      quick=args.quick, progress=args.progress, log=log, claims=claims, truth=truth)
    meta = {"command": "noisefit " + " ".join(args.argv),
            "data": f"simulated, {n} samples at {DEMO_RATE:g} Hz",
            "truth": ", ".join(f"{k} = {v:g}" for k, v in DEMO_TRUTH.items()) + " (datasheet units)",
            "seed": args.seed}
    path = write_report(out, [ch], title="noisefit demo: a simulated MEMS gyro", meta=meta)
    _print_channel(ch, truth)
    print(f"\nreport: {path}  ({time.perf_counter() - log.t0:.0f} s)")
    return 0


def _cmd_analyze(args) -> int:
    import noisefit as nf
    from noisefit.report import write_report

    log = _Log(args.quiet)
    methods = _methods(args.method)
    claims = _parse_claims(args.claims)
    out = _check_out(Path(args.out))
    columns = None
    if args.column:
        columns = [c for item in args.column for c in item.split(",") if c.strip()]
        columns = [int(c) if c.strip().lstrip("-").isdigit() else c.strip() for c in columns]
    log(f"reading {args.file}")
    units = args.units
    if units is not None and "," in units:
        units = [u.strip() for u in units.split(",")]
    rec = nf.load(args.file, column=columns, rate=args.rate, dt=args.dt, time_column=args.time_column,
                  units=units, topic=args.topic, nonuniform=args.nonuniform)
    y = rec.y[:, None] if rec.y.ndim == 1 else rec.y
    if claims:
        missing = [c for c, u in zip(rec.columns, rec.column_units) if u is None]
        if missing:
            raise UsageError(f"--claims needs the units of columns {missing}: pass --units (e.g. deg/s)")
    channels = []
    for i, name in enumerate(rec.columns):
        channels.append(_fit_channel(name, y[:, i], rec.dt, rec.column_units[i], methods,
                                     components=args.components, seed=args.seed, quick=args.quick,
                                     progress=args.progress, log=log, claims=claims))
    if claims:
        checked = {q for ch in channels for c in ch.checks for q in c.index}
        unused = sorted(set(claims) - checked)
        if unused:
            raise UsageError(f"--claims {unused} apply to none of the channels (units "
                             f"{sorted(set(map(str, rec.column_units)))})")
    meta = {"command": "noisefit " + " ".join(args.argv), "data": str(rec.source),
            "columns": ", ".join(rec.columns), "dt": f"{rec.dt:g} s", "seed": args.seed}
    path = write_report(out, channels, title=f"noisefit: {Path(args.file).name}", meta=meta)
    for ch in channels:
        _print_channel(ch)
    print(f"\nreport: {path}  ({time.perf_counter() - log.t0:.0f} s)")
    return 0


def _cmd_simulate(args) -> int:
    import noisefit as nf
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
    dt = 1.0 / args.rate
    n = int(round(args.duration * args.rate))
    if n < 3:
        raise UsageError(f"--duration {args.duration} s at {args.rate} Hz gives {n} samples: too few")
    y = nf.simulate(params, n, dt, seed=args.seed, channels=args.channels)
    out = Path(args.out)
    _write_series(out, y, dt, args.units)
    if not args.quiet:
        print(f"wrote {out}: {n} samples at {args.rate:g} Hz in {args.units}, "
              + ", ".join(f"{k}={v:.4g}" for k, v in params.as_dict().items() if v), file=sys.stderr)
    return 0


def _write_series(path: Path, y: np.ndarray, dt: float, units: str) -> None:
    """Write simulated samples so that ``noisefit.load(path)`` reads them back with dt and units."""
    ycols = y[:, None] if y.ndim == 1 else y
    names = ["y"] if ycols.shape[1] == 1 else [f"y{i}" for i in range(ycols.shape[1])]
    suffix = "".join(path.suffixes[-2:]).lower()
    if not path.parent.exists():
        raise UsageError(f"--out {path}: the folder {path.parent} does not exist")
    if suffix.endswith(".npz"):
        np.savez(path, y=y, dt=dt, units=units)
    elif suffix.endswith(".npy"):
        np.save(path, y)
        print(f"note: {path.name} holds only the samples: load it with rate={1 / dt:g} units={units!r}",
              file=sys.stderr)
    elif suffix.endswith((".csv", ".csv.gz", ".tsv", ".txt", ".parquet")):
        import pandas as pd

        frame = pd.DataFrame({"t_s": np.arange(ycols.shape[0]) * dt})
        for i, name in enumerate(names):
            frame[f"{name} [{units}]"] = ycols[:, i]
        if suffix.endswith(".parquet"):
            frame.to_parquet(path, index=False)
        else:
            frame.to_csv(path, index=False, sep="\t" if suffix.endswith(".tsv") else ",",
                         float_format="%.10g")
    else:
        raise UsageError(f"--out {path}: use .csv, .csv.gz, .tsv, .txt, .npz, .npy or .parquet")


# ----------------------------------------------------------------------------------------------

def _build_parser() -> argparse.ArgumentParser:
    from noisefit import __version__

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
                       "channel of a recording and write a report (one section per channel).")
    a.add_argument("file", help="CSV/TSV (.gz), .npy, .npz, .parquet or ROS bag")
    a.add_argument("--column", action="append", metavar="C",
                   help="column name or index (repeat, or comma-separate, for several)")
    g = a.add_mutually_exclusive_group()
    g.add_argument("--rate", type=float, help="sampling rate in Hz")
    g.add_argument("--dt", type=float, help="sampling interval in s")
    g.add_argument("--time-column", dest="time_column", metavar="T", help="column of time stamps")
    a.add_argument("--units", help="rate units of the data, e.g. deg/s, rad/s, deg/h, m/s^2, g, mg "
                   "(comma-separated: one per column)")
    a.add_argument("--method", default="slope,lsq,avar", help="comma-separated subset of "
                   "slope,lsq,avar,kalman (default slope,lsq,avar)")
    a.add_argument("--components", default="QNBKR", help="noise terms to fit (default QNBKR)")
    a.add_argument("--claims", nargs="+", metavar="CLAIM",
                   help="datasheet claims, e.g. 'arw<=2 deg/sqrt(h)' 'bias_instability<=25 deg/h'")
    a.add_argument("--topic", help="Imu topic of a ROS bag with several")
    a.add_argument("--nonuniform", choices=("raise", "warn"), default="raise",
                   help="non-uniform time stamps: stop (default) or warn and use the median dt")
    common(a, "noisefit-report")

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
    return p


def _showwarning(message, category, filename, lineno, file=None, line=None):
    print(f"noisefit: warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    """Entry point of the ``noisefit`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _build_parser()
    prog = "noisefit"
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 2
        prog = f"noisefit {args.command}"
        args.argv = argv
        args.progress = not getattr(args, "quiet", False) and sys.stderr.isatty()
        import matplotlib

        matplotlib.use("Agg")
        handler = {"demo": _cmd_demo, "analyze": _cmd_analyze, "simulate": _cmd_simulate}[args.command]
        with warnings.catch_warnings():
            warnings.showwarning = _showwarning
            return handler(args)
    except UsageError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError, ImportError) as err:
        if isinstance(err, np.linalg.LinAlgError):  # a numerical failure inside, not the user's input
            raise
        text = " ".join(str(err).split()) or type(err).__name__
        print(f"{prog}: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
