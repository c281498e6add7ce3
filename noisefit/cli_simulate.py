"""``noisefit simulate``: the noise model of eq. (14) (:func:`noisefit.simulate`) written to a
file that ``noisefit analyze`` and :func:`noisefit.load` read back with dt and units (a
``t_s`` column and ``y [units]`` columns in text and Parquet; ``y``, ``dt``, ``units`` in
``.npz``; the bare samples in ``.npy``). A request too large for this machine's memory is a
usage error before anything is simulated.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from noisefit.cli_args import EXIT_OK, UsageError
from noisefit.cli_demo import DEMO_TRUTH, DEMO_UNITS

__all__ = ["parse_params", "cmd_simulate", "write_series"]

# bytes of working memory per output sample (the (c, n) float64 build array, one component's
# draws, the flicker FFT batch and the transposed result)
_SIM_BYTES_PER_SAMPLE = 4 * 8


def parse_params(text: str | None, units: str):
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
    """`nbytes` in binary units for a message (``"1.5 GiB"``)."""
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if nbytes < 1024 or unit == "PiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    return f"{nbytes:.3g} PiB"


_SERIES_SUFFIXES = (".csv", ".csv.gz", ".tsv", ".txt", ".parquet", ".npz", ".npy")


def cmd_simulate(args) -> int:
    """``noisefit simulate``: check the request against this machine's memory, simulate, write."""
    from noisefit import units as _units

    try:
        _units.rate_kind(args.units)
    except ValueError as err:
        raise UsageError(f"--units: {err}") from None
    params = parse_params(args.params, args.units)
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
    write_series(out, y, dt, args.units)
    if not args.quiet:
        print(f"wrote {out}: {n} samples at {args.rate:g} Hz in {args.units}, "
              + ", ".join(f"{k}={v:.4g}" for k, v in params.as_dict().items() if v), file=sys.stderr)
    return EXIT_OK


def _announce_replace(path: Path) -> None:
    """Say on stderr that `path` is overwritten, or that a symbolic link there is replaced."""
    from noisefit._files import Replaced, existing

    before = existing(path)
    if before is Replaced.SYMLINK:
        print(f"noisefit: note: {path} is a symbolic link to {os.readlink(path)}: replacing the link by a "
              "plain file, the target is untouched", file=sys.stderr)
    elif before is Replaced.FILE:
        print(f"noisefit: note: overwriting {path}", file=sys.stderr)


def write_series(path: Path, y, dt: float, units: str) -> None:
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
