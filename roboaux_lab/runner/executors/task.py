"""The Dask task: one worker slot, running ``roboaux worker`` in a subprocess until it exits.

It runs on a Dask worker's thread. Training happens in the subprocess, so Dask's heartbeats keep
flowing while torch holds the GIL, and the task does nothing but wait. The subprocess is tied to
the Dask worker's life (Linux: ``PR_SET_PDEATHSIG``): if the Dask worker process dies, its
``roboaux worker`` gets SIGTERM, stops at the next epoch boundary and releases its jobs as
interrupted; if the whole host dies, the jobs' leases expire and any other worker resumes them.
Its output goes to a file in the runs folder's ``workers/`` (copied to the Dask worker's stdout),
and the store's URL to its environment (``ROBOAUX_DB``), not to its command line.
This module imports only the standard library and, lazily, ``distributed`` and ``psutil``.
"""

from __future__ import annotations

import collections
import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

TAIL_LINES = 20
MIN_RUN_S = 60.0
"""A slot with less time than this before its deadline starts no worker."""

# Run in the child before it becomes `roboaux worker`: ask the kernel for SIGTERM when the parent
# (the Dask worker) dies; a parent that died before prctl ran is noticed by the pid check.
GUARD = (
    "import ctypes, os, signal, sys\n"
    "try:\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG\n"
    "except (AttributeError, OSError):\n"
    "    pass  # not Linux: the worker outlives a dead Dask worker and ends on --idle-exit\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(75)\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


@dataclass(frozen=True, slots=True)
class WorkerSlot:
    """What one task runs; picklable, built by the submitter."""

    args: tuple[str, ...]
    """``worker`` and its options (run as ``python -m roboaux_lab ARGS``)."""
    stop_event: str
    """The name of the Dask Event the submitter sets to stop every slot of its run."""
    sqlite_host: str | None = None
    """A SQLite store: the only host its workers may run on (the submitter's)."""
    deadline_s: float | None = None
    """Stop this many seconds after the Dask worker process started (a batch job's walltime)."""
    log_dir: str | None = None
    """Where each slot's output file goes (the runs folder's ``workers/``); None: a temp folder."""
    command: tuple[str, ...] = ()
    """What runs ``args`` (default: this Python's ``-m roboaux_lab``), e.g. a container's ``roboaux``."""


@dataclass(frozen=True, slots=True)
class SlotExit:
    host: str
    pid: int | None
    """The ``roboaux worker`` process; None if none was started."""
    code: int | None
    """Its exit status (negative: killed by that signal); None if none was started."""
    tail: str
    """Its last lines of output, or why none was started."""
    stopped: bool = False
    """The submitter asked it to stop."""
    log: str | None = None
    """The file holding its whole output."""
    declined: bool = False
    """No worker was started because its Dask worker is about to retire: not a failure."""


def run_slot(slot: WorkerSlot) -> SlotExit:
    """The task: start ``roboaux worker``, forward its output, stop it when told; returns its exit."""
    host = socket.gethostname()
    if slot.sqlite_host is not None and host != slot.sqlite_host:
        why = f"the store is a SQLite file on {slot.sqlite_host}; this Dask worker runs on {host}"
        return SlotExit(host, None, None, why)
    args = [*slot.args, *_dask_worker_args()]
    if slot.deadline_s is not None:
        left = slot.deadline_s - _process_age_s()
        if left < MIN_RUN_S:
            why = f"only {left:.0f} s left before this slot's deadline"
            return SlotExit(host, None, None, why, declined=True)
        args += ["--stop-after", f"{left:.0f}"]
    command = list(slot.command) or [sys.executable, "-m", "roboaux_lab"]
    if not os.path.isabs(command[0]):
        command[0] = shutil.which(command[0]) or command[0]  # execv takes a path
    args, db = _without_db(args)
    argv = [sys.executable, "-c", GUARD, str(os.getpid()), *command, *args]
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **({"ROBOAUX_DB": db} if db else {})}
    # Its output goes to a file, never a pipe: a pipe would break with a dead Dask worker and take
    # the worker's clean stop down with it.
    log = _log_path(slot.log_dir, host)
    # Its own session: a signal to the Dask worker's process group (a Ctrl-C at its terminal, a
    # group kill) does not stop it at once, as Ctrl-C; the Dask worker's death reaches it as
    # PDEATHSIG's SIGTERM, which stops it at an epoch boundary.
    with log.open("ab") as out:
        proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, env=env,
            start_new_session=True,
        )  # fmt: skip
    done = threading.Event()
    forward = threading.Thread(target=_forward, args=(log, proc.pid, done), daemon=True)
    forward.start()
    stopped = _wait(proc, slot.stop_event)
    done.set()
    forward.join(timeout=5.0)
    return SlotExit(host, proc.pid, proc.returncode, _tail(log), stopped, str(log))


