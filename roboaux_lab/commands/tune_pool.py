"""The tuner's executor on this machine: ``--workers`` local ``roboaux worker`` loops
(:func:`roboaux_lab.runner.run_worker`, each in its own spawned process) pulling from the sweep's
ONE store study, as workers on other hosts pull from any study.

:meth:`WorkersExecutor.submit` only records a trial's jobs in that study (config-hash dedup:
identical suggestions share jobs); the workers claim them as they come, packed with any other
runnable jobs of the study, and wait for more when there are none (no idle exit). A pruned trial's
stop is a store request (:meth:`RunStore.request_stop`): the worker training the job ends it
``pruned`` at its next epoch boundary. Each worker dies with the tuner (``PR_SET_PDEATHSIG``): a
killed tuner's workers get SIGTERM and stop, their attempts ``interrupted`` (at the epoch
boundary; at once, as by Ctrl-C, when the killed tuner shared its parent's process group: seen,
cause not found), and the next ``tune run`` starts new ones that resume those jobs from their
checkpoints. A worker's output goes to ``RUNS/workers/tune-NAME-PID-I.log``.

Here, not in :mod:`roboaux_lab.tune`, because it imports the runner (and so torch, in the workers).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import time
from dataclasses import replace
from multiprocessing.process import BaseProcess
from pathlib import Path

from roboaux_lab.commands.tune_workers import StoreExecutor
from roboaux_lab.db import RunStore
from roboaux_lab.runner.options import WorkerOptions
from roboaux_lab.tune.errors import TuneError

RESTARTS = 3
"""Times the workers may exit, all together, before the tuner gives up (a broken install)."""


def _say(line: str) -> None:  # pragma: no cover - in a worker
    print(line, flush=True)


def _worker(options: WorkerOptions, log: str, parent: int) -> None:  # pragma: no cover - in a child
    import ctypes

    from roboaux_lab.runner import run_worker

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the tuner died before prctl took effect
        return
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    for out in (1, 2):  # the pack processes it spawns inherit these
        os.dup2(fd, out)
    sys.stdout.reconfigure(line_buffering=True)  # type: ignore[union-attr]
    with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C: its attempts are already interrupted
        run_worker(options, _say)


class WorkersExecutor(StoreExecutor):
    """Keeps ``workers`` local worker processes on the sweep's store study (see the module docstring)."""

    def __init__(self, options: WorkerOptions, workers: int) -> None:
        if workers < 1:
            raise TuneError(f"--workers must be at least 1, got {workers}")
        if options.study is None:  # pragma: no cover - a caller's mistake
            raise TuneError("the workers need the sweep's store study")
        self.options = replace(options, workers=workers, idle_exit_s=None)
        self.n = workers
        self.store = RunStore(options.url)
        self.max_retries = options.max_retries
        self.ctx = mp.get_context("spawn")
        self.procs: list[BaseProcess | None] = [None] * workers
        self.exits = 0
        self.logs = Path(options.runs_dir) / "workers"

    def log(self, i: int) -> Path:
        return self.logs / f"tune-{self.options.study}-{os.getpid()}-{i}.log".replace(" ", "_")

    def _top_up(self) -> None:
        for i, p in enumerate(self.procs):
            if p is not None and p.is_alive():
                continue
            if p is not None:
                self.exits += 1
                if self.exits > RESTARTS:
                    raise TuneError(
                        f"the sweep's workers exited {self.exits} times (the last with code {p.exitcode}); "
                        f"see {self.log(i)}"
                    )
            self.logs.mkdir(parents=True, exist_ok=True)
            opts = replace(self.options, label=f"tune-{i}")
            proc = self.ctx.Process(
                target=_worker, args=(opts, str(self.log(i)), os.getpid()), name=f"roboaux-tune-worker-{i}"
            )
            proc.start()
            self.procs[i] = proc

    def close(self) -> None:
        """Stop every worker (Ctrl-C as the terminal sends it: they record their attempts
        interrupted, resumable by the next run)."""
        alive = [p for p in self.procs if p is not None and p.is_alive()]
        for sig, grace in ((signal.SIGINT, 30.0), (signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
            for p in alive:
                with contextlib.suppress(ProcessLookupError, TypeError):
                    os.kill(p.pid, sig)  # type: ignore[arg-type]
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(p.is_alive() for p in alive):
                time.sleep(0.1)
            alive = [p for p in alive if p.is_alive()]
            if not alive:
                break
        self.store.close()
