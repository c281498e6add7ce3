"""The results store of :func:`noisefit.fleet.analyze_many`: one record and one file of draws
per task, streamed as tasks finish, every file written atomically (:mod:`noisefit._files`),
so a rerun resumes where a killed one stopped.

    DIR/records/<key>.json   the task's summary row (the source of truth for resuming)
    DIR/draws/<key>.npz      posterior draws: log10 (S, d), logprior (S, d), names, prior bounds
    DIR/summary.parquet      every row in one table (rewritten at most every 2 s and at the end)
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from noisefit._files import atomic_open, atomic_write_text
from noisefit.json_safe import jsonable

__all__ = ["FleetResult", "ResultStore", "load_store"]

_PARQUET_EVERY_S = 2.0


# --------------------------------------------------------------------------------------------
# Store
# --------------------------------------------------------------------------------------------

def _safe(key: str) -> str:
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", key)[:120]
    return f"{base}-{hashlib.sha1(key.encode()).hexdigest()[:8]}"


class ResultStore:
    """The results folder `root` of a fleet run (created if missing): per task key a JSON
    record (the row and its config) and an ``.npz`` of draws, and the summary table; every
    file written atomically (module docstring)."""

    def __init__(self, root):
        self.root = Path(root)
        (self.root / "records").mkdir(parents=True, exist_ok=True)
        (self.root / "draws").mkdir(parents=True, exist_ok=True)
        self._last_parquet = 0.0

    def record_path(self, key):
        """Path of task `key`'s JSON record."""
        return self.root / "records" / f"{_safe(key)}.json"

    def draws_path(self, key):
        """Path of task `key`'s ``.npz`` of draws."""
        return self.root / "draws" / f"{_safe(key)}.npz"

    def done(self, key, config) -> dict | None:
        """Task `key`'s stored record if it was written with this `config`, else None (also
        for a missing or unreadable record)."""
        p = self.record_path(key)
        if not p.exists():
            return None
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError):
            return None
        if rec.get("config") != config:
            return None
        return rec

    def write(self, row, draws, config):
        """Store a finished task: its draws (if any), then its JSON-safe row with `config`."""
        if draws is not None:
            with atomic_open(self.draws_path(row["key"]), "wb") as f:
                np.savez(f, **draws)
        rec = {k: jsonable(v) for k, v in row.items()}
        rec["config"] = config
        atomic_write_text(self.record_path(row["key"]), json.dumps(rec, indent=1))

    def write_table(self, rows, force=False):
        """Rewrite ``summary.parquet`` from `rows`, at most every 2 s unless `force`."""
        if not force and time.monotonic() - self._last_parquet < _PARQUET_EVERY_S:
            return
        import pandas as pd

        with atomic_open(self.root / "summary.parquet", "wb") as f:
            pd.DataFrame(rows).to_parquet(f, index=False)
        self._last_parquet = time.monotonic()

    def load_draws(self, key) -> dict:
        """Task `key`'s draws, name -> array (see :func:`noisefit.fleet.draws_of`)."""
        with np.load(self.draws_path(key)) as z:
            return {k: z[k] for k in z.files}


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class FleetResult:
    """What :func:`analyze_many` returns.

    table : pandas DataFrame, one row per task in task order: key, unit, channel, method, status
        ("ok" / "failed"), error, Q..R medians and 90% intervals (``N_median``, ``N_lo``,
        ``N_hi``, ``N_upper_limit``; rate units), units, n_samples, dt, seconds (the task's own
        wall time), pid, worker_task (tasks that worker ran before this one), seed, skipped
        (True where a previous run's result was reused).
    store : the results folder or None.
    timing : wall time of the run, tasks run and skipped, the executor used.
    """

    table: Any
    store: Path | None
    timing: dict
    _draws: dict = dataclasses.field(default_factory=dict, repr=False)

    @property
    def failed(self):
        return self.table[self.table["status"] != "ok"]

    def draws(self, key: str) -> dict[str, np.ndarray]:
        """The posterior draws of task `key` (see :func:`draws_of`)."""
        if key in self._draws:
            return self._draws[key]
        if self.store is None:
            raise KeyError(f"no draws for {key!r}")
        return ResultStore(self.store).load_draws(key)

    def compile_cost(self):
        """Per worker process: seconds of its first task, median of its later tasks, and their
        difference (the one-off cost of imports, JAX compilation and numba cache loads)."""
        import pandas as pd

        t = self.table[(self.table["status"] == "ok") & ~self.table["skipped"]]
        rows = []
        for pid, g in t.groupby("pid"):
            first = g[g["worker_task"] == g["worker_task"].min()]["seconds"].iloc[0]
            rest = g[g["worker_task"] > g["worker_task"].min()]["seconds"]
            med = float(rest.median()) if len(rest) else np.nan
            rows.append(dict(pid=pid, tasks=len(g), first_task_s=float(first), later_task_median_s=med,
                             compile_s=float(first) - med))
        return pd.DataFrame(rows)


def load_store(store) -> FleetResult:
    """A FleetResult from a results folder written by :func:`analyze_many` (no computing)."""
    import pandas as pd

    st = ResultStore(store)
    recs = []
    for p in sorted((st.root / "records").glob("*.json")):
        rec = json.loads(p.read_text())
        rec.pop("config", None)
        rec["skipped"] = True
        recs.append(rec)
    if not recs:
        raise FileNotFoundError(f"{store}: no task records (records/*.json)")
    return FleetResult(pd.DataFrame(recs), st.root, {"tasks_run": 0, "tasks_skipped": len(recs)})
