"""Pack sizes per pack key: as many jobs of a key as fit a worker's share of memory.

A pack's worker costs :data:`PROCESS_BYTES` once (python, torch, gymnasium, MuJoCo) and each member
its replay plus :data:`MEMBER_OVERHEAD_BYTES` (networks, optimisers, its two envs). A replay costs
what is written: rows = min(epochs x cycles x rollout steps, replay_size), each obs, act, reward,
flags and episode id, plus the terminal observations of finished episodes (one per
:data:`MIN_EPISODE_STEPS` rows at most), plus ``fidx`` over the whole capacity (``np.full``
touches every page). Checkpoints append straight from the ring's memory and a resume reads the
files straight into it, so neither adds a copy: ``bench/memory.py --members 5`` (full-budget
Humanoid, 1e6 rows each, full checkpoints and resumes of every member) peaked at 8.08 GB RSS in
training, checkpoint and resume alike, 1,564 MB per member above the process; this estimate says
1,588 MB per member, 8.2 GB for that pack.

A pack must fit in :data:`RAM_SHARE` of (total RAM / workers), and cost at most a worker's share
of the study (:func:`~roboaux_lab.studies.cost.member_seconds` at the table's rates, summed over
the jobs, / workers): a pack is one process on one core, so a study of 4 Humanoid jobs on 2
workers trains as 2 packs of 2, not one of 4 beside an idle worker. Each key gets
``min(its jobs, what fits, the share, --pack)`` members at most, then the smallest size that needs
no more packs (18 jobs that may go 8 at a time train as 3 packs of 6, not 8 + 8 + 2; 5 at a time:
5 + 5 + 5 + 3).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

from roboaux_lab.config import RunConfig
from roboaux_lab.studies.cost import member_seconds
from roboaux_lab.studies.expand import JobSpec

PROCESS_BYTES = 280 * 2**20
"""A worker's imports (torch, gymnasium, MuJoCo, the store): 261 MB measured."""
MEMBER_OVERHEAD_BYTES = 48 * 2**20
"""Networks, optimisers, envs and training buffers of one member: ~26 MB measured, with margin."""
MIN_EPISODE_STEPS = 25
"""Early Humanoid episodes fall after ~25 steps: the most terminal observations a replay holds."""
RAM_SHARE = 0.7


@functools.cache
def env_dims(env_id: str) -> tuple[int, int]:
    """(obs_dim, act_dim) of an env, from one env built once per process."""
    from roboaux_lab.agent.envs import env_dims as dims
    from roboaux_lab.agent.envs import make_env

    env = make_env(env_id)
    try:
        return dims(env)
    finally:
        env.close()


def member_bytes(cfg: RunConfig, obs_dim: int, act_dim: int) -> int:
    """Estimated memory of one pack member at its full replay."""
    lp = cfg.loop
    capacity = cfg.ddpg.replay_size
    rows = min(lp.epochs * lp.cycles * lp.rollout_steps, capacity)
    row = (obs_dim + act_dim) * 4 + 4 + 2 + 8  # obs, act; reward; term, trunc; episode id
    finals = -(-rows // MIN_EPISODE_STEPS) * obs_dim * 4
    return rows * row + finals + capacity * 8 + MEMBER_OVERHEAD_BYTES


def pack_bytes(cfgs: Sequence[RunConfig], obs_dim: int, act_dim: int) -> int:
    """Estimated memory of one worker training these members."""
    return PROCESS_BYTES + sum(member_bytes(c, obs_dim, act_dim) for c in cfgs)


def total_ram() -> int:
    import psutil

    return int(psutil.virtual_memory().total)


def pack_sizes(
    jobs: Sequence[JobSpec], workers: int, cap: int | None = None, ram_bytes: int | None = None
) -> dict[str, int]:
    """The most members per pack, by pack key.

    Args:
        jobs: The jobs to run.
        workers: Worker processes sharing the machine's memory.
        cap: ``--pack``: a bound on every pack.
        ram_bytes: Total memory (default: this machine's).
    """
    if cap is not None and cap < 1:
        raise ValueError(f"the pack bound must be at least 1, got {cap}")
    by_key: dict[str, list[JobSpec]] = {}
    for j in jobs:
        by_key.setdefault(j.pack_key, []).append(j)
    budget = (ram_bytes if ram_bytes is not None else total_ram()) / max(workers, 1) * RAM_SHARE
    share = sum(member_seconds(j) for j in jobs) / max(workers, 1)
    sizes: dict[str, int] = {}
    for key, members in by_key.items():
        biggest = max(member_bytes(j.config, *env_dims(j.env)) for j in members)
        fits = int((budget - PROCESS_BYTES) // biggest)
        mean = sum(member_seconds(j) for j in members) / len(members)  # packs mix the key's arms
        balanced = int(share / mean + 1e-9)
        most = max(1, min(len(members), fits, balanced, cap or len(members)))
        packs = -(-len(members) // most)
        sizes[key] = -(-len(members) // packs)  # even split: no small remainder pack
    return sizes
