"""Schema versioning, migrations, URL resolution and the errors around them (SQLite files)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine
from store_helpers import make_cfg

from roboaux_lab.db import (
    SCHEMA_VERSION,
    RunStore,
    SchemaError,
    StoreNotFoundError,
    curves,
    init_db,
    resolve_url,
    runs,
)
from roboaux_lab.db.engine import alembic_config, make_engine
from roboaux_lab.db.errors import NotADatabaseError
from roboaux_lab.db.models import Base


def _set_version(url: str, version: str) -> None:
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.exec_driver_sql(f"UPDATE alembic_version SET version_num = '{version}'")
    engine.dispose()


def test_schema_version_is_the_migration_head() -> None:
    from alembic.script import ScriptDirectory

    assert ScriptDirectory.from_config(alembic_config()).get_current_head() == SCHEMA_VERSION


def test_migrations_build_exactly_the_models(sqlite_url: str) -> None:
    engine = create_engine(sqlite_url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    engine.dispose()
    assert diff == []


def test_init_db_is_idempotent_and_uses_wal(sqlite_url: str) -> None:
    assert init_db(sqlite_url) == sqlite_url
    path = sqlite_url.removeprefix("sqlite:///")
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone() == ("wal",)
        assert conn.execute("SELECT version_num FROM alembic_version").fetchall() == [(SCHEMA_VERSION,)]


def test_newer_schema_is_refused_everywhere_with_file_and_versions(sqlite_url: str) -> None:
    _set_version(sqlite_url, "0099")
    path = sqlite_url.removeprefix("sqlite:///")
    for action in (lambda: init_db(sqlite_url), lambda: RunStore(sqlite_url).job_states("x"),
                   lambda: curves(db=sqlite_url)):  # fmt: skip
        with pytest.raises(SchemaError) as err:
            action()
        assert path in str(err.value) and "0099" in str(err.value) and SCHEMA_VERSION in str(err.value)
        assert "newer" in str(err.value)


def test_database_at_revision_0001_is_migrated_with_its_data(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'old.sqlite'}"
    engine = make_engine(url, create=True)
    with engine.begin() as conn:  # a store as the first release left it: tables, no views
        command.upgrade(alembic_config(conn), "0001")
        conn.exec_driver_sql(
            "INSERT INTO jobs VALUES "
            "('h1', 'p1', 'Hopper-v5', 3, 'full', 'thesis', 500, '{}', '2026-01-01 00:00:00')"
        )
    engine.dispose()
    with pytest.raises(SchemaError, match="older"):
        RunStore(url).job_states("x")  # writers never run on an old schema

    init_db(url)
    df = runs(db=url)
    assert df[["job", "env", "seed", "state"]].values.tolist() == [["h1", "Hopper-v5", 3, "pending"]]


def test_empty_file_is_initialised(tmp_path: Path) -> None:
    path = tmp_path / "empty.sqlite"
    path.touch()
    init_db(str(path))
    with RunStore(str(path)) as store:
        store.add_job(make_cfg(), "s")
        assert len(store.job_states("s")) == 1


def test_foreign_database_is_not_touched(tmp_path: Path) -> None:
    path = tmp_path / "other.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("CREATE TABLE mlflow_runs (id INTEGER)")
    with pytest.raises(SchemaError, match="mlflow_runs"):
        init_db(str(path))
    with pytest.raises(SchemaError, match="no roboaux schema"):
        curves(db=str(path))


def test_a_file_that_is_not_sqlite_is_refused_and_left_untouched(tmp_path: Path) -> None:
    path = tmp_path / "notes.toml"
    path.write_text('name = "not a database"\n')
    before = path.read_bytes()
    opens = (lambda: init_db(str(path)), lambda: curves(db=str(path)), lambda: runs(db=str(path)))
    for read_or_write in opens:
        with pytest.raises(NotADatabaseError, match=r"notes\.toml is not a SQLite database"):
            read_or_write()
    with pytest.raises(NotADatabaseError):
        RunStore(str(path)).add_job(make_cfg(), "s")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.toml"]  # no -wal, no -journal


def test_missing_database_is_a_clear_error_and_never_created(tmp_path: Path) -> None:
    path = tmp_path / "nope" / "missing.sqlite"
    with pytest.raises(StoreNotFoundError, match=str(path)):
        curves(db=str(path))
    with pytest.raises(StoreNotFoundError):
        RunStore(str(path)).add_job(make_cfg(), "s")
    assert not path.exists() and not path.parent.exists()


def test_resolve_url_precedence(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve_url() == f"sqlite:///{tmp_path / 'db' / 'roboaux.sqlite'}"
    monkeypatch.setenv("ROBOAUX_DB", "sqlite:///from-env.sqlite")
    assert resolve_url() == f"sqlite:///{tmp_path / 'from-env.sqlite'}"
    assert resolve_url("x/y.sqlite") == f"sqlite:///{tmp_path / 'x' / 'y.sqlite'}"  # bare path
    assert resolve_url("postgresql+psycopg://u:pw@host/db") == "postgresql+psycopg://u:pw@host/db"


def test_default_location_is_db_folder_of_cwd(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    init_db()
    assert (tmp_path / "db" / "roboaux.sqlite").is_file()


@pytest.mark.parametrize("url", ["sqlite://", "sqlite:///:memory:"])
def test_in_memory_sqlite_is_refused(url: str) -> None:
    with pytest.raises(ValueError, match="in-memory"):
        RunStore(url).job_states("s")


def test_readers_cannot_write(sqlite_url: str) -> None:
    engine = make_engine(sqlite_url, readonly=True)
    with engine.connect() as conn, pytest.raises(Exception, match=r"readonly|read-only|attempt to write"):
        conn.exec_driver_sql("INSERT INTO metric_keys (name) VALUES ('x')")
    engine.dispose()


def test_a_0002_store_is_migrated_to_leases_without_losing_a_row(fresh_url: str) -> None:
    """0003 rebuilds ``attempts`` on SQLite (a new CHECK): metrics, episodes and artifacts that
    reference it must survive (foreign keys off while migrating), and ``pruned`` is then allowed."""
    url = resolve_url(fresh_url)
    engine = make_engine(url, create=True)
    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), "0002")
        conn.exec_driver_sql(
            "INSERT INTO jobs VALUES ('h1', 'p1', 'Hopper-v5', 3, 'full', 'thesis', 500, '{}', "
            "'2026-01-01 00:00:00')"
        )
        conn.exec_driver_sql(
            "INSERT INTO attempts (job_hash, attempt_no, state, created_at) "
            "VALUES ('h1', 1, 'interrupted', '2026-01-01 00:00:00')"
        )
        conn.exec_driver_sql("INSERT INTO metric_keys (name) VALUES ('k')")
        last = "SELECT max(id) FROM {}"
        a, k = (conn.exec_driver_sql(last.format(t)).scalar() for t in ("attempts", "metric_keys"))
        conn.exec_driver_sql(f"INSERT INTO metrics VALUES ({a}, 1, {k}, 0.5, 0), ({a}, 2, {k}, 0.25, 0)")
        conn.exec_driver_sql(f"INSERT INTO episodes VALUES ({a}, 2, 'eval', 0, 3.5, 0, 10)")
        conn.exec_driver_sql(
            "INSERT INTO artifacts (attempt_id, kind, path, epoch, size_bytes, sha256, created_at) "
            f"VALUES ({a}, 'checkpoint', '/x/ckpt.pt', 2, 1, 'aa', '2026-01-01 00:00:00')"
        )
    engine.dispose()
    init_db(url)
    with RunStore(url) as store:
        assert store.epoch_metrics(a) == {1: {"k": 0.5}, 2: {"k": 0.25}}
        assert [x.path for x in store.artifacts(a)] == ["/x/ckpt.pt"]
        (job,) = store.claim_next("s", "w", 1, "h") if store.add_job(make_cfg(), "s") else []
        store.finish_attempt(job.attempt_id, "pruned")
        assert store.attempts(job.job_hash)[-1].state == "pruned"
    assert len(runs(db=url)) == 2 and len(curves(db=url)) == 0
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("SELECT count(*) FROM episodes").scalar() == 1
    engine.dispose()
