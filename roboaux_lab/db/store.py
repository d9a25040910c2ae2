"""The run store: jobs, studies, attempts and per-epoch metrics behind one small class.

Contract (as Optuna's ``BaseStorage``): every public method is one transaction; values returned are
frozen dataclasses that later writes never change; a finished attempt is immutable, and writes to an
attempt that is not running raise :class:`AttemptStateError` (so a worker whose attempt was reaped as
lost learns it at its next write instead of racing its replacement).

Attempts and resume: each claim of a job creates a new attempt (``attempt_no`` 1, 2, ...). If the
previous attempt stored epochs, the new one starts with ``resumed_from_epoch`` = its last epoch and a
copy of its metrics and episodes for epochs <= that ("copy forward"), so every attempt holds its
job's whole curve so far and readers take the latest attempt alone. Replayed epochs overwrite the
copies (upsert on (attempt, epoch, key)). A runner that resumes from an earlier checkpoint, or from
scratch, calls :meth:`RunStore.set_resumed_from` to drop the copies it will recompute.
"""

from __future__ import annotations

import datetime as dt
import functools
import hashlib
import itertools
import os
import random
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from sqlalchemy import Engine, delete, func, insert, select, update
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from roboaux_lab.config import RunConfig
from roboaux_lab.db import queries as q
from roboaux_lab.db.claims import ClaimRequest, claim
from roboaux_lab.db.engine import check_schema, display_name, make_engine, resolve_url, upsert_insert
from roboaux_lab.db.errors import AttemptStateError, StoreError
from roboaux_lab.db.models import (
    FINISHED_STATES,
    Artifact,
    Attempt,
    Episode,
    Job,
    Metric,
    MetricKey,
    Study,
    StudyJob,
    encode_float,
)
from roboaux_lab.db.provenance import Provenance, collect_provenance
from roboaux_lab.db.reads import StoreReads
from roboaux_lab.db.records import ArtifactRecord, ClaimedJob

T = TypeVar("T")
_LOCK_RETRIES = 4  # on top of the 60 s busy timeout: "database is locked" should never surface
_RETRY_SQLSTATES = {"40001", "40P01"}  # PostgreSQL serialization failure, deadlock

# The code that runs is the code imported at process start: collect it once per process.
_process_provenance = functools.cache(collect_provenance)


def _retryable(exc: OperationalError) -> bool:
    orig = exc.orig
    if "database is locked" in str(orig) or "database table is locked" in str(orig):
        return True
    code = getattr(orig, "sqlstate", None) or getattr(orig, "pgcode", None)
    return code in _RETRY_SQLSTATES


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _check_key(key: object) -> str:
    if not isinstance(key, str) or not 0 < len(key) <= 128:
        raise ValueError(f"metric key must be a string of 1 to 128 characters, got {key!r}")
    return key


def _check_epoch(epoch: object) -> int:
    if isinstance(epoch, bool) or not isinstance(epoch, int) or epoch < 0:
        raise ValueError(f"epoch must be a non-negative integer, got {epoch!r}")
    return epoch


