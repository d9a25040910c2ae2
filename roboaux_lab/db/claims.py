"""Claiming jobs and creating their attempts, inside the caller's write transaction.

Resume is "copy forward": a new attempt of a job whose previous attempt stored epochs starts with a
copy of that attempt's metrics and episodes up to its last epoch, so each attempt holds the job's
whole curve so far and readers only ever look at one attempt per job.
"""

from __future__ import annotations

import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from sqlalchemy import Integer, func, insert, literal, select
from sqlalchemy.orm import Session

from roboaux_lab.db import queries as q
from roboaux_lab.db.models import Artifact, Attempt, Base, Job
from roboaux_lab.db.provenance import Provenance
from roboaux_lab.db.records import ClaimedJob


@dataclass(frozen=True, slots=True)
class ClaimRequest:
    worker: str
    pid: int
    host: str
    pack_max: int | Mapping[str, int]
    """Most jobs per claim: one bound, or a bound per pack key (a key it lacks: 1)."""
    job_filter: list[str] | None
    max_retries: int
    provenance: Provenance
    order: Sequence[str] | None = None
    """Job hashes in the order to claim them (the study's jobs among them); None: the study's order."""

    def most(self, pack_key: str) -> int:
        return self.pack_max if isinstance(self.pack_max, int) else self.pack_max.get(pack_key, 1)


def claim(s: Session, sid: int, req: ClaimRequest) -> list[ClaimedJob]:
    """Claim the first runnable job in the claim order and up to ``most(its key) - 1`` runnable
    jobs after it with its pack key."""
    latest = q.latest_attempts(s, q.study_hashes(sid))
    stop = q.stopped(s, q.study_hashes(sid))
    order = q.study_order(s, sid) if req.order is None else q.ordered_keys(s, sid, req.order)
    claimed: list[ClaimedJob] = []
    lead_pack: str | None = None
    busy: set[str] = set()  # pack keys another claimer holds right now (PostgreSQL)
    for h, pack_key in order:
        if lead_pack is not None and len(claimed) >= req.most(lead_pack):
            break
        if lead_pack not in (None, pack_key) or not q.runnable(latest.get(h), req.max_retries, h in stop):
            continue
        if req.job_filter is not None and not any(h.startswith(f) for f in req.job_filter):
            continue
        if lead_pack is None and (pack_key in busy or not pack_key_lock(s, pack_key)):
            busy.add(pack_key)
            continue
        # PostgreSQL: skip a job another coordinator is claiming right now (SQLite renders no
        # FOR UPDATE: its write transaction is already exclusive). Re-read under the lock.
        if s.scalar(select(Job.hash).where(Job.hash == h).with_for_update(skip_locked=True)) is None:
            continue
        now_latest = q.latest_attempts(s, [h]).get(h)
        if not q.runnable(now_latest, req.max_retries, bool(q.stopped(s, [h]))):
            continue
        claimed.append(new_attempt(s, h, now_latest, req))
        lead_pack = pack_key
    return claimed


def pack_key_lock(s: Session, pack_key: str) -> bool:
    """Whether this claim may take jobs of ``pack_key``: on PostgreSQL a transaction-scoped advisory
    lock per key, so two workers claiming at the same moment never split one key's jobs between
    them (SKIP LOCKED alone gave one worker 17 of an env's 18 and the other the 18th); the second
    takes another key, or this one's remaining jobs after the first commits. SQLite's write
    transaction is already exclusive."""
    if s.get_bind().dialect.name != "postgresql":
        return True
    return bool(s.scalar(select(func.pg_try_advisory_xact_lock(func.hashtextextended(pack_key, 0)))))


def new_attempt(s: Session, h: str, prev: q.Latest | None, req: ClaimRequest) -> ClaimedJob:
    prev_id = prev.attempt_id if prev else None
    resumed = q.last_epoch(s, prev_id) if prev_id is not None else None
    now, prov = q.db_now(s), req.provenance
    att = Attempt(
        job_hash=h,
        attempt_no=prev.attempt_no + 1 if prev else 1,
        state="running",
        previous_attempt_id=prev_id,
        resumed_from_epoch=resumed,
        worker=req.worker,
        host=req.host,
        pid=req.pid,
        created_at=now,
        started_at=now,
        heartbeat_at=now,
        git_commit=prov.git_commit,
        git_dirty=prov.git_dirty,
        python_version=prov.python_version,
        torch_version=prov.torch_version,
        gymnasium_version=prov.gymnasium_version,
        mujoco_version=prov.mujoco_version,
        roboaux_version=prov.roboaux_version,
        command=prov.command,
        lease_token=secrets.token_hex(16),  # 128 random bits: no two claims share one
    )
    s.add(att)
    s.flush()
    if prev_id is not None and resumed is not None:
        copy_forward(s, prev_id, att.id, resumed)
    ckpt = lineage_checkpoint(s, prev_id, resumed)
    config_json = s.scalar(select(Job.config_json).where(Job.hash == h))
    assert config_json is not None
    return ClaimedJob(
        att.id,
        att.attempt_no,
        h,
        config_json,
        prev_id,
        resumed,
        ckpt[0] if ckpt else None,
        ckpt[1] if ckpt else None,
        att.lease_token,
    )


def copy_forward(s: Session, src: int, dst: int, upto: int) -> None:
    """Copy attempt ``src``'s metrics and episodes of epochs <= ``upto`` into attempt ``dst``."""
    tables = {
        "metrics": ("epoch", "key_id", "value", "value_type"),
        "episodes": ("epoch", "kind", "episode", "episode_return", "return_type", "length"),
    }
    for name, cols in tables.items():
        table = Base.metadata.tables[name]
        rows = select(literal(dst, Integer), *(table.c[c] for c in cols)).where(
            table.c.attempt_id == src, table.c.epoch <= upto
        )
        s.execute(insert(table).from_select(["attempt_id", *cols], rows))


def lineage_checkpoint(s: Session, attempt_id: int | None, bound: int | None) -> tuple[str, int] | None:
    """The newest checkpoint with epoch <= ``bound`` along the chain of resumed attempts.

    An attempt's checkpoints stay valid up to the epoch the next attempt resumed from; an attempt
    that started fresh (resumed_from_epoch None) ends the chain.
    """
    best: tuple[str, int] | None = None
    while attempt_id is not None and bound is not None:
        row = s.execute(
            select(Artifact.path, Artifact.epoch)
            .where(
                Artifact.attempt_id == attempt_id,
                Artifact.kind == "checkpoint",
                Artifact.epoch.is_not(None),
                Artifact.epoch <= bound,
            )
            .order_by(Artifact.epoch.desc(), Artifact.id.desc())
            .limit(1)
        ).first()
        if row is not None and row.epoch is not None and (best is None or row.epoch > best[1]):
            best = (row.path, row.epoch)
        prev, resumed = s.execute(
            select(Attempt.previous_attempt_id, Attempt.resumed_from_epoch).where(Attempt.id == attempt_id)
        ).one()
        attempt_id, bound = prev, (min(bound, resumed) if resumed is not None else None)
    return best
