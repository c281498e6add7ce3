"""A resumable, shardable loop over simulated datasets, shared by the calibration studies:
rows are appended to a CSV (flushed per dataset), so a run killed half-way resumes where
it stopped, and ``--shard k/K`` splits the datasets across processes. With ``--scheduler
tcp://host:port`` (a dask cluster) or ``--workers N`` (a local one) the datasets run on the
executor layer of :func:`noisefit.fleet.analyze_many` (:func:`noisefit.fleet.executor_for`),
the rows still written here as each dataset finishes."""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path


def add_executor_args(ap) -> None:
    """--scheduler and --workers for a calibration script's argparse parser."""
    ap.add_argument("--scheduler", default=None,
                    help="run the datasets on the dask cluster at this address (tcp://host:port)")
    ap.add_argument("--workers", type=int, default=None,
                    help="run the datasets on a local dask cluster of this many processes")


def run_datasets(analyse: Callable[[int, int], list[dict]], fields: Sequence[str], n: int,
                 seed: int, out: Path, shard: tuple[int, int], *, scheduler: str | None = None,
                 workers: int | None = None) -> None:
    """Call ``analyse(i, seed)`` for each dataset i < n of this shard not yet in `out`, and
    append its rows (dicts, keys among `fields`) to the CSV `out`; in this process, or on a
    dask cluster (`scheduler` address, or `workers` local processes)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if out.exists():
        with out.open() as f:
            done = {(int(r["dataset"]), int(r["seed"])) for r in csv.DictReader(f)}
    new = not out.exists()
    k, K = shard
    with out.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        if new:
            w.writeheader()
        todo = [i for i in range(n) if i % K == k and (i, seed) not in done]

        def write(i, rows, seconds):
            for r in rows:
                w.writerow({key: r.get(key, "") for key in fields})
            f.flush()
            os.fsync(f.fileno())
            print(f"dataset {i}: {seconds:.1f} s", flush=True)

        if scheduler is None and workers is None:
            for i in todo:
                t0 = time.perf_counter()
                write(i, analyse(i, seed), time.perf_counter() - t0)
            return
        import concurrent.futures as cf

        from noisefit.fleet import executor_for

        with executor_for(scheduler=scheduler, n_workers=workers) as (ex, how):
            print(f"running {len(todo)} datasets on {how}", flush=True)
            t0 = time.perf_counter()
            futures = {ex.submit(analyse, i, seed): i for i in todo}
            for fut in cf.as_completed(futures):
                write(futures[fut], fut.result(), time.perf_counter() - t0)
