"""Fleet execution: N simulated one-hour 100 Hz gyros, serial against a 2-worker local dask
cluster; per-worker compile cost; scheduler overhead from a dry run of many no-op tasks.

    python benchmarks/bench_fleet.py [--units 200] [--workers 2] [--dry 10000]

Prints a table. The issue's sizes are --units 200 --dry 10000; on a shared 2-core machine use
fewer units (the figures in benchmarks/README.md say which were used).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import time
import warnings


def _noop(i):
    return i


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--units", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--dry", type=int, default=10000)
    ap.add_argument("--duration", type=float, default=3600.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    import distributed

    import noisefit as nf
    from noisefit import fleet

    p = nf.NoiseParams.from_datasheet("deg/s", arw=0.3, bias_instability=5.0, rrw=10.0)
    n = int(args.duration * 100)
    lot = {f"u{i:04d}": fleet.Simulated(p, n, 0.01, seed=i) for i in range(args.units)}
    comps = "NBK"

    t0 = time.perf_counter()
    serial = fleet.analyze_many(lot, components=comps, executor="serial")
    t_serial = time.perf_counter() - t0

    t0 = time.perf_counter()
    cluster = distributed.LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
    client = distributed.Client(cluster)
    t_start = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        par = fleet.analyze_many(lot, components=comps, executor=client)
        t_par = time.perf_counter() - t0
        ex = client.get_executor()
        t0 = time.perf_counter()
        futs = [ex.submit(_noop, i) for i in range(args.dry)]
        for f in cf.as_completed(futs):
            f.result()
        t_dry = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    same = all((serial.draws(k)["log10"] == par.draws(k)["log10"]).all() for k in serial.table["key"])
    task_s = float(par.table["seconds"].median())
    cc = par.compile_cost()
    busy = float(par.table["seconds"].sum()) / args.workers
    print(f"| units | {args.units} one-hour 100 Hz gyros (avar_posterior, NBK) |")
    print("|---|---|")
    print(f"| serial | {t_serial:.1f} s ({t_serial / args.units:.2f} s/unit, first task included) |")
    print(f"| {args.workers} workers | {t_par:.1f} s (+ {t_start:.1f} s cluster start) |")
    print(f"| speed-up | {t_serial / t_par:.2f}x (with start: {t_serial / (t_par + t_start):.2f}x) |")
    print(f"| task median | {task_s:.2f} s |")
    print(f"| worker first task - later median (compile, per worker) | "
          f"{', '.join(f'{v:.1f}' for v in cc['compile_s'])} s |")
    print(f"| scheduling + transfer per task (wall - busy/worker) | "
          f"{(t_par - busy) / args.units * 1000:.0f} ms |")
    print(f"| dry run | {args.dry} no-op tasks in {t_dry:.1f} s = {t_dry / args.dry * 1e3:.2f} ms/task "
          f"({t_dry / args.dry / task_s:.2%} of a task) |")
    print(f"| serial == parallel bit for bit | {same} |")


if __name__ == "__main__":
    main()
