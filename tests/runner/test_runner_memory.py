"""The default pack size: an arm's seeds, bounded by a memory estimate; and the store views behind plan."""

from __future__ import annotations

import pytest
from study_helpers import REPO_STUDIES

from roboaux_lab.runner.jobs import job_views, runnable_packs
from roboaux_lab.runner.memory import MEMBER_OVERHEAD_BYTES, default_pack_size, member_bytes
from roboaux_lab.studies import expand, load_study, with_overrides

GB = 2**30


@pytest.mark.mujoco
def test_a_full_humanoid_member_costs_its_replay_plus_overhead() -> None:
    (job,) = [j for j in expand(load_study("actor-critic", REPO_STUDIES)) if j.arm == "no aux"]
    # 500 x 20 x 100 = 1e6 rows of (348 obs + 17 act + 8) float32
    assert member_bytes(job.config, 348, 17) == 1_000_000 * 373 * 4 + MEMBER_OVERHEAD_BYTES


@pytest.mark.mujoco
def test_packs_are_the_seeds_of_an_arm_unless_memory_is_short() -> None:
    jobs = expand(load_study("individual-losses", REPO_STUDIES))
    assert default_pack_size(jobs, workers=2, ram_bytes=64 * GB) == 3  # never more than an arm's seeds
    assert default_pack_size(jobs, workers=2, ram_bytes=8 * GB) == 1  # 2.8 GB per worker: one Humanoid
    assert default_pack_size(jobs, workers=1, ram_bytes=8 * GB) == 3
    smoke = expand(with_overrides(load_study("individual-losses", REPO_STUDIES), budget="smoke"))
    assert default_pack_size(smoke, workers=2, ram_bytes=8 * GB) == 3  # a smoke replay is tiny


def test_runnable_packs_counts_claims() -> None:
    jobs = expand(load_study("joint-losses", REPO_STUDIES))
    views = job_views(None, jobs)
    assert runnable_packs(views, pack=3, max_retries=2) == 8
    assert runnable_packs(views, pack=2, max_retries=2) == 16
    assert all(v.plan_state(2) == "new" for v in views)
