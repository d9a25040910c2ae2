"""The runner's claims on a fresh store form exactly plan_packs' packs, in its order; the estimate's
claim order against the study order."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from runner_helpers import new_store
from study_helpers import REPO_STUDIES, THESIS_STUDIES

from roboaux_lab.runner.memory import pack_sizes
from roboaux_lab.runner.run import prepare_study
from roboaux_lab.studies import estimate, expand, load_study, with_overrides
from roboaux_lab.studies.cost import pack_seconds, schedule
from roboaux_lab.studies.packs import claim_order, key_packs, plan_packs

GB = 2**30


@pytest.mark.mujoco
@pytest.mark.parametrize(("cap", "ram"), [(None, 64 * GB), (4, 64 * GB), (None, 4 * GB)])
def test_claims_on_a_fresh_store_form_exactly_the_planned_packs(
    tmp_path: Path, cap: int | None, ram: int
) -> None:
    spec = with_overrides(load_study("individual-losses", REPO_STUDIES), budget="full")
    store = new_store(tmp_path)
    jobs = prepare_study(store, spec)
    sizes = pack_sizes(jobs, workers=2, cap=cap, ram_bytes=ram)
    planned = plan_packs(jobs, sizes)
    order = claim_order(planned)
    claims = []
    while got := store.claim_next(
        spec.store_name, f"w{len(claims) % 2}", os.getpid(), "h", pack_max=sizes, order=order
    ):
        claims.append([c.job_hash for c in got])
    assert claims == [[j.hash for j in p] for p in planned]
    assert len(claims) < len(jobs) or cap == 1 or ram == 4 * GB
    store.close()


@pytest.mark.parametrize("name", THESIS_STUDIES)
def test_costliest_first_balances_two_workers(name: str) -> None:
    jobs = expand(load_study(name, REPO_STUDIES))
    for size in (1, 2, 3, 5, 6, 18):
        sizes = {j.pack_key: size for j in jobs}
        costs = [pack_seconds(p) for p in key_packs(jobs, sizes)]  # in study order
        lpt = estimate(plan_packs(jobs, sizes), 2).seconds
        assert lpt <= max(sum(costs) / 2, max(costs)) * 4 / 3  # LPT's bound on the best split
        assert lpt <= schedule(costs, 2) + 1e-6, (name, size)
    if name == "joint-losses":  # 4 envs, one pack each: study order ends on HumanoidStandup alone
        sizes = {j.pack_key: 6 for j in jobs}
        costs = [pack_seconds(p) for p in key_packs(jobs, sizes)]
        # 0.90x at the measured table (bench/study.py): Standup + HalfCheetah | Humanoid + Ant
        assert estimate(plan_packs(jobs, sizes), 2).seconds < 0.95 * schedule(costs, 2)
