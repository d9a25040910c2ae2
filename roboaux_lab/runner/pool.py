"""The coordinator: a pull-based pool of worker processes over one study in the run store.

:class:`Coordinator` (started by :func:`roboaux_lab.runner.run.run_study`) reaps attempts whose
workers died, then keeps up to ``workers`` worker processes busy. Each worker is a fresh spawned
process that claims one pack (atomically, in the store, under its own pid), trains it and exits;
the coordinator never trains and never claims. Because claims are atomic, two ``study run``
commands on one database never run a job twice, and finished jobs are never claimed again:
rerunning a study is how it resumes.

When a worker process ends, every attempt it left ``running`` is settled here:

- killed or crashed after training at least one epoch -> ``lost`` (resumes from its checkpoint);
- killed or crashed before finishing an epoch -> ``failed`` (retried at most ``max_retries`` times,
  so a job that kills its worker at once cannot loop forever);
- during Ctrl-C -> ``interrupted``.

A worker whose heartbeat stops (a hung process, a rebooted machine) is settled the same way by
the reaper (``lost`` after a new epoch, else ``failed``), at start-up and every ``reap_every_s``
seconds, after ``stale_s`` seconds of silence, or at once if its process is gone on this host (no
such pid, a zombie nobody reaped, or a pid reused by a newer process).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue as queue_mod
import signal
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from roboaux_lab.db import RunStore
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.jobs import job_views, runnable_packs
from roboaux_lab.runner.options import RunEvents, RunOptions
from roboaux_lab.runner.settle import describe_exit, process_gone, settle_exit
from roboaux_lab.runner.worker import Claimed, Ended, EpochDone, Released, Started, WorkerTask, worker_main
from roboaux_lab.studies.expand import JobSpec

EARLY_DEATHS = 3
"""Worker processes in a row that die before claiming anything: the pool gives up."""


@dataclass
class _Child:
    slot: int
    process: BaseProcess
    attempts: dict[int, JobSpec] | None = None
    """Set when the worker reports its claim (empty: it found nothing to run)."""
    started: float = field(default_factory=time.monotonic)


class Coordinator:
    def __init__(
        self,
        store: RunStore,
        study: str,
        jobs: Sequence[JobSpec],
        sizes: Mapping[str, int],
        order: Sequence[str],
        options: RunOptions,
        events: RunEvents,
    ) -> None:
        self.store, self.study, self.jobs = store, study, list(jobs)
        self.sizes, self.order = dict(sizes), tuple(order)
        """The most members per pack by pack key, and the job hashes in claim order."""
        self.opts, self.events = options, events
        self.by_hash = {j.hash: j for j in self.jobs}
        self.host = socket.gethostname()
        self.runs_dir = str(Path(options.runs_dir).absolute())
        self.ctx = mp.get_context("spawn")
        self.queue: Any = None
        self.slots: list[_Child | None] = [None] * options.workers
        self.attempt_jobs: dict[int, JobSpec] = {}
        self.runnable = 0
        self.dirty = True
        self.idle = False
        """A worker found nothing to claim: spawn again only once something changes."""
        self.stopping = False
        self.early_deaths = 0
        self.next_reap = 0.0
        self.released: set[str] = set()
        """Jobs whose recorded checkpoint a worker could not reach: not claimed again in this run."""

    # --- the loop -----------------------------------------------------------------------------

    def run(self) -> None:
        self.queue = self.ctx.Queue()
        try:
            self._reap()
            while True:
                self._drain(0.2)
                self._collect_exits()
                if time.monotonic() >= self.next_reap:
                    self._reap()
                if self.dirty:
                    self._refresh()
                self._spawn()
                if not self._alive() and (self.runnable == 0 or self.idle):
                    break
        except KeyboardInterrupt:
            self._shutdown()
            raise
        finally:
            self.queue.close()
            self.queue.join_thread()

    def _alive(self) -> list[_Child]:
        return [c for c in self.slots if c is not None]

    def _refresh(self) -> None:
        views = job_views(self.store, self.jobs)
        # a live worker's claims stay its own (it may be giving one back right now)
        held = {j.hash for c in self._alive() for j in (c.attempts or {}).values()} | self.released
        claimable = [v for v in views if v.job.hash not in held]
        self.runnable = runnable_packs(claimable, self.sizes, self.opts.max_retries)
        self.dirty = False
        self.events.study_progress(views)

    def _reap(self) -> None:
        # Our own workers are alive as long as their processes are: vouch for them first, so that
        # a machine waking from suspend does not reap them for heartbeats they could not send.
        ours = [a for c in self._alive() if c.process.is_alive() for a in (c.attempts or {})]
        if ours:
            self.store.heartbeat(ours)
        if self.store.reap_lost(self.opts.stale_s, host=self.host) + self._reap_dead_workers():
            self.dirty, self.idle = True, False
        self.next_reap = time.monotonic() + self.opts.reap_every_s

    def _reap_dead_workers(self) -> int:
        """Running attempts of this host whose worker is a zombie or whose pid now names a newer
        process: dead, although the pid still exists (an orphan nobody reaped, a reused pid)."""
        mine = {c.process.pid for c in self._alive()}
        lost = 0
        for r in self.store.status(self.study).running:
            if r.host != self.host or r.pid is None or r.pid in mine or not process_gone(r.pid, r.started_at):
                continue
            lost += self.store.settle_gone(r.attempt_id, f"process {r.pid} on {self.host} is gone")
        return lost

    def _spawn(self) -> None:
        if self.idle or self.stopping:
            return
        claiming = sum(1 for c in self._alive() if c.attempts is None)
        want = self.runnable - claiming
        for slot, child in enumerate(self.slots):
            if want <= 0:
                break
            if child is not None:
                continue
            task = WorkerTask(
                slot=slot,
                study=self.study,
                url=self.store.url,
                runs_dir=self.runs_dir,
                pack_max=self.sizes,
                job_filter=tuple(h for h in self.by_hash if h not in self.released),
                claim_order=tuple(h for h in self.order if h not in self.released),
                max_retries=self.opts.max_retries,
                heartbeat_s=self.opts.heartbeat_s,
                prune=self.opts.prune,
                parent_pid=os.getpid(),
            )
            process = self.ctx.Process(target=worker_main, args=(task, self.queue), name=f"roboaux-w{slot}")
            process.start()
            self.slots[slot] = _Child(slot, process)
            want -= 1

    # --- messages -----------------------------------------------------------------------------

    def _drain(self, timeout: float) -> None:
        """Handle every queued message, waiting up to ``timeout`` for the first."""
        wait = timeout
        while True:
            try:
                msg = self.queue.get(timeout=wait) if wait > 0 else self.queue.get_nowait()
            except queue_mod.Empty:
                return
            wait = 0
            self._handle(msg)

    def _handle(self, msg: object) -> None:
        if isinstance(msg, Claimed):
            child = self.slots[msg.slot]
            claimed = {att: self.by_hash[h] for att, h in msg.jobs if h in self.by_hash}
            if child is not None and child.process.pid == msg.pid:
                child.attempts = claimed
            self.attempt_jobs.update(claimed)
            self.early_deaths = 0
            if not msg.jobs:
                self.idle = True
            self.dirty = True
        elif isinstance(msg, Started):
            job = self.attempt_jobs.get(msg.attempt_id)
            if job is not None:
                self.events.job_started(msg.attempt_id, job, msg.epoch)
        elif isinstance(msg, Released):
            self.released.add(msg.job_hash)
            job = self.attempt_jobs.get(msg.attempt_id)
            if job is not None:
                self.events.job_ended(msg.attempt_id, job, "interrupted", f"released: {msg.why}")
            self.dirty = True
        elif isinstance(msg, EpochDone):
            self.events.job_epoch(msg.attempt_id, msg.epoch, msg.ret, msg.sps)
        elif isinstance(msg, Ended):
            job = self.attempt_jobs.get(msg.attempt_id)
            if job is not None:
                self.events.job_ended(msg.attempt_id, job, msg.state, msg.error)
            if msg.state in ("failed", "interrupted"):  # it may be runnable again (a retry, a resume)
                self.idle = False
            self.dirty = True

    # --- worker exits -------------------------------------------------------------------------

    def _collect_exits(self) -> None:
        for slot, child in enumerate(self.slots):
            if child is None or child.process.is_alive():
                continue
            child.process.join()
            self._drain(0.05)  # what it sent just before it exited
            self.slots[slot] = None
            self.dirty = True
            self._settle(child)

    def _settle(self, child: _Child) -> None:
        code = child.process.exitcode or 0
        if child.attempts is None:
            # it died before reporting a claim: any attempt it did claim is found by its dead pid
            self.store.reap_lost(self.opts.stale_s, host=self.host)
            if code != 0 and not self.stopping:
                self.early_deaths += 1
                if self.early_deaths >= EARLY_DEATHS:
                    raise RunnerError(
                        f"{EARLY_DEATHS} worker processes in a row {describe_exit(code)} "
                        "before claiming a job; see their output above"
                    )
            return
        for attempt_id, job in child.attempts.items():
            self._settle_attempt(attempt_id, job, code)

    def _settle_attempt(self, attempt_id: int, job: JobSpec, code: int) -> None:
        settled = settle_exit(self.store, attempt_id, code, self.stopping)
        if settled is None:
            return
        state, error = settled
        if state != "interrupted":
            self.idle = False
        self.events.job_ended(attempt_id, job, state, error)

    # --- Ctrl-C -------------------------------------------------------------------------------

    def _shutdown(self) -> None:
        """Stop every worker (they record their attempts as interrupted), then settle what is left."""
        self.stopping = True
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
        try:
            self._wait_children(2.0)  # a terminal's Ctrl-C reached the workers too
            for sig, grace in ((signal.SIGINT, 15.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                alive = [c for c in self._alive() if c.process.is_alive()]
                if not alive:
                    break
                for c in alive:
                    with contextlib.suppress(ProcessLookupError, TypeError):
                        os.kill(c.process.pid, sig)  # type: ignore[arg-type]
                self._wait_children(grace)
            self._collect_exits()
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)

    def _wait_children(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and any(c.process.is_alive() for c in self._alive()):
            self._drain(0.1)
        self._collect_exits()


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()
