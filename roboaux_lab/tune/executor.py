"""What the tuner needs from whatever runs its jobs: the executor interface, and the store reads
every executor shares (a job's state, its stored epochs, its curve).

The tuner never trains and never claims: it submits a trial's jobs (a one-arm study on the sweep's
envs and seeds, stored under the sweep's store name), reads how they stand, and asks for jobs to
stop when their trial is pruned. Results always go through the run store, so the tuner reads the
same curves whichever executor ran them (the fake one of the tests, ``roboaux worker`` processes
pulling from the sweep's store study). A stop is a store request (:meth:`RunStore.request_stop`):
whoever trains the job honours it at its next epoch boundary.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from roboaux_lab.db import STATES, RunStore, StoreError
from roboaux_lab.studies.spec import StudySpec
from roboaux_lab.tune.objective import Curve

STOPPED = ("pruned",)
"""How a job told to stop ends: its worker honours the store's stop request at its next epoch
boundary and ends the attempt ``pruned`` (kept; resumable once the request is cleared)."""
FINAL = ("succeeded", "diverged", *STOPPED)
"""Store states after which the tuner waits no more for a job (``failed`` too, once its retries
are spent)."""


@dataclass(frozen=True, slots=True)
class JobProgress:
    job: str
    state: str
    """Its latest attempt's state in the store; ``pending`` before the first."""
    epochs: int
    """Epochs stored (epochs count from 1: the latest attempt's last epoch)."""
    error: str | None
    final: bool
    """No attempt will follow: succeeded, diverged, pruned, failed with no retry left, or held by
    a stop request while no attempt runs (never claimed until cleared)."""
    stop_requested: bool = False

    @property
    def stopped(self) -> bool:
        """Ended by a stop request: pruned, or held before it ran again."""
        return self.state in STOPPED or (self.stop_requested and self.final and self.state not in FINAL)


class Executor(Protocol):
    def submit(self, study: StudySpec) -> list[str]:
        """Record the study's jobs in the store under its store name and arm, and run them (a job
        already finished, by any study, is not run again). Returns the config hashes in
        expansion order. Idempotent: a resumed tuner submits its in-flight trials again."""
        ...

    def progress(self, jobs: Sequence[str]) -> dict[str, JobProgress]:
        """How each job stands now."""
        ...

    def request_stop(self, jobs: Sequence[str]) -> None:
        """Stop these jobs at their next epoch boundary (their trial was pruned)."""
        ...

    def wait(self, seconds: float) -> None:
        """Let the jobs run for a while (up to ``seconds``) before the tuner looks again."""
        ...

    def close(self) -> None:
        """Stop what this executor started; stored epochs stay (the jobs resume later)."""
        ...


def store_progress(store: RunStore, jobs: Sequence[str], max_retries: int) -> dict[str, JobProgress]:
    """:class:`JobProgress` of each job from its attempts in the store."""
    out: dict[str, JobProgress] = {}
    unique = list(dict.fromkeys(jobs))
    stop = store.stop_requests(unique)
    for job in unique:
        held = job in stop
        attempts = store.attempts(job)
        if not attempts:
            out[job] = JobProgress(job, "pending", 0, None, held, held)
            continue
        last = attempts[-1]
        epoch = store.last_epoch(last.id)
        failures = sum(a.state == "failed" for a in attempts)
        final = last.state in FINAL or (last.state == "failed" and failures > max_retries)
        final = final or (held and last.state != "running")
        out[job] = JobProgress(job, last.state, epoch or 0, last.error, final, held)
    return out


def read_curves(url: str, study: str, key: str, jobs: Sequence[str]) -> dict[str, dict[int, float]]:
    """Each job's values of ``key`` by epoch, from its latest attempt in any state (a running
    attempt holds its whole curve so far); jobs with no stored epoch are absent."""
    from roboaux_lab.db.frames import curves

    wanted = set(jobs)
    try:
        df = curves(study=study, keys=[key], db=url, states=[s for s in STATES if s != "pending"])
    except StoreError:  # no such study yet
        return {}
    out: dict[str, dict[int, float]] = {}
    for job, epoch, value in zip(df["job"], df["epoch"], df["value"], strict=True):
        if job in wanted:
            out.setdefault(job, {})[int(epoch)] = float(value)
    return out


def curves_of(out: Mapping[str, Curve], jobs: Sequence[str]) -> dict[str, Curve]:
    return {j: out[j] for j in jobs if j in out}
