"""Frozen values the store returns; ORM rows never leave ``roboaux_lab.db``."""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Mapping
from dataclasses import dataclass

from roboaux_lab.config import RunConfig, from_dict


@dataclass(frozen=True, slots=True)
class ClaimedJob:
    """A job claimed by :meth:`RunStore.claim_next`, with its new attempt already ``running``."""

    attempt_id: int
    attempt_no: int
    """1 for a job's first attempt, 2 for its first retry, ..."""
    job_hash: str
    config_json: str
    previous_attempt_id: int | None
    resumed_from_epoch: int | None
    """The previous attempt's last stored epoch; its epochs <= this were copied into this attempt."""
    checkpoint_path: str | None
    """The newest checkpoint artifact of this job's lineage with epoch <= resumed_from_epoch."""
    checkpoint_epoch: int | None
    lease_token: str | None = None
    """This claim's lease: the runner passes it to every write of the attempt (``token=``)."""

    def config(self) -> RunConfig:
        """The job's :class:`RunConfig`, rebuilt from its canonical JSON."""
        return from_dict(json.loads(self.config_json))


@dataclass(frozen=True, slots=True)
class StudyRecord:
    id: int
    name: str
    spec_json: str | None
    created_at: dt.datetime
    updated_at: dt.datetime


@dataclass(frozen=True, slots=True)
class JobRecord:
    hash: str
    pack_key: str
    env_id: str
    seed: int
    budget: str
    profile: str
    epochs: int
    config_json: str
    created_at: dt.datetime


@dataclass(frozen=True, slots=True)
class AttemptRecord:
    id: int
    job_hash: str
    attempt_no: int
    state: str
    previous_attempt_id: int | None
    resumed_from_epoch: int | None
    worker: str | None
    host: str | None
    pid: int | None
    created_at: dt.datetime
    started_at: dt.datetime | None
    heartbeat_at: dt.datetime | None
    ended_at: dt.datetime | None
    error: str | None
    traceback: str | None
    git_commit: str | None
    git_dirty: bool | None
    python_version: str | None
    torch_version: str | None
    gymnasium_version: str | None
    mujoco_version: str | None
    roboaux_version: str | None
    command: str | None
    lease_token: str | None = None


@dataclass(frozen=True, slots=True)
class ArtifactRecord:
    id: int
    attempt_id: int
    kind: str
    path: str
    epoch: int | None
    size_bytes: int
    sha256: str
    created_at: dt.datetime


@dataclass(frozen=True, slots=True)
class RunningAttempt:
    """A running attempt as ``study status`` shows it."""

    attempt_id: int
    job_hash: str
    attempt_no: int
    worker: str | None
    host: str | None
    pid: int | None
    started_at: dt.datetime | None
    heartbeat_age_s: float | None
    """Seconds since its last heartbeat, on the database's clock."""
    last_epoch: int | None
    epochs: int
    """The job's planned epochs (config loop.epochs)."""


@dataclass(frozen=True, slots=True)
class AttemptError:
    attempt_id: int
    job_hash: str
    state: str
    ended_at: dt.datetime | None
    error: str
    traceback: str | None


@dataclass(frozen=True, slots=True)
class StudyStatus:
    study: str
    jobs: int
    counts: Mapping[str, int]
    """Jobs by the state of their latest attempt; "pending" for jobs without attempts."""
    running: tuple[RunningAttempt, ...]
    last_error: AttemptError | None
