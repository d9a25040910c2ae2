"""``roboaux db``: inspect, migrate and export the run store.

:mod:`roboaux_lab.commands.app` attaches it with ``app.add_typer(db_app, name="db")``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from sqlalchemy import func, select
from sqlalchemy.exc import SQLAlchemyError

from roboaux_lab.db.engine import check_schema, display_name, init_db, make_engine, resolve_url, sqlite_path
from roboaux_lab.db.errors import StoreError
from roboaux_lab.db.models import SCHEMA_VERSION, STATES, Attempt, Job, Metric, Study
from roboaux_lab.db.store import RunStore

db_app = typer.Typer(help="Inspect, migrate and export the run store.", no_args_is_help=True)

DbOption = Annotated[
    str | None,
    typer.Option("--db", help="Database URL or SQLite path [default: $ROBOAUX_DB, else db/roboaux.sqlite]"),
]


@contextmanager
def _clear_errors() -> Iterator[None]:
    """Known failures become one red line and exit code 1, never a traceback."""
    try:
        yield
    except (StoreError, ValueError, OSError, SQLAlchemyError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        err = Console(stderr=True, soft_wrap=True)  # one line, however long the path
        err.print(f"[bold red]error:[/bold red] [red]{escape(message)}[/red]")
        raise typer.Exit(1) from None


@db_app.command()
def info(db: DbOption = None) -> None:
    """Show where the store is, its schema version, and jobs and attempts by state."""
    with _clear_errors():
        _info(resolve_url(db))


def _info(url: str) -> None:
    console = Console(soft_wrap=True)
    path = sqlite_path(url)
    engine = make_engine(url, readonly=True)  # never creates a file
    try:
        with engine.connect() as conn:
            revision = check_schema(conn, display_name(url), allow_older=True)
            if revision != SCHEMA_VERSION:
                console.print(f"store    {escape(display_name(url))}")
                console.print(f"schema   {revision} (this code: {SCHEMA_VERSION}): run `roboaux db migrate`")
                return
            totals = {name: conn.scalar(select(func.count()).select_from(model))
                      for name, model in (("studies", Study), ("jobs", Job), ("attempts", Attempt),
                                          ("metric rows", Metric))}  # fmt: skip
            by_state = dict(conn.execute(select(Attempt.state, func.count()).group_by(Attempt.state)).all())
    finally:
        engine.dispose()
    size = f", {path.stat().st_size / 1e6:.1f} MB" if path is not None else ""
    console.print(f"store    {escape(display_name(url))}{size}")
    console.print(f"schema   {revision} (this code: {SCHEMA_VERSION})")
    console.print("totals   " + ", ".join(f"{n} {k}" for k, n in totals.items()))
    console.print("attempts " + (", ".join(f"{s} {by_state[s]}" for s in STATES if s in by_state) or "none"))
    _state_table(console, RunStore(url))


def _state_table(console: Console, store: RunStore) -> None:
    with store:
        counts = store.state_counts()
    if not counts:
        return
    states = [s for s in STATES if any(s in c for c in counts.values())]
    table = Table(
        "study", "jobs", *states, title="jobs by state of their latest attempt", title_justify="left"
    )
    for study, c in counts.items():
        table.add_row(study, str(sum(c.values())), *(str(c.get(s, 0)) for s in states))
    console.print(table)


@db_app.command()
def migrate(db: DbOption = None) -> None:
    """Create the store, or migrate it to this code's schema (studies do this before they start)."""
    with _clear_errors():
        url = init_db(db)
        Console(soft_wrap=True).print(f"{escape(display_name(url))} is at schema version {SCHEMA_VERSION}")


@db_app.command()
def export(
    fmt: Annotated[str, typer.Option("--format", "-f", help="csv or parquet")] = "csv",
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder to write into")] = Path("db/export"),
    db: DbOption = None,
) -> None:
    """Write every table, and the tidy curves and runs frames, one file each."""
    with _clear_errors():
        from roboaux_lab.db.export import export as run_export  # pandas: load only when exporting

        for path in run_export(db, out, fmt):
            Console(soft_wrap=True).print(f"wrote {escape(str(path))}")
