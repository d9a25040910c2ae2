"""What workers anywhere ask the store (a mixin of :class:`roboaux_lab.db.store.RunStore`): which
studies have work, a study's jobs, stop requests, and the database's clock.

A stop request (``jobs.stop_requested_at``, set by a sweep's pruner) is honoured by the training
worker at the job's next epoch boundary: its attempt ends ``pruned``. A job with a stop request is
never claimed; :meth:`StoreControl.clear_stop` makes a pruned job runnable again (it resumes from
its checkpoint like an interrupted one).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from roboaux_lab.db import queries as q
from roboaux_lab.db.models import Job, Study, StudyJob
from roboaux_lab.db.records import JobRecord

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class StudyJobRecord:
    """A job's link to a study: the job, its arm, and its place in the study's order."""

    job: JobRecord
    arm: str
    position: int


class StoreControl:
    _where: str

    def _tx(self, fn: Callable[[Session], T], *, readonly: bool = False) -> T:
        raise NotImplementedError  # provided by RunStore

    def now(self) -> dt.datetime:
        """The database's clock (PostgreSQL's ``now()``; this process's for SQLite)."""
        return self._tx(q.db_now, readonly=True)

    # --- stop requests ----------------------------------------------------------------------

    def request_stop(self, job_hashes: Sequence[str]) -> int:
        """Ask these jobs to stop at their next epoch boundary (a running one ends ``pruned``) and
        never to be claimed until :meth:`clear_stop`. Idempotent.

        Returns:
            How many jobs got a new request (unknown hashes and repeated requests count 0).
        """
        hashes = list(dict.fromkeys(job_hashes))

        def fn(s: Session) -> int:
            todo = (Job.hash.in_(hashes)) & Job.stop_requested_at.is_(None)
            done = s.execute(update(Job).where(todo).values(stop_requested_at=q.db_now(s)))
            return int(done.rowcount)  # type: ignore[attr-defined]

        return self._tx(fn) if hashes else 0

    def clear_stop(self, job_hashes: Sequence[str]) -> int:
        """Withdraw the stop requests of these jobs: a pruned one is runnable again (it resumes).

        Returns:
            How many requests were cleared.
        """
        hashes = list(dict.fromkeys(job_hashes))

        def fn(s: Session) -> int:
            todo = (Job.hash.in_(hashes)) & Job.stop_requested_at.is_not(None)
            done = s.execute(update(Job).where(todo).values(stop_requested_at=None))
            return int(done.rowcount)  # type: ignore[attr-defined]

        return self._tx(fn) if hashes else 0

    def stop_requests(self, job_hashes: Sequence[str]) -> set[str]:
        """The jobs among these with a stop request."""
        hashes = list(job_hashes)
        return self._tx(lambda s: q.stopped(s, hashes), readonly=True) if hashes else set()

    # --- what there is to run -----------------------------------------------------------------

    def runnable_studies(self, max_retries: int = 2) -> list[str]:
        """Studies with at least one runnable job (:func:`roboaux_lab.db.queries.runnable`), oldest first."""

        def fn(s: Session) -> list[str]:
            out = []
            for sid, name in s.execute(select(Study.id, Study.name).order_by(Study.id)):
                if _runnable(s, sid, max_retries):
                    out.append(name)
            return out

        return self._tx(fn, readonly=True)

    def runnable_jobs(self, study: str, max_retries: int = 2) -> list[str]:
        """The study's runnable job hashes, in its order."""
        return self._tx(lambda s: _runnable(s, q.study_id(s, study, self._where), max_retries), readonly=True)

    def study_jobs(self, study: str) -> list[StudyJobRecord]:
        """Every (job, arm) link of a study, in its order."""

        def fn(s: Session) -> list[StudyJobRecord]:
            sid = q.study_id(s, study, self._where)
            rows = s.execute(
                select(Job, StudyJob.arm, StudyJob.position)
                .join(StudyJob, StudyJob.job_hash == Job.hash)
                .where(StudyJob.study_id == sid)
                .order_by(StudyJob.position, Job.hash)
            )
            return [
                StudyJobRecord(
                    JobRecord(
                        j.hash, j.pack_key, j.env_id, j.seed, j.budget, j.profile, j.epochs, j.config_json,
                        j.created_at,
                    ),
                    arm,
                    pos,
                )
                for j, arm, pos in rows
            ]  # fmt: skip

        return self._tx(fn, readonly=True)

    def known_jobs(self, job_hashes: Sequence[str]) -> set[str]:
        """The jobs among these that the store already has."""
        hashes = list(job_hashes)
        if not hashes:
            return set()
        return self._tx(lambda s: set(s.scalars(select(Job.hash).where(Job.hash.in_(hashes)))), readonly=True)


def _runnable(s: Session, sid: int, max_retries: int) -> list[str]:
    latest = q.latest_attempts(s, q.study_hashes(sid))
    stop = q.stopped(s, q.study_hashes(sid))
    return [h for h, _ in q.study_order(s, sid) if q.runnable(latest.get(h), max_retries, h in stop)]
