"""A resumable, shardable loop over simulated datasets, shared by the calibration studies:
rows are appended to a CSV (flushed per dataset), so a run killed half-way resumes where
it stopped, and ``--shard k/K`` splits the datasets across processes."""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path


def run_datasets(analyse: Callable[[int, int], list[dict]], fields: Sequence[str], n: int,
                 seed: int, out: Path, shard: tuple[int, int]) -> None:
    """Call ``analyse(i, seed)`` for each dataset i < n of this shard not yet in `out`, and
    append its rows (dicts, keys among `fields`) to the CSV `out`."""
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
        for i in range(n):
            if i % K != k or (i, seed) in done:
                continue
            t0 = time.perf_counter()
            for r in analyse(i, seed):
                w.writerow({key: r.get(key, "") for key in fields})
            f.flush()
            os.fsync(f.fileno())
            print(f"dataset {i}: {time.perf_counter() - t0:.1f} s", flush=True)
