"""The store's liveness methods (a mixin of :class:`roboaux_lab.db.store.RunStore`): heartbeats,
and settling the attempts whose workers are gone.

A gone worker's attempt becomes ``lost`` (resumable, at no cost to the retries) when it stored an
epoch beyond the one it resumed from, else ``failed`` (a counted retry): a job that kills its
worker or its machine before finishing an epoch cannot be reclaimed without end.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Mapping, Sequence
from typing import TypeVar

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from roboaux_lab.db import queries as q
from roboaux_lab.db.models import Attempt

T = TypeVar("T")


class StoreLiveness:
    def _tx(self, fn: Callable[[Session], T], *, readonly: bool = False) -> T:
        raise NotImplementedError  # provided by RunStore

    def heartbeat(self, attempt_ids: Sequence[int], tokens: Mapping[int, str] | None = None) -> list[int]:
        """Mark these attempts alive now (on the database's clock).

        Args:
            attempt_ids: The attempts to stamp.
            tokens: Their lease tokens (fenced: an attempt whose token differs is not stamped).

        Returns:
            The ids that are no longer running (reaped as lost, or finished) or whose lease is held
            by another token: their workers should stop.
        """
        ids = list(attempt_ids)

        def fn(s: Session) -> list[int]:
            alive = Attempt.id.in_(ids) & (Attempt.state == "running")
            held = set(s.scalars(select(Attempt.id).where(alive)))
            if tokens is not None:
                rows = s.execute(select(Attempt.id, Attempt.lease_token).where(Attempt.id.in_(held)))
                held = {i for i, token in rows if i not in tokens or tokens[i] == token}
            if held:
                s.execute(update(Attempt).where(Attempt.id.in_(held)).values(heartbeat_at=q.db_now(s)))
            return [i for i in ids if i not in held]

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
            now = q.db_now(s)  # heartbeats were stamped on this clock too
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
            outcome = _gone_outcome(s, attempt_id, start, why)
            return bool(_settle_running(s, attempt_id, *outcome, q.db_now(s)))

        return self._tx(fn)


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
