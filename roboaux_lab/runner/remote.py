"""``roboaux worker``: a long-lived process that pulls packs from one store, on any host.

The store is the source of truth: a worker owns no job state, so any number of them on any hosts
can share one PostgreSQL store (or one SQLite file on one machine), and a dead one loses at most
the epoch it was training (its lease expires; another worker resumes the job from its
checkpoint). Each loop:

1. reap: settle running attempts whose lease expired (heartbeat older than ``stale_s`` on the
   database's clock), and those of this host whose process is gone;
2. pick a study with runnable jobs (``--study``, else the oldest that has some) and size its packs
   from the study's jobs (:func:`roboaux_lab.runner.memory.pack_sizes`; claimed in the plan's
   balanced order, :func:`roboaux_lab.studies.packs.plan_packs`);
3. train one pack in a spawned child process (:func:`roboaux_lab.runner.worker.worker_main`, the
   same code the local pool runs): it claims the pack under its own pid, heartbeats, trains and
   exits, so a segfault or an out-of-memory kill costs that pack's epoch, not the worker; the
   child dies with this process (PR_SET_PDEATHSIG), so an orphan never holds a lease;
4. settle what the child left running (:mod:`roboaux_lab.runner.settle`) and repeat.

It exits when ``max_jobs`` jobs ended, after ``idle_exit_s`` with nothing to claim, or once
``stop_after_s`` passed: the pack then stops at its next epoch boundary, checkpointed, its
attempts ``interrupted`` (resumable, no retry counted), and the process exits 0, so a batch job
ends before its walltime. SIGTERM does the same (a second SIGTERM 2 s or more later, or Ctrl-C,
stops at once).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import queue as queue_mod
import signal
import socket
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

from roboaux_lab.db import RunStore, StoreError
from roboaux_lab.db.engine import display_name
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.options import WorkerOptions, WorkerResult
from roboaux_lab.runner.pool import EARLY_DEATHS
from roboaux_lab.runner.reach import check_runs_dir
from roboaux_lab.runner.settle import describe_exit, settle_exit
from roboaux_lab.runner.study_jobs import StudyPlan, study_plan
from roboaux_lab.runner.worker import Claimed, Ended, Released, WorkerTask, worker_main

Say = Callable[[str], None]

SIGTERM_AGAIN_S = 2.0
"""A second SIGTERM at least this long after the first stops the pack at once (as Ctrl-C)."""


def stops_now(first_at: float | None, now: float) -> bool:
    """Whether a SIGTERM at ``now`` stops the pack at once: a second one (``first_at``: when the
    first came), but not one that comes with the first. When a Dask worker process dies, its
    slot's worker can get two SIGTERMs at once (the parent-death signal and a second whose sender
    is not pinned down: tests/runner/test_dask_processes.py saw it); taken as two, the pack would
    stop as by Ctrl-C and lose its epoch instead of ending at its boundary."""
    return first_at is not None and now - first_at >= SIGTERM_AGAIN_S


class RemoteWorker:
    def __init__(self, options: WorkerOptions, say: Say = print) -> None:
        self.opts, self.say = options, say
        self.runs_dir = check_runs_dir(options.runs_dir)
        self.store = RunStore(options.url)
        self.store.check()  # unreachable, missing, not a store, another schema: before any claim
        if options.study is not None and self.store.get_study(options.study) is None:
            raise StoreError(
                f"no study {options.study!r} in {self.store}; submit it first (roboaux study submit)"
            )
        self.host = options.host or socket.gethostname()
        self.pid_check = self.host == socket.gethostname()  # pids mean something on this machine only
        self.ctx = mp.get_context("spawn")
        self.result = WorkerResult()
        self.plans: dict[str, StudyPlan] = {}
        self.start = time.monotonic()
        self.deadline = None if options.stop_after_s is None else time.time() + options.stop_after_s
        self.stopping = False
        """SIGTERM: let the pack stop at its epoch boundary, then exit."""
        self.stop_seen = 0.0  # when the first SIGTERM came (monotonic)
        self.child: Any = None
        self.early_deaths = 0

    # --- the loop -----------------------------------------------------------------------------

    def run(self) -> WorkerResult:
        which = f"study {self.opts.study}" if self.opts.study else "any study"
        self.say(
            f"worker {self.opts.label} (pid {os.getpid()} on {self.host}): store "
            f"{display_name(self.store.url)}, job folders in {self.runs_dir}; {which}"
        )
        queue = self.ctx.Queue()
        idle_since: float | None = None
        try:
            with self._sigterm_stops():
                while (why := self._done()) is None:
                    self._reap()
                    pick = self._pick()
                    if pick is None or not self._train(pick, queue):
                        idle_since = idle_since or time.monotonic()
                        if self._idle_too_long(idle_since):
                            break
                        self._sleep(self.opts.poll_s)
                        continue
                    idle_since = None
                self.result.reason = why or f"idle for {self.opts.idle_exit_s:g} s"
        finally:
            queue.close()
            queue.join_thread()
            self.store.close()
        return self.result

    def _done(self) -> str | None:
        o = self.opts
        if self.stopping:
            return "SIGTERM"
        if o.max_jobs is not None and self.result.jobs >= o.max_jobs:
            return f"{self.result.jobs} jobs done (--max-jobs {o.max_jobs})"
        if self.deadline is not None and time.time() >= self.deadline:
            return f"--stop-after {o.stop_after_s:g} s reached"
        return None

    def _idle_too_long(self, since: float) -> bool:
        return self.opts.idle_exit_s is not None and time.monotonic() - since >= self.opts.idle_exit_s

    def _sleep(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        if self.deadline is not None:
            end = min(end, time.monotonic() + max(self.deadline - time.time(), 0))
        while not self.stopping and time.monotonic() < end:
            time.sleep(min(0.2, max(end - time.monotonic(), 0)))

    def _reap(self) -> None:
        reaped = self.store.reap_lost(self.opts.stale_s, host=self.host if self.pid_check else None)
        if reaped:
            self.say(f"reaped {reaped} attempt(s) whose worker is gone (lease {self.opts.stale_s:g} s)")

    # --- what to claim ------------------------------------------------------------------------

    def _pick(self) -> StudyPlan | None:
        """The first study with a runnable job this worker has not given back."""
        names = [self.opts.study] if self.opts.study else self.store.runnable_studies(self.opts.max_retries)
        for name in names:
            runnable = self.store.runnable_jobs(name, self.opts.max_retries)
            runnable = [h for h in runnable if h not in self.result.released]
            if not runnable:
                continue
            plan = self.plans.get(name)
            if plan is None or not plan.covers(runnable):
                o = self.opts
                plan = self.plans[name] = study_plan(self.store, name, o.workers, o.host_workers, o.pack)
            return plan
        return None

    def _pack_max(self, plan: StudyPlan) -> dict[str, int]:
        left = math.inf if self.opts.max_jobs is None else self.opts.max_jobs - self.result.jobs
        return {k: int(min(n, left)) for k, n in plan.sizes.items()}

    # --- one pack -------------------------------------------------------------------------------

    def _train(self, plan: StudyPlan, queue: Any) -> bool:
        """Train one pack of ``plan``'s study in a child process; False if it claimed nothing."""
        task = WorkerTask(
            slot=0,
            study=plan.study,
            url=self.store.url,
            runs_dir=str(self.runs_dir),
            pack_max=self._pack_max(plan),
            job_filter=(),
            claim_order=tuple(h for h in plan.order if h not in self.result.released),
            max_retries=self.opts.max_retries,
            heartbeat_s=self.opts.heartbeat_s,
            prune=self.opts.prune,
            parent_pid=os.getpid(),
            label=self.opts.label,
            host=self.host,
            stop_at=self.deadline,
            graceful_term=True,
            die_with_parent=True,
        )
        child = self.ctx.Process(target=worker_main, args=(task, queue), name=f"roboaux-{self.opts.label}")
        child.start()
        self.child = child
        claimed: dict[int, str] = {}
        try:
            while child.is_alive():
                self._drain(queue, plan, claimed, 0.2)
                if self.stopping:
                    with contextlib.suppress(ProcessLookupError, TypeError):
                        os.kill(child.pid, signal.SIGUSR1)  # type: ignore[arg-type]  # the epoch boundary
        except KeyboardInterrupt:
            self._interrupt(child, queue, plan, claimed)
            raise
        child.join()
        self._drain(queue, plan, claimed, 0.05)
        self.child = None
        code = child.exitcode or 0
        for attempt_id, h in claimed.items():
            settled = settle_exit(self.store, attempt_id, code, self.stopping)
            if settled is not None:
                self.say(f"{settled[0]}: {plan.label(h)}: {settled[1]}")
        if not claimed:
            self._early_death(code)
            return False
        self.early_deaths = 0
        self.result.packs += 1
        self.result.jobs += len(claimed)
        return True

    def _early_death(self, code: int) -> None:
        """A child that dies before it claims anything, again and again, is a broken install."""
        if code == 0 or self.stopping:
            return
        self.early_deaths += 1
        if self.early_deaths >= EARLY_DEATHS:
            raise RunnerError(
                f"{EARLY_DEATHS} pack processes in a row {describe_exit(code)} before claiming a job; "
                f"see their output above"
            )

    def _interrupt(self, child: Any, queue: Any, plan: StudyPlan, claimed: dict[int, str]) -> None:
        """Ctrl-C: the child got it too and records its attempts interrupted; settle what it left."""
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with contextlib.suppress(ProcessLookupError, TypeError):
            os.kill(child.pid, signal.SIGINT)  # a second SIGTERM reached only this process
        deadline = time.monotonic() + 20
        while child.is_alive() and time.monotonic() < deadline:
            self._drain(queue, plan, claimed, 0.2)
        if child.is_alive():
            child.kill()
        child.join()
        for attempt_id in claimed:
            settle_exit(self.store, attempt_id, child.exitcode or 0, True)

    def _drain(self, queue: Any, plan: StudyPlan, claimed: dict[int, str], timeout: float) -> None:
        wait = timeout
        while True:
            try:
                msg = queue.get(timeout=wait) if wait > 0 else queue.get_nowait()
            except queue_mod.Empty:
                return
            wait = 0
            if isinstance(msg, Claimed):
                claimed.update(msg.jobs)
                if msg.jobs:
                    labels = ", ".join(plan.label(h) for _, h in msg.jobs)
                    self.say(f"claimed {len(msg.jobs)} job(s) of {plan.study} (pid {msg.pid}): {labels}")
            elif isinstance(msg, Ended):
                h = claimed.get(msg.attempt_id)
                why = f": {msg.error}" if msg.error else ""
                self.say(f"{msg.state}: {plan.label(h) if h else msg.attempt_id}{why}")
            elif isinstance(msg, Released):  # given back untouched: not one of this worker's jobs
                claimed.pop(msg.attempt_id, None)
                self.result.released.add(msg.job_hash)
                self.say(f"released {plan.label(msg.job_hash)}: {msg.why}")

    @contextlib.contextmanager
    def _sigterm_stops(self) -> Any:
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum: int, frame: FrameType | None) -> None:
            now = time.monotonic()
            if stops_now(self.stop_seen if self.stopping else None, now):
                raise KeyboardInterrupt
            if not self.stopping:
                self.stopping, self.stop_seen = True, now

        old = signal.signal(signal.SIGTERM, handler)
        try:
            yield
        finally:
            signal.signal(signal.SIGTERM, old)


def run_worker(options: WorkerOptions, say: Say = print) -> WorkerResult:
    """Run one worker until it is told to stop or runs out of work (see the module docstring).

    Raises:
        RunnerError: The runs folder is not writable. StoreError: the store cannot be used.
        KeyboardInterrupt: After the running attempts were recorded as interrupted.
    """
    return RemoteWorker(options, say).run()
