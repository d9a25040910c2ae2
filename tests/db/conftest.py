"""Fixtures for the store's contract tests: a fresh database per test, on SQLite and PostgreSQL.

SQLite (a temporary file) always runs. PostgreSQL runs against ROBOAUX_TEST_PG_URL when it is set
(e.g. postgresql+psycopg://user:pw@localhost/roboaux_test; that database is wiped before each
test), else against a throwaway server this session starts from the system's packages
(``pg_server``); where neither is possible its tests are skipped, saying why.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pg_server
import pytest
from store_helpers import wipe_pg

from roboaux_lab.db import RunStore, init_db

BACKENDS = ["sqlite", "postgresql"]


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    """ROBOAUX_TEST_PG_URL, or a server started for this session (skipped where none can be)."""
    yield from pg_server.serve()


@pytest.fixture(autouse=True)
def _no_env_db(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROBOAUX_DB", raising=False)


@pytest.fixture(params=BACKENDS)
def fresh_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A URL with no store behind it yet (SQLite: no file; PostgreSQL: an emptied database)."""
    if request.param == "postgresql":
        url = request.getfixturevalue("pg_url")
        wipe_pg(url)
        return url
    return f"sqlite:///{tmp_path / 'store.sqlite'}"


@pytest.fixture
def db_url(fresh_url: str) -> str:
    """An initialised, empty store."""
    return init_db(fresh_url)


@pytest.fixture
def store(db_url: str) -> Iterator[RunStore]:
    with RunStore(db_url) as s:
        yield s


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    """An initialised SQLite store, for tests of SQLite-only behaviour (files, read-only URIs)."""
    return init_db(f"sqlite:///{tmp_path / 'store.sqlite'}")
