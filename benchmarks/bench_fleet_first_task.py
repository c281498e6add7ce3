"""A fresh worker's first task against its later ones: what the fleet preload
(``noisefit.fleet.warm_up``) and JAX's persistent compilation cache each take off it.

    python benchmarks/bench_fleet_first_task.py [--tasks 3] [--repeat 1]

Each configuration runs in a fresh Python process (as a dask worker is): import noisefit.fleet,
optionally ``warm_up()``, then `--tasks` one-hour 100 Hz gyro tasks (avar_posterior, N B K).
CPU seconds (process_time, every thread of the process) are reported, so other load on the
machine inflates them less than wall time. The cache is a fresh temporary folder, filled by one
untimed process first (JAX_COMPILATION_CACHE_DIR, with the minimum compile time and entry size
set to keep every compilation: JAX's default keeps only compilations over 1 s, and none of a
task's is that long).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
t0 = time.process_time()
import noisefit as nf
from noisefit import fleet
if sys.argv[1] == "1":
    fleet.warm_up()
t_start = time.process_time() - t0
p = nf.NoiseParams.from_datasheet("deg/s", arw=0.3, bias_instability=5.0, rrw=10.0)
ts = []
for i in range(int(sys.argv[2])):
    task = fleet.make_tasks({f"u{i}": fleet.Simulated(p, 360000, 0.01, seed=i)}, components="NBK")[0]
    a = time.process_time()
    fleet.run_task(task)
    ts.append(time.process_time() - a)
print(json.dumps({"start": t_start, "tasks": ts}))
"""


def _child(warm: bool, tasks: int, cache: str | None) -> dict:
    env = dict(os.environ)
    for k in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
              "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"):
        env.pop(k, None)
    if cache:
        env.update(JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
                   JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="-1")
    out = subprocess.run([sys.executable, "-c", CHILD, "1" if warm else "0", str(tasks)], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    print("load average {:.2f}, {:.2f}, {:.2f}".format(*os.getloadavg()))
    print("| preload warm_up | JAX cache | import (+ warm_up) CPU s | first task | later tasks (min) "
          "| first - later |\n|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as cache:
        _child(False, 1, cache)  # fills the cache (untimed)
        for _ in range(args.repeat):
            for warm in (False, True):
                for c in (None, cache):
                    r = _child(warm, args.tasks, c)
                    first, later = r["tasks"][0], min(r["tasks"][1:])
                    print(f"| {'yes' if warm else 'no'} | {'warm' if c else 'off'} | {r['start']:.2f} | "
                          f"{first:.2f} | {later:.2f} | {first - later:.2f} |")


if __name__ == "__main__":
    main()
