"""The default pack size: the seeds of one arm, as many as fit a worker's share of memory.

A member costs its replay (rows = min(epochs x cycles x rollout_steps, replay_size), each
obs + act + 8 float32 values) plus about 300 MB (networks, optimisers, env, torch). A pack must
fit in 70 % of (total RAM / workers).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

from roboaux_lab.config import RunConfig
from roboaux_lab.studies.expand import JobSpec

MEMBER_OVERHEAD_BYTES = 300 * 2**20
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
    """Estimated memory of one pack member."""
    lp = cfg.loop
    rows = min(lp.epochs * lp.cycles * lp.rollout_steps, cfg.ddpg.replay_size)
    return rows * (obs_dim + act_dim + 8) * 4 + MEMBER_OVERHEAD_BYTES


def total_ram() -> int:
    import psutil

    return int(psutil.virtual_memory().total)


def default_pack_size(jobs: Sequence[JobSpec], workers: int, ram_bytes: int | None = None) -> int:
    """The largest number of seeds of one arm, capped so that the costliest env's pack fits.

    Args:
        jobs: The jobs to run.
        workers: Worker processes sharing the machine's memory.
        ram_bytes: Total memory (default: this machine's).
    """
    if not jobs:
        return 1
    seeds: dict[str, int] = {}
    for j in jobs:
        seeds[j.pack_key] = seeds.get(j.pack_key, 0) + 1
    budget = (ram_bytes if ram_bytes is not None else total_ram()) / max(workers, 1) * RAM_SHARE
    biggest = max(member_bytes(j.config, *env_dims(j.env)) for j in jobs)
    fits = int(budget // biggest)
    return max(1, min(max(seeds.values()), fits))
