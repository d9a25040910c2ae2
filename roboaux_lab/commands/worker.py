"""``roboaux worker``: pull packs from one store and train them until told to stop or idle.

Start as many as you like, on any hosts that reach the database (PostgreSQL for several hosts) and
share the runs folder; put work in with ``roboaux study submit``. See docs/studies.md, "Workers".
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from roboaux_lab.commands.errors import clean_errors


def _positive(name: str, value: float | None) -> None:
    if value is not None and value <= 0:
        from roboaux_lab.runner import RunnerError

        raise RunnerError(f"{name} must be positive, got {value:g}")


@clean_errors
def worker(
    db: Annotated[
        str | None,
        typer.Option("--db", help="Store URL or SQLite path (default $ROBOAUX_DB, then db/roboaux.sqlite)."),
    ] = None,
    runs_dir: Annotated[
        Path, typer.Option(help="Job folders (checkpoints, replay, log): storage every worker reaches.")
    ] = Path("runner"),
    max_jobs: Annotated[int | None, typer.Option(help="Exit after this many jobs ended.")] = None,
    idle_exit: Annotated[
        float | None, typer.Option(help="Exit after this many seconds with nothing to claim (default: wait).")
    ] = None,
    stop_after: Annotated[
        float | None,
        typer.Option(
            help="After this many seconds stop at the next epoch boundary, checkpoint, release the "
            "claims (interrupted) and exit 0: end a batch job before its walltime."
        ),
    ] = None,
    study: Annotated[
        str | None, typer.Option(help="Only this study (its store name); default: any, oldest first.")
    ] = None,
    label: Annotated[
        str, typer.Option("--label", "--workers-label", help="This worker's name in the store and status.")
    ] = "worker",
    host: Annotated[
        str | None, typer.Option(help="Host name to record (default this machine's; where names collide).")
    ] = None,
    workers: Annotated[
        int, typer.Option(help="Workers sharing a study: each pack is at most one worker's share of it.")
    ] = 1,
    host_workers: Annotated[
        int | None, typer.Option(help="Workers sharing this host's memory (default --workers).")
    ] = None,
    pack: Annotated[int | None, typer.Option(help="Most jobs per pack.")] = None,
    retries: Annotated[int, typer.Option(help="Retries of a failed job.")] = 2,
    heartbeat: Annotated[float, typer.Option(help="Seconds between heartbeats.")] = 5.0,
    lease: Annotated[
        float, typer.Option(help="A running attempt silent this long (database clock) is reaped.")
    ] = 60.0,
    poll: Annotated[float, typer.Option(help="Seconds between looks for work when idle.")] = 5.0,
    prune: Annotated[bool, typer.Option(help="Delete each job's replay files when it succeeds.")] = False,
) -> None:
    """Claim runnable packs from the store, train them, heartbeat, and exit when told to or idle.

    Exits 0 when done (--max-jobs, --idle-exit, --stop-after, SIGTERM), 130 on Ctrl-C, 2 on bad
    input (an unreachable database, a wrong URL, a runs folder it cannot write), having claimed
    nothing.
    """
    from roboaux_lab.db import check_url
    from roboaux_lab.runner import WorkerOptions, run_worker

    for name, value in (("--max-jobs", max_jobs), ("--idle-exit", idle_exit), ("--stop-after", stop_after),
                        ("--workers", workers), ("--host-workers", host_workers), ("--pack", pack),
                        ("--heartbeat", heartbeat), ("--lease", lease), ("--poll", poll)):  # fmt: skip
        _positive(name, value)
    if lease <= 2 * heartbeat:
        from roboaux_lab.runner import RunnerError

        raise RunnerError(f"--lease ({lease:g} s) must be more than twice --heartbeat ({heartbeat:g} s)")
    url = check_url(db)
    options = WorkerOptions(
        url=url,
        runs_dir=runs_dir,
        study=study,
        max_jobs=max_jobs,
        idle_exit_s=idle_exit,
        stop_after_s=stop_after,
        label=label,
        host=host,
        workers=workers,
        host_workers=host_workers,
        pack=pack,
        max_retries=retries,
        heartbeat_s=heartbeat,
        stale_s=lease,
        poll_s=poll,
        prune=prune,
    )
    console = Console(highlight=False, soft_wrap=True)

    def say(line: str) -> None:
        stamp = dt.datetime.now().strftime("%H:%M:%S")
        console.print(f"[dim]{stamp}[/] {escape(line)}")

    result = run_worker(options, say)
    say(f"exiting: {result.reason}; {result.jobs} job(s) in {result.packs} pack(s)")
