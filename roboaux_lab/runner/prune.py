"""Pruning: a finished job's replay files are its bulk (about 1.5 GB for a full Humanoid run).

Only the replay (``replay/*.bin``) of *succeeded* jobs is deleted; the checkpoint (networks,
optimisers, statistics) and the log stay. A succeeded job never runs again, so nothing needs it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from roboaux_lab.runner.jobs import JobView
from roboaux_lab.train.job_dir import job_dir


def prune_replay(workdir: Path) -> int:
    """Delete ``workdir/replay/*.bin``; returns the bytes freed."""
    freed = 0
    for f in sorted((workdir / "replay").glob("*.bin")):
        freed += f.stat().st_size
        f.unlink()
    return freed


@dataclass(frozen=True, slots=True)
class PruneResult:
    jobs: int
    """Succeeded jobs whose folders had replay files."""
    freed_bytes: int


def prune_succeeded(views: Sequence[JobView], runs_dir: Path) -> PruneResult:
    """Prune the replay of every succeeded job among ``views``."""
    jobs, freed = 0, 0
    for v in views:
        if v.state != "succeeded":
            continue
        n = prune_replay(job_dir(runs_dir, v.job.config))
        if n:
            jobs, freed = jobs + 1, freed + n
    return PruneResult(jobs, freed)
