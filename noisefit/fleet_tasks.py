"""The tasks of :func:`noisefit.fleet.analyze_many`: one per (unit, channel, method).

Sources (files, folders, globs, arrays, ``(y, dt)`` pairs, Recordings, :class:`Simulated`
recordings, callables) are expanded to named units, each unit's channels are read from the
file header, and every (unit, channel, method) becomes a :class:`Task` whose key
``"unit/channel/method"`` names its store files and seeds it: :func:`task_seed` derives the
sampler seed from ``(seed, key)`` by SHA-256 into a numpy SeedSequence, never from the order of
execution, so serial and parallel runs give the same draws. :func:`task_config` fingerprints
what a stored result depends on (a rerun skips a task whose record has the same one), and
:func:`task_data` reads a task's samples inside the worker (one channel, rate units, dt in s).
"""

from __future__ import annotations

import dataclasses
import glob as _glob
import hashlib
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["METHODS", "Simulated", "Task", "task_seed", "make_tasks", "task_config", "task_data"]

METHODS = ("avar", "kalman")
_FILE_SUFFIXES = (".csv", ".csv.gz", ".tsv", ".tsv.gz", ".txt", ".txt.gz", ".npz", ".npy",
                  ".parquet", ".bag", ".db3", ".mcap")



@dataclasses.dataclass(frozen=True)
class Simulated:
    """A simulated recording made inside the task: ``noisefit.simulate(params, n, dt, seed=seed)``.

    ``params`` a NoiseParams in rate `units` (default deg/s); `n` samples at interval `dt` s.
    Only these few numbers travel to the worker, not the samples; the data seed is part of the
    source (the task's sampler seed is derived separately, see :func:`task_seed`).
    """

    params: Any
    n: int
    dt: float
    seed: int
    units: str = "deg/s"

    def load(self):
        from noisefit.simulation import simulate

        return simulate(self.params, int(self.n), float(self.dt), seed=int(self.seed)), float(self.dt)


@dataclasses.dataclass(frozen=True)
class Task:
    """One unit of work: a channel of a source, analysed by one method.

    key : ``"unit/channel/method"``, unique in a run; names the store files and seeds the task.
    source : a file path (str), an array (n,) or (n, c), a :class:`Simulated`, or a callable
        returning ``(y, dt)``.
    column : column name or index within the source (None: the only one).
    """

    key: str
    unit: str
    channel: str
    method: str
    source: Any
    column: Any
    dt: float | None
    units: str | None
    components: str
    options: tuple
    seed: int
    load_options: tuple = ()


def task_seed(seed: int, key: str) -> int:
    """Seed of one task from the run's `seed` and the task `key` (independent of order/worker).

    ``SeedSequence([seed, *sha256(key) as 8 uint32 words]).generate_state(2, uint32)`` as one
    non-negative 63-bit int.
    """
    words = np.frombuffer(hashlib.sha256(key.encode()).digest(), dtype="<u4").tolist()
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *words]).generate_state(2, np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1]))


def _is_file_like(s) -> bool:
    return isinstance(s, (str, os.PathLike))


def _expand_path(s) -> list[Path]:
    text = os.fspath(s)
    if any(ch in text for ch in "*?["):
        found = sorted(Path(p) for p in _glob.glob(text, recursive=True))
        found = [p for p in found if p.is_file() or p.suffix in (".bag",)]
        if not found:
            raise FileNotFoundError(f"no files match {text!r}")
        return found
    p = Path(text)
    if p.is_dir():
        found = sorted(q for q in p.iterdir() if q.is_file() and q.name.endswith(_FILE_SUFFIXES))
        if not found:
            raise FileNotFoundError(f"{text}: no recordings ({', '.join(_FILE_SUFFIXES)}) in this folder")
        return found
    if not p.exists():
        raise FileNotFoundError(f"{text}: no such file, folder or glob match")
    return [p]


def _unit_names(paths: list[Path]) -> list[str]:
    """File stems, made unique by the parent folder where two share a stem."""
    stems = [p.name.split(".")[0] for p in paths]
    if len(set(stems)) == len(stems):
        return stems
    return [f"{p.parent.name}_{s}" for p, s in zip(paths, stems)]


def _normalise_sources(sources, dt) -> list[tuple[str, Any]]:
    """[(unit name, source)], where source is a Path, an ndarray, a Simulated or a callable."""
    if isinstance(sources, Mapping):
        items = [(str(k), v) for k, v in sources.items()]
    elif _is_file_like(sources) or isinstance(sources, (np.ndarray, Simulated)) or callable(sources):
        items = [(None, sources)]
    elif isinstance(sources, Iterable):
        items = [(None, s) for s in sources]
    else:
        raise TypeError(f"sources must be files, a glob, arrays, or a dict name -> source, not "
                        f"{type(sources).__name__}")
    if not items:
        raise ValueError("sources is empty: give files, a folder, a glob or arrays")
    out: list[tuple[str, Any]] = []
    for i, (name, s) in enumerate(items):
        if _is_file_like(s):
            paths = _expand_path(s)
            names = [name] if (name is not None and len(paths) == 1) else _unit_names(paths)
            out += [(n if name is None or len(paths) == 1 else f"{name}_{n}", p)
                    for n, p in zip(names, paths)]
        elif isinstance(s, Simulated) or callable(s):
            out.append((name or f"sim{i:04d}", s))
        else:
            if isinstance(s, tuple) and len(s) == 2:  # (y, dt)
                s, s_dt = s
                s = (np.asarray(s, dtype=float), float(s_dt))
            elif hasattr(s, "y") and hasattr(s, "dt"):  # a Recording
                s = (np.asarray(s.y, dtype=float), float(s.dt))
            else:
                arr = np.asarray(s, dtype=float)
                if arr.ndim not in (1, 2) or arr.shape[0] < 2:
                    raise ValueError(f"source {i}: an array must have shape (n,) or (n, c), not {arr.shape}")
                if dt is None:
                    raise ValueError(f"source {i} is an array: pass dt= (sampling interval in s) "
                                     "or give (y, dt) pairs")
                s = (arr, float(dt))
            out.append((name or f"array{i:04d}", s))
    names = [n for n, _ in out]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"unit names {dup} are not unique: give sources as a dict name -> source")
    return out


