"""The cost model: a member's arm factor on its env's rate; the projection model of bench/study.py
(a pack's run from its measured parts, then the schedule)."""

from __future__ import annotations

import pytest
from study_helpers import REPO_STUDIES

from roboaux_lab.studies import JobSpec, expand, load_study, with_overrides
from roboaux_lab.studies.cost import (
    AUX_EXTRA_LOSS,
    AUX_FACTORS,
    PACK_START_S,
    PackTiming,
    Rates,
    estimate,
    evaluations,
    member_seconds,
    pack_seconds,
    remaining_steps,
    schedule,
)


def _jobs(name: str, **overrides: object) -> list[JobSpec]:
    return expand(with_overrides(load_study(name, REPO_STUDIES), **overrides))  # type: ignore[arg-type]


def test_figure_5_s_arms_average_one_so_the_env_table_keeps_its_meaning() -> None:
    jobs = _jobs("individual-losses")
    for env in {j.env for j in jobs}:
        mine = [j for j in jobs if j.env == env]
        per_arm = {j.arm: member_seconds(j) for j in mine}
        assert len(per_arm) == len(AUX_FACTORS) == 6
        mean = sum(member_seconds(j) for j in mine) / len(mine)
        assert mean == pytest.approx(mine[0].env_steps * Rates({}).step_seconds(env), rel=1e-3)


def test_a_no_aux_pack_costs_less_than_a_repeat_pack_of_its_env_and_size() -> None:
    jobs = _jobs("individual-losses")
    for env in ("Ant-v5", "HalfCheetah-v5", "Humanoid-v5", "HumanoidStandup-v5"):
        none, repeat = ([j for j in jobs if j.env == env and j.arm == arm] for arm in ("no aux", "repeat"))
        assert len(none) == len(repeat) == 3
        cheap, dear = pack_seconds(none) - PACK_START_S, pack_seconds(repeat) - PACK_START_S
        assert cheap < 0.9 * dear  # measured 0.58 (HalfCheetah) to 0.74 (HumanoidStandup) of repeat's


def test_several_losses_cost_their_dearest_plus_a_little_per_further_loss() -> None:
    single = {j.arm: member_seconds(j) for j in _jobs("individual-losses", envs=["Humanoid-v5"], seeds=[0])}
    both = {j.arm: member_seconds(j) for j in _jobs("joint-losses", envs=["Humanoid-v5"], seeds=[0])}
    assert both["no aux"] == pytest.approx(single["no aux"])
    extras = [single[a] - single["no aux"] for a in ("tc", "prop", "caus", "repeat")]
    per_loss = AUX_EXTRA_LOSS * single["no aux"] / AUX_FACTORS["none"]  # the factor in seconds
    assert both["all"] == pytest.approx(single["no aux"] + max(extras) + 3 * per_loss)
    assert max(single.values()) < both["all"] < single["no aux"] + sum(extras)


def test_the_arm_factor_applies_on_top_of_a_store_rate() -> None:
    none, repeat = (
        j for j in _jobs("individual-losses", envs=["Ant-v5"], seeds=[0]) if j.arm in ("no aux", "repeat")
    )
    store = Rates({"Ant-v5": 1e-3})
    assert member_seconds(none, store) == pytest.approx(none.env_steps * 1e-3 * AUX_FACTORS["none"])
    ratio = member_seconds(repeat, store) / member_seconds(none, store)
    assert ratio == pytest.approx(member_seconds(repeat) / member_seconds(none))


def _trainer_rule(epochs: int, every: int) -> int:
    """PackTrainer._evaluate's condition, epoch by epoch."""
    return sum(1 for e in range(1, epochs + 1) if every and (e % every == 0 or e == epochs))


@pytest.mark.parametrize("epochs", [1, 9, 10, 11, 25, 500])
@pytest.mark.parametrize("every", [0, 1, 3, 10])
def test_evaluations_count_the_trainer_s_eval_epochs(epochs: int, every: int) -> None:
    assert evaluations(epochs, every) == _trainer_rule(epochs, every)


def test_the_full_budget_evaluates_50_times() -> None:
    assert evaluations(500, 10) == 50  # epochs 10, 20, ..., 500; the last is one of them
    assert evaluations(25, 10) == 3  # 10, 20 and the last, 25


def test_a_run_is_start_epoch_one_steady_epochs_evals_and_a_checkpoint_per_epoch() -> None:
    t = PackTiming(startup=5.0, first_epoch=10.0, steady_epoch=2.0, eval_pass=3.0, checkpoint=0.5)
    # 5 + 10 + 24 x 2 + 3 evaluations x 3 + 25 checkpoints x 0.5
    assert t.run_seconds(25, 10) == pytest.approx(84.5)
    assert t.run_seconds(1, 10) == pytest.approx(5 + 10 + 3 + 0.5)  # the last epoch evaluates
    assert t.run_seconds(3, 0) == pytest.approx(5 + 10 + 4 + 1.5)
    with pytest.raises(ValueError, match="at least 1 epoch"):
        t.run_seconds(0, 10)


def test_the_projection_is_the_makespan_of_the_runs_in_claim_order() -> None:
    big = PackTiming(startup=5.0, first_epoch=10.0, steady_epoch=4.0, eval_pass=0.0, checkpoint=0.0)
    small = PackTiming(startup=5.0, first_epoch=10.0, steady_epoch=1.0, eval_pass=0.0, checkpoint=0.0)
    runs = [p.run_seconds(11, 0) for p in (big, small, small, small)]  # 55, 25, 25, 25
    assert schedule(runs, 2) == 75  # 55 | 25 + 25 + 25: the last starts at 50, before 55
    assert schedule(runs, 1) == sum(runs)
    assert schedule(runs, 4) == max(runs)


def test_a_partly_trained_job_costs_what_it_has_left() -> None:
    job, other = _jobs("individual-losses", envs=["Ant-v5"], seeds=[0])[:2]
    epochs = job.config.loop.epochs
    assert remaining_steps(job) == job.env_steps
    assert remaining_steps(job, {job.hash: epochs // 2}) == job.env_steps // 2
    assert (
        remaining_steps(job, {job.hash: epochs + 7}) == 0
        and remaining_steps(job, {job.hash: -1}) == job.env_steps
    )
    half = {job.hash: epochs // 2}
    assert member_seconds(job, done=half) == pytest.approx(member_seconds(job) / 2)
    assert member_seconds(other, done=half) == member_seconds(other)  # another job's epochs: not its own
    full, resumed = estimate([[job, other]], 2), estimate([[job, other]], 2, done=half)
    assert resumed.env_steps == full.env_steps - job.env_steps // 2
    assert resumed.seconds == pytest.approx(full.seconds - member_seconds(job) / 2)
