"""noisefit.fleet: serial == parallel bit for bit, resumable store, failed channels recorded."""

from __future__ import annotations

import json
import os
import sys
import warnings

import numpy as np
import pytest

import noisefit as nf
from noisefit import fleet, fleet_store

# short chains: these tests are about execution, not about the posteriors
OPTS = {"avar": {"walkers": 12, "steps": 150}}
P = nf.NoiseParams.from_datasheet("deg/s", arw=0.3, bias_instability=5.0, rrw=10.0)


def _lot(n=2, samples=20000):
    return {f"u{i}": fleet.Simulated(P, samples, 0.01, seed=i) for i in range(n)}


@pytest.fixture(scope="module")
def client():
    import distributed
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # the local cluster analyze_many starts (fleet.executor_for): warmed up by the preload
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=40,
                                           preload=["noisefit.fleet"])
        c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_task_seed_depends_on_seed_and_key_only():
    a = fleet.task_seed(0, "u1/y/avar")
    assert a == fleet.task_seed(0, "u1/y/avar")
    assert a != fleet.task_seed(1, "u1/y/avar") and a != fleet.task_seed(0, "u2/y/avar")
    keys = [t.key for t in fleet.make_tasks(_lot())]
    seeds = {t.key: t.seed for t in fleet.make_tasks(dict(reversed(list(_lot().items()))))}
    assert all(seeds[k] == fleet.task_seed(0, k) for k in keys)


def test_two_worker_cluster_equals_serial_bit_for_bit(client):
    lot = _lot()
    serial = fleet.analyze_many(lot, components="NBK", executor="serial", method_options=OPTS)
    par = fleet.analyze_many(lot, components="NBK", executor=client, method_options=OPTS)
    assert (serial.table["status"] == "ok").all() and (par.table["status"] == "ok").all()
    assert par.table["pid"].nunique() == 2, "both workers should have taken tasks"
    for key in serial.table["key"]:
        a, b = serial.draws(key), par.draws(key)
        assert np.array_equal(a["log10"], b["log10"]), key
        assert np.array_equal(a["logprior"], b["logprior"]), key
    cols = [f"{n}_{s}" for n in "NBK" for s in ("median", "lo", "hi")]
    assert np.array_equal(serial.table[cols].to_numpy(), par.table[cols].to_numpy())


def test_preload_warms_each_worker_before_its_first_task(client):
    def loaded(dask_worker):
        return (getattr(dask_worker, "noisefit_warm_up_s", None),
                [m for m in fleet.TASK_MODULES if m not in sys.modules])

    for warm_s, missing in client.run(loaded).values():
        assert warm_s is not None and warm_s > 0, "dask_setup ran in the worker"
        assert missing == [], missing


def test_store_resume_skips_finished_and_records_failures(tmp_path):
    y_bad = np.full(20000, np.nan)  # allan_variance refuses NaN: this channel fails
    src = {**_lot(1), "bad": (y_bad, 0.01)}
    store = tmp_path / "store"
    first = fleet.analyze_many(src, components="NBK", executor="serial", method_options=OPTS, store=store)
    t = first.table.set_index("unit")
    assert list(t["status"]) == ["ok", "failed"]
    assert t.loc["bad", "error"], "the reason is recorded"
    assert (store / "summary.parquet").exists()
    assert len(list((store / "draws").glob("*.npz"))) == 1
    import pandas as pd
    assert len(pd.read_parquet(store / "summary.parquet")) == 2
    # a rerun repeats nothing that finished; the failed channel is retried (and fails again)
    again = fleet.analyze_many(src, components="NBK", executor="serial", method_options=OPTS, store=store)
    assert again.timing["tasks_run"] == 1 and again.timing["tasks_skipped"] == 1
    a = again.table.set_index("unit")
    assert a.loc["u0", "skipped"] and not a.loc["bad", "skipped"]
    assert a.loc["u0", "started"] == t.loc["u0", "started"]
    none = fleet.analyze_many(src, components="NBK", executor="serial", method_options=OPTS, store=store,
                              retry_failed=False)
    assert none.timing["tasks_run"] == 0
    # the draws read back from the store equal those in memory
    mem = fleet.analyze_many(_lot(1), components="NBK", executor="serial", method_options=OPTS)
    assert np.array_equal(mem.draws("u0/y/avar")["log10"], fleet.load_store(store).draws("u0/y/avar")["log10"])
    # a changed configuration (another seed) is not mistaken for a finished task
    other = fleet.analyze_many(_lot(1), components="NBK", executor="serial", store=store, seed=1,
                               method_options=OPTS)
    assert other.timing["tasks_run"] == 1


