"""What ``study run`` can be asked (:class:`RunOptions`) and what it reports (:class:`RunEvents`);
what ``roboaux worker`` can be asked (:class:`WorkerOptions`) and what it did (:class:`WorkerResult`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from roboaux_lab.runner.jobs import JobView
from roboaux_lab.studies.expand import JobSpec


@dataclass(frozen=True, slots=True)
class RunOptions:
    workers: int = 2
    pack: int | None = None
    """Most jobs per pack (``--pack``); None: every job of a pack key, bounded by the memory estimate."""
    runs_dir: Path = Path("runner")
    max_retries: int = 2
    """Retries of a failed job (1 + max_retries tries in all)."""
    heartbeat_s: float = 5.0
    stale_s: float = 60.0
    """A running attempt whose heartbeat is older than this is lost."""
    reap_every_s: float = 30.0
    prune: bool = False
    """Delete each job's replay files when it succeeds."""


@dataclass(frozen=True, slots=True)
class WorkerOptions:
    url: str
    runs_dir: Path = Path("runner")
    study: str | None = None
    """Only this study (its store name); None: any study with runnable jobs, oldest first."""
    max_jobs: int | None = None
    idle_exit_s: float | None = None
    """Exit after this long with nothing to claim; None: wait for work forever."""
    stop_after_s: float | None = None
    label: str = "worker"
    host: str | None = None
    """The host name recorded on attempts (default this machine's; give one where names collide)."""
    workers: int = 1
    """Workers sharing a study: packs are cut so each gets a share (runner/memory.py)."""
    host_workers: int | None = None
    """Workers sharing this host's memory (default ``workers``)."""
    pack: int | None = None
    max_retries: int = 2
    heartbeat_s: float = 5.0
    stale_s: float = 60.0
    """A running attempt whose heartbeat is older than this (on the database's clock) is reaped."""
    poll_s: float = 5.0
    """How often an idle worker looks for work."""
    prune: bool = False


@dataclass
class WorkerResult:
    jobs: int = 0
    """Jobs whose attempts ended under this worker (any state)."""
    packs: int = 0
    reason: str = ""
    released: set[str] = field(default_factory=set)


class RunEvents(Protocol):
    """What the coordinator reports as it goes (the live progress display implements it)."""

    def job_started(self, attempt_id: int, job: JobSpec, epoch: int) -> None: ...
    def job_epoch(self, attempt_id: int, epoch: int, ret: float, sps: float) -> None: ...
    def job_ended(self, attempt_id: int, job: JobSpec, state: str, error: str | None) -> None: ...
    def study_progress(self, views: Sequence[JobView]) -> None: ...


class NoEvents:
    def job_started(self, attempt_id: int, job: JobSpec, epoch: int) -> None:
        pass

    def job_epoch(self, attempt_id: int, epoch: int, ret: float, sps: float) -> None:
        pass

    def job_ended(self, attempt_id: int, job: JobSpec, state: str, error: str | None) -> None:
        pass

    def study_progress(self, views: Sequence[JobView]) -> None:
        pass
