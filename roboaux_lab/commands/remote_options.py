"""The executor options of ``study run`` (``--executor local|dask|slurm|pbs`` and what the remote
ones take), and their translation into :class:`~roboaux_lab.runner.executors.RemoteOptions`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from roboaux_lab.runner.executors import RemoteOptions

PANEL = "Workers elsewhere (--executor dask|slurm|pbs; README: Dask and Slurm)"

Executor = Annotated[
    str,
    typer.Option(
        help="Who starts the workers: local (a pool on this machine), dask (on --scheduler's workers), "
        "slurm or pbs (batch jobs through dask-jobqueue). The store must be PostgreSQL for workers on "
        "other hosts.",
        rich_help_panel=PANEL,
    ),
]
Scheduler = Annotated[
    str | None,
    typer.Option(help="The Dask scheduler, e.g. tcp://HOST:8786 (--executor dask).", rich_help_panel=PANEL),
]
IdleExit = Annotated[
    float | None,
    typer.Option(
        help="Seconds a remote worker waits with nothing to claim before it exits (default: 60).",
        rich_help_panel=PANEL,
    ),
]
JobCores = Annotated[
    int | None,
    typer.Option(help="Cores per batch job = worker slots per job (default: 4).", rich_help_panel=PANEL),
]
JobMemory = Annotated[
    str | None, typer.Option(help="Memory per batch job, e.g. 16GB (default: 16GB).", rich_help_panel=PANEL)
]
Walltime = Annotated[
    str | None,
    typer.Option(help="Per batch job: HH:MM:SS or D-HH:MM:SS (default: 08:00:00).", rich_help_panel=PANEL),
]
Partition = Annotated[
    str | None, typer.Option(help="Slurm partition (PBS queue) (default: the site's).", rich_help_panel=PANEL)
]
Account = Annotated[
    str | None, typer.Option(help="Account to charge (default: yours).", rich_help_panel=PANEL)
]
Directive = Annotated[
    list[str] | None,
    typer.Option(
        "--job-directive",
        help="An extra #SBATCH/#PBS directive (repeatable), e.g. --job-directive=--constraint=skylake.",
        rich_help_panel=PANEL,
    ),
]
Prologue = Annotated[
    list[str] | None,
    typer.Option(
        "--job-prologue",
        help="A shell line run before the worker (repeatable), e.g. 'module load python/3.11'.",
        rich_help_panel=PANEL,
    ),
]
Interface = Annotated[
    str | None,
    typer.Option(help="Network interface the nodes reach the scheduler on, e.g. ib0.", rich_help_panel=PANEL),
]


def remote_from_cli(
    executor: str,
    scheduler: str | None = None,
    idle_exit: float | None = None,
    job_cores: int | None = None,
    job_memory: str | None = None,
    walltime: str | None = None,
    partition: str | None = None,
    account: str | None = None,
    directives: list[str] | None = None,
    prologue: list[str] | None = None,
    interface: str | None = None,
) -> RemoteOptions | None:
    """The remote executor's options (None: ``local``); an option its executor does not take is
    refused in one line, before anything runs."""
    from roboaux_lab.runner.errors import RunnerError
    from roboaux_lab.runner.executors.options import BATCH, BatchOptions, RemoteOptions, check_executor

    check_executor(executor)
    batch = {
        "--job-cores": job_cores,
        "--job-memory": job_memory,
        "--walltime": walltime,
        "--partition": partition,
        "--account": account,
        "--job-directive": directives,
        "--job-prologue": prologue,
        "--interface": interface,
    }
    given = [name for name, value in batch.items() if value is not None and value != []]
    if executor not in BATCH and given:
        raise RunnerError(f"{given[0]} is for --executor slurm or pbs, not {executor}")
    if executor != "dask" and scheduler:
        raise RunnerError(f"--scheduler is for --executor dask, not {executor}")
    if executor == "local":
        if idle_exit is not None:
            raise RunnerError("--idle-exit is for the remote executors (dask, slurm, pbs), not local")
        return None
    if idle_exit is not None and idle_exit <= 0:
        raise RunnerError(f"--idle-exit must be more than 0 seconds, got {idle_exit:g}")
    defaults = BatchOptions()
    opts = BatchOptions(
        cores=defaults.cores if job_cores is None else job_cores,
        memory=job_memory or defaults.memory,
        walltime=walltime or defaults.walltime,
        partition=partition,
        account=account,
        directives=tuple(directives or ()),
        prologue=tuple(prologue or ()),
        interface=interface,
    )
    idle = RemoteOptions().idle_exit_s if idle_exit is None else idle_exit
    return RemoteOptions(executor=executor, scheduler=scheduler, idle_exit_s=idle, batch=opts)
