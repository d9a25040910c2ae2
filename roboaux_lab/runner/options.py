"""What ``study run`` can be asked (:class:`RunOptions`) and what it reports (:class:`RunEvents`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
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
