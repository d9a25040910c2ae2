"""What the tuner's real executors share: jobs go into the store, `roboaux worker`s run them.

:class:`~roboaux_lab.commands.tune_pool.WorkersExecutor` (local processes) and
:class:`~roboaux_lab.commands.tune_dask.DaskExecutor` (Dask tasks) differ only in how they start
and keep their workers (``_top_up``) and how they stop them (``close``); submitting, reading
progress, stop requests and waiting all go through the store, here once.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from roboaux_lab.db import RunStore
from roboaux_lab.runner.run import prepare_study
from roboaux_lab.studies.spec import StudySpec
from roboaux_lab.tune.executor import JobProgress, store_progress


class StoreExecutor:
    store: RunStore
    max_retries: int

    def _top_up(self) -> None:
        """Start the workers that are not running (the first time, or after one exited)."""
        raise NotImplementedError

    def submit(self, study: StudySpec) -> list[str]:
        jobs = [j.hash for j in prepare_study(self.store, study)]
        self._top_up()
        return jobs

    def progress(self, jobs: Sequence[str]) -> dict[str, JobProgress]:
        self._top_up()
        return store_progress(self.store, jobs, self.max_retries)

    def request_stop(self, jobs: Sequence[str]) -> None:
        self.store.request_stop(jobs)

    def wait(self, seconds: float) -> None:
        time.sleep(seconds)
