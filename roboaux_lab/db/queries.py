"""Session-level query helpers shared by the store's methods (each runs inside the caller's transaction)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable
from dataclasses import dataclass

from sqlalchemy import Select, and_, case, func, select
from sqlalchemy.orm import Session

from roboaux_lab.db.errors import StoreError
from roboaux_lab.db.models import Attempt, Job, Metric, Study, StudyJob
from roboaux_lab.db.records import AttemptError, AttemptRecord, RunningAttempt

RETRYABLE = frozenset({"lost", "interrupted"})


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


@dataclass(frozen=True, slots=True)
class Latest:
    """A job's latest attempt, and how many of its attempts failed."""

    attempt_id: int
    attempt_no: int
    state: str
    failed: int


def runnable(latest: Latest | None, max_retries: int) -> bool:
    """No attempt yet, or the latest was lost/interrupted, or failed with retries left.

    Succeeded, diverged (a result) and cancelled jobs are never rerun; running ones belong to a worker.
    """
    if latest is None:
        return True
    if latest.state in RETRYABLE:
        return True
    return latest.state == "failed" and latest.failed <= max_retries


def study_id(s: Session, name: str, where: str) -> int:
    sid = s.scalar(select(Study.id).where(Study.name == name))
    if sid is None:
        raise StoreError(f"no study {name!r} in {where}")
    return sid


def study_hashes(sid: int) -> Select[str]:
    return select(StudyJob.job_hash).where(StudyJob.study_id == sid)


def study_order(s: Session, sid: int) -> list[tuple[str, str]]:
    """(job hash, pack key) of a study's jobs in its deterministic order (first position wins)."""
    pos = func.min(StudyJob.position).label("pos")
    q = (
        select(StudyJob.job_hash, Job.pack_key, pos)
        .join(Job, Job.hash == StudyJob.job_hash)
        .where(StudyJob.study_id == sid)
        .group_by(StudyJob.job_hash, Job.pack_key)
        .order_by(pos, StudyJob.job_hash)
    )
    return [(h, pk) for h, pk, _ in s.execute(q)]


def latest_attempts(s: Session, hashes: Select[str] | Iterable[str]) -> dict[str, Latest]:
    """The latest attempt of each of ``hashes`` that has one."""
    a = Attempt
    failed = func.sum(case((a.state == "failed", 1), else_=0))
    agg = (
        select(a.job_hash, func.max(a.attempt_no).label("n"), failed.label("failed"))
        .where(a.job_hash.in_(hashes if isinstance(hashes, Select) else list(hashes)))
        .group_by(a.job_hash)
        .subquery()
    )
    q = select(a.job_hash, a.id, a.attempt_no, a.state, agg.c.failed).join(
        agg, and_(a.job_hash == agg.c.job_hash, a.attempt_no == agg.c.n)
    )
    return {h: Latest(i, n, st, int(f)) for h, i, n, st, f in s.execute(q)}


def job_states(s: Session, sid: int) -> dict[str, str]:
    """{job hash: latest attempt state, or "pending"} in the study's order."""
    latest = latest_attempts(s, study_hashes(sid))
    return {h: latest[h].state if h in latest else "pending" for h, _ in study_order(s, sid)}


def last_epoch(s: Session, attempt_id: int) -> int | None:
    return s.scalar(select(func.max(Metric.epoch)).where(Metric.attempt_id == attempt_id))


def running_attempts(s: Session, sid: int, now: dt.datetime) -> tuple[RunningAttempt, ...]:
    q = (
        select(Attempt, Job.epochs)
        .join(Job, Job.hash == Attempt.job_hash)
        .where(Attempt.state == "running", Attempt.job_hash.in_(study_hashes(sid)))
        .order_by(Attempt.id)
    )
    out = []
    for att, epochs in s.execute(q):
        age = (now - att.heartbeat_at).total_seconds() if att.heartbeat_at else None
        out.append(
            RunningAttempt(
                att.id,
                att.job_hash,
                att.attempt_no,
                att.worker,
                att.host,
                att.pid,
                att.started_at,
                age,
                last_epoch(s, att.id),
                epochs,
            )
        )
    return tuple(out)


def last_error(s: Session, sid: int) -> AttemptError | None:
    att = s.scalars(
        select(Attempt)
        .where(
            Attempt.job_hash.in_(study_hashes(sid)), Attempt.error.is_not(None), Attempt.ended_at.is_not(None)
        )
        .order_by(Attempt.ended_at.desc(), Attempt.id.desc())
        .limit(1)
    ).first()
    if att is None or att.error is None:
        return None
    return AttemptError(att.id, att.job_hash, att.state, att.ended_at, att.error, att.traceback)


def attempt_record(a: Attempt) -> AttemptRecord:
    return AttemptRecord(
        a.id,
        a.job_hash,
        a.attempt_no,
        a.state,
        a.previous_attempt_id,
        a.resumed_from_epoch,
        a.worker,
        a.host,
        a.pid,
        a.created_at,
        a.started_at,
        a.heartbeat_at,
        a.ended_at,
        a.error,
        a.traceback,
        a.git_commit,
        a.git_dirty,
        a.python_version,
        a.torch_version,
        a.gymnasium_version,
        a.mujoco_version,
        a.roboaux_version,
        a.command,
    )
