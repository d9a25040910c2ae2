"""The entry point of a worker process, and the messages it sends to the coordinator.

The coordinator (or a ``roboaux worker``, :mod:`roboaux_lab.runner.remote`) spawns (never forks)
one process per pack: :func:`worker_main` claims a pack in the store under its own pid, gives back
the jobs whose recorded checkpoint it cannot reach (:mod:`roboaux_lab.runner.reach`), trains the
rest (:mod:`roboaux_lab.runner.pack`) and exits, so a segfault or an out-of-memory kill loses that
pack's current epoch, not the pool. This module imports only the
standard library at the top: the thread limits must be in the environment before numpy and torch
load.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
from collections.abc import Mapping
from dataclasses import dataclass
from types import FrameType
from typing import Any

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass(frozen=True, slots=True)
class WorkerTask:
    """Everything a worker needs; picklable (no engine, no open files)."""

    slot: int
    study: str
    """The study's name in the store."""
    url: str
    runs_dir: str
    """Absolute; each job's folder is runs_dir / config_hash[:16]."""
    pack_max: int | Mapping[str, int]
    """The most members per pack, by pack key (runner/memory.py pack_sizes)."""
    job_filter: tuple[str, ...]
    """The hashes this run may claim (the expanded study, with its overrides); empty: any job of the study."""
    max_retries: int
    heartbeat_s: float = 5.0
    prune: bool = False
    """Delete a job's replay files as soon as it succeeds."""
    parent_pid: int = 0
    redirect_output: bool = True
    """Send the process's stdout and stderr (C level too) to the lead job's log.txt."""
    claim_order: tuple[str, ...] = ()
    """Job hashes in the order to claim them (studies/packs.py); empty: the study's order."""
    label: str | None = None
    """The worker's name in the store (default ``w<slot>``)."""
    host: str | None = None
    """The host name recorded on its attempts (default this machine's)."""
    stop_at: float | None = None
    """Wall-clock time (``time.time()``) after which it stops at the next epoch boundary."""
    graceful_term: bool = False
    """SIGTERM (or SIGUSR1) stops at the next epoch boundary instead of at once (``roboaux worker``)."""
    die_with_parent: bool = False
    """Linux: SIGTERM this process when its parent dies, so no orphan keeps a lease alive."""


@dataclass(frozen=True, slots=True)
class Claimed:
    slot: int
    pid: int
    jobs: tuple[tuple[int, str], ...]
    """(attempt id, job hash) of each claimed job; empty if nothing was runnable."""


@dataclass(frozen=True, slots=True)
class Started:
    attempt_id: int
    epoch: int
    """The epoch it resumed after (0: from scratch)."""


@dataclass(frozen=True, slots=True)
class EpochDone:
    attempt_id: int
    epoch: int
    ret: float
    """rollout/return_history."""
    sps: float
    """perf/env_steps_per_s."""


@dataclass(frozen=True, slots=True)
class Ended:
    attempt_id: int
    state: str
    error: str | None


@dataclass(frozen=True, slots=True)
class Released:
    """A claimed job given back untouched: its recorded checkpoint is out of this worker's reach."""

    attempt_id: int
    job_hash: str
    why: str


class Terminated(BaseException):
    """SIGTERM arrived: stop like Ctrl-C (the attempts end as interrupted)."""


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


class StopFlag:
    """Set by SIGTERM/SIGUSR1 in a graceful worker: the pack stops at its next epoch boundary.
    A second SIGTERM stops at once."""

    requested = False

    @classmethod
    def handle(cls, signum: int, frame: FrameType | None) -> None:
        if signum == signal.SIGTERM and cls.requested:
            raise Terminated()
        cls.requested = True


def _die_with_parent(parent_pid: int) -> None:
    """PR_SET_PDEATHSIG: the kernel sends SIGTERM when the parent dies (Linux; elsewhere a no-op)."""
    import ctypes
    import ctypes.util

    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:  # it died before the call above took effect
        StopFlag.requested = True


def ignore_stop_signals() -> None:
    """While a worker records how it stopped, a second Ctrl-C or SIGTERM must not cut that short."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread
            signal.signal(sig, signal.SIG_IGN)


def worker_main(task: WorkerTask, queue: Any) -> None:
    """Claim one pack of ``task.study`` and train it; the process's top-level function.

    A Ctrl-C or SIGTERM before the pack starts training just ends the process: an attempt it had
    already claimed is found by its pid and settled by the coordinator.
    """
    for var in THREAD_VARS:
        os.environ[var] = "1"
    with contextlib.suppress(ValueError):  # not the main thread (in-process tests)
        if task.graceful_term:
            signal.signal(signal.SIGTERM, StopFlag.handle)
            signal.signal(signal.SIGUSR1, StopFlag.handle)
        else:
            signal.signal(signal.SIGTERM, _raise_terminated)
    if task.die_with_parent:
        _die_with_parent(task.parent_pid)
    try:
        _claim_and_train(task, queue)
    except (KeyboardInterrupt, Terminated):
        pass
    finally:
        if os.getppid() != task.parent_pid:  # orphaned: nobody reads the queue, do not block on it
            queue.cancel_join_thread()


def _claim_and_train(task: WorkerTask, queue: Any) -> None:
    import torch

    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # already set in this process
        torch.set_num_interop_threads(1)

    from roboaux_lab.db import RunStore
    from roboaux_lab.runner.pack import PackRun
    from roboaux_lab.runner.reach import release_unreachable

    store = RunStore(task.url)
    try:
        claimed = store.claim_next(
            task.study,
            task.label or f"w{task.slot}",
            os.getpid(),
            task.host or socket.gethostname(),
            pack_max=task.pack_max,
            job_filter=list(task.job_filter) or None,
            max_retries=task.max_retries,
            order=list(task.claim_order) or None,
        )
        queue.put(Claimed(task.slot, os.getpid(), tuple((c.attempt_id, c.job_hash) for c in claimed)))
        claimed = release_unreachable(store, claimed, queue)
        if claimed:
            PackRun(task, store, claimed, queue).run()
    finally:
        store.close()
