"""``study run --executor dask``: submit the study's jobs to the store, then keep ``--workers`` Dask
tasks running ``roboaux worker`` until the study is done.

Dask only starts workers; the store owns every job's state. Each task is one slot (``pure=False``,
no Dask retries: the store retries failed jobs and resumes lost ones). The submitter polls the store
for progress, runs the reaper (any process may), and submits a new task whenever a slot ended while
jobs are still runnable: a worker that exited on ``--idle-exit``, one whose Dask worker died. A dead
scheduler, or a dead submitter, loses nothing: the workers' results are in the store, and running
the same command again (with a new scheduler) goes on from there.
"""

from __future__ import annotations

import contextlib
import socket
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roboaux_lab.db import RunStore
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.executors.options import (
    RemoteOptions,
    check_hosts_local,
    check_scheduler,
    check_store_url,
)
from roboaux_lab.runner.executors.task import SlotExit, WorkerSlot, run_slot
from roboaux_lab.runner.executors.watch import StoreWatch
from roboaux_lab.runner.jobs import JobView, runnable_packs
from roboaux_lab.runner.memory import pack_sizes
from roboaux_lab.runner.options import NoEvents, RunEvents, RunOptions
from roboaux_lab.runner.run import RunResult, check_run, prepare_study
from roboaux_lab.runner.run import _sigterm_as_interrupt as sigterm_as_interrupt
from roboaux_lab.studies.spec import StudySpec

EARLY_EXITS = 3
"""Slots in a row whose worker failed before any job of the study moved: give up, with its output."""
STARTING_S = 30.0
"""A slot submitted this recently counts as about to claim: no second slot is added for its pack."""
STOP_GRACE_S = 30.0
"""After the study is done (or on Ctrl-C), how long to wait for the slots to stop."""


def worker_args(study: str, url: str, options: RunOptions, remote: RemoteOptions) -> tuple[str, ...]:
    """``roboaux worker`` as each slot runs it: the run's study, store, runs folder and settings."""
    args = ["worker", "--db", url, "--runs-dir", str(Path(options.runs_dir).absolute()), "--study", study]
    args += ["--idle-exit", f"{remote.idle_exit_s:g}", "--workers", str(options.workers)]
    args += ["--retries", str(options.max_retries), "--heartbeat", f"{options.heartbeat_s:g}"]
    args += ["--lease", f"{options.stale_s:g}"]  # the submitter reaps with the same lease
    if options.pack is not None:
        args += ["--pack", str(options.pack)]
    if options.prune:
        args.append("--prune")
    return (*args, *remote.worker_args)


class DaskRun:
    """A study run on a Dask scheduler's workers: everything that can be refused is checked when
    it is made (the address, the store, the scheduler reached, options, envs, SQLite's hosts), so
    a caller draws its progress only after; :meth:`run` then submits and waits. A context manager."""

    def __init__(
        self,
        spec: StudySpec,
        url: str,
        options: RunOptions,
        remote: RemoteOptions,
        say: Callable[[str], None] = print,
        deadline_s: float | None = None,
    ) -> None:
        self.spec, self.url, self.options, self.remote = spec, url, options, remote
        self.address = check_scheduler(remote.scheduler)
        self.where = self.address
        self.sqlite = check_store_url(url, remote.executor)
        self.here = socket.gethostname()
        self.deadline_s = deadline_s
        self.client = connect(self.address, remote.connect_timeout_s)
        try:
            check_run(spec, url, options)  # options, envs, the store (created or migrated)
            if self.sqlite:
                check_hosts_local(self.client.run(socket.gethostname), self.here)
            if not self.client.scheduler_info().get("workers"):
                say(f"no Dask workers on {self.address} yet: the slots start as workers join")
        except BaseException:
            self.close()
            raise

    def run(self, events: RunEvents | None = None) -> RunResult:
        """Submit the study's jobs to the store, then keep the slots going until none is left to run.

        Raises:
            RunnerError: Slots that keep failing, or the scheduler lost mid-run.
            KeyboardInterrupt: After the slots were told to stop (their jobs end as interrupted).
        """
        spec, options = self.spec, self.options
        store = RunStore(self.url)
        try:
            jobs = prepare_study(store, spec)
            slot = WorkerSlot(
                worker_args(spec.store_name, self.url, options, self.remote),
                f"roboaux-stop-{uuid.uuid4().hex}",
                sqlite_host=self.here if self.sqlite else None,
                deadline_s=self.deadline_s,
                log_dir=str(Path(options.runs_dir).absolute() / "workers"),
                command=self.remote.worker_command,
            )
            sizes = pack_sizes(jobs, options.workers, options.pack)
            watch = StoreWatch(store, spec.store_name, jobs, events or NoEvents())
            with sigterm_as_interrupt():  # kill or a service manager stops it like Ctrl-C
                views = _Slots(self.client, slot, options, self.remote, watch, sizes, self.address).run()
            return RunResult(spec.store_name, tuple(views), sizes)
        finally:
            store.close()

    def close(self) -> None:
        try:
            self.client.close(timeout=5)
        except Exception:  # a scheduler that is already gone
            pass

    def __enter__(self) -> DaskRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_on_dask(
    spec: StudySpec,
    url: str,
    options: RunOptions,
    remote: RemoteOptions,
    events: RunEvents | None = None,
    say: Callable[[str], None] = print,
) -> RunResult:
    """Run (or resume) a study on a Dask cluster's workers; returns when no job is left to run.

    Raises:
        RunnerError: A bad scheduler address or store URL, an unreachable scheduler, a SQLite store
            with workers on other hosts, slots that keep failing, or a scheduler lost mid-run.
        KeyboardInterrupt: After the slots were told to stop (their jobs end as interrupted).
    """
    with DaskRun(spec, url, options, remote, say) as run:
        return run.run(events)


