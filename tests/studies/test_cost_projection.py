"""The projection model of bench/study.py: a pack's run from its measured parts, then the schedule."""

from __future__ import annotations

import pytest

from roboaux_lab.studies.cost import PackTiming, evaluations, schedule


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
