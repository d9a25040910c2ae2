"""The store's result writes (a mixin of :class:`roboaux_lab.db.store.RunStore`): per-epoch
metrics, raw episodes, artifacts, and the end of an attempt.

Every write checks, under a row lock, that its attempt is still running: a worker whose attempt
was reaped learns it here (:class:`AttemptStateError`) instead of racing its replacement. Given
``token`` (the claim's lease token, as the runner always gives it) the write is fenced by
(attempt id, token) and a lost lease raises :class:`LeaseLostError`; without it (tools settling
an attempt, tests) only the state is checked.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TypeVar

from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from roboaux_lab.db import queries as q
from roboaux_lab.db.engine import upsert_insert
from roboaux_lab.db.models import FINISHED_STATES, Artifact, Attempt, Episode, Metric, MetricKey, encode_float
from roboaux_lab.db.records import ArtifactRecord

T = TypeVar("T")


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


class StoreWrites:
    _key_ids: dict[str, int]

    def _tx(self, fn: Callable[[Session], T], *, readonly: bool = False) -> T:
        raise NotImplementedError  # provided by RunStore

    def _running(self, s: Session, attempt_id: int, token: str | None = None) -> Attempt:
        raise NotImplementedError  # provided by RunStore

    def log_epoch(
        self, attempt_id: int, epoch: int, metrics: Mapping[str, float], *, token: str | None = None
    ) -> None:
        """Store all metrics of one epoch in one transaction; a replayed epoch overwrites.

        Values may be NaN or +-inf (stored exactly). Also counts as a heartbeat.

        Raises:
            AttemptStateError: The attempt is not running (LeaseLostError: fenced by ``token``).
        """
        epoch = _check_epoch(epoch)
        encoded = {_check_key(k): encode_float(v) for k, v in metrics.items()}

        def fn(s: Session) -> dict[str, int]:
            self._running(s, attempt_id, token).heartbeat_at = q.db_now(s)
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
        self,
        attempt_id: int,
        epoch: int,
        kind: str,
        returns: Sequence[float],
        lengths: Sequence[int],
        *,
        token: str | None = None,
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
            self._running(s, attempt_id, token)
            s.execute(
                delete(Episode).where(
                    Episode.attempt_id == attempt_id, Episode.epoch == epoch, Episode.kind == kind
                )
            )
            if rows:
                s.execute(insert(Episode), rows)

        self._tx(fn)

    def add_artifact(
        self,
        attempt_id: int,
        kind: str,
        path: str | os.PathLike[str],
        epoch: int | None = None,
        *,
        token: str | None = None,
    ) -> ArtifactRecord:
        """Record a file (e.g. kind "checkpoint") with its size and SHA-256 (hashed before the transaction).

        The path is stored absolute: on shared storage a resuming worker finds the job's folder
        there, whatever its own runs folder is.

        Raises:
            FileNotFoundError: ``path`` does not exist.
        """
        file = Path(path).absolute()
        size, digest = file.stat().st_size, _sha256(file)

        def fn(s: Session) -> ArtifactRecord:
            self._running(s, attempt_id, token)
            art = Artifact(
                attempt_id=attempt_id,
                kind=kind,
                path=str(file),
                epoch=epoch,
                size_bytes=size,
                sha256=digest,
                created_at=q.db_now(s),
            )
            s.add(art)
            s.flush()
            return ArtifactRecord(art.id, attempt_id, kind, art.path, epoch, size, digest, art.created_at)

        return self._tx(fn)

    def finish_attempt(
        self,
        attempt_id: int,
        state: str,
        error: str | None = None,
        traceback: str | None = None,
        *,
        token: str | None = None,
    ) -> None:
        """End a running attempt in ``state`` (succeeded, failed, diverged, lost, interrupted,
        cancelled, pruned).

        Raises:
            ValueError: ``state`` is not a finished state.
            AttemptStateError: The attempt already ended (finished attempts are immutable).
        """
        if state not in FINISHED_STATES:
            raise ValueError(f"not a finished state: {state!r}; valid: {', '.join(sorted(FINISHED_STATES))}")

        def fn(s: Session) -> None:
            att = self._running(s, attempt_id, token)
            now = q.db_now(s)
            att.state, att.ended_at, att.heartbeat_at = state, now, now
            att.error, att.traceback = error, traceback

        self._tx(fn)
