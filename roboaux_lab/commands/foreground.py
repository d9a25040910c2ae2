"""A study run in the foreground: live progress bars, then a summary (``study run`` and ``train``)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.markup import escape

from roboaux_lab.studies.spec import StudySpec

if TYPE_CHECKING:
    from roboaux_lab.runner.jobs import JobView
    from roboaux_lab.runner.options import RunOptions


def run_in_foreground(
    spec: StudySpec, url: str, options: RunOptions, console: Console, status_hint: str
) -> None:
    """Run a study with live progress bars and a summary; exit 1 if jobs failed for good."""
    # torch and the runner load here, not when the CLI starts (`roboaux report` never needs them)
    from roboaux_lab.agent import kernels
    from roboaux_lab.runner import run_study

    with warnings.catch_warnings():  # said once here, as a line, not as a warning per worker
        warnings.simplefilter("ignore")
        kernels.library()  # a bad ROBOAUX_KERNELS fails here; built once, before the workers load it
    if (why := kernels.unavailable()) is not None:
        console.print(f"[yellow]note[/]: {escape(why)}")
    from roboaux_lab.commands.progress import ProgressDisplay
    from roboaux_lab.runner.run import check_run

    check_run(spec, url, options)  # bad options, envs or store fail here, before any progress is drawn

    from roboaux_lab.studies.expand import expand

    n = len(expand(spec))  # arms that share a job (a normaliser that cannot act) count it once
    plural = "s" if options.workers > 1 else ""
    console.print(
        f"[bold]{spec.store_name}[/]: {n} jobs on {options.workers} worker{plural}; store {url}; "
        f"job folders in {options.runs_dir}/"
    )
    with ProgressDisplay(console, spec.store_name, n, options.max_retries) as display:
        result = run_study(spec, url, options, display)
    finish(result.views, options.max_retries, console, status_hint)


def finish(views: Sequence[JobView], max_retries: int, console: Console, status_hint: str) -> None:
    """The end of a foreground run (local or remote): the summary; exit 1 if jobs failed for good."""
    from roboaux_lab.commands import study_output

    console.print(study_output.summary(views, max_retries))
    failed = [v for v in views if v.state == "failed"]
    if failed:
        console.print(
            f"[red]{len(failed)} jobs failed[/]: {status_hint} shows the last error; "
            "the tracebacks are in the store and each job's log.txt"
        )
        raise typer.Exit(1)
