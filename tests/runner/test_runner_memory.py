"""Pack sizes per pack key, bounded by a memory estimate; and the store views behind plan."""

from __future__ import annotations

import pytest
from study_helpers import REPO_STUDIES

from roboaux_lab.runner.jobs import job_views, runnable_packs
from roboaux_lab.runner.memory import (
    MEMBER_OVERHEAD_BYTES,
    MIN_EPISODE_STEPS,
    PROCESS_BYTES,
    member_bytes,
    pack_sizes,
)
from roboaux_lab.studies import expand, load_study, with_overrides
from roboaux_lab.studies.packs import plan_packs

GB = 2**30


@pytest.mark.mujoco
def test_a_full_humanoid_member_costs_its_replay_plus_overhead() -> None:
    (job,) = [j for j in expand(load_study("actor-critic", REPO_STUDIES)) if j.arm == "no aux"]
    # 500 x 20 x 100 = 1e6 rows of 348 obs + 17 act float32, reward, 2 flags, episode id; a terminal
    # obs every 25 rows; fidx over the whole capacity
    rows = 1_000_000
    want = rows * (365 * 4 + 14) + rows // MIN_EPISODE_STEPS * 348 * 4 + rows * 8 + MEMBER_OVERHEAD_BYTES
    assert member_bytes(job.config, 348, 17) == want
    assert 1.5e9 < want < 1.9e9  # bench/memory.py: ~1.53 kB per stored transition


def _by_env(jobs: list, sizes: dict[str, int]) -> dict[str, int]:
    return {j.env: sizes[j.pack_key] for j in jobs}


@pytest.mark.mujoco
def test_pack_sizes_are_per_key_and_bounded_by_memory() -> None:
    jobs = expand(load_study("individual-losses", REPO_STUDIES))  # 18 jobs per env, one key per env
    roomy = _by_env(jobs, pack_sizes(jobs, workers=2, ram_bytes=256 * GB))
    assert roomy == dict.fromkeys(roomy, 18)  # every job of a key
    tight = _by_env(jobs, pack_sizes(jobs, workers=2, ram_bytes=16 * GB))
    fits = int((16 * GB / 2 * 0.7 - PROCESS_BYTES) // member_bytes(jobs[0].config, 348, 17))
    assert fits == 3 and tight["Humanoid-v5"] == tight["HumanoidStandup-v5"] == 3
    assert tight["Ant-v5"] > 3  # obs 105: a smaller replay
    assert _by_env(jobs, pack_sizes(jobs, workers=2, ram_bytes=4 * GB))["Humanoid-v5"] == 1  # at least 1
    smoke = expand(with_overrides(load_study("individual-losses", REPO_STUDIES), budget="smoke"))
    assert set(pack_sizes(smoke, workers=2, ram_bytes=8 * GB).values()) == {18}  # a smoke replay is tiny


@pytest.mark.mujoco
def test_the_pack_bound_caps_every_key_and_keys_split_evenly() -> None:
    spec = with_overrides(load_study("individual-losses", REPO_STUDIES), budget="smoke", envs=["Ant-v5"])
    jobs = expand(spec)
    for cap, want in ((6, [6, 6, 6]), (8, [6, 6, 6]), (7, [6, 6, 6]), (5, [5, 5, 5, 3]), (1, [1] * 18)):
        sizes = pack_sizes(jobs, workers=2, cap=cap, ram_bytes=64 * GB)
        got = sorted((len(p) for p in plan_packs(jobs, sizes)), reverse=True)
        assert got == want, cap
    with pytest.raises(ValueError, match="at least 1"):
        pack_sizes(jobs, workers=2, cap=0)


def test_runnable_packs_counts_claims() -> None:
    jobs = expand(load_study("joint-losses", REPO_STUDIES))
    views = job_views(None, jobs)
    keys = {j.pack_key for j in jobs}
    assert runnable_packs(views, dict.fromkeys(keys, 3), max_retries=2) == 8
    assert runnable_packs(views, dict.fromkeys(keys, 2), max_retries=2) == 12
    assert runnable_packs(views, {}, max_retries=2) == len(jobs)
    assert all(v.plan_state(2) == "new" for v in views)


@pytest.mark.mujoco
def test_a_pack_costs_at_most_a_workers_share_of_the_study() -> None:
    jobs = expand(load_study("actor-critic", REPO_STUDIES))  # 4 Humanoid jobs, one pack key
    assert len({j.pack_key for j in jobs}) == 1
    assert set(pack_sizes(jobs, workers=2, ram_bytes=256 * GB).values()) == {2}  # 2 + 2, no idle worker
    assert set(pack_sizes(jobs, workers=1, ram_bytes=256 * GB).values()) == {4}
    assert set(pack_sizes(jobs, workers=4, ram_bytes=256 * GB).values()) == {1}
