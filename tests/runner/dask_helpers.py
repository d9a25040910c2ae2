"""Shared pieces of the Dask executor tests: a PostgreSQL store (tests/db's throwaway server), Dask
on 127.0.0.1, and killing the Dask worker that hosts a running job."""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from sqlalchemy import create_engine, text

_DB_TESTS = str(Path(__file__).resolve().parents[1] / "db")
if _DB_TESTS not in sys.path:
    sys.path.insert(0, _DB_TESTS)

import pg_server  # noqa: E402  (tests/db: the throwaway server the store's contract tests use)

from roboaux_lab.db import RunStore, StoreError, init_db  # noqa: E402
from roboaux_lab.db.models import Base  # noqa: E402


@pytest.fixture(scope="session")
def dask_pg_server() -> Iterator[str]:
    """ROBOAUX_TEST_PG_URL, or a server started for this session (skipped where none can be)."""
    yield from pg_server.serve()


@pytest.fixture
def pg_store(dask_pg_server: str) -> str:
    """An emptied, initialised PostgreSQL store."""
    engine = create_engine(dask_pg_server)
    with engine.begin() as conn:
        conn.execute(text("DROP VIEW IF EXISTS curves, runs"))
        Base.metadata.drop_all(conn)
        conn.execute(text("DROP TABLE IF EXISTS alembic_version"))
    engine.dispose()
    return init_db(dask_pg_server)


def running_pids(store: RunStore, job_hash: str, epoch: int = 2) -> tuple[int, int] | None:
    """(attempt id, pid) of the job's running attempt once it has a checkpoint at ``epoch`` or later."""
    try:
        atts = store.attempts(job_hash)
        if not atts or atts[-1].state != "running" or atts[-1].pid is None:
            return None
        arts = store.artifacts(atts[-1].id)
    except StoreError:
        return None
    done = any(a.kind == "checkpoint" and (a.epoch or 0) >= epoch for a in arts)
    return (atts[-1].id, atts[-1].pid) if done else None


def dask_worker_of(pid: int, worker_pids: set[int]) -> psutil.Process:
    """The Dask worker process among ``pid``'s ancestors (the slot's task runs in it)."""
    proc: psutil.Process | None = psutil.Process(pid)
    while proc is not None:
        if proc.pid in worker_pids:
            return proc
        proc = proc.parent()
    raise AssertionError(f"process {pid} does not run under a Dask worker ({sorted(worker_pids)})")


def kill_host(worker: psutil.Process) -> list[int]:
    """SIGKILL a Dask worker and everything it started at once, as a machine that dies would."""
    procs = [worker, *worker.children(recursive=True)]
    for p in procs:
        try:
            p.send_signal(signal.SIGKILL)
        except psutil.NoSuchProcess:
            pass
    return [p.pid for p in procs]
