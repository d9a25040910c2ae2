"""``study run``: record a study's jobs, then run them on the coordinator's pool until none is left.

From Python, call :func:`run_study` under ``if __name__ == "__main__":``: its workers are spawned,
and a spawned process imports the main module again.
"""

from __future__ import annotations

import contextlib
import random
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from types import FrameType

from roboaux_lab.db import RunStore, check_url, init_db
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.jobs import JobView, job_views, stored_epochs
from roboaux_lab.runner.memory import env_dims, pack_sizes
from roboaux_lab.runner.options import NoEvents, RunEvents, RunOptions
from roboaux_lab.runner.pool import Coordinator
from roboaux_lab.studies.expand import JobSpec, expand
from roboaux_lab.studies.packs import claim_order, plan_packs
from roboaux_lab.studies.spec import StudySpec


@dataclass(frozen=True, slots=True)
class RunResult:
    study: str
    """The study's name in the store."""
    views: tuple[JobView, ...]
    """Every job of the run, as it stands at the end."""
    sizes: dict[str, int]
    """The most members per pack, by pack key."""


@dataclass(frozen=True, slots=True)
class SubmitResult:
    study: str
    """The study's name in the store."""
    url: str
    jobs: int
    new: int
    """Jobs the store did not have before."""
    present: int
    """Jobs it already had (this study's, or another's that asks for the same config)."""
    runnable: int
    """Jobs a worker would claim now."""


def submit_study(spec: StudySpec, url: str, max_retries: int = 2) -> SubmitResult:
    """``study submit``: check the envs, create or migrate the store, record the study's jobs
    (deduped by config hash) and return; workers anywhere then pull them (``roboaux worker``).

    Raises:
        EnvError: An env the trainer cannot drive. StoreError: a store that cannot be used.
    """
    for env_id in spec.envs:
        env_dims(env_id)
    url = check_url(url)
    init_store(url)
    with RunStore(url) as store:
        hashes = list(dict.fromkeys(j.hash for j in expand(spec)))
        known = store.known_jobs(hashes)
        prepare_study(store, spec)
        runnable = len(store.runnable_jobs(spec.store_name, max_retries))
    return SubmitResult(spec.store_name, url, len(hashes), len(hashes) - len(known), len(known), runnable)


def prepare_study(store: RunStore, spec: StudySpec) -> list[JobSpec]:
    """Expand the study and record its jobs (idempotent), in expansion order."""
    jobs = expand(spec)
    store.ensure_study(spec.store_name, spec.to_json())
    links = [(j.config, arm) for j in jobs for arm in j.arms]  # a job two arms share: both cells
    store.add_jobs([c for c, _ in links], spec.store_name, [arm for _, arm in links])
    return jobs


def run_study(
    spec: StudySpec, url: str, options: RunOptions | None = None, events: RunEvents | None = None
) -> RunResult:
    """Run (or resume) every job of a study; returns when none is left to run, or re-raises Ctrl-C.

    Raises:
        RunnerError: Bad options, or worker processes that keep dying before they claim a job.
        KeyboardInterrupt: After the running attempts were recorded as interrupted.
    """
    options = options or RunOptions()
    check_run(spec, url, options)
    store = RunStore(url)
    try:
        jobs = prepare_study(store, spec)
        sizes = pack_sizes(jobs, options.workers, options.pack)
        done = stored_epochs(store, job_views(store, jobs))  # a resumed study: what each job has left
        order = claim_order(plan_packs(jobs, sizes, options.workers, done))  # balanced: studies/packs.py
        coordinator = Coordinator(store, spec.store_name, jobs, sizes, order, options, events or NoEvents())
        with _sigterm_as_interrupt():
            coordinator.run()
        return RunResult(spec.store_name, tuple(job_views(store, jobs)), sizes)
    finally:
        store.close()


def check_run(spec: StudySpec, url: str, options: RunOptions) -> None:
    """Everything that can be refused before a job starts: options, envs, then the store (created
    or migrated here). Idempotent, so a caller may check before it draws any progress.

    Raises:
        RunnerError: Bad options. EnvError: an env the trainer cannot drive. StoreError: a store
            that cannot be opened (not a database, a newer schema).
    """
    if options.workers < 1:
        raise RunnerError(f"--workers must be at least 1, got {options.workers}")
    if options.pack is not None and options.pack < 1:
        raise RunnerError(f"--pack must be at least 1, got {options.pack}")
    for env_id in spec.envs:  # an env the trainer cannot drive (not a Box) fails here, not in a worker
        env_dims(env_id)
    init_store(check_url(url))


def init_store(url: str, tries: int = 6) -> None:
    """init_db, retried when SQLite says "database is locked".

    Two ``study run`` commands that create one new SQLite file at the same moment can collide on
    its switch to WAL mode (``PRAGMA journal_mode=WAL`` answers "locked" without waiting).
    """
    from sqlalchemy.exc import OperationalError

    for attempt in range(tries):
        try:
            init_db(url)
            return
        except OperationalError as e:
            if "locked" not in str(e) or attempt == tries - 1:
                raise
            time.sleep(random.uniform(0.1, 0.4) * (attempt + 1))


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM on the coordinator (kill, a service manager) stops it like Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
