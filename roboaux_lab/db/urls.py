"""Database URLs: which database a URL or path means, what to call it in a message, and which
URLs the store can use (SQLite files and PostgreSQL); no engine is made here."""

from __future__ import annotations

import os
from pathlib import Path

from sqlalchemy import URL, make_url
from sqlalchemy.exc import ArgumentError

from roboaux_lab.db.errors import UnreachableError

DEFAULT_URL = "sqlite:///db/roboaux.sqlite"
ENV_VAR = "ROBOAUX_DB"


def resolve_url(url: str | None = None) -> str:
    """The database URL to use: ``url``, else ``$ROBOAUX_DB``, else ``sqlite:///db/roboaux.sqlite``.

    A bare path (no ``://``) means a SQLite file. Relative SQLite paths are made absolute against
    the current working directory, so the URL means the same file in spawned workers.

    Args:
        url: Any SQLAlchemy URL, a file path, or None.

    Returns:
        The resolved URL as a string.
    """
    raw = url or os.environ.get(ENV_VAR) or DEFAULT_URL
    if "://" not in raw:
        raw = "sqlite:///" + raw
    parsed = make_url(raw)
    if parsed.get_backend_name() == "sqlite" and parsed.database and not _is_memory(parsed):
        if not parsed.database.startswith("file:"):
            parsed = parsed.set(database=str(Path(parsed.database).expanduser().absolute()))
    return parsed.render_as_string(hide_password=False)


BACKENDS = ("sqlite", "postgresql")


def check_url(url: str | None) -> str:
    """:func:`resolve_url`, refusing what the store cannot use, in one line.

    Raises:
        UnreachableError: Not a URL SQLAlchemy can parse, or a backend other than SQLite and
            PostgreSQL (``postgres://``, ``mysql://``, ``http://``).
    """
    try:
        resolved = resolve_url(url)
        backend = make_url(resolved).get_backend_name()
    except ArgumentError:
        raise UnreachableError(f"{url!r} is not a database URL or path") from None
    if backend not in BACKENDS:
        raise UnreachableError(
            f"{url!r}: unsupported database {backend!r}; give a SQLite path (sqlite:///FILE) "
            "or a postgresql+psycopg://USER@HOST/DB URL"
        )
    return resolved


def first_line(exc: Exception) -> str:
    """A driver error's first line (psycopg's messages run to several)."""
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip()
    return text.splitlines()[0] if text else type(orig).__name__


def display_name(url: str) -> str:
    """What to call the database in a message: its file path, or the URL without password."""
    path = sqlite_path(url)
    return str(path) if path is not None else make_url(url).render_as_string(hide_password=True)


def _is_memory(u: URL) -> bool:
    return not u.database or u.database == ":memory:" or u.query.get("mode") == "memory"


def sqlite_path(url: str) -> Path | None:
    """The file behind a SQLite URL, or None for other backends.

    Raises:
        ValueError: For in-memory SQLite (each connection would see its own empty database) and
            for ``file:`` URIs (the store builds its own URI to choose read-only or read-write).
    """
    u = make_url(url)
    if u.get_backend_name() != "sqlite":
        return None
    if _is_memory(u):
        raise ValueError("in-memory SQLite cannot be shared between connections; use a file")
    assert u.database is not None
    if u.database.startswith("file:"):
        raise ValueError(f"give a plain sqlite:///path URL, not a SQLite URI: {url}")
    return Path(u.database).expanduser().absolute()
