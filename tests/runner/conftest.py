"""The runner tests share the study-file helpers of tests/studies (study_helpers) and the store
tests' PostgreSQL server (tests/db/pg_server.py)."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

for _part in ("studies", "db"):  # study files; the throwaway PostgreSQL server (pg_server)
    _path = str(Path(__file__).resolve().parents[1] / _part)
    if _path not in sys.path:
        sys.path.insert(0, _path)

import pg_server  # noqa: E402


@pytest.fixture(autouse=True)
def _no_env_db(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROBOAUX_DB", raising=False)


@pytest.fixture(scope="session")
def pg_server_url() -> Iterator[str]:
    """A PostgreSQL server for this session (ROBOAUX_TEST_PG_URL, or a throwaway one)."""
    yield from pg_server.serve()


@pytest.fixture
def pg_url(pg_server_url: str) -> str:
    """An emptied, initialised PostgreSQL store."""
    from store_helpers import wipe_pg

    from roboaux_lab.db import init_db

    wipe_pg(pg_server_url)
    return init_db(pg_server_url)


@pytest.fixture
def restore_process_state() -> Iterator[None]:
    """worker_main, run in the test's process, sets signal handlers and thread variables for it:
    put them back."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    env = dict(os.environ)
    yield
    for s, h in handlers.items():
        signal.signal(s, h)
    os.environ.clear()
    os.environ.update(env)
