"""Remote workers' progress, read from the store: the local pool's :class:`RunEvents` without its
queue (a worker on another host reports only to the store)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

from roboaux_lab.db import RunStore
from roboaux_lab.runner.jobs import JobView, job_views
from roboaux_lab.runner.options import RunEvents
from roboaux_lab.studies.expand import JobSpec

RETURN_KEY, SPS_KEY = "rollout/return_history", "perf/env_steps_per_s"
METRICS_EVERY_S = 5.0
"""Read an attempt's return and steps/s at most this often (its whole curve is read)."""
ENDED = ("succeeded", "failed", "diverged", "lost", "interrupted", "cancelled", "pruned")


class StoreWatch:
    """Polls one study's jobs in the store and reports what changed to ``events``."""

    def __init__(self, store: RunStore, study: str, jobs: Sequence[JobSpec], events: RunEvents) -> None:
        self.store, self.study, self.jobs, self.events = store, study, list(jobs), events
        self.by_hash = {j.hash: j for j in self.jobs}
        self.views: list[JobView] = []
        self.signature: object = None
        self.epochs: dict[int, int] = {}
        """Running attempts shown, with their last epoch shown."""
        self.metrics: dict[int, tuple[float, float, float]] = {}
        """attempt -> (read at, return, steps/s)."""
        self.before: set[int] = set()
        """Attempts that had ended before the watch began: not reported again."""
        self.reported: set[int] = set()
        self.changes = 0
        """How many times a job moved (an epoch, a claim, an end): the workers make progress."""

    def start(self) -> list[JobView]:
        self.views = job_views(self.store, self.jobs)
        self.before = {a.id for v in self.views for a in v.attempts if a.state in ENDED}
        self.signature = None
        return self.update()

    def update(self) -> list[JobView]:
        """Read the store; report started, advancing and ended attempts, and the study's counts."""
        status = self.store.status(self.study)
        running = {r.attempt_id: r for r in status.running if r.job_hash in self.by_hash}
        signature = (tuple(sorted(status.counts.items())), frozenset(running))
        if signature != self.signature:
            self.views, self.signature = job_views(self.store, self.jobs), signature
            self.changes += 1
            self._report_ended()
        started = {a.id: a.resumed_from_epoch or 0 for v in self.views for a in v.attempts}
        for attempt_id, r in running.items():
            if attempt_id in self.reported:  # it ended between the two reads
                continue
            epoch = r.last_epoch or 0
            if attempt_id not in self.epochs:
                resumed = started.get(attempt_id, 0)
                self.events.job_started(attempt_id, self.by_hash[r.job_hash], resumed)
                self.epochs[attempt_id] = resumed
            if epoch > self.epochs[attempt_id]:
                ret, sps = self._metrics(attempt_id, epoch)
                self.events.job_epoch(attempt_id, epoch, ret, sps)
                self.epochs[attempt_id] = epoch
                self.changes += 1
        self.events.study_progress(self.views)
        return self.views

    def _report_ended(self) -> None:
        for v in self.views:
            for a in v.attempts:
                if a.state in ENDED and a.id not in self.before and a.id not in self.reported:
                    self.reported.add(a.id)
                    self.epochs.pop(a.id, None)
                    self.events.job_ended(a.id, v.job, a.state, a.error)

    def _metrics(self, attempt_id: int, epoch: int) -> tuple[float, float]:
        now = time.monotonic()
        read_at, ret, sps = self.metrics.get(attempt_id, (-math.inf, math.nan, math.nan))
        if now - read_at >= METRICS_EVERY_S:
            row = self.store.epoch_metrics(attempt_id).get(epoch, {})
            ret, sps = row.get(RETURN_KEY, math.nan), row.get(SPS_KEY, math.nan)
            self.metrics[attempt_id] = (now, ret, sps)
        return ret, sps
