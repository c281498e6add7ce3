"""The command line of the fleet work: ``noisefit fleet DIR_OR_GLOB ...`` and ``noisefit fleet
--demo`` (an embedded simulated lot). Numerics are imported inside :func:`cmd_fleet`, after the
arguments are parsed, so ``noisefit --help`` stays quick."""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["add_cli", "cmd_fleet", "demo_lot", "DEMO_LOT"]


# --------------------------------------------------------------------------------------------
# CLI (registered in noisefit.cli)
# --------------------------------------------------------------------------------------------

def add_cli(subparsers) -> None:
    """Add ``noisefit fleet`` to the CLI's subparsers (see :func:`cmd_fleet`)."""
    f = subparsers.add_parser(
        "fleet", help="analyse a lot of recordings and pool the units",
        description="Run the AVAR posterior on every channel of every recording (in parallel on "
        "dask), pool the units (log10 of each parameter normal across units) and check population "
        "claims such as 'arw:typ<=0.3 deg/sqrt(h)' (the population median) and 'arw:max<=0.5 "
        "deg/sqrt(h)' (the 95th percentile). Writes units.csv, population.csv, claims.csv, "
        "fleet.html and the results store (resumable) to --out.")
    f.add_argument("sources", nargs="*", help="files, folders or globs (quote the glob)")
    f.add_argument("--demo", action="store_true", help="an embedded simulated lot of gyros")
    f.add_argument("--column", action="append", metavar="C",
                   help="channel(s) to analyse (repeat or comma-separate)")
    f.add_argument("--units", help="rate units of the data where the files do not say (e.g. deg/s)")
    f.add_argument("--rate", type=float, help="sampling rate in Hz where the files have no time column")
    f.add_argument("--claims", nargs="+", metavar="CLAIM", default=[],
                   help="population claims quantity:stat<=value unit, stat typ (median), max "
                   "(--max-quantile), q99 (a quantile) or all (every unit)")
    f.add_argument("--max-quantile", type=float, default=0.95, dest="max_quantile",
                   help="the population quantile a 'max' claim is about (default 0.95)")
    f.add_argument("--level", type=float, default=0.95, help="verdict level (default 0.95)")
    f.add_argument("--group-by", dest="group_by", choices=("none", "channel", "unit"), default="channel",
                   help="pool units per channel (default), every channel together, or axes per unit")
    f.add_argument("--components", default="QNBKR", help="noise terms fitted (default QNBKR)")
    f.add_argument("--scheduler", help="dask scheduler address, e.g. tcp://host:8786")
    f.add_argument("--workers", type=int, help="local workers (default: one per core)")
    f.add_argument("--serial", action="store_true", help="run in this process (no dask)")
    f.add_argument("--out", default="noisefit-fleet", help="output folder (default noisefit-fleet)")
    f.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(handler=cmd_fleet)


DEMO_LOT = dict(units=12, duration=900.0, rate=100.0, arw=(0.25, 0.15), bias_instability=(5.0, 0.2),
                rrw=(8.0, 0.25))


def demo_lot(n_units: int | None = None, seed: int = 0) -> dict:
    """The embedded simulated lot of ``noisefit fleet --demo``: gyros (deg/s) whose ARW, BI and RRW
    are log-normal across units (median, sd of log10) as in ``DEMO_LOT``; 15 min at 100 Hz."""
    import numpy as np

    from noisefit.fleet import Simulated
    from noisefit.params import NoiseParams

    n_units = int(n_units or DEMO_LOT["units"])
    rng = np.random.default_rng(seed)
    lot = {}
    for i in range(n_units):
        q = {k: float(10 ** (math.log10(DEMO_LOT[k][0]) + DEMO_LOT[k][1] * rng.standard_normal()))
             for k in ("arw", "bias_instability", "rrw")}
        p = NoiseParams.from_datasheet("deg/s", **q)
        lot[f"unit{i:02d}"] = Simulated(p, int(DEMO_LOT["duration"] * DEMO_LOT["rate"]),
                                        1.0 / DEMO_LOT["rate"], seed=1000 + i, units="deg/s")
    return lot


def cmd_fleet(args) -> int:
    """``noisefit fleet``: numerics imported here, not at CLI start-up."""
    import sys

    from noisefit import population, population_report
    from noisefit.fleet import analyze_many

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    column = None
    if args.column:
        column = [c.strip() for item in args.column for c in item.split(",") if c.strip()]
        column = [int(c) if c.isdigit() else c for c in column]
    if args.demo:
        if args.sources:
            raise ValueError("give sources or --demo, not both")
        sources = demo_lot(seed=args.seed)
        components, units = "NBK", "deg/s"
    else:
        if not args.sources:
            raise ValueError("give files, folders or a glob (or --demo)")
        sources, components, units = list(args.sources), args.components, args.units
    claims = [population.parse_population_claim(c) for c in args.claims]
    if args.demo and not claims:
        claims = [population.parse_population_claim(c) for c in
                  ("arw:typ<=0.3 deg/sqrt(h)", "arw:max<=0.5 deg/sqrt(h)", "bias_instability:typ<=6 deg/h")]
    res = analyze_many(sources, column=column, units=units, components=components,
                       executor="serial" if args.serial else None, scheduler=args.scheduler,
                       n_workers=args.workers, store=out / "store", seed=args.seed,
                       progress=not args.quiet and sys.stderr.isatty(),
                       load_options={"rate": args.rate} if args.rate else None)
    res.table.to_csv(out / "units.csv", index=False)
    nfail = int((res.table["status"] != "ok").sum())
    group = {"none": None, "channel": "channel", "unit": "unit"}[args.group_by]
    fits = population.fit(res, group_by=group, max_quantile=args.max_quantile, seed=args.seed)
    if not isinstance(fits, dict):
        fits = {"all": fits}
    pop_rows, claim_rows = [], []
    for g, pf in fits.items():
        s = pf.summary()
        s.insert(0, "group", g)
        pop_rows.append(s)
        if claims:
            c = pf.check(claims, level=args.level)
            c.insert(0, "group", g)
            claim_rows.append(c)
    import pandas as pd

    pop = pd.concat(pop_rows) if pop_rows else pd.DataFrame()
    pop.to_csv(out / "population.csv", index=False)
    ctab = pd.concat(claim_rows) if claim_rows else pd.DataFrame()
    ctab.to_csv(out / "claims.csv", index=False)
    population_report.write_html(out / "fleet.html", fits, ctab, res)
    if not args.quiet:
        print(f"{len(res.table)} tasks ({res.timing['tasks_skipped']} from the store, {nfail} failed) "
              f"in {res.timing['wall_s']:.1f} s on {res.timing['executor']}")
        with pd.option_context("display.width", 160, "display.max_columns", 20):
            print(pop.to_string(index=False))
            if len(ctab):
                cols = ["group", "claim", "estimate", "lo", "hi", "p_holds", "verdict"]
                print(ctab[cols].to_string(index=False))
        print(f"wrote {out / 'fleet.html'}, units.csv, population.csv, claims.csv")
    return 0
