"""Many recordings in parallel: one task per (unit, channel, method), streamed to a results store.

    result = analyze_many("lot42/*.csv", column=["gyro_x_dps", "gyro_y_dps"], units="deg/s",
                          store="lot42-results", progress=True)
    result.table                      # one row per task: medians, 90% intervals, status, timing
    noisefit.population.fit(result)   # pool the units (hierarchical model)

Execution
---------
Tasks go to any :class:`concurrent.futures.Executor` (``executor=``; ``"serial"`` runs them in
this process). Without one, a local ``dask.distributed`` cluster is started (processes, one
thread each, one worker per core, with glibc's own malloc thresholds and no profiler:
``_local_worker_config``) and closed at the end; ``scheduler="tcp://host:port"``
connects to a running cluster instead (``dask scheduler`` / ``dask worker`` on the machines;
the workers need noisefit installed and read the files at the same paths).

Each worker process imports noisefit once (which turns on JAX's float64 mode, the one place
where it is set, so x64 holds inside the workers too), then keeps its JAX compilations and the
numba kernels (cached on disk) for every later task: the compile cost is paid once per worker,
not once per task. The local cluster's workers run :func:`warm_up` as they start (the dask
preload :func:`dask_setup`; on a cluster of your own start the workers with
``dask worker tcp://host:8786 --preload noisefit.fleet``): the modules and numba kernels a task
loads are loaded before the first task, which then pays only its JAX compilations.
``FleetResult.table`` records, per task, the worker process (``pid``) and how many tasks that
process ran before it (``worker_task``), so the cost of a worker's first task
against the rest is read straight off the table (``FleetResult.compile_cost()``; figures in
``benchmarks/README.md``).

Reproducibility
---------------
Every task's seed is derived from ``(seed, task key)`` (:func:`task_seed`, SHA-256 of the key
into a numpy SeedSequence), never from the order of execution, and every task runs with one
numba thread (``numba.set_num_threads(1)``, restored after), so a serial run and a parallel
run give the same draws bit for bit.

The store (resumable runs)
--------------------------
``store=DIR`` streams each finished task to disk as it completes, every file written to a
temporary name and moved into place with :func:`os.replace` (a killed run leaves no half file):

    DIR/records/<key>.json   the task's summary row (the source of truth for resuming)
    DIR/draws/<key>.npz      posterior draws: log10 (S, d), logprior (S, d), names, prior bounds
    DIR/summary.parquet      every row in one table (rewritten at most every 2 s and at the end)

A rerun with the same store skips every task whose record says ``ok`` with the same
configuration (methods, components, options, seed) and retries failed ones
(``retry_failed=True``). A killed worker loses only the task it was running: dask reschedules it
on another worker; a task that raises is recorded as ``failed`` with its reason and the rest
go on.

The sources and their tasks (keys, seeds, configurations, reading a task's data) are in
:mod:`noisefit.fleet_tasks`, the store in :mod:`noisefit.fleet_store`; this module runs them.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from noisefit.fleet_store import FleetResult, ResultStore, load_store  # noqa: F401  (re-exported)
from noisefit.fleet_tasks import (  # noqa: F401  (public names kept at their old path)
    METHODS,
    Simulated,
    Task,
    make_tasks,
    task_config,
    task_data,
    task_seed,
)
from noisefit.params import NAMES

__all__ = ["analyze_many", "executor_for", "FleetResult", "Simulated", "SerialExecutor", "task_seed", "Task",
           "load_store", "warm_up", "dask_setup"]


# --------------------------------------------------------------------------------------------
# The task function (runs in the workers)
# --------------------------------------------------------------------------------------------

_WORKER = {"tasks": 0}


@contextlib.contextmanager
def _one_numba_thread():
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _posterior(task: Task, y, dt, units):
    import noisefit as nf

    opts = dict(task.options)
    if task.method == "avar":
        av = nf.allan_variance(y, dt, units=units)
        return nf.avar_posterior(av, components=task.components, seed=task.seed, **opts)
    if task.method == "kalman":
        post = nf.kalman_posterior(y, dt, components=task.components, seed=task.seed, **opts)
        if getattr(post, "units", None) is None and units is not None:
            post.units = units
        return post
    raise ValueError(f"unknown method {task.method!r}; use one of {METHODS}")


def draws_of(post) -> dict[str, np.ndarray]:
    """What the store keeps of a Posterior: log10 draws (S, d), the unit prior's marginal log
    densities of each parameter at those draws (S, d; the prior is a product over parameters),
    the names and the prior's bounds and knees (rate units; knee 0 = none). Where the draws
    average the fits with and without an unresolved term (``fit.averaged``,
    :mod:`noisefit.avar_term_average`), a term at its prior's floor is an atom the unit
    prior's density does not describe, so the population fit could not reweight it: an
    averaged B keeps the draws of the fits with B only, and an averaged Q is left out (the
    other parameters keep both fits', with Q and without it, as the fleet calibration of
    ``benchmarks/calibration_fleet.py`` measured them)."""
    names = tuple(post.names)
    x = np.asarray(post.chains, dtype=float).reshape(-1, len(names))
    averaged = tuple(getattr(post.fit, "averaged", ()))
    present = [post.where_present(n) for n in averaged if n != "Q"]
    if present:   # the runs where B is present
        x = x[np.all(present, axis=0)]
    if "Q" in averaged:
        keep = [j for j, n in enumerate(names) if n != "Q"]
        names, x = tuple(names[j] for j in keep), x[:, keep]
    prior = post.prior
    lp = np.column_stack([prior.subset([n]).logpdf(x[:, [j]]) for j, n in enumerate(names)])
    return {"names": np.array(names), "log10": x, "logprior": lp,
            "prior_bounds": np.array([prior.bounds[n] for n in names], dtype=float),
            "prior_knee": np.array([prior.knee.get(n, 0.0) for n in names], dtype=float),
            "units": np.array(post.units or "")}


def _summary(post, level: float = 0.9) -> dict:
    row: dict[str, Any] = {}
    ivl = post.interval(level)
    for n in NAMES:
        if n in post.names:
            s = np.asarray(post.samples[n])
            row[f"{n}_median"] = float(np.median(s))
            row[f"{n}_lo"], row[f"{n}_hi"] = ivl[n]
            row[f"{n}_upper_limit"] = bool(post.upper_limits.get(n, False))
        else:
            row[f"{n}_median"] = row[f"{n}_lo"] = row[f"{n}_hi"] = np.nan
            row[f"{n}_upper_limit"] = False
    d = getattr(post, "diagnostics", None)

    def diag(name, default):
        if isinstance(d, Mapping):
            return d.get(name, default)
        return getattr(d, name, default)

    row["converged"] = bool(diag("converged", False))
    row["acceptance"] = float(np.mean(diag("acceptance_fraction", np.nan)))
    row["n_draws"] = int(post.n_draws)
    return row


def run_task(task: Task) -> dict:
    """Run one task; never raises for a bad channel: ``{"row": {...}, "draws": {...} or None}``
    with ``row["status"]`` ``"ok"`` or ``"failed"`` and ``row["error"]`` the reason;
    ``row["seconds"]`` its wall time, ``row["cpu_seconds"]`` the CPU time of its process over it
    (every thread)."""
    import noisefit  # noqa: F401  (float64 mode on in this process, once)

    t0, c0 = time.perf_counter(), time.process_time()
    row: dict[str, Any] = dict(key=task.key, unit=task.unit, channel=task.channel, method=task.method,
                               seed=task.seed, pid=os.getpid(), worker_task=_WORKER["tasks"],
                               started=time.time())
    _WORKER["tasks"] += 1
    draws = None
    try:
        with _one_numba_thread():
            y, dt, units = task_data(task)
            row.update(n_samples=int(y.size), dt=dt, units=units or "")
            post = _posterior(task, y, dt, units)
        row.update(_summary(post))
        draws = draws_of(post)
        row.update(status="ok", error="")
    except TASK_ERRORS as err:  # a failed channel is recorded and does not stop the rest
        row.update(status="failed", error=f"{type(err).__name__}: {' '.join(str(err).split())}"[:500])
    row["seconds"] = time.perf_counter() - t0
    row["cpu_seconds"] = time.process_time() - c0  # below `seconds` where the worker waited for a core
    return {"row": row, "draws": draws}


#: what a task can raise and be recorded as failed with (bad data, a failed fit, a file that
#: cannot be read, a JAX/XLA runtime error); anything else is a bug and stops the run
TASK_ERRORS = (ValueError, TypeError, OSError, ArithmeticError, np.linalg.LinAlgError,
               MemoryError, RuntimeError)


#: what a task loads on first use beyond ``import noisefit.fleet`` (emcee, scipy.signal and
#: the AVAR kernels are each 0.2-2 s): :func:`warm_up` loads them before a worker's first task
TASK_MODULES = ("emcee", "scipy.optimize", "scipy.signal", "scipy.stats", "noisefit.simulation",
                "noisefit.avar", "noisefit.avar_path", "noisefit.avar_likelihood", "noisefit.sampler",
                "noisefit.posterior", "noisefit.kalman")


def warm_up() -> float:
    """Load in this process what a task needs before its first one: the modules of
    :data:`TASK_MODULES`, and the numba AVAR kernels from their disk cache (one AVAR of 4,096
    simulated samples). Returns the seconds it took. Nothing here changes a later task's
    results (no global random state is touched); JAX compilations of the tasks' own shapes are
    still paid by the first task (set ``JAX_COMPILATION_CACHE_DIR`` to keep them on disk across
    runs: benchmarks/README.md measures both)."""
    import importlib

    t0 = time.perf_counter()
    for name in TASK_MODULES:
        importlib.import_module(name)
    from noisefit.avar import allan_variance
    from noisefit.params import NoiseParams
    from noisefit.simulation import simulate

    with _one_numba_thread():
        allan_variance(simulate(NoiseParams(N=1e-3, B=1e-4, K=1e-5), 4096, 0.01, seed=0), 0.01)
    return time.perf_counter() - t0


def dask_setup(worker) -> None:
    """The dask preload hook: ``dask worker --preload noisefit.fleet`` (and every local cluster
    of :func:`executor_for`) runs :func:`warm_up` in each worker as it starts, before it takes
    a task, so that its first task costs what the later ones do plus its JAX compilations."""
    worker.noisefit_warm_up_s = warm_up()


def _lost_task_errors() -> tuple:
    """What a future raises when its task, not the task's code, was lost: the worker was
    killed (dask's KilledWorker), the connection or the pool broke, the task was cancelled."""
    lost = (cf.CancelledError, OSError, RuntimeError)
    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - a dependency; a plain Executor then
        return lost
    return (*lost, KilledWorker)


# --------------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------------

class SerialExecutor(cf.Executor):
    """Runs each submitted call at once, in this process (the reference for bit-for-bit checks)."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        # run_task records its own failures; anything else raised here is a bug and propagates
        fut.set_result(fn(*args, **kwargs))
        return fut


@contextlib.contextmanager
def executor_for(executor=None, scheduler=None, n_workers=None):
    """``(executor, description)`` for a run, as a context manager: `executor` as given (a
    concurrent.futures.Executor, a distributed.Client, "serial"), else a client of the dask
    cluster at `scheduler` (tcp://host:port), else a local dask cluster of `n_workers`
    processes with one thread each (default: one per core; each warmed up at its start by the
    preload :func:`dask_setup`), closed on exit. The executor layer
    of :func:`analyze_many`, and of the calibration studies in benchmarks/."""
    if executor is not None and scheduler is not None:
        raise ValueError("give executor= or scheduler=, not both")
    if isinstance(executor, str):
        if executor != "serial":
            raise ValueError(f"executor={executor!r}: give a concurrent.futures.Executor, a "
                             "dask.distributed Client, 'serial', or None (a local dask cluster)")
        yield SerialExecutor(), "serial"
        return
    if executor is not None:
        if hasattr(executor, "get_executor") and not isinstance(executor, cf.Executor):
            yield executor.get_executor(), "dask client"  # a distributed.Client
        elif isinstance(executor, cf.Executor):
            yield executor, type(executor).__name__
        else:
            raise TypeError(f"executor must be a concurrent.futures.Executor, not {type(executor).__name__}")
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError as err:  # pragma: no cover - a dependency
        raise ImportError("analyze_many without an executor needs dask.distributed: "
                          "pip install 'dask[distributed]'") from err
    if scheduler is not None:
        if not re.match(r"^(tcp|tls|inproc|ucx|ws|wss)://", str(scheduler)):
            raise ValueError(f"scheduler={scheduler!r}: give an address such as tcp://host:8786")
        with Client(str(scheduler)) as client:
            yield client.get_executor(), f"dask {scheduler}"
        return
    n = int(n_workers or os.cpu_count() or 1)
    with _local_worker_config(), LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                              dashboard_address=None, silence_logs=40,
                                              preload=["noisefit.fleet"]) as cluster:
        with Client(cluster) as client:
            yield client.get_executor(), f"dask local cluster, {n} workers"


def _local_worker_config():
    """The dask settings the local cluster's workers start with (a ``dask.config.set``
    context), two changes from dask's defaults, measured in benchmarks/README.md (fleet):

    - no ``MALLOC_TRIM_THRESHOLD_`` in the workers' environment. Dask sets it to 65536, and a
      glibc trim threshold set by hand also freezes the mmap threshold at 128 KiB, so every
      array of a task above that (one-hour series, draws, tensors) is mapped and unmapped
      again on each use: a task took 1.84-1.91 s with it and 1.63-1.73 s without, as long as
      in this process (glibc's dynamic thresholds);
    - no statistical profiler in the workers: it samples the running task's stack every 10 ms
      for a dashboard this cluster does not start.
    """
    import dask

    env = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
           if k != "MALLOC_TRIM_THRESHOLD_"}
    return dask.config.set({"distributed.nanny.pre-spawn-environ": env,
                            "distributed.worker.profile.enabled": False})


# --------------------------------------------------------------------------------------------
# analyze_many
# --------------------------------------------------------------------------------------------

def analyze_many(sources, *, methods: Sequence[str] | str = ("avar",), column=None, dt: float | None = None,
                 units: str | None = None, components: str = "QNBKR", executor=None,
                 scheduler: str | None = None, n_workers: int | None = None, store=None, seed: int = 0,
                 progress: bool = False, retry_failed: bool = True, max_retries: int = 2,
                 method_options: Mapping[str, Mapping] | None = None,
                 load_options: Mapping | None = None) -> FleetResult:
    """Analyse many recordings, one task per (unit, channel, method), in parallel.

    Args:
        sources: a file, a folder (every recording in it), a glob (``"lot/*.csv.gz"``), an array
            (n,) or (n, c) (with `dt`), a ``(y, dt)`` pair, a Recording, a :class:`Simulated`, a
            callable returning ``(y, dt)``; or a list of those, or a dict unit name -> source.
            Unit names are the file stems, the dict keys, or ``array0000``...
        methods: subset of ("avar", "kalman"): ``avar_posterior`` of the overlapping AVAR, or
            ``kalman_posterior`` of the raw series.
        column: the channel(s) to analyse in every source (name or index, or a list); None:
            every channel.
        dt: sampling interval in s for array sources (files carry theirs; see ``load_options``).
        units: rate units of the data (e.g. "deg/s") where the sources do not say.
        components: noise terms fitted (letters of "QNBKR").
        executor: a ``concurrent.futures.Executor`` (thread or process pool, dask's
            ``Client.get_executor()``), a ``distributed.Client``, ``"serial"`` (this process), or
            None: a local dask cluster with `n_workers` (default: the number of cores) worker
            processes of one thread each, closed at the end.
        scheduler: address of a running dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
        store: results folder (see the module docs); None keeps everything in memory.
        seed: the run's seed; each task's sampler seed is ``task_seed(seed, key)``.
        progress: a tqdm bar that counts tasks (resumed ones count as done from the start).
        retry_failed: on a rerun, run again the tasks whose record says failed.
        max_retries: a task whose future raises (its worker died, the pool broke) is submitted
            again up to this many times before it is recorded as failed. (A task that raises
            inside is recorded at once: it would fail again.)
        method_options: per method, keyword arguments of the posterior function, e.g.
            ``{"avar": {"walkers": 16, "steps": 500}}``.
        load_options: keyword arguments of :func:`noisefit.load` for file sources (rate, ...).

    Returns:
        :class:`FleetResult`. A task that fails (bad file, unknown column, a sampler error) is a
        row with ``status="failed"`` and the reason in ``error``; the others complete.
    """
    import pandas as pd
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
    tasks = make_tasks(sources, methods=methods, column=column, dt=dt, units=units,
                       components=components, seed=seed, method_options=method_options,
                       load_options=load_options)
    st = ResultStore(store) if store is not None else None
    rows, todo = _resume(tasks, st, retry_failed)
    draws: dict[str, dict] = {}
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="fleet", unit="task",
               disable=not progress)
    how = "nothing to run"
    try:
        if todo:
            with executor_for(executor, scheduler, n_workers) as (ex, how):
                _run_all(ex, todo, st, rows, draws, bar, max_retries)
    finally:
        bar.close()
        if st is not None and rows:
            st.write_table([rows[k] for k in rows], force=True)
    table = pd.DataFrame([rows[t.key] for t in tasks if t.key in rows])
    timing = dict(wall_s=time.perf_counter() - t_start, tasks=len(tasks), tasks_run=len(todo),
                  tasks_skipped=len(tasks) - len(todo), executor=how)
    return FleetResult(table, Path(store) if store is not None else None, timing, draws)


def _resume(tasks, st, retry_failed) -> tuple[dict[str, dict], list[Task]]:
    """(rows reused from the store `st`, keyed by task key; the tasks still to run). A record is
    reused where its config matches and it is ok with its draws on disk, or failed and
    `retry_failed` is off."""
    rows: dict[str, dict] = {}
    todo = []
    for t in tasks:
        rec = st.done(t.key, task_config(t)) if st is not None else None
        if rec is not None and (rec.get("status") == "ok" or not retry_failed) \
                and (rec.get("status") != "ok" or st.draws_path(t.key).exists()):
            rec.pop("config", None)
            rows[t.key] = {**rec, "skipped": True}
        else:
            todo.append(t)
    return rows, todo


def _run_all(ex, todo, st, rows, draws, bar, max_retries) -> None:
    """Submit every task of `todo` to the executor `ex` and record each as it finishes; a task
    whose future raises a lost-task error (the worker died, the pool broke) is submitted again
    up to `max_retries` times, then recorded as failed."""
    futures = {ex.submit(run_task, t): t for t in todo}
    attempts = dict.fromkeys((t.key for t in todo), 1)
    while futures:
        done, _ = cf.wait(list(futures), return_when=cf.FIRST_COMPLETED)
        for fut in done:
            t = futures.pop(fut)
            try:
                out = fut.result()
            except _lost_task_errors() as err:  # the worker died, the pool broke
                if attempts[t.key] <= max_retries:
                    attempts[t.key] += 1
                    futures[ex.submit(run_task, t)] = t
                    continue
                out = {"row": dict(key=t.key, unit=t.unit, channel=t.channel, method=t.method,
                                   seed=t.seed, status="failed",
                                   error=f"{type(err).__name__}: {err}"[:500]),
                       "draws": None}
            _record(t, out, st, rows, draws)
            bar.update(1)


def _record(t: Task, out: dict, st, rows: dict, draws: dict) -> None:
    """Keep a finished task's result: its row in `rows` (with ``skipped=False``) and its draws
    in the store `st` (record, draws file, the summary table) or, without one, in `draws`."""
    row = {**out["row"], "skipped": False}
    if st is not None:
        st.write(out["row"], out["draws"], task_config(t))
    elif out["draws"] is not None:
        draws[t.key] = out["draws"]
    rows[t.key] = row
    if st is not None:
        st.write_table([rows[k] for k in rows])
