"""The end of a foreground run (``foreground.finish``, which ``remote`` shares): the summary, then
exit 1 with one red line when jobs failed for good, nothing more when none did."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import typer
from rich.console import Console
from study_helpers import write_study

from roboaux_lab.commands.foreground import finish
from roboaux_lab.runner.jobs import JobView
from roboaux_lab.studies import expand, load_study


def _views(tmp_path: Path, *states: str) -> list[JobView]:
    spec = load_study(write_study(tmp_path, "s", arms={"a": {}}, seeds=range(len(states))))
    return [JobView(job, state, ()) for job, state in zip(expand(spec), states, strict=True)]


def _console() -> Console:
    return Console(width=200, record=True, file=io.StringIO())


def test_a_run_without_failures_prints_the_summary_and_returns(tmp_path: Path) -> None:
    console = _console()
    finish(_views(tmp_path, "succeeded", "diverged"), 2, console, "`roboaux study status s`")
    out = console.export_text()
    assert "jobs: 1 diverged, 1 succeeded" in out and "failed" not in out


def test_failed_jobs_are_one_line_and_exit_1(tmp_path: Path) -> None:
    console = _console()
    with pytest.raises(typer.Exit) as stop:
        finish(_views(tmp_path, "failed", "succeeded", "failed"), 2, console, "`roboaux study status s`")
    assert stop.value.exit_code == 1
    out = console.export_text()
    assert "jobs: 2 failed, 1 succeeded" in out
    assert (
        "2 jobs failed: `roboaux study status s` shows the last error; "
        "the tracebacks are in the store and each job's log.txt" in out
    )
