"""Live progress of ``study run``: one bar for the study, one per running job (epoch, return, steps/s)."""

from __future__ import annotations

from collections.abc import Sequence
from types import TracebackType

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

from roboaux_lab.runner.jobs import JobView
from roboaux_lab.studies.expand import JobSpec

FINISHED = ("done", "diverged", "failed", "cancelled", "pruned", "stopped")
STYLE = {
    "succeeded": "green",
    "diverged": "yellow",
    "failed": "red",
    "lost": "magenta",
    "interrupted": "yellow",
    "cancelled": "dim",
    "pruned": "dim",
}


class ProgressDisplay:
    """A :class:`~roboaux_lab.runner.RunEvents` drawing rich progress bars; a context manager.

    The runner reports through that protocol and never imports this module.
    """

    def __init__(self, console: Console, study: str, total: int, max_retries: int) -> None:
        self.console, self.max_retries = console, max_retries
        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(bar_width=30),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            console=console,
        )
        self.study_task = self.progress.add_task(f"[bold]{study}[/] jobs", total=total, info="")
        self.tasks: dict[int, TaskID] = {}

    def __enter__(self) -> ProgressDisplay:
        self.progress.start()
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.progress.stop()

    def job_started(self, attempt_id: int, job: JobSpec, epoch: int) -> None:
        info = f"resumed after epoch {epoch}" if epoch else "starting"
        if attempt_id in self.tasks:
            self.progress.update(self.tasks[attempt_id], completed=epoch, info=info)
            return
        self.tasks[attempt_id] = self.progress.add_task(
            f"  {job.env} [cyan]{job.arm}[/] seed {job.seed}",
            total=job.config.loop.epochs,
            completed=epoch,
            info=info,
        )

    def job_epoch(self, attempt_id: int, epoch: int, ret: float, sps: float) -> None:
        task = self.tasks.get(attempt_id)
        if task is not None:
            self.progress.update(task, completed=epoch, info=f"return {ret:9.1f}  {sps:5.0f} steps/s")

    def job_ended(self, attempt_id: int, job: JobSpec, state: str, error: str | None) -> None:
        task = self.tasks.pop(attempt_id, None)
        if task is not None:
            self.progress.remove_task(task)
        style = STYLE.get(state, "white")
        if error and error.startswith(f"{state}: "):
            error = error[len(state) + 2 :]
        why = f": {error}" if error and state != "succeeded" else ""
        self.progress.console.print(f"[{style}]{state}[/] {job.label}{why}", highlight=False)

    def study_progress(self, views: Sequence[JobView]) -> None:
        states = [v.plan_state(self.max_retries) for v in views]
        done = sum(s in FINISHED for s in states)
        running = states.count("running")
        bad = {s: states.count(s) for s in ("diverged", "failed") if states.count(s)}
        info = ", ".join([f"{running} running", *(f"{n} {s}" for s, n in bad.items())])
        self.progress.update(self.study_task, completed=done, info=info)