class RunStore(StoreReads):
    """Read and write the run store at one database URL.

    Cheap to create; engines open lazily, per process. Picklable, so it can be handed to spawned
    workers (the engine is dropped and rebuilt on the other side). The schema must exist: run
    :func:`roboaux_lab.db.init_db` once before workers start.

    Args:
        url: SQLAlchemy URL or SQLite path; None resolves ``$ROBOAUX_DB`` then
            ``sqlite:///db/roboaux.sqlite`` (see :func:`roboaux_lab.db.resolve_url`).

    Raises:
        StoreNotFoundError: On first use, if the SQLite file does not exist.
        SchemaError: On first use, if the database is not at this code's schema version.
    """

    def __init__(self, url: str | None = None) -> None:
        self.url = resolve_url(url)
        self._where = display_name(self.url)
        self._engines: dict[bool, Engine] = {}
        self._pid = os.getpid()
        self._key_ids: dict[str, int] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {"url": self.url}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["url"])  # type: ignore[misc]

    def __repr__(self) -> str:
        return f"RunStore({self._where!r})"

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close pooled connections (the store stays usable and reconnects on next use)."""
        for engine in self._engines.values():
            engine.dispose()
        self._engines.clear()

    # --- plumbing ---------------------------------------------------------------------------

    def _engine(self, readonly: bool) -> Engine:
        if self._pid != os.getpid():  # forked: never touch the parent's pooled connections
            for stale in self._engines.values():
                stale.dispose(close=False)
            self._engines.clear()
            self._pid = os.getpid()
        engine = self._engines.get(readonly)
        if engine is None:
            engine = make_engine(self.url, readonly=readonly)
            try:
                with engine.connect() as conn:
                    check_schema(conn, self._where)
            except BaseException:
                engine.dispose()
                raise
            self._engines[readonly] = engine
        return engine

    def _tx(self, fn: Callable[[Session], T], *, readonly: bool = False) -> T:
        """Run ``fn`` in one transaction (BEGIN IMMEDIATE for writes on SQLite), retrying lock errors."""
        engine = self._engine(readonly)
        for attempt in itertools.count():
            try:
                with Session(engine, expire_on_commit=False) as session, session.begin():
                    return fn(session)
            except OperationalError as exc:
                if attempt >= _LOCK_RETRIES or not _retryable(exc):
                    raise
                time.sleep(random.uniform(0.05, 0.2) * 2**attempt)
        raise AssertionError("unreachable")  # pragma: no cover

    def _running(self, s: Session, attempt_id: int) -> Attempt:
        # FOR UPDATE (PostgreSQL) so a concurrent reaper cannot flip the state under this write.
        att = s.scalars(select(Attempt).where(Attempt.id == attempt_id).with_for_update()).one_or_none()
        if att is None:
            raise StoreError(f"no attempt {attempt_id} in {self._where}")
        if att.state != "running":
            raise AttemptStateError(f"attempt {attempt_id} is {att.state}, not running: no more writes")
        return att

    # --- studies and jobs -------------------------------------------------------------------

    def ensure_study(self, name: str, spec_json: str | None = None) -> int:
        """Create the study if missing; store ``spec_json`` if given (the latest spec wins).

        Returns:
            The study's id.
        """
        return self._tx(lambda s: self._ensure_study(s, name, spec_json))

    def _ensure_study(self, s: Session, name: str, spec_json: str | None) -> int:
        if not isinstance(name, str) or not name:
            raise ValueError(f"study name must be a non-empty string, got {name!r}")
        now = q.utcnow()
        study = s.scalars(select(Study).where(Study.name == name)).one_or_none()
        if study is None:
            ins = upsert_insert(s.connection(), Study.__table__)
            s.execute(
                ins.values(
                    name=name, spec_json=spec_json, created_at=now, updated_at=now
                ).on_conflict_do_nothing(index_elements=["name"])
            )
            study = s.scalars(select(Study).where(Study.name == name)).one()
        elif spec_json is not None and study.spec_json != spec_json:
            study.spec_json, study.updated_at = spec_json, now
        return study.id

    def add_job(self, cfg: RunConfig, study: str | None = None, arm: str | None = None) -> str:
        """Record a job (idempotent: the same config is one job) and link it to ``study``/``arm``.

        Returns:
            The job's config hash.
        """
        return self.add_jobs([cfg], study, [arm])[0]

    def add_jobs(
        self, cfgs: Sequence[RunConfig], study: str | None = None, arms: Sequence[str | None] | None = None
    ) -> list[str]:
        """:meth:`add_job` for many configs in one transaction; the study's job order is ``cfgs``' order.

        A job already in the study under the same arm keeps its place; the study is created if missing.

        Returns:
            The config hashes, in order.
        """
        arms = list(arms) if arms is not None else [None] * len(cfgs)
        if len(arms) != len(cfgs):
            raise ValueError(f"{len(cfgs)} configs but {len(arms)} arms")
        now = q.utcnow()
        hashes = [cfg.config_hash() for cfg in cfgs]
        rows = {
            h: dict(
                hash=h,
                pack_key=cfg.without_seed().config_hash(),
                env_id=cfg.env.id,
                seed=cfg.seed,
                budget=cfg.budget,
                profile=cfg.fidelity.profile,
                epochs=cfg.loop.epochs,
                config_json=cfg.canonical_json(),
                created_at=now,
            )
            for h, cfg in zip(hashes, cfgs, strict=True)
        }

        def fn(s: Session) -> list[str]:
            if rows:
                ins = upsert_insert(s.connection(), Job.__table__).on_conflict_do_nothing(
                    index_elements=["hash"]
                )
                s.execute(ins, list(rows.values()))
            if study is not None:
                self._link(s, self._ensure_study(s, study, None), hashes, arms)
            return hashes

        return self._tx(fn)

    def _link(self, s: Session, sid: int, hashes: list[str], arms: list[str | None]) -> None:
        # PostgreSQL: one adder per study at a time, so positions stay unique (SQLite: already so).
        s.execute(select(Study.id).where(Study.id == sid).with_for_update())
        rows = s.execute(select(StudyJob.job_hash, StudyJob.arm).where(StudyJob.study_id == sid))
        have = {(h, arm) for h, arm in rows}
        pos = s.scalar(select(func.max(StudyJob.position)).where(StudyJob.study_id == sid))
        pos = -1 if pos is None else pos
        links = []
        for h, arm in zip(hashes, arms, strict=True):
            if (h, arm or "") in have:
                continue
            have.add((h, arm or ""))
            pos += 1
            links.append(dict(study_id=sid, job_hash=h, arm=arm or "", position=pos))
        if links:  # DO NOTHING: on PostgreSQL a concurrent adder may link the same job first
            ins = upsert_insert(s.connection(), StudyJob.__table__)
            s.execute(ins.on_conflict_do_nothing(index_elements=["study_id", "job_hash", "arm"]), links)

    # --- claiming ---------------------------------------------------------------------------

    def claim_next(
        self,
        study: str,
        worker: str,
        pid: int,
        host: str,
        pack_max: int = 1,
        job_filter: list[str] | None = None,
        max_retries: int = 2,
        provenance: Provenance | None = None,
    ) -> list[ClaimedJob]:
        """Atomically claim the study's next runnable job, and up to ``pack_max - 1`` pack mates.

        Runnable: no attempt yet, or the latest attempt is lost or interrupted, or failed while the job
        has failed at most ``max_retries`` times (so 1 + max_retries tries in all). Jobs are taken in
        the study's order; pack mates are further runnable jobs with the lead's pack key (the same
        config but for the seed). Each claimed job gets a new ``running`` attempt (see the module
        docstring for resume). On PostgreSQL job rows are locked ``FOR UPDATE SKIP LOCKED``, so two
        coordinators never claim one job; on SQLite the write transaction itself is exclusive.

        Args:
            study: Study name.
            worker: A label for the claiming worker (e.g. "w0").
            pid: The worker's process id.
            host: The worker's host name.
            pack_max: Most jobs to claim at once (>= 1).
            job_filter: Only jobs whose hash starts with one of these strings.
            max_retries: Retries of a failed job.
            provenance: Recorded on the attempts; default :func:`collect_provenance` of this process.

        Returns:
            The claimed jobs (empty when nothing is runnable).
        """
        if pack_max < 1:
            raise ValueError(f"pack_max must be >= 1, got {pack_max}")
        req = ClaimRequest(
            worker, pid, host, pack_max, job_filter, max_retries, provenance or _process_provenance()
        )
        return self._tx(lambda s: claim(s, q.study_id(s, study, self._where), req))

    def set_resumed_from(self, attempt_id: int, epoch: int | None) -> None:
        """Say the attempt really resumed after ``epoch`` (a checkpoint), or from scratch (None).

        Drops the copied-forward metrics and episodes after ``epoch``; call it before logging any
        epoch. ``epoch`` may not exceed the attempt's current ``resumed_from_epoch``.
        """

        def fn(s: Session) -> None:
            att = self._running(s, attempt_id)
            if epoch is not None and (att.resumed_from_epoch is None or epoch > att.resumed_from_epoch):
                raise ValueError(
                    f"attempt {attempt_id} has epochs up to {att.resumed_from_epoch}, not {epoch}"
                )
            keep = -1 if epoch is None else epoch
            for model in (Metric, Episode):
                s.execute(delete(model).where(model.attempt_id == attempt_id, model.epoch > keep))
            att.resumed_from_epoch = epoch

        self._tx(fn)

    # --- liveness ---------------------------------------------------------------------------

    def heartbeat(self, attempt_ids: Sequence[int]) -> list[int]:
        """Mark these attempts alive now.

        Returns:
            The ids that are no longer running (reaped as lost, or finished): their workers should stop.
        """
        ids = list(attempt_ids)

        def fn(s: Session) -> list[int]:
            alive = Attempt.id.in_(ids) & (Attempt.state == "running")
            s.execute(update(Attempt).where(alive).values(heartbeat_at=q.utcnow()))
            running = set(s.scalars(select(Attempt.id).where(alive)))
            return [i for i in ids if i not in running]

        return self._tx(fn) if ids else []

    def reap_lost(self, stale_after_s: float, *, host: str | None = None) -> int:
        """Settle running attempts whose worker is gone: heartbeat older than ``stale_after_s``
        seconds, or (with ``host``) a pid on this host that no longer exists.

        One that stored an epoch beyond where it started becomes ``lost`` (it resumes from its
        checkpoint); one that did not becomes ``failed``, so that a job that kills its worker
        before finishing an epoch is retried a bounded number of times, as when the pool sees
        the worker die (``roboaux_lab.runner.pool``).

        Args:
            stale_after_s: Heartbeat age after which a worker counts as dead (e.g. 3 x its interval).
            host: Also settle, at once, running attempts on this host whose pid no longer exists.

        Returns:
            How many attempts were settled (lost or failed).
        """

        def fn(s: Session) -> int:
            now = q.utcnow()
            running = select(
                Attempt.id, Attempt.pid, Attempt.host, Attempt.heartbeat_at, Attempt.resumed_from_epoch
            ).where(Attempt.state == "running")
            stale = now - dt.timedelta(seconds=stale_after_s)
            reasons: dict[int, tuple[str, str]] = {}
            for att_id, pid, att_host, beat, start in s.execute(running):
                if beat is None or beat < stale:
                    why = f"no heartbeat for {stale_after_s:g} s"
                elif host is not None and att_host == host and pid is not None and not _pid_alive(pid):
                    why = f"process {pid} on {host} is gone"
                else:
                    continue
                reasons[att_id] = _gone_outcome(s, att_id, start, why)
            return sum(_settle_running(s, att_id, *outcome, now) for att_id, outcome in reasons.items())

        return self._tx(fn)

    def settle_gone(self, attempt_id: int, why: str) -> bool:
        """Settle one running attempt whose worker is known to be dead, as :meth:`reap_lost`
        does (lost after a new epoch, else failed); False if it was no longer running."""

        def fn(s: Session) -> bool:
            start = s.scalar(select(Attempt.resumed_from_epoch).where(Attempt.id == attempt_id))
            return bool(_settle_running(s, attempt_id, *_gone_outcome(s, attempt_id, start, why), q.utcnow()))

        return self._tx(fn)

    # --- results ----------------------------------------------------------------------------

    def log_epoch(self, attempt_id: int, epoch: int, metrics: Mapping[str, float]) -> None:
        """Store all metrics of one epoch in one transaction; a replayed epoch overwrites.

        Values may be NaN or +-inf (stored exactly). Also counts as a heartbeat.

        Raises:
            AttemptStateError: The attempt is not running.
        """
        epoch = _check_epoch(epoch)
        encoded = {_check_key(k): encode_float(v) for k, v in metrics.items()}

        def fn(s: Session) -> dict[str, int]:
            self._running(s, attempt_id).heartbeat_at = q.utcnow()
            ids = self._metric_key_ids(s, list(encoded))
            if encoded:
                ins = upsert_insert(s.connection(), Metric.__table__)
                stmt = ins.on_conflict_do_update(
                    index_elements=["attempt_id", "epoch", "key_id"],
                    set_={"value": ins.excluded.value, "value_type": ins.excluded.value_type},
                )
                s.execute(
                    stmt,
                    [
                        dict(attempt_id=attempt_id, epoch=epoch, key_id=ids[k], value=v, value_type=t)
                        for k, (v, t) in encoded.items()
                    ],
                )
            return ids

        self._key_ids.update(self._tx(fn))  # cache only ids whose insert committed

    def _metric_key_ids(self, s: Session, names: list[str]) -> dict[str, int]:
        ids = {n: self._key_ids[n] for n in names if n in self._key_ids}
        missing = [n for n in names if n not in ids]
        if missing:
            ins = upsert_insert(s.connection(), MetricKey.__table__).on_conflict_do_nothing(
                index_elements=["name"]
            )
            s.execute(ins, [{"name": n} for n in missing])
            ids.update(
                s.execute(select(MetricKey.name, MetricKey.id).where(MetricKey.name.in_(missing))).all()
            )
        return ids

    def log_episodes(
        self, attempt_id: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        """Store the raw episodes of ``kind`` (e.g. "eval") finished during ``epoch``; replaces a replay's."""
        epoch = _check_epoch(epoch)
        if len(returns) != len(lengths):
            raise ValueError(f"{len(returns)} returns but {len(lengths)} lengths")
        rows = []
        for i, (ret, length) in enumerate(zip(returns, lengths, strict=True)):
            value, vtype = encode_float(ret)
            rows.append(
                dict(
                    attempt_id=attempt_id,
                    epoch=epoch,
                    kind=kind,
                    episode=i,
                    episode_return=value,
                    return_type=vtype,
                    length=int(length),
                )
            )

        def fn(s: Session) -> None:
            self._running(s, attempt_id)
            s.execute(
                delete(Episode).where(
                    Episode.attempt_id == attempt_id, Episode.epoch == epoch, Episode.kind == kind
                )
            )
            if rows:
                s.execute(insert(Episode), rows)

        self._tx(fn)

    def add_artifact(
        self, attempt_id: int, kind: str, path: str | os.PathLike[str], epoch: int | None = None
    ) -> ArtifactRecord:
        """Record a file (e.g. kind "checkpoint") with its size and SHA-256 (hashed before the transaction).

        Raises:
            FileNotFoundError: ``path`` does not exist.
        """
        file = Path(path).absolute()
        size, digest = file.stat().st_size, _sha256(file)

        def fn(s: Session) -> ArtifactRecord:
            self._running(s, attempt_id)
            art = Artifact(
                attempt_id=attempt_id,
                kind=kind,
                path=str(file),
                epoch=epoch,
                size_bytes=size,
                sha256=digest,
                created_at=q.utcnow(),
            )
            s.add(art)
            s.flush()
            return ArtifactRecord(art.id, attempt_id, kind, art.path, epoch, size, digest, art.created_at)

        return self._tx(fn)

    def finish_attempt(
        self, attempt_id: int, state: str, error: str | None = None, traceback: str | None = None
    ) -> None:
        """End a running attempt in ``state`` (succeeded, failed, diverged, lost, interrupted, cancelled).

        Raises:
            ValueError: ``state`` is not a finished state.
            AttemptStateError: The attempt already ended (finished attempts are immutable).
        """
        if state not in FINISHED_STATES:
            raise ValueError(f"not a finished state: {state!r}; valid: {', '.join(sorted(FINISHED_STATES))}")

        def fn(s: Session) -> None:
            att = self._running(s, attempt_id)
            now = q.utcnow()
            att.state, att.ended_at, att.heartbeat_at = state, now, now
            att.error, att.traceback = error, traceback

        self._tx(fn)


def _pid_alive(pid: int) -> bool:
    """A live process with this pid; a zombie (killed, not yet reaped by its parent) is dead."""
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False
    except psutil.AccessDenied:
        return True  # exists, owned by someone else


def _gone_outcome(s: Session, attempt_id: int, start: int | None, why: str) -> tuple[str, str]:
    """(state, error) of an attempt whose worker died: lost (resumable, free) when it stored an
    epoch beyond where it started, failed (a counted retry) when it did not."""
    last = q.last_epoch(s, attempt_id)
    if last is not None and last > (start or 0):
        return "lost", f"lost: {why} after epoch {last}; resumes from its checkpoint"
    return "failed", f"lost before finishing an epoch: {why}"


def _settle_running(s: Session, attempt_id: int, state: str, error: str, now: dt.datetime) -> int:
    """End the attempt if it is still running (it may have finished meanwhile): 1, else 0."""
    still = (Attempt.id == attempt_id) & (Attempt.state == "running")
    done = s.execute(update(Attempt).where(still).values(state=state, ended_at=now, error=error))
    return int(done.rowcount)  # type: ignore[attr-defined]
