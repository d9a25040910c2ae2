"""``roboaux db``: inspect, migrate, export and copy the run store.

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
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
from rich.table import Table
from sqlalchemy import func, select
from sqlalchemy.exc import SQLAlchemyError

from roboaux_lab.db.engine import check_schema, display_name, init_db, make_engine, resolve_url, sqlite_path
from roboaux_lab.db.errors import StoreError
from roboaux_lab.db.models import SCHEMA_VERSION, STATES, Attempt, Job, Metric, Study
from roboaux_lab.db.store import RunStore

db_app = typer.Typer(help="Inspect, migrate, export and copy the run store.", no_args_is_help=True)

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


@db_app.command("copy")
def copy_cmd(
    source: Annotated[str, typer.Option("--from", help="The store to copy: a database URL or SQLite path")],
    target: Annotated[str, typer.Option("--to", help="Where to: a new or empty store (created, migrated)")],
    merge: Annotated[
        bool,
        typer.Option("--merge", help="Copy into a non-empty store: jobs dedupe by hash, studies by name"),
    ] = False,
) -> None:
    """Copy a whole store to another database (SQLite <-> PostgreSQL) without loss."""
    with _clear_errors():
        from roboaux_lab.db.copy import copy_store

        console = Console(soft_wrap=True)
        with CopyProgress(console) as progress:
            summary = copy_store(source, target, merge=merge, progress=progress)
        ends = (
            f"from {escape(display_name(resolve_url(source)))} to {escape(display_name(resolve_url(target)))}"
        )
        console.print(f"copied {summary.line()} {ends}")


class CopyProgress:
    """One rich bar per table that takes more than one chunk, on a terminal; gone when the copy ends."""

    def __init__(self, console: Console, min_rows: int = 10_000) -> None:
        self.min_rows, self.enabled = min_rows, console.is_terminal
        self.progress = Progress(
            TextColumn("{task.description:>12}"),
            BarColumn(bar_width=30),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            transient=True,
        )
        self.tasks: dict[str, TaskID] = {}

    def __enter__(self) -> CopyProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.tasks:
            self.progress.stop()

    def __call__(self, table: str, done: int, total: int) -> None:
        if not self.enabled or total <= self.min_rows:
            return
        if not self.tasks:
            self.progress.start()
        if table not in self.tasks:
            self.tasks[table] = self.progress.add_task(table, total=total)
        self.progress.update(self.tasks[table], completed=done)
