"""The tuner's bridge to the local pool: each submission (a trial's one-arm study, or the no-aux
baseline) is :func:`roboaux_lab.runner.run_study` in its own spawned process, so the runner packs,
claims, heartbeats, retries and resumes its jobs as any study's; its jobs land in the sweep's store
study under the trial's arm. Stopping a pruned trial's jobs goes through the store
(:func:`roboaux_lab.tune.executor.cancel_jobs`): its worker stops at its next epoch boundary and
the trial's coordinator, finding nothing left to run, exits.

Here, not in :mod:`roboaux_lab.tune`, because it imports the runner (and so torch, in the workers).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess

from roboaux_lab.db import RunStore
from roboaux_lab.runner.options import RunOptions
from roboaux_lab.studies.expand import expand
from roboaux_lab.studies.spec import StudySpec
from roboaux_lab.tune.errors import TuneError
from roboaux_lab.tune.executor import JobProgress, cancel_jobs, store_progress

RESTARTS = 3
"""Times a submission's runner may exit with jobs left to run before the tuner gives up."""


def _run(spec: StudySpec, url: str, options: RunOptions) -> None:  # pragma: no cover - in a child
    from roboaux_lab.runner import run_study

    with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C: the attempts are already interrupted
        run_study(spec, url, options)


@dataclass
class _Submission:
    spec: StudySpec
    jobs: list[str]
    process: BaseProcess | None = None
    starts: int = 0
    stopped: set[str] = field(default_factory=set)


class PoolExecutor:
    """Runs submissions on the local pool, one ``run_study`` process (with ``options.workers``
    worker processes, 1 by default) per submission; the tuner keeps ``--workers`` of them in flight."""

    def __init__(self, url: str, options: RunOptions | None = None) -> None:
        self.url, self.options = url, options or RunOptions(workers=1)
        self.store = RunStore(url)
        self.ctx = mp.get_context("spawn")
        self.subs: dict[str, _Submission] = {}
        self.study = ""

    def submit(self, study: StudySpec) -> list[str]:
        jobs = [j.hash for j in expand(study)]
        key, self.study = study.arms[0].label, study.store_name
        sub = self.subs.setdefault(key, _Submission(study, jobs))
        self._start(sub)
        return jobs

    def _start(self, sub: _Submission) -> None:
        if sub.process is not None and sub.process.is_alive():
            return
        if sub.starts >= RESTARTS:
            code = sub.process.exitcode if sub.process is not None else None
            raise TuneError(
                f"the runner of {sub.spec.arms[0].label!r} exited (code {code}) {RESTARTS} times with jobs "
                "left to run; see its output above and the jobs' log.txt"
            )
        sub.starts += 1
        sub.process = self.ctx.Process(
            target=_run,
            args=(sub.spec, self.url, self.options),
            name=f"roboaux-tune-{sub.spec.arms[0].label}",
        )
        sub.process.start()

    def progress(self, jobs: Sequence[str]) -> dict[str, JobProgress]:
        out = store_progress(self.store, jobs, self.options.max_retries)
        for sub in self.subs.values():
            if sub.process is None or sub.process.is_alive():
                continue
            mine = [j for j in sub.jobs if j not in sub.stopped]
            left = store_progress(self.store, mine, self.options.max_retries)
            if any(not p.final and p.state != "running" for p in left.values()):
                # a job shared with a pruned trial whose stop interrupted it, a runner that died
                self._start(sub)
        return out

    def request_stop(self, jobs: Sequence[str]) -> None:
        for sub in self.subs.values():
            sub.stopped.update(j for j in jobs if j in sub.jobs)
        cancel_jobs(self.store, self.study, jobs)

    def wait(self, seconds: float) -> None:
        time.sleep(seconds)

    def close(self) -> None:
        """Stop every runner (Ctrl-C as the terminal sends it: their workers record interrupted)."""
        alive = [s.process for s in self.subs.values() if s.process is not None and s.process.is_alive()]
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
