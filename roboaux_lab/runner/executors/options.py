"""What a remote executor is asked (:class:`RemoteOptions`, :class:`BatchOptions`) and the checks of
its input that run before anything is submitted or claimed."""

from __future__ import annotations

from dataclasses import dataclass, field
from urllib.parse import urlsplit

from roboaux_lab.runner.errors import RunnerError

EXECUTORS = ("local", "dask", "slurm", "pbs")
BATCH = ("slurm", "pbs")
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
"""Dask's comm backends that reach another process (inproc:// cannot)."""
DB_SCHEMES = ("sqlite", "postgresql")


@dataclass(frozen=True, slots=True)
class BatchOptions:
    """For ``slurm`` and ``pbs``: one batch job = one Dask worker with ``cores`` slots."""

    cores: int = 4
    memory: str = "16GB"
    """Per Slurm job, in Dask's units (``16GB``, ``64GiB``)."""
    walltime: str = "08:00:00"
    partition: str | None = None
    """Slurm's partition, PBS's queue."""
    account: str | None = None
    directives: tuple[str, ...] = ()
    """Extra ``#SBATCH`` lines, e.g. ``--gres=gpu:1`` or ``--constraint=skylake``."""
    prologue: tuple[str, ...] = ()
    """Shell lines before the worker starts, e.g. ``source /shared/roboaux/.venv/bin/activate``."""
    python: str | None = None
    """The Python on the nodes (default: this one, which must be on shared storage)."""
    interface: str | None = None
    """The network interface the nodes reach the scheduler on (e.g. ``ib0``)."""


@dataclass(frozen=True, slots=True)
class RemoteOptions:
    executor: str = "dask"
    scheduler: str | None = None
    """The Dask scheduler's address (``tcp://HOST:8786``); for ``dask`` only."""
    idle_exit_s: float = 60.0
    """A worker that finds nothing to claim for this long exits (its slot is given back to Dask)."""
    poll_s: float = 2.0
    """How often the submitter reads the store and tops up the worker tasks."""
    connect_timeout_s: float = 10.0
    worker_args: tuple[str, ...] = ()
    """More ``roboaux worker`` options for every task (e.g. lease settings)."""
    worker_command: tuple[str, ...] = ()
    """What runs ``worker ARGS`` on the Dask workers (default: their Python's ``-m roboaux_lab``)."""
    batch: BatchOptions = field(default_factory=BatchOptions)


def check_executor(name: str) -> str:
    if name not in EXECUTORS:
        raise RunnerError(f"--executor must be one of {', '.join(EXECUTORS)}, got {name!r}")
    return name


def check_scheduler(address: str | None) -> str:
    """A Dask scheduler address with a scheme that reaches other processes and a port."""
    if not address:
        raise RunnerError("--executor dask needs --scheduler tcp://HOST:8786 (the `dask scheduler` address)")
    parts = urlsplit(address)
    if "://" not in address or parts.scheme not in SCHEDULER_SCHEMES:
        raise RunnerError(
            f"--scheduler {address!r}: give a Dask scheduler address such as tcp://HOST:8786 "
            f"(schemes: {', '.join(SCHEDULER_SCHEMES)})"
        )
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None:
        raise RunnerError(f"--scheduler {address!r}: give a host and a port, such as tcp://HOST:8786")
    return address


def check_store_url(url: str, executor: str) -> bool:
    """The store URL for remote workers; True when it is a SQLite file.

    SQLite is allowed for ``dask`` only while every worker runs on this host (checked against the
    scheduler's workers, then again by each task): SQLite's locks do not hold across machines or
    over NFS. ``slurm`` puts workers on other nodes, so it needs PostgreSQL.
    """
    scheme = url.split(":", 1)[0].split("+", 1)[0]
    if scheme not in DB_SCHEMES:
        raise RunnerError(
            f"--db {url.split('://', 1)[0]}://...: unsupported database {scheme!r}; give "
            "postgresql+psycopg://USER@HOST/DB (or, for workers on this host only, a SQLite path)"
        )
    sqlite = scheme == "sqlite"
    if sqlite and executor in BATCH:
        raise RunnerError(
            f"--executor {executor} needs a PostgreSQL store (--db postgresql+psycopg://USER@HOST/DB): "
            "SQLite's locks do not hold across nodes or over NFS"
        )
    return sqlite


def check_hosts_local(hosts: dict[str, str], here: str) -> None:
    """SQLite with Dask: refuse while a worker of the scheduler runs on another host."""
    other = sorted({h for h in hosts.values() if h != here})
    if other:
        raise RunnerError(
            f"the store is a SQLite file but Dask workers run on other hosts ({', '.join(other)}); "
            "use a PostgreSQL store (--db postgresql+psycopg://USER@HOST/DB) for several machines"
        )