def _without_db(args: list[str]) -> tuple[list[str], str | None]:
    """``--db URL`` taken out of the arguments: the worker reads it from ``ROBOAUX_DB`` instead, so
    that neither ``ps`` nor the command its attempts record shows the store's password."""
    for i, a in enumerate(args):
        if a == "--db" and i + 1 < len(args):
            return args[:i] + args[i + 2 :], args[i + 1]
        if a.startswith("--db="):
            return args[:i] + args[i + 1 :], a[len("--db=") :]
    return args, None


def _log_path(folder: str | None, host: str) -> Path:
    """A new file for one slot's output: ``folder`` (the runs folder's ``workers/``), else a temp dir."""
    name = f"{host}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}.log"
    for where in ([Path(folder)] if folder else []) + [Path(tempfile.gettempdir()) / "roboaux-workers"]:
        try:
            where.mkdir(parents=True, exist_ok=True)
            path = where / name
            path.touch()
            return path
        except OSError:
            continue
    raise OSError(f"no folder for the worker's output ({folder})")


def _wait(proc: subprocess.Popen[Any], stop_event: str) -> bool:
    """Wait for the worker to exit; SIGTERM it (a clean stop) once the stop event is set."""
    event = _event(stop_event)
    stopped = False
    while proc.poll() is None:
        if stopped or event is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=1.0)
            continue
        try:
            stopped = bool(event.wait(timeout=1.0))
        except Exception:  # the scheduler went away: the worker goes on; the store keeps its results
            event = None
        if stopped:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
    return stopped


def _dask_worker_args() -> list[str]:
    """``--label`` (the Dask worker's name) and ``--host-workers`` (the Dask slots on this host, which
    share its memory), when this runs in a Dask worker."""
    try:
        from distributed import get_worker

        worker = get_worker()
        workers = worker.client.scheduler_info(n_workers=-1)["workers"].values()
    except Exception:  # not in a Dask worker, or the scheduler cannot say
        return []
    mine = (
        sum(int(w.get("nthreads", 1)) for w in workers if w.get("host") == worker.ip) or worker.state.nthreads
    )
    return ["--label", f"dask:{worker.name}", "--host-workers", str(max(mine, 1))]


def _event(name: str) -> Any:
    try:
        from distributed import Event

        return Event(name)
    except Exception:  # not inside a Dask worker (tests calling run_slot directly)
        return None


def _forward(log: Path, pid: int, done: threading.Event) -> None:
    """Copy the worker's output, line by line, to the Dask worker's stdout until it exited."""
    prefix = f"[roboaux worker {pid}] "
    with log.open(errors="replace") as f:
        while True:
            line = f.readline()
            if line:
                with contextlib.suppress(OSError, ValueError):
                    sys.stdout.write(prefix + line)
                    sys.stdout.flush()
            elif done.is_set():
                return
            else:
                time.sleep(0.2)


def _tail(log: Path) -> str:
    try:
        with log.open(errors="replace") as f:
            return "".join(collections.deque(f, maxlen=TAIL_LINES))
    except OSError:
        return ""


def _process_age_s() -> float:
    import psutil

    return time.time() - psutil.Process().create_time()
