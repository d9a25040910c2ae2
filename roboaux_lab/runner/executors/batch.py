"""``study run --executor slurm|pbs``: dask-jobqueue submits batch jobs that each run one Dask
worker, and the Dask executor puts ``roboaux worker`` slots on them.

One batch job = one Dask worker process with ``cores`` threads = ``cores`` slots, each a
``roboaux worker`` training one pack at a time on one thread. ``--workers N`` slots ask for
ceil(N / cores) jobs, kept up by ``adapt`` as jobs end. Walltime is handled at both levels: each
``roboaux worker`` gets ``--stop-after`` so that it stops at an epoch boundary ``margin`` before the
job's end (checkpoint, release), and the Dask worker retires (``--lifetime``) shortly before Slurm
would kill it, so that a fresh job takes its place.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from collections.abc import Callable
from typing import Any

from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.executors.dask_run import DaskRun
from roboaux_lab.runner.executors.options import BatchOptions, RemoteOptions, check_store_url
from roboaux_lab.runner.options import RunEvents, RunOptions
from roboaux_lab.runner.run import RunResult, check_run
from roboaux_lab.studies.spec import StudySpec

MARGIN_MAX_S = 15 * 60.0
MARGIN_SHARE = 0.25
_WALLTIME = re.compile(r"^(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?$")


def walltime_seconds(text: str) -> float:
    """Slurm's walltime formats: M, M:S, H:M:S, D-H, D-H:M, D-H:M:S."""
    m = _WALLTIME.match(text.strip())
    if m is None or not any(int(x or 0) for x in m.groups()):
        raise RunnerError(f"--walltime {text!r}: give HH:MM:SS, D-HH:MM:SS or minutes (more than 0)")
    days, a, b, c = (int(x) if x is not None else None for x in m.groups())
    assert a is not None
    if days is not None:  # D-H, D-H:M, D-H:M:S
        h, mi, s = a, b or 0, c or 0
        return float(((days * 24 + h) * 60 + mi) * 60 + s)
    if c is not None:  # H:M:S
        return float((a * 60 + (b or 0)) * 60 + c)
    if b is not None:  # M:S
        return float(a * 60 + b)
    return float(a * 60)  # M


def hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"


def margins(walltime_s: float) -> tuple[float, float]:
    """(when each ``roboaux worker`` stops, when the Dask worker retires), in seconds from its start."""
    margin = min(MARGIN_MAX_S, MARGIN_SHARE * walltime_s)
    return walltime_s - margin, walltime_s - margin / 4


def jobs_for(workers: int, cores: int) -> int:
    return math.ceil(workers / cores)


def cluster_kwargs(opts: BatchOptions, kind: str = "slurm") -> dict[str, Any]:
    """The dask-jobqueue cluster's arguments for these options (``kind``: slurm or pbs)."""
    if opts.cores < 1:
        raise RunnerError(f"--job-cores must be at least 1, got {opts.cores}")
    _, lifetime = margins(walltime_seconds(opts.walltime))
    kwargs: dict[str, Any] = {
        "cores": opts.cores,
        "processes": 1,  # one Dask worker per job, `cores` threads: one slot per core
        "memory": opts.memory,
        # Slurm reads its own formats as given; PBS wants HH:MM:SS
        "walltime": opts.walltime if kind == "slurm" else hms(walltime_seconds(opts.walltime)),
        "queue": opts.partition,
        "account": opts.account,
        "job_extra_directives": list(opts.directives),
        "job_script_prologue": list(opts.prologue),
        "python": opts.python or sys.executable,
        "worker_extra_args": ["--lifetime", f"{lifetime:.0f}s", "--lifetime-stagger", "0s"],
        "scheduler_options": {"dashboard_address": None},
        "job_name": "roboaux",
    }
    if opts.interface:
        kwargs["interface"] = opts.interface
    if kind == "slurm":
        kwargs["job_cpu"] = opts.cores
    return kwargs


def start_cluster(opts: BatchOptions, workers: int, kind: str = "slurm") -> Any:
    """A dask-jobqueue cluster (its scheduler runs here) that keeps enough jobs for ``workers`` slots."""
    kwargs = cluster_kwargs(opts, kind)
    try:
        import dask_jobqueue
    except ImportError as exc:
        raise RunnerError(f"--executor {kind} needs dask-jobqueue ({exc})") from None
    cls = dask_jobqueue.SLURMCluster if kind == "slurm" else dask_jobqueue.PBSCluster
    cluster = cls(**kwargs)
    n = jobs_for(workers, opts.cores)
    cluster.adapt(minimum_jobs=n, maximum_jobs=n)
    return cluster


class BatchRun:
    """A study run on batch jobs: checks, then a dask-jobqueue cluster (its scheduler here) with a
    :class:`DaskRun` on it. A context manager; closing it cancels the cluster's jobs."""

    def __init__(
        self,
        spec: StudySpec,
        url: str,
        options: RunOptions,
        remote: RemoteOptions,
        say: Callable[[str], None] = print,
    ) -> None:
        check_store_url(url, remote.executor)  # SQLite refused before any job reaches the queue
        cluster_kwargs(remote.batch, remote.executor)  # bad cores or walltime, likewise
        check_run(spec, url, options)
        stop_after, _ = margins(walltime_seconds(remote.batch.walltime))
        self.cluster = start_cluster(remote.batch, options.workers, remote.executor)
        try:
            address = self.cluster.scheduler_address
            n = jobs_for(options.workers, remote.batch.cores)
            self.where = f"{n} {remote.executor} jobs of {remote.batch.cores} slots, scheduler {address}"
            on_cluster = dataclasses.replace(remote, scheduler=address)
            self.dask = DaskRun(spec, url, options, on_cluster, say, deadline_s=stop_after)
        except BaseException:
            self.cluster.close()
            raise

    def run(self, events: RunEvents | None = None) -> RunResult:
        return self.dask.run(events)

    def close(self) -> None:
        try:
            self.dask.close()
        finally:
            self.cluster.close()

    def __enter__(self) -> BatchRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
