"""``study run --executor dask|slurm|pbs`` in the foreground: the local pool's progress bars and
summary, fed from the store, while Dask runs ``roboaux worker`` elsewhere."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rich.console import Console
from rich.markup import escape

from roboaux_lab.db.engine import display_name
from roboaux_lab.studies.spec import StudySpec

if TYPE_CHECKING:
    from roboaux_lab.runner.executors import RemoteOptions
    from roboaux_lab.runner.options import RunOptions


def run_remote_in_foreground(
    spec: StudySpec,
    url: str,
    options: RunOptions,
    remote: RemoteOptions,
    console: Console,
    status_hint: str,
) -> None:
    """Run a study on remote workers with live progress and a summary; exit 1 if jobs failed for good."""
    from roboaux_lab.commands.foreground import finish
    from roboaux_lab.commands.progress import ProgressDisplay
    from roboaux_lab.runner.executors import open_remote
    from roboaux_lab.studies.expand import expand

    def say(line: str) -> None:
        console.print(f"[yellow]note[/]: {escape(line)}")

    with open_remote(spec, url, options, remote, say) as run:  # bad input fails here, before the bars
        n = len(expand(spec))
        console.print(
            f"[bold]{spec.store_name}[/]: {n} jobs on {options.workers} worker slots ({run.where}); "
            f"store {display_name(url)}; job folders in {options.runs_dir}/"
        )
        with ProgressDisplay(console, spec.store_name, n, options.max_retries) as display:
            result = run.run(display)
    finish(result.views, options.max_retries, console, status_hint)
