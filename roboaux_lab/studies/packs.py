"""The packs a study's claims form, and the order the runner claims them in (torch-free).

Jobs with equal pack keys (:func:`roboaux_lab.config.pack_key`: they differ only in seed and
aux-step fields) may train as one pack. :func:`plan_packs` cuts each key's jobs, in study order,
into packs of its size, then orders the packs costliest first (:func:`~roboaux_lab.studies.cost.
pack_seconds` at the table's rates; ties in study order). The runner claims in exactly that order
(its jobs, pack after pack, are the claim's ``order``), so on a fresh store the claims form exactly
these packs.

Why costliest first: two workers pull packs greedily, so the last pack to start decides how long
one worker sits idle at the end. In study order (env-major) a study ends on its costliest env
(HumanoidStandup), so one worker can train a big pack for hours alone; longest first (LPT list
scheduling, within 4/3 of the best split) ends on the small remainder packs instead. The study's
stored order stays the report order; only the claim order differs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from roboaux_lab.studies.cost import pack_seconds
from roboaux_lab.studies.expand import JobSpec


def key_packs(jobs: Sequence[JobSpec], sizes: Mapping[str, int]) -> list[list[JobSpec]]:
    """Each pack key's jobs, in the given order, cut into packs of ``sizes[key]`` (1 if absent)."""
    by_key: dict[str, list[JobSpec]] = {}
    for j in jobs:
        by_key.setdefault(j.pack_key, []).append(j)
    packs: list[list[JobSpec]] = []
    for key, members in by_key.items():
        n = sizes.get(key, 1)
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"pack size of key {key[:12]} must be an int >= 1, got {n!r}")
        packs += [members[i : i + n] for i in range(0, len(members), n)]
    return packs


def plan_packs(jobs: Sequence[JobSpec], sizes: Mapping[str, int]) -> list[list[JobSpec]]:
    """The packs the claims form from a fresh store, in claim order (costliest first).

    Args:
        jobs: The jobs to run, in study order.
        sizes: The most members per pack, by pack key (a key missing here packs 1 job).
    """
    index = {j.hash: i for i, j in enumerate(jobs)}
    packs = key_packs(jobs, sizes)
    return sorted(packs, key=lambda p: (-pack_seconds(p), index[p[0].hash]))


def claim_order(packs: Sequence[Sequence[JobSpec]]) -> tuple[str, ...]:
    """The job hashes the claim walks, pack after pack."""
    return tuple(j.hash for p in packs for j in p)
