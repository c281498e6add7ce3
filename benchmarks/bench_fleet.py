"""Fleet execution: N simulated one-hour 100 Hz gyros, serial against a 2-worker local dask
cluster; per-worker first-task cost; scheduler overhead from a dry run of many no-op tasks.

    python benchmarks/bench_fleet.py [--units 200] [--workers 2] [--dry 10000] [--no-preload]

The cluster is the one ``analyze_many`` starts (:func:`noisefit.fleet.executor_for`: processes
of one thread, each warmed up by the ``noisefit.fleet`` preload as it starts); ``--no-preload``
starts the same cluster without it, to compare. The speed-up is given with the cluster's start
(preload included) counted against the parallel run, and without. Prints a markdown table and
the 1,000-unit estimate from the measured per-task cost. The issue's sizes are --units 200
--dry 10000.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import os
import time
import warnings


def _noop(i):
    return i


def _load():
    return "{:.2f}, {:.2f}, {:.2f}".format(*os.getloadavg())


@contextlib.contextmanager
def _cluster(workers, preload):
    """A Client.get_executor() of a local cluster of `workers` one-thread processes."""
    import distributed

    from noisefit import fleet

    if preload:
        with fleet.executor_for(n_workers=workers) as (ex, _):
            yield ex
        return
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=40) as cluster, \
            distributed.Client(cluster) as client:
        yield client.get_executor()


def _dry(ex, n):
    """Seconds for `n` no-op tasks through the executor `ex` (submitted, then all collected)."""
    t0 = time.perf_counter()
    futs = [ex.submit(_noop, i) for i in range(n)]
    for f in cf.as_completed(futs):
        f.result()
    return time.perf_counter() - t0


def _table(args, t_serial, t_start, t_par, t_dry, serial, par, loads):
    """The markdown rows of one run (figures in s unless marked)."""
    tab = par.table
    task_s = float(tab["seconds"].median())
    cc = par.compile_cost()
    idle = (args.workers * t_par - float(tab["seconds"].sum())) / args.units
    same = all((serial.draws(k)["log10"] == par.draws(k)["log10"]).all() for k in serial.table["key"])
    dry = t_dry / args.dry
    first = float(cc["compile_s"].max())
    rows = [
        ("units", f"{args.units} one-hour 100 Hz gyros (avar_posterior, N B K, default steps)"),
        ("load average (1, 5, 15 min) before / after serial / after parallel", " ; ".join(loads)),
        ("serial", f"{t_serial:.1f} s ({t_serial / args.units:.2f} s/unit, first task included)"),
        (f"{args.workers} workers", f"{t_par:.1f} s + {t_start:.1f} s cluster start "
         f"({'with' if not args.no_preload else 'no'} preload)"),
        ("speed-up, cluster start counted", f"{t_serial / (t_par + t_start):.2f}x"),
        ("speed-up, tasks only", f"{t_serial / t_par:.2f}x"),
        ("task median (serial / parallel)", f"{float(serial.table['seconds'].median()):.2f} / {task_s:.2f} s"),
        ("first task minus the later median: serial process / each worker",
         f"{float(serial.compile_cost()['compile_s'].iloc[0]):.1f} s / "
         + ", ".join(f"{v:.1f}" for v in cc["compile_s"]) + " s"),
        ("task CPU time / task wall time, serial / parallel (1 = a core to itself)",
         f"{serial.table['cpu_seconds'].sum() / serial.table['seconds'].sum():.2f} / "
         f"{tab['cpu_seconds'].sum() / tab['seconds'].sum():.2f}"),
        ("worker idle per task (W x wall - task seconds) / units",
         f"{idle * 1e3:.0f} ms = {idle / task_s:.1%} of a task"),
        ("dry run", f"{args.dry} no-op tasks in {t_dry:.1f} s = {dry * 1e3:.2f} ms/task "
         f"({dry / task_s:.2%} of a task)"),
        ("serial == parallel bit for bit", str(same)),
    ]
    for w in (1, 2, 16, 64):
        est = t_start + first + 1000 * task_s / w
        rows.append((f"1,000 units on {w} workers (start + first task + 1000 x task / W)",
                     f"{est / 60:.1f} min (scheduler floor 1000 x dry = {1000 * dry:.0f} s)"))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--units", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--dry", type=int, default=10000)
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--no-preload", action="store_true", dest="no_preload",
                    help="start the cluster without the noisefit.fleet warm-up preload")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    import noisefit as nf
    from noisefit import fleet

    p = nf.NoiseParams.from_datasheet("deg/s", arw=0.3, bias_instability=5.0, rrw=10.0)
    n = int(args.duration * 100)
    lot = {f"u{i:04d}": fleet.Simulated(p, n, 0.01, seed=i) for i in range(args.units)}
    loads = [_load()]
    t0 = time.perf_counter()
    serial = fleet.analyze_many(lot, components="NBK", executor="serial")
    t_serial = time.perf_counter() - t0
    loads.append(_load())
    t0 = time.perf_counter()
    with _cluster(args.workers, not args.no_preload) as ex:
        t_start = time.perf_counter() - t0
        t0 = time.perf_counter()
        par = fleet.analyze_many(lot, components="NBK", executor=ex)
        t_par = time.perf_counter() - t0
        loads.append(_load())
        t_dry = _dry(ex, args.dry)
    print("| | |\n|---|---|")
    for k, v in _table(args, t_serial, t_start, t_par, t_dry, serial, par, loads):
        print(f"| {k} | {v} |")


if __name__ == "__main__":
    main()
