"""The whole path as a user runs it (slow): ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1, ``roboaux study run --executor dask`` against PostgreSQL in a subprocess, and one Dask
worker process SIGKILLed mid-job (its nanny restarts it). Its ``roboaux worker`` gets SIGTERM, stops
at the epoch boundary and releases the job as interrupted; another slot resumes it from its
checkpoint; every epoch is stored once and equals an uninterrupted run's."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
from dask_helpers import dask_pg_server, pg_store, running_pids
from runner_helpers import assert_same_curve, cli_process, reference_curve, wait_for
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import RunStore
from roboaux_lab.studies import expand, load_study

__all__ = ["dask_pg_server", "pg_store"]  # fixtures

pytest.importorskip("distributed")
DASK = str(Path(sys.executable).parent / "dask")
EPOCHS = 10


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _workers_up(address: str, n: int) -> bool:
    from distributed import Client

    try:
        with Client(address, timeout=2, set_as_default=False) as c:
            return len(c.scheduler_info()["workers"]) >= n
    except OSError:
        return False


def _dask_worker_process(pid: int, nannies: list[subprocess.Popen[bytes]]) -> psutil.Process:
    """The Dask worker process (a nanny's child) that ``pid`` runs under."""
    ours = {n.pid for n in nannies}
    proc: psutil.Process | None = psutil.Process(pid)
    while proc is not None and (proc.parent() is None or proc.parent().pid not in ours):
        proc = proc.parent()
    assert proc is not None, f"process {pid} runs under none of the dask workers"
    return proc


@pytest.mark.slow
def test_dask_processes_run_a_study_from_the_cli_and_resume_a_job_whose_dask_worker_died(
    tmp_path: Path, pg_store: str
) -> None:
    path = write_study(tmp_path, "dask-cli", arms={"w16": {}, "w12": {"net.width": 12}}, epochs=EPOCHS)
    jobs = expand(load_study(path))
    victim = jobs[0]
    address = f"tcp://127.0.0.1:{_free_port()}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    port = address.rsplit(":", 1)[1]
    procs = [
        subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"], **quiet
        )
    ]
    try:
        nannies = [
            subprocess.Popen(
                [DASK, "worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"], **quiet
            )
            for _ in range(2)
        ]
        procs += nannies
        wait_for("two Dask workers", lambda: _workers_up(address, 2), timeout=120, every=1.0)
        args = ["run", str(path), "--db", pg_store, "--runs-dir", str(tmp_path / "runner"), "--workers", "2"]
        cli = cli_process([*args, "--executor", "dask", "--scheduler", address, "--idle-exit", "5"], tmp_path)
        store = RunStore(pg_store)
        try:
            attempt_id, pid = wait_for("a checkpoint", lambda: running_pids(store, victim.hash), timeout=180)
            _dask_worker_process(pid, nannies).send_signal(signal.SIGKILL)
            out, _ = cli.communicate(timeout=300)
        finally:
            cli.kill()
        print(out)
        assert cli.returncode == 0, out
        atts = store.attempts(victim.hash)
        assert [a.state for a in atts] == ["interrupted", "succeeded"], [(a.state, a.error) for a in atts]
        assert atts[0].id == attempt_id and "SIGTERM" in (atts[0].error or "")
        assert (atts[1].resumed_from_epoch or 0) >= 2  # from its checkpoint, not from scratch
        assert_same_curve(store.epoch_metrics(atts[1].id), reference_curve(victim.config))
        assert store.attempts(jobs[1].hash)[-1].state == "succeeded"
        store.close()
        status = CliRunner().invoke(
            study_app, ["status", str(path), "--db", pg_store], env={"COLUMNS": "200"}
        )
        assert status.exit_code == 0 and "2 succeeded" in status.output, status.output
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
