"""Optuna's storage, beside the run store and never inside its schema.

- SQLite store ``db/roboaux.sqlite`` -> a journal file ``db/roboaux.optuna.journal`` (Optuna's
  ``JournalFileBackend``; the tuner is its one writer, readers such as optuna-dashboard are safe);
- PostgreSQL store -> Optuna's tables in a schema ``optuna`` of the same database (created if
  missing; its connections put ``optuna`` first on the search path), so ``public`` keeps only ours.

Any other database is refused in one line.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from roboaux_lab.db import resolve_url
from roboaux_lab.db.engine import display_name, sqlite_path
from roboaux_lab.tune.errors import TuneError

if TYPE_CHECKING:
    from optuna.storages import BaseStorage

SCHEMA = "optuna"
JOURNAL_SUFFIX = ".optuna.journal"


def journal_path(url: str) -> Path | None:
    """The journal file beside a SQLite store (None for other databases).

    Raises:
        TuneError: An in-memory SQLite store or a SQLite URI (no file to put it beside).
    """
    try:
        path = sqlite_path(resolve_url(url))
    except ValueError as e:
        raise TuneError(f"{url}: {e}; Optuna's journal goes beside the store's file") from None
    return path.with_name(path.stem + JOURNAL_SUFFIX) if path is not None else None


def _backend(url: str) -> str:
    return make_url(url).get_backend_name()


def _pg_url(url: str) -> str:
    """The store's URL with ``optuna`` first on the search path (libpq ``options``)."""
    return (
        make_url(url)
        .update_query_dict({"options": f"-csearch_path={SCHEMA}"})
        .render_as_string(hide_password=False)
    )


def optuna_storage(url: str | None) -> BaseStorage:
    """Optuna's storage for the run store at ``url`` (see the module docstring).

    Raises:
        TuneError: An in-memory SQLite store, or a database that is neither SQLite nor PostgreSQL.
    """
    import optuna
    from optuna.storages.journal import JournalFileBackend

    url = resolve_url(url)
    backend = _backend(url)
    if backend == "sqlite":
        path = journal_path(url)
        assert path is not None
        path.parent.mkdir(parents=True, exist_ok=True)
        backend_file = JournalFileBackend(str(path))
        return optuna.storages.JournalStorage(backend_file)
    if backend == "postgresql":
        engine = create_engine(url)
        try:
            with engine.begin() as conn:
                conn.execute(text(f"CREATE SCHEMA IF NOT EXISTS {SCHEMA}"))
        finally:
            engine.dispose()
        return optuna.storages.RDBStorage(_pg_url(url))
    raise TuneError(f"{display_name(url)}: Optuna's storage goes beside SQLite or PostgreSQL stores only")


def dashboard_target(url: str | None) -> str:
    """What to give ``optuna-dashboard`` to read the sweeps of this store."""
    url = resolve_url(url)
    path = journal_path(url)
    if path is not None:
        return str(path)
    if _backend(url) == "postgresql":
        return _pg_url(url)
    raise TuneError(f"{display_name(url)}: Optuna's storage goes beside SQLite or PostgreSQL stores only")
