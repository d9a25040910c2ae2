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

import functools
import itertools
import os
import random
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from sqlalchemy import Engine, delete, select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from roboaux_lab.db import queries as q
from roboaux_lab.db.adding import StoreJobs
from roboaux_lab.db.claims import ClaimRequest, claim
from roboaux_lab.db.control import StoreControl
from roboaux_lab.db.engine import (
    check_schema,
    display_name,
    first_line,
    make_engine,
    resolve_url,
)
from roboaux_lab.db.errors import AttemptStateError, LeaseLostError, StoreError, UnreachableError
from roboaux_lab.db.liveness import StoreLiveness
from roboaux_lab.db.models import Attempt, Episode, Metric
from roboaux_lab.db.provenance import Provenance, collect_provenance
from roboaux_lab.db.reads import StoreReads
from roboaux_lab.db.records import ClaimedJob
from roboaux_lab.db.writes import StoreWrites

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


class RunStore(StoreJobs, StoreWrites, StoreLiveness, StoreReads, StoreControl):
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
            except OperationalError as exc:  # a server that is down, a wrong host or password
                engine.dispose()
                raise UnreachableError(f"cannot reach {self._where}: {first_line(exc)}") from None
            except BaseException:
                engine.dispose()
                raise
            self._engines[readonly] = engine
        return engine

    def check(self) -> None:
        """Open the database now: raise the one-line error a worker must stop on before it claims.

        Raises:
            StoreNotFoundError, UnreachableError, SchemaError, NotADatabaseError.
        """
        self._engine(readonly=False)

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

    def _running(self, s: Session, attempt_id: int, token: str | None = None) -> Attempt:
        # FOR UPDATE (PostgreSQL) so a concurrent reaper cannot flip the state under this write.
        att = s.scalars(select(Attempt).where(Attempt.id == attempt_id).with_for_update()).one_or_none()
        if att is None:
            raise StoreError(f"no attempt {attempt_id} in {self._where}")
        if token is not None and (att.state != "running" or att.lease_token != token):
            why = f"it is {att.state}" + (f" ({att.error})" if att.error else "")
            if att.state == "running":
                why = "another claim holds it"
            raise LeaseLostError(
                f"lease lost on attempt {attempt_id} of job {att.job_hash[:16]}: {why}; "
                "another worker may own the job now, so this one writes nothing more"
            )
        if att.state != "running":
            raise AttemptStateError(f"attempt {attempt_id} is {att.state}, not running: no more writes")
        return att

    # --- claiming ---------------------------------------------------------------------------

    def claim_next(
        self,
        study: str,
        worker: str,
        pid: int,
        host: str,
        pack_max: int | Mapping[str, int] = 1,
        job_filter: list[str] | None = None,
        max_retries: int = 2,
        provenance: Provenance | None = None,
        order: Sequence[str] | None = None,
    ) -> list[ClaimedJob]:
        """Atomically claim the study's next runnable job, and up to ``pack_max - 1`` pack mates.

        Runnable: no attempt yet, or the latest attempt is lost or interrupted, or failed while the job
        has failed at most ``max_retries`` times (so 1 + max_retries tries in all). Jobs are taken in
        the study's order, or in ``order``; pack mates are further runnable jobs, in that order, with
        the lead's pack key (:func:`roboaux_lab.config.pack_key`). Each claim is one transaction, but
        every job in it gets its own new ``running`` attempt (see the module
        docstring for resume). On PostgreSQL job rows are locked ``FOR UPDATE SKIP LOCKED``, so two
        coordinators never claim one job; on SQLite the write transaction itself is exclusive.

        Args:
            study: Study name.
            worker: A label for the claiming worker (e.g. "w0").
            pid: The worker's process id.
            host: The worker's host name.
            pack_max: Most jobs to claim at once (>= 1), or that bound by pack key (a key missing
                from the mapping claims 1 job).
            job_filter: Only jobs whose hash starts with one of these strings.
            max_retries: Retries of a failed job.
            provenance: Recorded on the attempts; default :func:`collect_provenance` of this process.
            order: The job hashes in the order to walk them (jobs of the study only; others are
                never claimed); default the study's stored order.

        Returns:
            The claimed jobs (empty when nothing is runnable).
        """
        bounds = [pack_max] if isinstance(pack_max, int) else list(pack_max.values())
        if not all(isinstance(n, int) and n >= 1 for n in bounds):
            raise ValueError(f"pack_max must be >= 1, got {pack_max}")
        req = ClaimRequest(
            worker,
            pid,
            host,
            pack_max if isinstance(pack_max, int) else dict(pack_max),
            job_filter,
            max_retries,
            provenance or _process_provenance(),
            list(order) if order is not None else None,
        )
        return self._tx(lambda s: claim(s, q.study_id(s, study, self._where), req))

    def set_resumed_from(self, attempt_id: int, epoch: int | None, *, token: str | None = None) -> None:
        """Say the attempt really resumed after ``epoch`` (a checkpoint), or from scratch (None).

        Drops the copied-forward metrics and episodes after ``epoch``; call it before logging any
        epoch. ``epoch`` may not exceed the attempt's current ``resumed_from_epoch``.
        """

        def fn(s: Session) -> None:
            att = self._running(s, attempt_id, token)
            if epoch is not None and (att.resumed_from_epoch is None or epoch > att.resumed_from_epoch):
                raise ValueError(
                    f"attempt {attempt_id} has epochs up to {att.resumed_from_epoch}, not {epoch}"
                )
            keep = -1 if epoch is None else epoch
            for model in (Metric, Episode):
                s.execute(delete(model).where(model.attempt_id == attempt_id, model.epoch > keep))
            att.resumed_from_epoch = epoch

        self._tx(fn)
