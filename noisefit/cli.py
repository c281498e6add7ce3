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

Modules: the parser in :mod:`noisefit.cli_parser`, argument values, the user error and the
exit statuses in :mod:`noisefit.cli_args`, the commands in :mod:`noisefit.cli_analyze`,
:mod:`noisefit.cli_demo`, :mod:`noisefit.cli_simulate` and :mod:`noisefit.fleet_cli`.
"""

from __future__ import annotations

import sys
import warnings

from noisefit.cli_analyze import claims_table, cmd_analyze  # noqa: F401  (public name kept at its old path)
from noisefit.cli_args import (  # noqa: F401  (public names kept at their old path)
    EXIT_CHANNEL_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    METHODS,
    UsageError,
    finish_analyze_args,
)
from noisefit.cli_demo import (  # noqa: F401  (public names kept at their old path)
    DEMO_DURATION,
    DEMO_RATE,
    DEMO_TRUTH,
    DEMO_UNITS,
    QUICK_DURATION,
    cmd_demo,
    demo_truth,
)
from noisefit.cli_parser import build_parser
from noisefit.cli_simulate import cmd_simulate

__all__ = ["main", "DEMO_TRUTH", "demo_truth"]


def _showwarning(message, category, filename, lineno, file=None, line=None):
    """Warnings during a command: one line on stderr, ``noisefit: warning: ...``."""
    print(f"noisefit: warning: {message}", file=sys.stderr)


def _is_numpy_linalg_error(err) -> bool:
    """A numpy LinAlgError (a ValueError subclass): a numerical failure, not a user error."""
    numpy = sys.modules.get("numpy")
    return numpy is not None and isinstance(err, numpy.linalg.LinAlgError)


def main(argv=None) -> int:
    """Entry point of the ``noisefit`` console script; returns the exit status (module docs)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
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
            finish_analyze_args(args)
        import matplotlib

        matplotlib.use("Agg")
        handler = getattr(args, "handler", None) or {"demo": cmd_demo, "analyze": cmd_analyze,
                                                      "simulate": cmd_simulate}[args.command]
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