def connect(address: str, timeout_s: float) -> Any:
    """A Dask client of the scheduler at ``address``, or one line saying why not."""
    from distributed import Client

    try:
        return Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunnerError(f"cannot reach the Dask scheduler at {address}: {why}") from None


@dataclass
class _Slots:
    """The submitter's loop: keep up to ``options.workers`` slots while jobs are runnable."""

    client: Any
    slot: WorkerSlot
    options: RunOptions
    remote: RemoteOptions
    watch: StoreWatch
    sizes: dict[str, int]
    address: str
    futures: dict[Any, float] = field(default_factory=dict)
    """Live slots and when each was submitted."""
    early_exits: int = 0
    last_exit: SlotExit | None = None
    next_reap: float = 0.0
    lost_since: float | None = None
    hold_until: float = 0.0
    """No new slots before this (a slot declined: its Dask worker retires soon)."""

    def run(self) -> list[JobView]:
        try:
            self.watch.start()
            while True:
                self._check_client()
                self._reap()
                changes = self.watch.changes
                views = self.watch.update()
                if self.watch.changes != changes:
                    self.early_exits = 0  # a job moved: the slots work
                self._collect()
                runnable = runnable_packs(views, self.sizes, self.options.max_retries)
                if runnable == 0 and not any(v.state == "running" for v in views):
                    break
                self._top_up(runnable)
                time.sleep(self.remote.poll_s)
            self._stop()
            return self.watch.update()
        except KeyboardInterrupt:
            self._stop()
            with contextlib.suppress(Exception):
                self.watch.update()  # the slots' interrupted jobs, as the local pool shows them
            raise
        except (OSError, TimeoutError) as exc:
            raise self._lost(str(exc) or type(exc).__name__) from None

    def _lost(self, why: str) -> RunnerError:
        return RunnerError(
            f"lost the Dask scheduler at {self.address} ({why}); the store keeps every result and "
            "running jobs resume from their checkpoints: run the same command again to go on"
        )

    def _check_client(self) -> None:
        """A client that stays disconnected past the connect timeout: the scheduler is gone."""
        if self.client.status == "running":
            self.lost_since = None
            return
        now = time.monotonic()
        self.lost_since = self.lost_since or now
        if now - self.lost_since > self.remote.connect_timeout_s:
            raise self._lost(f"the client is {self.client.status}")

    def _reap(self) -> None:
        if time.monotonic() >= self.next_reap:
            self.watch.store.reap_lost(self.options.stale_s)
            self.next_reap = time.monotonic() + self.options.reap_every_s

    def _collect(self) -> None:
        for future in [f for f in self.futures if f.done()]:
            del self.futures[future]
            try:
                result: SlotExit = future.result()
            except Exception as exc:  # the task itself failed (e.g. its Dask worker died too often)
                result = SlotExit("?", None, None, f"the Dask task failed: {type(exc).__name__}: {exc}")
            self.last_exit = result
            if result.declined:  # a batch job near its end: wait for its replacement
                self.hold_until = time.monotonic() + STARTING_S
            elif result.code != 0 and not result.stopped:
                self.early_exits += 1
        if self.early_exits >= EARLY_EXITS:
            raise RunnerError(f"{EARLY_EXITS} worker slots in a row failed: {_describe(self.last_exit)}")

    def _top_up(self, runnable: int) -> None:
        now = time.monotonic()
        if now < self.hold_until:
            return
        starting = sum(1 for at in self.futures.values() if now - at < STARTING_S)
        add = min(self.options.workers - len(self.futures), runnable - starting)
        for _ in range(max(add, 0)):
            future = self.client.submit(
                run_slot, self.slot, key=f"roboaux-worker-{uuid.uuid4().hex}", pure=False, retries=0
            )
            self.futures[future] = now

    def _stop(self) -> None:
        """Tell every slot to stop (idle workers exit at once, busy ones at an epoch boundary)."""
        from distributed import Event

        try:
            Event(self.slot.stop_event, client=self.client).set()
        except (OSError, TimeoutError):
            return  # they stop on their own; the store settles what they leave running
        deadline = time.monotonic() + STOP_GRACE_S
        while time.monotonic() < deadline and not all(f.done() for f in self.futures):
            time.sleep(0.2)


def _describe(exit_: SlotExit | None) -> str:
    if exit_ is None:
        return "no output"
    how = "was not started" if exit_.code is None else f"exited with code {exit_.code}"
    lines = [ln.strip() for ln in exit_.tail.splitlines() if ln.strip()]
    return f"roboaux worker on {exit_.host} {how}: {lines[-1] if lines else 'no output'}"
