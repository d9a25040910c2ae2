"""plan_packs: each key's jobs cut in study order, packs costliest first; the estimate's schedule."""

from __future__ import annotations

import pytest
from study_helpers import REPO_STUDIES

from roboaux_lab.studies import JobSpec, estimate, expand, load_study, with_overrides
from roboaux_lab.studies.cost import MEMBER_EPOCH_S, PACK_START_S, Rates, pack_seconds, schedule
from roboaux_lab.studies.packs import claim_order, plan_packs


def _jobs(name: str = "individual-losses", **overrides: object) -> list[JobSpec]:
    return expand(with_overrides(load_study(name, REPO_STUDIES), **overrides))  # type: ignore[arg-type]


def test_every_job_is_in_exactly_one_pack_of_one_key_within_its_size() -> None:
    jobs = _jobs()
    sizes = {j.pack_key: {"Ant-v5": 4, "HalfCheetah-v5": 18}.get(j.env, 5) for j in jobs}
    packs = plan_packs(jobs, sizes)
    assert sorted(j.hash for p in packs for j in p) == sorted(j.hash for j in jobs)
    assert all(len({j.pack_key for j in p}) == 1 and len(p) <= sizes[p[0].pack_key] for p in packs)
    shapes = sorted((p[0].env, len(p)) for p in packs)
    assert shapes.count(("HalfCheetah-v5", 18)) == 1  # all 6 arms x 3 seeds of an env in one pack
    assert [n for env, n in shapes if env == "Ant-v5"] == [2, 4, 4, 4, 4]
    # within a pack, members keep study order
    assert all([j.position for j in p] == sorted(j.position for j in p) for p in packs)


def test_packs_come_costliest_first_and_a_missing_key_packs_one() -> None:
    jobs = _jobs()
    packs = plan_packs(jobs, {j.pack_key: 3 for j in jobs})
    costs = [pack_seconds(p) for p in packs]
    assert costs == sorted(costs, reverse=True)
    costliest = max(MEMBER_EPOCH_S, key=MEMBER_EPOCH_S.__getitem__)
    assert packs[0][0].env == costliest != jobs[0].env  # not the study order
    assert all(len(p) == 1 for p in plan_packs(jobs, {}))
    with pytest.raises(ValueError, match="pack size"):
        plan_packs(jobs, {jobs[0].pack_key: 0})


def test_claim_order_lists_each_pack_contiguously() -> None:
    jobs = _jobs(envs=["HalfCheetah-v5"], budget="smoke")
    packs = plan_packs(jobs, {jobs[0].pack_key: 4})
    assert [len(p) for p in packs] == [4, 4, 4, 4, 2]
    order = claim_order(packs)
    assert order[:4] == tuple(j.hash for j in jobs[:4])  # equal costs: study order
    assert order[-2:] == tuple(j.hash for j in jobs[-2:])


def test_schedule_starts_each_pack_on_the_first_free_worker() -> None:
    assert schedule([5, 3, 3, 1], 2) == 6  # 5 | 3 + 3: the 1 goes after the 5
    assert schedule([1, 3, 3, 5], 2) == 8  # 1 + 3 | 3 + 5: cheapest first ends on the 5
    assert schedule([4, 4], 1) == 8 and schedule([], 2) == 0


def test_the_estimate_uses_measured_rates_where_given() -> None:
    jobs = _jobs(envs=["HalfCheetah-v5", "Ant-v5"], budget="smoke")
    packs = plan_packs(jobs, {j.pack_key: 18 for j in jobs})
    table = estimate(packs, workers=2)
    assert table.packs == (("Ant-v5", 18), ("HalfCheetah-v5", 18))
    steps = jobs[0].env_steps * 18
    want = PACK_START_S + steps * MEMBER_EPOCH_S["Ant-v5"] / 2000
    assert table.seconds == pytest.approx(want)
    fast = Rates({"Ant-v5": 1e-4})
    measured = estimate(packs, workers=2, rates=fast)
    assert measured.rates.source("Ant-v5") == "store" and measured.rates.source("HalfCheetah-v5") == "table"
    ant, cheetah = (pack_seconds(p, fast) for p in packs)
    assert measured.seconds == pytest.approx(max(ant, cheetah))
