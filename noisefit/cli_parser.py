"""The argument parser of the ``noisefit`` command line: one builder per command (demo,
analyze, simulate; ``fleet`` comes from :func:`noisefit.fleet_cli.add_cli`).

Only argparse and the version are imported here, so ``noisefit --help`` answers at once;
argparse errors are :class:`noisefit.cli_args.UsageError` (one line, exit status 2).
"""

from __future__ import annotations

import argparse

from noisefit.cli_args import Parser
from noisefit.cli_demo import DEMO_UNITS

__all__ = ["build_parser"]


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``noisefit {demo,analyze,simulate,fleet}`` (and ``--version``)."""
    from noisefit._version import __version__
    from noisefit.fleet_cli import add_cli as add_fleet

    p = Parser(prog="noisefit", description="Bayesian noise-model estimation for gyros, accelerometers "
               "and oscillators (Allan variance, eq. (14): Q N B K R).")
    p.add_argument("--version", action="version", version=f"noisefit {__version__}")
    sub = p.add_subparsers(dest="command", metavar="{demo,analyze,simulate}", parser_class=Parser)
    _add_demo(sub)
    _add_analyze(sub)
    _add_simulate(sub)
    add_fleet(sub)  # noisefit fleet (issue 14)
    return p


def _add_common(sp, out_default) -> None:
    """--out, --seed, --quick and --quiet of demo and analyze."""
    sp.add_argument("--out", default=out_default, help=f"output folder (default {out_default})")
    sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sp.add_argument("--quick", action="store_true", help="shorter runs (for a first look and tests)")
    sp.add_argument("--quiet", action="store_true", help="no progress bars or status lines")


def _add_demo(sub) -> None:
    d = sub.add_parser("demo", help="simulate a MEMS gyro with known noise and analyse it",
                       description="Simulate one hour of a 100 Hz MEMS gyro (ARW 0.3 deg/sqrt(h), BI 5 "
                       "deg/h, RRW 10 deg/h/sqrt(h), quantization 1 arcsec), run slope reading, least "
                       "squares and the AVAR posterior (and the Kalman posterior with --kalman), write a "
                       "report and print the comparison with the truth.")
    d.add_argument("--kalman", action="store_true", help="also run the Kalman-likelihood posterior")
    _add_common(d, "noisefit-demo")



def _add_analyze(sub) -> None:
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
                   "slope,lsq,avar,kalman (default slope,lsq,avar); clock data also avar+mdev, "
                   "the joint ADEV + MDEV posterior (white PM told from flicker PM)")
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
    _add_common(a, "noisefit-report")
    a.set_defaults(quiet=False)



def _add_simulate(sub) -> None:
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
