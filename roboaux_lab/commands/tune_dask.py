"""The tuner's executor on a Dask cluster (``tune run --executor dask --scheduler ADDR``): up to
``--workers`` Dask tasks, each running ``roboaux worker --study SWEEP`` (the runner's
:class:`~roboaux_lab.runner.executors.task.WorkerSlot`, as ``study run --executor dask`` submits
them), pulling the sweep's jobs from its one store study.

The runner's :class:`~roboaux_lab.runner.executors.dask_run.DaskRun` runs a fixed study until it is
done; a sweep's study grows as trials are asked, so this keeps its own slots from the same pieces
(checks, ``connect``, ``worker_args``, ``run_slot``): a slot that ended (idle exit, a dead Dask
worker) is submitted again while the sweep runs, and all are told to stop (the Dask Event) at the
end. Stops, progress and results go through the store, as with the local workers.
"""

from __future__ import annotations

import socket
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from roboaux_lab.commands.tune_workers import StoreExecutor
from roboaux_lab.db import RunStore
from roboaux_lab.runner.executors.dask_run import STOP_GRACE_S, connect, worker_args
from roboaux_lab.runner.executors.options import (
    RemoteOptions,
    check_hosts_local,
    check_scheduler,
    check_store_url,
)
from roboaux_lab.runner.executors.task import SlotExit, WorkerSlot, run_slot
from roboaux_lab.runner.options import RunOptions
from roboaux_lab.runner.run import check_run
from roboaux_lab.studies.spec import StudySpec
from roboaux_lab.tune.errors import TuneError
from roboaux_lab.tune.executor import JobProgress

FAILURES = 3
"""Slots in a row that exit non-zero before the tuner gives up, with the last one's output."""
IDLE_EXIT_S = 600.0
"""A slot's worker waits this long for a trial's jobs before it exits (the slot is then resubmitted)."""


class DaskExecutor(StoreExecutor):
    def __init__(self, spec: StudySpec, url: str, options: RunOptions, scheduler: str | None) -> None:
        self.address = check_scheduler(scheduler)
        sqlite = check_store_url(url, "dask")
        self.url, self.options, self.study = url, options, spec.store_name
        self.client = connect(self.address, 10.0)
        try:
            check_run(spec, url, options)  # options, envs, the store (created or migrated)
            here = socket.gethostname()
            if sqlite:
                check_hosts_local(self.client.run(socket.gethostname), here)
        except BaseException:
            self.client.close(timeout=5)
            raise
        remote = RemoteOptions(scheduler=self.address, idle_exit_s=IDLE_EXIT_S)
        self.slot = WorkerSlot(
            worker_args(self.study, url, options, remote),
            f"roboaux-stop-{uuid.uuid4().hex}",
            sqlite_host=here if sqlite else None,
            log_dir=str(Path(options.runs_dir).absolute() / "workers"),
        )
        self.store = RunStore(url)
        self.max_retries = options.max_retries
        self.futures: list[Any] = []
        self.failures = 0
        self.next_reap = 0.0

    def _top_up(self) -> None:
        for future in [f for f in self.futures if f.done()]:
            self.futures.remove(future)
            try:
                result: SlotExit = future.result()
            except Exception as exc:  # the task itself failed (e.g. its Dask worker died too often)
                result = SlotExit("?", None, None, f"the Dask task failed: {type(exc).__name__}: {exc}")
            self.failures = 0 if result.code == 0 else self.failures + 1
            if self.failures >= FAILURES:
                tail = [ln for ln in result.tail.splitlines() if ln.strip()]
                raise TuneError(
                    f"{FAILURES} Dask worker slots in a row failed; the last on {result.host} "
                    f"(code {result.code}): {tail[-1] if tail else 'no output'}"
                )
        while len(self.futures) < self.options.workers:
            key = f"roboaux-tune-worker-{uuid.uuid4().hex}"
            self.futures.append(self.client.submit(run_slot, self.slot, key=key, pure=False, retries=0))

    def progress(self, jobs: Sequence[str]) -> dict[str, JobProgress]:
        if time.monotonic() >= self.next_reap:  # a dead host's attempts: their lease expired
            self.store.reap_lost(self.options.stale_s)
            self.next_reap = time.monotonic() + self.options.reap_every_s
        return super().progress(jobs)

    def close(self) -> None:
        """Tell every slot to stop (idle workers exit at once, busy ones at an epoch boundary)."""
        from distributed import Event

        try:
            Event(self.slot.stop_event, client=self.client).set()
            deadline = time.monotonic() + STOP_GRACE_S
            while time.monotonic() < deadline and not all(f.done() for f in self.futures):
                time.sleep(0.2)
        except (OSError, TimeoutError):
            pass  # a scheduler already gone: the workers stop on their own, the store settles the rest
        finally:
            self.store.close()
            try:
                self.client.close(timeout=5)
            except Exception:  # a scheduler that is already gone
                pass
