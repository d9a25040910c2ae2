"""The live progress of ``study run``: a bar for the study and one per running job."""

from __future__ import annotations

import io

from rich.console import Console
from study_helpers import REPO_STUDIES

from roboaux_lab.commands.progress import ProgressDisplay
from roboaux_lab.runner.jobs import job_views
from roboaux_lab.studies import expand, load_study, with_overrides


def test_one_bar_per_running_job_with_epoch_return_and_steps_per_second() -> None:
    spec = with_overrides(load_study("actor-critic", REPO_STUDIES), budget="smoke")
    jobs = expand(spec)
    out = io.StringIO()
    display = ProgressDisplay(Console(file=out, width=150), spec.store_name, len(jobs), max_retries=2)
    with display:
        display.study_progress(job_views(None, jobs))
        display.job_started(7, jobs[1], 0)
        display.job_started(8, jobs[2], 1)
        display.job_epoch(7, 2, -123.4, 456.0)
        bars = {t.description: t for t in display.progress.tasks}
        job_bar = bars["  Humanoid-v5 [cyan]actor[/] seed 0"]
        assert (job_bar.completed, job_bar.total) == (2, 3)
        assert job_bar.fields["info"] == "return    -123.4    456 steps/s"
        assert bars["  Humanoid-v5 [cyan]critic[/] seed 0"].fields["info"] == "resumed after epoch 1"
        study_bar = display.progress.tasks[0]
        assert (study_bar.completed, study_bar.total) == (0, 4) and study_bar.fields["info"] == "0 running"
        display.job_ended(7, jobs[1], "diverged", "non-finite actor or critic loss in epoch 2")
        display.job_ended(8, jobs[2], "lost", "lost: the worker process was killed by SIGKILL after epoch 2")
        assert len(display.progress.tasks) == 1  # the finished jobs' bars are gone
    text = out.getvalue()
    assert "diverged Humanoid-v5 actor seed 0: non-finite actor or critic loss in epoch 2" in text
    assert "lost Humanoid-v5 critic seed 0: the worker process was killed by SIGKILL" in text