def test_prepopulated_store_interrupted_run(tmp_path):
    """A run killed after some tasks: their records are in the store; the rerun does the rest."""
    lot = _lot(2)
    store = tmp_path / "s"
    fleet.analyze_many(dict(list(lot.items())[:1]), components="NBK", executor="serial",
                       method_options=OPTS, store=store)
    # a half-written temp file left by a killed writer is ignored
    (store / "records" / ".junk.json.tmp").write_text("{")
    res = fleet.analyze_many(lot, components="NBK", executor="serial", method_options=OPTS, store=store)
    assert res.timing["tasks_run"] == 1
    assert list(res.table["skipped"]) == [True, False]
    rec = json.loads(fleet_store.ResultStore(store).record_path("u1/y/avar").read_text())
    assert rec["status"] == "ok"


def test_files_glob_and_channels(tmp_path):
    for i in range(2):
        y = nf.simulate(P, 5000, 0.01, seed=10 + i, channels=2)
        np.savez(tmp_path / f"imu{i}.npz", gx=y[:, 0], gy=y[:, 1], dt=0.01, units="deg/s")
    tasks = fleet.make_tasks(str(tmp_path / "*.npz"))
    assert [t.key for t in tasks] == ["imu0/gx/avar", "imu0/gy/avar", "imu1/gx/avar", "imu1/gy/avar"]
    res = fleet.analyze_many(str(tmp_path / "imu0.npz"), column="gy", components="NBK", executor="serial",
                             method_options=OPTS)
    assert list(res.table["key"]) == ["imu0/gy/avar"]
    assert (res.table["status"] == "ok").all() and (res.table["units"] == "deg/s").all()
    with pytest.raises(FileNotFoundError):
        fleet.make_tasks(str(tmp_path / "*.csv"))
    with pytest.raises(ValueError, match="dt="):
        fleet.make_tasks([np.zeros(100)])
    with pytest.raises(ValueError, match="methods"):
        fleet.make_tasks(_lot(1), methods=("slope",))


# --- a worker that dies in the middle of a task -----------------------------------------------

def _die_once(flag: str, seed: int):
    """Kill this worker process the first time (the flag file records it), then load data."""
    if not os.path.exists(flag):
        open(flag, "w").close()
        os._exit(1)
    return nf.simulate(P, 20000, 0.01, seed=seed), 0.01


@pytest.mark.slow
def test_killed_worker_loses_only_its_task(client, tmp_path):
    import functools

    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        flag = str(tmp_path / "died")
        src = {**_lot(2), "fragile": functools.partial(_die_once, flag, 7)}
        store = tmp_path / "store"
        res = fleet.analyze_many(src, components="NBK", units="deg/s", executor=client,
                                 method_options=OPTS, store=store)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert os.path.exists(flag), "the worker was killed once"
    assert (res.table["status"] == "ok").all(), res.table[["key", "status", "error"]].to_dict("records")
    assert res.timing["tasks_run"] == 3


# --- CLI --------------------------------------------------------------------------------------

def test_cli_fleet_user_errors(tmp_path, capsys):
    from noisefit.cli import main

    assert main(["fleet", "--out", str(tmp_path / "o")]) == 2
    assert "give files" in capsys.readouterr().err
    assert main(["fleet", str(tmp_path / "none*.csv"), "--out", str(tmp_path / "o")]) == 2
    assert main(["fleet", "--demo", "--claims", "arw<=0.3", "--out", str(tmp_path / "o")]) == 2


@pytest.mark.slow
def test_cli_fleet_demo(tmp_path):
    from noisefit.cli import main

    out = tmp_path / "demo"
    assert main(["fleet", "--demo", "--serial", "--quiet", "--out", str(out)]) == 0
    for name in ("units.csv", "population.csv", "claims.csv", "fleet.html"):
        assert (out / name).exists(), name
    import pandas as pd
    claims = pd.read_csv(out / "claims.csv")
    assert set(claims["verdict"]) <= {"consistent", "inconsistent", "undecided"}
    # the rerun reads every task from the store
    assert main(["fleet", "--demo", "--serial", "--quiet", "--out", str(out)]) == 0
