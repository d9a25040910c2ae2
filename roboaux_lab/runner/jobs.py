"""Where each job of a study stands in the store: what ``study plan`` and ``study status`` show and
what the runner would claim.

A job's state is global: it is the state of its latest attempt, whichever study ran it (jobs are
content-addressed), so a baseline finished by one study reads as done in every study that has it.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from roboaux_lab.db import AttemptRecord, RunStore, StoreNotFoundError
from roboaux_lab.db.queries import Latest, runnable
from roboaux_lab.studies.expand import JobSpec
from roboaux_lab.studies.packs import key_packs

PLAN_COLUMNS = (
    "new",
    "done",
    "diverged",
    "running",
    "resume",
    "retry",
    "failed",
    "cancelled",
    "pruned",
    "stopped",
)


@dataclass(frozen=True, slots=True)
class JobView:
    job: JobSpec
    state: str
    """The latest attempt's state, or "pending" if the job was never tried."""
    attempts: tuple[AttemptRecord, ...]
    stop_requested: bool = False
    """Its stop was requested in the store (a sweep pruned it): never claimed until cleared."""

    @property
    def latest(self) -> AttemptRecord | None:
        return self.attempts[-1] if self.attempts else None

    @property
    def failures(self) -> int:
        return sum(a.state == "failed" for a in self.attempts)

    def runnable(self, max_retries: int) -> bool:
        """Whether a claim would take it (the store's own rule)."""
        latest = self.latest
        if latest is None:
            return not self.stop_requested
        now = Latest(latest.id, latest.attempt_no, latest.state, self.failures)
        return runnable(now, max_retries, self.stop_requested)

    def plan_state(self, max_retries: int) -> str:
        """new, done, diverged, running, resume (lost/interrupted), retry, failed, cancelled,
        pruned (stopped at a stop request, kept) or stopped (a stop request before it ended)."""
        if self.stop_requested and self.state not in ("running", "pruned", "succeeded", "diverged"):
            return "stopped"
        if self.state == "pruned" and not self.stop_requested:
            return "resume"
        if self.state == "failed":
            return "retry" if self.runnable(max_retries) else "failed"
        return {"pending": "new", "succeeded": "done", "lost": "resume", "interrupted": "resume"}.get(
            self.state, self.state
        )


def job_views(store: RunStore | None, jobs: Sequence[JobSpec]) -> list[JobView]:
    """Each job with its attempts (oldest first); a missing database means nothing has run."""
    if store is None:
        return [JobView(j, "pending", ()) for j in jobs]
    try:
        stop = store.stop_requests([j.hash for j in jobs])
        out = []
        for j in jobs:
            atts = tuple(store.attempts(j.hash))
            out.append(JobView(j, atts[-1].state if atts else "pending", atts, j.hash in stop))
        return out
    except StoreNotFoundError:
        return [JobView(j, "pending", ()) for j in jobs]


def stored_epochs(store: RunStore | None, views: Sequence[JobView]) -> dict[str, int]:
    """Epochs each job's latest attempt holds, by job hash (its whole curve so far: a resumed
    attempt copies its predecessor's forward); jobs without a stored epoch are absent. The plans
    cost a resumed study by what is left (:func:`roboaux_lab.studies.cost.remaining_steps`)."""
    out: dict[str, int] = {}
    for v in views:
        att = v.latest
        epoch = store.last_epoch(att.id) if store is not None and att is not None else None
        if epoch:
            out[v.job.hash] = epoch
    return out


def counts(views: Sequence[JobView]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in views:
        out[v.state] = out.get(v.state, 0) + 1
    return out


def runnable_packs(views: Sequence[JobView], sizes: Mapping[str, int], max_retries: int) -> int:
    """How many claims (of up to ``sizes[key]`` jobs of one pack key) start every runnable job."""
    return len(key_packs([v.job for v in views if v.runnable(max_retries)], sizes))


def last_error(views: Sequence[JobView]) -> tuple[JobView, AttemptRecord] | None:
    """The most recently ended attempt with an error, among these jobs."""
    best: tuple[JobView, AttemptRecord] | None = None
    for v in views:
        for a in v.attempts:
            if (
                a.error
                and a.ended_at
                and (best is None or best[1].ended_at is None or a.ended_at > best[1].ended_at)
            ):
                best = (v, a)
    return best


@dataclass(frozen=True, slots=True)
class RunningView:
    view: JobView
    epoch: int | None
    """The last stored epoch (copied-forward epochs included)."""
    heartbeat_age_s: float | None
    seconds_per_epoch: float | None
    """This attempt's pace so far, from its start and the epochs it trained."""


def running(store: RunStore, views: Sequence[JobView], now: dt.datetime | None = None) -> list[RunningView]:
    """The running jobs among ``views``; heartbeat ages on the database's clock (the one leases use)."""
    if now is None and any(v.state == "running" for v in views):
        now = store.now()
    now = now or dt.datetime.now(dt.UTC)
    out = []
    for v in views:
        att = v.latest
        if att is None or att.state != "running":
            continue
        epoch = store.last_epoch(att.id)
        age = (now - att.heartbeat_at).total_seconds() if att.heartbeat_at else None
        trained = (epoch or 0) - (att.resumed_from_epoch or 0)
        pace = (now - att.started_at).total_seconds() / trained if att.started_at and trained > 0 else None
        out.append(RunningView(v, epoch, age, pace))
    return out


def eta_seconds(views: Sequence[JobView], run: Sequence[RunningView], max_retries: int) -> float | None:
    """Remaining epochs at the running jobs' pace, spread over as many jobs as run now; None if idle."""
    paces = [r.seconds_per_epoch for r in run if r.seconds_per_epoch]
    if not paces:
        return None
    at = {r.view.job.hash: r.epoch or 0 for r in run}
    remaining = 0
    for v in views:
        if v.job.hash in at:
            remaining += max(v.job.config.loop.epochs - at[v.job.hash], 0)
        elif v.runnable(max_retries):
            remaining += v.job.config.loop.epochs
    return remaining * (sum(paces) / len(paces)) / len(run)
