"""``study run --executor dask`` on Dask at 127.0.0.1 against PostgreSQL: a LocalCluster of two worker
processes runs a smoke study to completion while one Dask worker is killed mid-job (with the
``roboaux worker`` it hosts, as a machine dies): the job's lease expires, another slot resumes it
from its checkpoint, and every epoch is stored once, equal to an uninterrupted run's."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest
from dask_helpers import dask_pg_server, dask_worker_of, kill_host, pg_store, running_pids
from runner_helpers import assert_same_curve, reference_curve, wait_for
from study_helpers import write_study

from roboaux_lab.db import RunStore
from roboaux_lab.runner import RunOptions
from roboaux_lab.runner.executors import RemoteOptions, run_remote
from roboaux_lab.studies import JobSpec, expand, load_study

__all__ = ["dask_pg_server", "pg_store"]  # fixtures

distributed = pytest.importorskip("distributed")

EPOCHS = 8
# two pack keys (the width is a main-step field), so each slot trains one job
ARMS = {"w16": {}, "w12": {"net.width": 12}}
LEASE = RunOptions(workers=2, heartbeat_s=0.5, stale_s=4.0, reap_every_s=1.0)


def _remote(address: str) -> RemoteOptions:
    return RemoteOptions(scheduler=address, idle_exit_s=3.0, poll_s=0.5)


def _jobs(tmp_path: Path) -> tuple[object, list[JobSpec]]:
    path = write_study(tmp_path, "dask-smoke", arms=ARMS, epochs=EPOCHS)
    spec = load_study(path)
    return spec, expand(spec)


def test_a_local_cluster_runs_a_smoke_study_on_postgresql_and_survives_a_dead_worker(
    tmp_path: Path, pg_store: str, cluster: object
) -> None:
    spec, jobs = _jobs(tmp_path)
    victim = jobs[0]
    client = distributed.Client(cluster, set_as_default=False)  # type: ignore[no-untyped-call]
    worker_pids = set(client.run(os.getpid).values())
    store = RunStore(pg_store)
    killed: dict[str, object] = {}

    def kill_one() -> None:
        try:
            attempt_id, pid = wait_for("a checkpoint", lambda: running_pids(store, victim.hash), timeout=120)
            killed["attempt"], killed["pids"] = attempt_id, kill_host(dask_worker_of(pid, worker_pids))
            killed["epoch"] = store.last_epoch(attempt_id)
        except BaseException as exc:
            killed["error"] = exc

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    options = RunOptions(**{**_fields(LEASE), "runs_dir": tmp_path / "runner"})
    result = run_remote(spec, pg_store, options, _remote(cluster.scheduler_address))  # type: ignore[attr-defined]
    killer.join(timeout=10)
    client.close()
    assert "error" not in killed, killed.get("error")
    assert sorted(v.state for v in result.views) == ["succeeded", "succeeded"]

    atts = store.attempts(victim.hash)
    assert atts[0].id == killed["attempt"] and atts[0].state == "lost", [(a.state, a.error) for a in atts]
    assert atts[-1].state == "succeeded" and atts[-1].resumed_from_epoch is not None
    killed_at = int(killed["epoch"])  # type: ignore[call-overload]
    resumed = atts[-1].resumed_from_epoch
    assert 2 <= resumed <= killed_at and resumed >= killed_at - 1  # from the checkpoint: <= 1 epoch lost
    assert_same_curve(store.epoch_metrics(atts[-1].id), reference_curve(victim.config))
    other = store.attempts(jobs[1].hash)
    assert other[-1].state == "succeeded"
    store.close()


def _fields(options: RunOptions) -> dict[str, object]:
    return {name: getattr(options, name) for name in options.__dataclass_fields__}
