"""A fake executor for tests and demos: it trains nothing and writes synthetic curves into a real
run store, through the same RunStore calls a worker makes (claim, log_epoch, finish_attempt).

Each :meth:`FakeExecutor.wait` is one tick: up to ``capacity`` unfinished jobs, in submission
order, "train" one epoch each, storing ``curve(config, epoch)`` as the objective's key (NaN is
stored as it is: the real return is NaN until an episode ends). ``diverges(config, epoch)`` true
ends the job ``diverged`` in that epoch, as a non-finite loss would; a job with a stop request in
the store (:meth:`RunStore.request_stop`) ends ``pruned`` at its next epoch boundary, as a
worker's does, and is not claimed while the request stands. A job whose latest attempt is running when this
executor first meets it belongs to a dead one (one fake per store at a time): it is settled as a
killed worker's attempt is (lost, so it resumes after its stored epochs) and claimed again.
"""

from __future__ import annotations

import hashlib
import math
import os
import socket
from collections.abc import Callable, Sequence

from roboaux_lab.config import RunConfig
from roboaux_lab.db import ClaimedJob, RunStore
from roboaux_lab.studies.expand import expand
from roboaux_lab.studies.spec import StudySpec
from roboaux_lab.tune.executor import JobProgress, store_progress

CurveFn = Callable[[RunConfig, int], float]
DivergesFn = Callable[[RunConfig, int], bool]
STOPPED = "pruned: its stop was requested; stopped at an epoch boundary"


class FakeExecutor:
    def __init__(
        self,
        url: str,
        curve: CurveFn,
        *,
        key: str = "rollout/return_history",
        diverges: DivergesFn | None = None,
        capacity: int | None = None,
        max_retries: int = 2,
    ) -> None:
        self.store = RunStore(url)
        self.curve, self.key, self.capacity, self.max_retries = curve, key, capacity, max_retries
        self.diverges = diverges or (lambda cfg, epoch: False)
        self.configs: dict[str, RunConfig] = {}
        self.study_of: dict[str, str] = {}
        self.queue: list[str] = []
        self.claimed: dict[str, ClaimedJob] = {}
        self.done: set[str] = set()
        self.stopped: list[str] = []
        """Jobs this executor stopped on request, in order (for tests)."""
        self.epochs_trained = 0

    def submit(self, study: StudySpec) -> list[str]:
        jobs = expand(study)
        links = [(j.config, arm) for j in jobs for arm in j.arms]
        self.store.add_jobs([c for c, _ in links], study.store_name, [a for _, a in links])
        for j in jobs:
            if j.hash not in self.configs:
                self.configs[j.hash], self.study_of[j.hash] = j.config, study.store_name
                self.queue.append(j.hash)
        return [j.hash for j in jobs]

    def progress(self, jobs: Sequence[str]) -> dict[str, JobProgress]:
        return store_progress(self.store, jobs, self.max_retries)

    def request_stop(self, jobs: Sequence[str]) -> None:
        self.store.request_stop(jobs)

    def wait(self, seconds: float) -> None:
        todo = [h for h in self.queue if h not in self.done]
        for job in todo[: self.capacity]:
            self._tick(job)

    def close(self) -> None:
        self.store.close()

    def _tick(self, job: str) -> None:
        claim = self.claimed.get(job) or self._claim(job)
        if claim is None:
            self.done.add(job)
            return
        if self.store.stop_requests([job]):
            self._finish(job, "pruned", STOPPED)
            self.stopped.append(job)
            return
        last = self.store.last_epoch(claim.attempt_id)
        epoch = 1 if last is None else last + 1  # epochs count from 1, as the trainer's
        value = float(self.curve(self.configs[job], epoch))
        if self.diverges(self.configs[job], epoch):
            value = math.nan
        self.store.log_epoch(claim.attempt_id, epoch, {self.key: value})
        self.epochs_trained += 1
        if self.diverges(self.configs[job], epoch):
            self._finish(job, "diverged", f"non-finite actor or critic loss in epoch {epoch}")
        elif epoch >= self.configs[job].loop.epochs:
            self._finish(job, "succeeded")

    def _claim(self, job: str) -> ClaimedJob | None:
        attempts = self.store.attempts(job)
        if attempts and attempts[-1].state == "running":
            self.store.settle_gone(attempts[-1].id, "the fake executor that ran it is gone")
        got = self.store.claim_next(
            self.study_of[job], "fake", os.getpid(), socket.gethostname(), 1, [job], self.max_retries
        )
        if not got:
            return None  # finished already (by any study), or out of retries
        self.claimed[job] = got[0]
        return got[0]

    def _finish(self, job: str, state: str, error: str | None = None) -> None:
        self.store.finish_attempt(self.claimed.pop(job).attempt_id, state, error=error)
        self.done.add(job)


def demo_curve(cfg: RunConfig, epoch: int) -> float:
    """A synthetic return for demos of ``roboaux tune run --executor fake``: NaN in epoch 1 (no
    episode has ended yet), then rising at a rate fixed by the config's hash (a made-up landscape,
    no training), plus the seed."""
    if epoch <= 1:
        return math.nan
    u = int(hashlib.sha256(cfg.without_seed().canonical_json().encode()).hexdigest()[:8], 16) / 2**32
    return (5.0 + 10.0 * u) * epoch + cfg.seed
