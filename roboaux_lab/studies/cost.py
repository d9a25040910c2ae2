"""A rough cost estimate for ``study show`` and ``study plan``: env steps, and a time from per-env rates.

The rates are training env steps per second *per job*, for a pack of 3 seeds in one worker on one
CPU thread, under the full schedule (100 env steps then 50 updates per cycle), measured on a 2-core
development machine (torch 2.13 CPU). They are an estimate: the machine, the pack size, the aux
losses and evaluation episodes all move them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from roboaux_lab.studies.expand import JobSpec

RATES = {"HalfCheetah-v5": 320.0, "Ant-v5": 230.0, "Humanoid-v5": 175.0, "HumanoidStandup-v5": 145.0}
DEFAULT_RATE = 250.0
PACK_OVERHEAD_S = 5.0
"""Starting a worker process (imports, envs) and its claim, per pack."""


@dataclass(frozen=True, slots=True)
class Cost:
    jobs: int
    env_steps: int
    seconds: float
    workers: int
    pack: int


def estimate(jobs: Sequence[JobSpec], workers: int, pack: int) -> Cost:
    """Env steps in total and an estimated wall time on ``workers`` workers with packs of ``pack``."""
    steps = sum(j.env_steps for j in jobs)
    job_seconds = sum(j.env_steps / RATES.get(j.env, DEFAULT_RATE) for j in jobs)
    per_pack: dict[str, int] = {}
    for j in jobs:
        per_pack[j.pack_key] = per_pack.get(j.pack_key, 0) + 1
    packs = sum(math.ceil(n / max(pack, 1)) for n in per_pack.values())
    together = max(workers, 1) * max(1, min(pack, max(per_pack.values(), default=1)))
    seconds = job_seconds / together + packs * PACK_OVERHEAD_S / max(workers, 1)
    return Cost(len(jobs), steps, seconds, workers, pack)


def format_duration(seconds: float) -> str:
    """A short human duration: 45 s, 12 min, 3.5 h, 2.1 days."""
    if not math.isfinite(seconds):
        return "unknown"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def format_steps(steps: int) -> str:
    if steps >= 10**6:
        return f"{steps / 1e6:.1f}M"
    if steps >= 10**3:
        return f"{steps / 1e3:.0f}k"
    return str(steps)
