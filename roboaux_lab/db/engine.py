"""Engines and schema versioning: the only place that knows which database it talks to (what a URL
means is ``urls.py``, re-exported here).

SQLite set-up follows SQLAlchemy's "Enabling Non-Legacy SQLite Transactional Modes" recipe: the
sqlite3 driver's own BEGIN handling is switched off (``isolation_level = None``) and a ``begin``
hook emits ``BEGIN IMMEDIATE`` on writer engines, so a write transaction takes the write lock up
front and waits in the busy handler instead of failing with "database is locked" on a lock
upgrade. Files are in WAL mode, so readers (``mode=ro`` URIs) never block the writer.
PostgreSQL needs nothing special; everything outside this module is portable SQL.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import quote

from sqlalchemy import URL, Connection, Engine, create_engine, event, inspect, text
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.dialects.postgresql import Insert as PGInsert
from sqlalchemy.dialects.sqlite import Insert as SQLiteInsert
from sqlalchemy.exc import OperationalError

from roboaux_lab.db.errors import (
    NotADatabaseError,
    SchemaError,
    StoreError,
    StoreNotFoundError,
    UnreachableError,
)
from roboaux_lab.db.models import SCHEMA_VERSION
from roboaux_lab.db.urls import (  # re-exported: the store's modules import them from here
    BACKENDS,
    DEFAULT_URL,
    ENV_VAR,
    check_url,
    display_name,
    first_line,
    resolve_url,
    sqlite_path,
)

__all__ = [
    "BACKENDS",
    "DEFAULT_URL",
    "ENV_VAR",
    "alembic_config",
    "check_schema",
    "check_url",
    "display_name",
    "first_line",
    "init_db",
    "make_engine",
    "read_revision",
    "resolve_url",
    "sqlite_path",
    "upsert_insert",
]

BUSY_TIMEOUT_S = 60.0
_MIGRATION_LOCK_KEY = 0x526F626F  # "Robo": the PostgreSQL advisory lock taken while migrating


def make_engine(
    url: str, *, readonly: bool = False, create: bool = False, foreign_keys: bool = True
) -> Engine:
    """An engine for ``url`` with the store's connection settings.

    Args:
        url: A resolved URL (see :func:`resolve_url`).
        readonly: SQLite: open ``mode=ro`` with deferred BEGIN; PostgreSQL: read-only sessions.
        create: SQLite: create the file if missing (only :func:`init_db` does).
        foreign_keys: SQLite: enforce foreign keys (off only while migrating: rebuilding a table
            in batch mode drops the old one, which would cascade into the rows that reference it).

    Raises:
        StoreNotFoundError: A SQLite file that does not exist, unless ``create``.
    """
    path = sqlite_path(url)
    if path is None:
        engine = create_engine(url, pool_pre_ping=True)
        if readonly and engine.dialect.name == "postgresql":
            engine = engine.execution_options(postgresql_readonly=True)
        return engine
    if not create and not path.is_file():
        raise StoreNotFoundError(f"no database at {path} (a study run creates it)")
    _check_sqlite_file(path)
    mode = "ro" if readonly else ("rwc" if create else "rw")
    uri = URL.create(
        "sqlite+pysqlite", database=f"file:{quote(path.as_posix())}", query={"mode": mode, "uri": "true"}
    )
    engine = create_engine(uri, connect_args={"timeout": BUSY_TIMEOUT_S})
    _install_sqlite_hooks(engine, readonly=readonly, foreign_keys=foreign_keys)
    return engine


SQLITE_HEADER = b"SQLite format 3\x00"
_CHECKED: set[Path] = set()  # SQLite files this process has checked (and may hold locks on)


def _check_sqlite_file(path: Path) -> None:
    """Refuse a file that exists but is not a SQLite database, before SQLite opens it.

    An empty file is a valid empty database; anything else must start with SQLite's header.
    Reading 16 bytes changes nothing, so the file is left as it was. Only the first time this
    process opens the path: closing any descriptor of a file drops the POSIX locks that SQLite's
    open connections in this process hold on it, so the header is never read again afterwards.
    """
    if path in _CHECKED:
        return
    if path.is_dir():
        raise NotADatabaseError(f"{path} is a folder, not a SQLite database; give a file path")
    if not path.exists() or path.stat().st_size == 0:
        _CHECKED.add(path)  # SQLite will write its own header into it
        return
    with path.open("rb") as f:
        head = f.read(len(SQLITE_HEADER))
    if head != SQLITE_HEADER:
        raise NotADatabaseError(
            f"{path} is not a SQLite database (left untouched); give a .sqlite file or a new path"
        )
    _CHECKED.add(path)


def _enable_wal(cur: Any) -> None:
    """Switch a database to WAL once (the mode is persistent).

    Changing the journal mode needs an exclusive lock, and SQLite may answer SQLITE_BUSY at once
    instead of calling the busy handler, so two processes creating one new file could see
    "database is locked": read the mode first, and retry the switch for the busy timeout.
    """
    import sqlite3
    import time

    if str(cur.execute("PRAGMA journal_mode").fetchone()[0]).lower() == "wal":
        return
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    while True:
        try:
            cur.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as e:
            if "locked" not in str(e) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def _install_sqlite_hooks(engine: Engine, *, readonly: bool, foreign_keys: bool = True) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # we emit BEGIN ourselves (SQLAlchemy SQLite docs)
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout={int(BUSY_TIMEOUT_S * 1000)}")
        if readonly:
            cur.execute("PRAGMA query_only=ON")
        else:
            _enable_wal(cur)
            cur.execute("PRAGMA synchronous=NORMAL")  # safe in WAL: an app crash loses no commit
            cur.execute(f"PRAGMA foreign_keys={'ON' if foreign_keys else 'OFF'}")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        conn.exec_driver_sql("BEGIN" if readonly else "BEGIN IMMEDIATE")


def upsert_insert(conn: Connection, table: Any) -> SQLiteInsert | PGInsert:
    """``INSERT`` into ``table`` (a model or Table) with ``on_conflict_do_update``/``_do_nothing``.

    Both SQLite (>= 3.24) and PostgreSQL spell upserts ``ON CONFLICT``; SQLAlchemy exposes them
    through each dialect's own ``insert``, chosen here from the connection's dialect.
    """
    name = conn.dialect.name
    if name == "sqlite":
        return sqlite.insert(table)
    if name == "postgresql":
        return postgresql.insert(table)
    raise StoreError(f"unsupported database {name!r}: the store supports SQLite and PostgreSQL")


# --- schema versioning ------------------------------------------------------------------------


def read_revision(conn: Connection) -> str | None:
    """The database's Alembic revision, or None if it has no ``alembic_version`` table."""
    if not inspect(conn).has_table("alembic_version"):
        return None
    return conn.execute(text("SELECT version_num FROM alembic_version")).scalar_one_or_none()


