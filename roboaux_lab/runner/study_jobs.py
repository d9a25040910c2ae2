"""A stored study's jobs as the runner plans them, read back from the store alone (a worker on
another host has no study file): pack sizes per pack key and the claim order, as ``study run``
computes them from the expanded study."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass

from roboaux_lab.config import from_dict
from roboaux_lab.db import RunStore
from roboaux_lab.runner.jobs import job_views, stored_epochs
from roboaux_lab.runner.memory import pack_sizes, total_ram
from roboaux_lab.studies.expand import JobSpec
from roboaux_lab.studies.packs import claim_order, plan_packs


@dataclass(frozen=True, slots=True)
class StudyPlan:
    study: str
    jobs: tuple[JobSpec, ...]
    sizes: dict[str, int]
    """The most members per pack, by pack key."""
    order: tuple[str, ...]
    """Job hashes in claim order (packs balanced over the workers: studies/packs.py)."""

    def covers(self, hashes: Iterable[str]) -> bool:
        """Whether the plan knows all these jobs (else the study grew since it was made)."""
        known = {j.hash for j in self.jobs}
        return all(h in known for h in hashes)

    def label(self, job_hash: str) -> str:
        for j in self.jobs:
            if j.hash == job_hash:
                return j.label
        return job_hash[:16]


def stored_jobs(store: RunStore, study: str) -> list[JobSpec]:
    """The study's jobs in its order, each once (a job two arms share: its first arm, then ``also``)."""
    jobs: dict[str, JobSpec] = {}
    also: dict[str, list[str]] = {}
    for link in store.study_jobs(study):
        j = link.job
        if j.hash in jobs:
            also[j.hash].append(link.arm)
            continue
        cfg = from_dict(json.loads(j.config_json))
        jobs[j.hash] = JobSpec(link.position, j.env_id, link.arm, j.seed, cfg, j.hash, j.pack_key)
        also[j.hash] = []
    return [JobSpec(j.position, j.env, j.arm, j.seed, j.config, j.hash, j.pack_key, tuple(also[h]))
            for h, j in jobs.items()]  # fmt: skip


def study_plan(
    store: RunStore, study: str, workers: int = 1, host_workers: int | None = None, pack: int | None = None
) -> StudyPlan:
    """Pack sizes and claim order for a stored study.

    Args:
        workers: Workers sharing the study (a pack is at most one worker's share of its cost).
        host_workers: Workers sharing this host's memory (default ``workers``).
        pack: ``--pack``: a bound on every pack.
    """
    jobs = stored_jobs(store, study)
    ram = total_ram() * max(workers, 1) / max(host_workers or workers, 1)  # memory per host worker
    sizes = pack_sizes(jobs, workers, pack, ram_bytes=int(ram))
    done = stored_epochs(store, job_views(store, jobs))  # the order by what each pack has left
    return StudyPlan(study, tuple(jobs), sizes, tuple(claim_order(plan_packs(jobs, sizes, workers, done))))