def _source_channels(src, column, load_options=()) -> list[tuple[str, Any]]:
    """[(channel name, column selector)] of one source, read from the file header where needed."""
    if column is not None:
        cols = [column] if isinstance(column, (str, int)) else list(column)
        return [(str(c), c) for c in cols]
    if isinstance(src, Path):
        rec = _load_file(str(src), None, load_options)
        return [(c, c) for c in rec.columns] if np.ndim(rec.y) == 2 else [(rec.columns[0], None)]
    if isinstance(src, tuple):
        y = src[0]
        return [("y", None)] if y.ndim == 1 else [(f"y_{j}", j) for j in range(y.shape[1])]
    return [("y", None)]


_FILE_CACHE: dict = {}


def _load_file(path: str, column, load_options: tuple):
    """noisefit.load with a one-file cache per process (the channels of one file are consecutive
    tasks, so a worker reads a multi-column file once, not once per channel)."""
    from noisefit.io import load

    key = (path, os.path.getmtime(path), load_options)
    if _FILE_CACHE.get("key") != key:
        _FILE_CACHE.clear()
        _FILE_CACHE["key"] = key
        _FILE_CACHE["rec"] = load(path, **dict(load_options))
    rec = _FILE_CACHE["rec"]
    if column is None:
        return rec
    return rec.channel(column)



def task_data(task: Task) -> tuple[np.ndarray, float, str | None]:
    """``(y, dt, units)`` of one task: its channel of the source as float64 samples (n,) in
    rate units, the sampling interval in s (the task's `dt` where given) and the units
    (the task's, else the source's, else None); ValueError where the channel is ambiguous."""
    src = task.source
    units = task.units
    if isinstance(src, Simulated):
        y, dt = src.load()
        units = units or src.units
    elif isinstance(src, (str, Path)):
        rec = _load_file(str(src), task.column, task.load_options)
        y, dt = np.asarray(rec.y, dtype=float), float(rec.dt)
        units = units or rec.units
    elif isinstance(src, tuple):
        y, dt = src
    else:
        out = src()
        y, dt = out[0], float(out[1])
        units = units or getattr(out, "units", None)
    y = np.asarray(y, dtype=float)
    if task.column is not None and not isinstance(src, (str, Path)):
        if y.ndim != 2:
            raise ValueError(f"column {task.column!r} given but the source has one channel")
        y = y[:, int(task.column)]
    if y.ndim == 2 and y.shape[1] == 1:
        y = y[:, 0]
    if y.ndim != 1:
        raise ValueError(f"source has {y.shape[1]} channels: name the one to analyse (column=...)")
    return y, float(task.dt or dt), units



def _canon_options(options) -> tuple:
    return tuple(sorted((str(k), v) for k, v in dict(options or {}).items()))


def make_tasks(sources, *, methods=("avar",), column=None, dt=None, units=None, components="QNBKR",
               seed=0, method_options=None, load_options=None) -> list[Task]:
    """The task list :func:`analyze_many` runs (one per unit x channel x method)."""
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise ValueError(f"methods={methods!r}: use a subset of {METHODS}")
    from noisefit.params import parse_components

    comps = "".join(parse_components(components))
    method_options = dict(method_options or {})
    extra = sorted(set(method_options) - set(METHODS))
    if extra:
        raise ValueError(f"method_options has keys {extra}; use {METHODS}")
    lopts = _canon_options(load_options)
    tasks = []
    for unit, src in _normalise_sources(sources, dt):
        for ch, col in _source_channels(src, column, lopts):
            for m in methods:
                key = f"{unit}/{ch}/{m}"
                tasks.append(Task(key=key, unit=unit, channel=ch, method=m, source=src, column=col,
                                  dt=dt if not isinstance(src, tuple) else None, units=units,
                                  components=comps, options=_canon_options(method_options.get(m)),
                                  seed=task_seed(seed, key), load_options=lopts))
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("two tasks share a key (unit/channel/method): give unique unit names")
    return tasks


def task_config(task: Task) -> str:
    """SHA-1 of what a task's result depends on (method, components, options, seed, dt,
    units, load options): a stored record with the same config is reused on a rerun."""
    return hashlib.sha1(repr((task.method, task.components, task.options, task.seed, task.dt,
                              task.units, task.load_options)).encode()).hexdigest()