def _newer(revision: str) -> bool:
    try:
        return int(revision) > int(SCHEMA_VERSION)
    except ValueError:
        return True  # not one of ours, so written by something we do not know


def _newer_error(where: str, revision: str) -> SchemaError:
    return SchemaError(
        f"{where} has schema version {revision}, newer than this roboaux-lab's {SCHEMA_VERSION}: "
        "upgrade roboaux-lab to read it"
    )


def check_schema(conn: Connection, where: str, *, allow_older: bool = False) -> str:
    """Raise unless the database is at this code's schema version (or older, if ``allow_older``).

    Returns:
        The database's revision.

    Raises:
        SchemaError: Newer (upgrade the code), older (run :func:`init_db`), or unversioned.
    """
    revision = read_revision(conn)
    if revision == SCHEMA_VERSION:
        return revision
    if revision is None:
        raise SchemaError(f"{where} has no roboaux schema (no alembic_version table); run init_db")
    if _newer(revision):
        raise _newer_error(where, revision)
    if allow_older:
        return revision
    raise SchemaError(
        f"{where} has schema version {revision}, older than this roboaux-lab's {SCHEMA_VERSION}: "
        "migrate it with `roboaux db migrate` (or init_db)"
    )


def alembic_config(connection: Connection | None = None) -> Any:
    """An in-memory Alembic config for our migrations (no alembic.ini); env.py uses ``connection``."""
    from alembic.config import Config

    cfg = Config()
    location = Path(__file__).with_name("migrations").as_posix()
    cfg.set_main_option("script_location", location.replace("%", "%%"))
    cfg.attributes["connection"] = connection
    return cfg


def init_db(url: str | None = None) -> str:
    """Create the database or migrate it to this code's schema; run once before workers start.

    Safe to call from two processes at once: the check and migration run in one write transaction
    (``BEGIN IMMEDIATE`` on SQLite, an advisory lock on PostgreSQL), and DDL is transactional on both,
    so a failed migration leaves the database as it was.

    Args:
        url: Database URL or path; see :func:`resolve_url`.

    Returns:
        The resolved URL.

    Raises:
        SchemaError: The database is newer than this code, or holds tables but no version.
    """
    from alembic import command

    url = resolve_url(url)
    where = display_name(url)
    path = sqlite_path(url)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    engine = make_engine(url, create=True, foreign_keys=False)  # see make_engine; 0003 checks them
    try:
        if path is None:  # a server: say in one line that it cannot be reached
            try:
                engine.connect().close()
            except OperationalError as exc:
                raise UnreachableError(f"cannot reach {where}: {first_line(exc)}") from None
        with engine.begin() as conn:
            if conn.dialect.name == "postgresql":
                conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _MIGRATION_LOCK_KEY})
            revision = read_revision(conn)
            if revision is None:
                tables = sorted(inspect(conn).get_table_names())
                if tables:
                    raise SchemaError(
                        f"{where} holds tables ({', '.join(tables)}) but no roboaux schema version; "
                        "refusing to touch it"
                    )
            elif _newer(revision):
                raise _newer_error(where, revision)
            if revision != SCHEMA_VERSION:
                command.upgrade(alembic_config(conn), "head")
    finally:
        engine.dispose()
    return url
