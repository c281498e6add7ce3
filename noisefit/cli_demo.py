"""``noisefit demo``: one hour of a simulated 100 Hz consumer MEMS gyro with known noise
(datasheet values: ARW 0.3 deg/sqrt(h), bias instability 5 deg/h as the ADEV floor, RRW
10 deg/h/sqrt(h), quantization 1 arcsec), through slope reading, least squares and the AVAR
posterior (and the Kalman posterior with ``--kalman``), reported beside the truth.
"""

from __future__ import annotations

import time
from pathlib import Path

from noisefit.cli_analyze import StatusLog, check_out, fit_channel, prepare_out, print_channel

__all__ = ["DEMO_TRUTH", "DEMO_UNITS", "DEMO_RATE", "DEMO_DURATION", "QUICK_DURATION", "demo_truth",
           "cmd_demo"]

# The embedded demo sensor: a consumer MEMS gyro, datasheet values (gyro units deg/s).
DEMO_TRUTH = dict(arw=0.3, bias_instability=5.0, rrw=10.0, quantization=1.0)
DEMO_UNITS = "deg/s"
DEMO_RATE = 100.0
DEMO_DURATION = 3600.0
QUICK_DURATION = 900.0


def demo_truth():
    """The demo sensor's NoiseParams in deg/s (ARW 0.3 deg/sqrt(h), BI 5 deg/h as the ADEV floor,
    RRW 10 deg/h/sqrt(h), quantization 1 arcsec, no ramp)."""
    from noisefit.params import NoiseParams

    return NoiseParams.from_datasheet(DEMO_UNITS, **DEMO_TRUTH)


def cmd_demo(args) -> int:
    """``noisefit demo``: simulate the demo gyro, fit it, write the report, print the comparison."""
    import noisefit as nf
    from noisefit.report import write_report

    log = StatusLog(args.quiet)
    out = check_out(Path(args.out))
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
    ch = fit_channel("gyro", y, dt, DEMO_UNITS, methods, components="QNBKR", seed=args.seed,
                     quick=args.quick, progress=args.progress, log=log, claims=claims, truth=truth)
    meta = {"command": "noisefit " + " ".join(args.argv),
            "data": f"simulated, {n} samples at {DEMO_RATE:g} Hz",
            "truth": ", ".join(f"{k} = {v:g}" for k, v in DEMO_TRUTH.items()) + " (datasheet units)",
            "seed": args.seed}
    prepare_out(out)
    path = write_report(out, [ch], title="noisefit demo: a simulated MEMS gyro", meta=meta)
    print_channel(ch, truth)
    print(f"\nreport: {path}  ({time.perf_counter() - log.t0:.0f} s)")
    return 0

