"""StoreWatch: remote workers' progress read back from the store as the local pool's RunEvents
(started with the epoch it resumed after, each new epoch with its return, ended with its state),
each attempt's bar opened once and closed once, even when it ends between two reads."""

from __future__ import annotations

import math
import socket
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from runner_helpers import new_store
from study_helpers import write_study

from roboaux_lab.db import RunStore
from roboaux_lab.runner.executors.watch import StoreWatch
from roboaux_lab.runner.jobs import JobView
from roboaux_lab.runner.run import prepare_study
from roboaux_lab.studies import JobSpec, load_study


class Recorder:
    def __init__(self) -> None:
        self.events: list[tuple[Any, ...]] = []
        self.progress: list[int] = []

    def job_started(self, attempt_id: int, job: JobSpec, epoch: int) -> None:
        self.events.append(("started", attempt_id, job.arm, epoch))

    def job_epoch(self, attempt_id: int, epoch: int, ret: float, sps: float) -> None:
        self.events.append(("epoch", attempt_id, epoch, ret))

    def job_ended(self, attempt_id: int, job: JobSpec, state: str, error: str | None) -> None:
        self.events.append(("ended", attempt_id, job.arm, state))

    def study_progress(self, views: Sequence[JobView]) -> None:
        self.progress.append(sum(v.state == "succeeded" for v in views))


def _setup(tmp_path: Path) -> tuple[RunStore, str, list[JobSpec]]:
    spec = load_study(write_study(tmp_path, "watch", arms={"a": {}, "b": {"net.width": 12}}, epochs=3))
    store = new_store(tmp_path)
    return store, spec.store_name, prepare_study(store, spec)


def _claim(store: RunStore, study: str, job: JobSpec) -> tuple[int, str | None]:
    (c,) = store.claim_next(study, "w", 1, socket.gethostname(), job_filter=[job.hash])
    return c.attempt_id, c.lease_token


def test_started_epochs_and_ended_come_from_the_store(tmp_path: Path) -> None:
    store, study, jobs = _setup(tmp_path)
    rec = Recorder()
    watch = StoreWatch(store, study, jobs, rec)
    watch.start()
    assert rec.events == [] and rec.progress == [0]
    att, token = _claim(store, study, jobs[0])
    watch.update()
    assert rec.events == [("started", att, "a", 0)]
    store.log_epoch(att, 1, {"rollout/return_history": -12.5, "perf/env_steps_per_s": 900.0}, token=token)
    watch.update()
    watch.update()  # nothing new: nothing reported twice
    assert rec.events[1:] == [("epoch", att, 1, -12.5)]
    store.finish_attempt(att, "succeeded", token=token)
    watch.update()
    assert rec.events[2:] == [("ended", att, "a", "succeeded")] and rec.progress[-1] == 1
    assert watch.changes >= 3


def test_an_attempt_that_ended_between_the_reads_opens_no_bar(tmp_path: Path) -> None:
    store, study, jobs = _setup(tmp_path)
    rec = Recorder()
    att, token = _claim(store, study, jobs[1])
    stale = store.status(study)  # still shows it running
    store.log_epoch(att, 1, {"rollout/return_history": 1.0}, token=token)
    store.finish_attempt(att, "failed", error="boom", token=token)

    class StaleStatus:
        def __getattr__(self, name: str) -> Any:
            return getattr(store, name)

        def status(self, name: str) -> Any:
            return stale

    watch = StoreWatch(StaleStatus(), study, jobs, rec)  # type: ignore[arg-type]
    watch.before = set()
    watch.update()
    assert rec.events == [("ended", att, "b", "failed")]


def test_a_resumed_attempt_starts_from_its_resumed_epoch(tmp_path: Path) -> None:
    store, study, jobs = _setup(tmp_path)
    first, token = _claim(store, study, jobs[0])
    store.log_epoch(first, 1, {"rollout/return_history": 1.0}, token=token)
    store.log_epoch(first, 2, {"rollout/return_history": 2.0}, token=token)
    store.finish_attempt(first, "lost", token=token)
    rec = Recorder()
    watch = StoreWatch(store, study, jobs, rec)
    watch.start()
    second, _ = _claim(store, study, jobs[0])
    watch.update()
    assert rec.events == [("started", second, "a", 2)]  # the copied-forward epochs are not news
    assert not any(e[0] == "ended" and e[1] == first for e in rec.events)  # ended before the watch
    assert math.isnan(watch._metrics(second, 9)[0])  # an epoch it has not stored: NaN, not an error
