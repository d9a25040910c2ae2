"""The store's read methods (a mixin of :class:`roboaux_lab.db.store.RunStore`).

Reads run on a read-only connection (SQLite ``mode=ro``, deferred BEGIN), so they never take the
write lock a running study needs.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from sqlalchemy import select
from sqlalchemy.orm import Session

from roboaux_lab.db import queries as q
from roboaux_lab.db.models import Artifact, Attempt, Job, Metric, MetricKey, Study, decode_float
from roboaux_lab.db.records import ArtifactRecord, AttemptRecord, JobRecord, StudyRecord, StudyStatus

T = TypeVar("T")


class StoreReads:
    _where: str

    def _tx(self, fn: Callable[[Session], T], *, readonly: bool = False) -> T:
        raise NotImplementedError  # provided by RunStore

    def get_study(self, name: str) -> StudyRecord | None:
        def fn(s: Session) -> StudyRecord | None:
            st = s.scalars(select(Study).where(Study.name == name)).one_or_none()
            return StudyRecord(st.id, st.name, st.spec_json, st.created_at, st.updated_at) if st else None

        return self._tx(fn, readonly=True)

    def get_job(self, job_hash: str) -> JobRecord | None:
        def fn(s: Session) -> JobRecord | None:
            j = s.get(Job, job_hash)
            if j is None:
                return None
            return JobRecord(
                j.hash,
                j.pack_key,
                j.env_id,
                j.seed,
                j.budget,
                j.profile,
                j.epochs,
                j.config_json,
                j.created_at,
            )

        return self._tx(fn, readonly=True)

    def get_attempt(self, attempt_id: int) -> AttemptRecord | None:
        def fn(s: Session) -> AttemptRecord | None:
            att = s.get(Attempt, attempt_id)
            return q.attempt_record(att) if att else None

        return self._tx(fn, readonly=True)

    def attempts(self, job_hash: str) -> list[AttemptRecord]:
        """All attempts of a job, oldest first."""
        return self._tx(
            lambda s: [
                q.attempt_record(a)
                for a in s.scalars(
                    select(Attempt).where(Attempt.job_hash == job_hash).order_by(Attempt.attempt_no)
                )
            ],
            readonly=True,
        )

    def artifacts(self, attempt_id: int) -> list[ArtifactRecord]:
        def fn(s: Session) -> list[ArtifactRecord]:
            rows = s.scalars(select(Artifact).where(Artifact.attempt_id == attempt_id).order_by(Artifact.id))
            return [
                ArtifactRecord(
                    a.id, a.attempt_id, a.kind, a.path, a.epoch, a.size_bytes, a.sha256, a.created_at
                )
                for a in rows
            ]

        return self._tx(fn, readonly=True)

    def last_epoch(self, attempt_id: int) -> int | None:
        """The highest epoch with stored metrics (copied-forward epochs included), or None."""
        return self._tx(lambda s: q.last_epoch(s, attempt_id), readonly=True)

    def epoch_metrics(self, attempt_id: int) -> dict[int, dict[str, float]]:
        """Every stored metric of an attempt: {epoch: {key: value}}, values exact (NaN, +-inf)."""

        def fn(s: Session) -> dict[int, dict[str, float]]:
            out: dict[int, dict[str, float]] = {}
            rows = s.execute(
                select(Metric.epoch, MetricKey.name, Metric.value, Metric.value_type)
                .join(MetricKey, MetricKey.id == Metric.key_id)
                .where(Metric.attempt_id == attempt_id)
                .order_by(Metric.epoch, MetricKey.name)
            )
            for epoch, key, value, vtype in rows:
                out.setdefault(epoch, {})[key] = decode_float(value, vtype)
            return out

        return self._tx(fn, readonly=True)

    def member_rates(
        self, job_hashes: Sequence[str], weight: Callable[[dict[str, Any]], float] | None = None
    ) -> dict[str, q.MemberRate]:
        """Per env, the packs that trained these jobs: wall time, member-epochs and env steps, those
        also weighted by ``weight`` of each member's config (:func:`roboaux_lab.db.queries.
        member_rates`); envs without a trained epoch are absent."""
        return self._tx(lambda s: q.member_rates(s, job_hashes, weight), readonly=True)

    def job_states(self, study: str) -> dict[str, str]:
        """{job hash: state of its latest attempt, or "pending"}, in the study's job order."""
        return self._tx(lambda s: q.job_states(s, q.study_id(s, study, self._where)), readonly=True)

    def state_counts(self, study: str | None = None) -> dict[str, dict[str, int]]:
        """{study: {state: jobs}} by each job's latest attempt, for one study or all of them."""

        def fn(s: Session) -> dict[str, dict[str, int]]:
            names = [study] if study is not None else list(s.scalars(select(Study.name).order_by(Study.name)))
            return {name: _counts(q.job_states(s, q.study_id(s, name, self._where))) for name in names}

        return self._tx(fn, readonly=True)

    def status(self, study: str) -> StudyStatus:
        """What ``study status`` shows: counts by state, running attempts, the last error."""

        def fn(s: Session) -> StudyStatus:
            sid = q.study_id(s, study, self._where)
            states = q.job_states(s, sid)
            return StudyStatus(
                study,
                len(states),
                _counts(states),
                q.running_attempts(s, sid, q.db_now(s)),
                q.last_error(s, sid),
            )

        return self._tx(fn, readonly=True)


def _counts(states: Mapping[str, str]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for state in states.values():
        counts[state] = counts.get(state, 0) + 1
    return counts
