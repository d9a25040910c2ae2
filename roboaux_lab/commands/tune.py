"""``roboaux tune``: run a sweep (studies/*.toml with a [search]), see its trials, write its best.

Also ``roboaux report tune NAME`` (registered on the report group here, so that the report
commands' module stays as it is). Optuna's storage sits beside the run store
(:mod:`roboaux_lab.tune.storage`): ``optuna-dashboard`` reads it, ``tune status`` prints the command.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

from roboaux_lab.commands.errors import clean_errors
from roboaux_lab.commands.report import FormatOpt, OutOpt, _reported, _show, report_app
from roboaux_lab.commands.study import Db, RunsDir, StudiesDir, default_studies_dir
from roboaux_lab.studies.sweep import SweepSpec, load_sweep, sweep_files, with_budget

if TYPE_CHECKING:
    from roboaux_lab.tune import Executor

tune_app = typer.Typer(
    name="tune",
    help="Sweeps: tune config keys with Optuna (TPE, pruning on stored curves), trials as store jobs.",
    no_args_is_help=True,
    rich_markup_mode="rich",
)
Name = Annotated[str, typer.Argument(help="A sweep in studies/ (see `roboaux tune list`) or a sweep file.")]
Budget = Annotated[
    str | None,
    typer.Option(help="smoke, quick or full instead of the sweep's budget (its own Optuna study)."),
]
EXECUTORS = ("pool", "dask", "fake")


def load(name: str, budget: str | None, studies_dir: Path | None) -> SweepSpec:
    return with_budget(load_sweep(name, studies_dir or default_studies_dir()), budget)


def _url(db: str | None) -> str:
    from roboaux_lab.db import resolve_url

    return resolve_url(db)


def _quiet_optuna() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)  # the tuner prints its own lines


@tune_app.command("list")
@clean_errors
def list_(studies_dir: StudiesDir = None) -> None:
    """The sweep files in studies/: search keys, trials, envs and budget."""
    from roboaux_lab.studies.errors import StudyError

    folder = studies_dir or default_studies_dir()
    console = Console(highlight=False)
    for path in sweep_files(folder):
        try:
            s = load_sweep(path, folder)
        except StudyError as e:
            console.print(f"[bold]{path.stem}[/]  [red]invalid: {e}[/]")
            continue
        keys = ", ".join(d.key for d in s.search)
        grid = f"{', '.join(s.envs)} x {len(s.seeds)} seeds, budget {s.budget}"
        console.print(f"[bold]{s.name}[/]  {s.trials} trials of {keys}; {grid}")
        if s.description:
            console.print(f"    [dim]{s.description}[/]")
    if not sweep_files(folder):
        console.print(f"no sweep files in {folder}")


@tune_app.command()
@clean_errors
def run(
    name: Name,
    trials: Annotated[int | None, typer.Option(help="Trials in all (default: the sweep's `trials`).")] = None,
    budget: Budget = None,
    workers: Annotated[
        int, typer.Option(help="Local `roboaux worker` processes pulling the sweep's jobs; trials in flight.")
    ] = 2,
    db: Db = None,
    runs_dir: RunsDir = Path("runner"),
    retries: Annotated[int, typer.Option(help="Retries of a failed job (the runner's, not Optuna's).")] = 2,
    executor: Annotated[
        str,
        typer.Option(
            help="pool: --workers local `roboaux worker` processes; dask: --workers slots on --scheduler's "
            "Dask workers; fake: synthetic curves, no training (demos)."
        ),
    ] = "pool",
    scheduler: Annotated[
        str | None, typer.Option(help="The Dask scheduler, e.g. tcp://HOST:8786 (--executor dask).")
    ] = None,
    poll: Annotated[float, typer.Option(help="Seconds between looks at the store.", hidden=True)] = 2.0,
    studies_dir: StudiesDir = None,
) -> None:
    """Run (or resume) a sweep: trials in flight up to --workers, refilled as they end; Ctrl-C
    stops it and running it again re-attaches to its trials."""
    from roboaux_lab.commands import tune_output
    from roboaux_lab.tune import TuneError, Tuner
    from roboaux_lab.tune.results import load_results
    from roboaux_lab.tune.storage import dashboard_target

    if executor not in EXECUTORS:
        raise TuneError(f"--executor: unknown executor {executor!r}; valid: {', '.join(EXECUTORS)}")
    spec, url = load(name, budget, studies_dir), _url(db)
    _quiet_optuna()
    console = Console(highlight=False)
    ex = _executor(executor, spec, url, runs_dir, retries, workers, poll, scheduler)
    lines = tune_output.TrialLines(console)
    tuner = Tuner(spec, url, ex, trials=trials, parallel=workers, poll_s=poll, events=lines)
    try:
        with _sigterm_as_interrupt():
            tuner.run()
    finally:
        ex.close()  # on Ctrl-C or SIGTERM too: the runners record their attempts interrupted
    console.print(tune_output.status(load_results(spec, url), _where(url), dashboard_target(url)))


def _executor(
    kind: str,
    spec: SweepSpec,
    url: str,
    runs_dir: Path,
    retries: int,
    workers: int,
    poll: float,
    scheduler: str | None,
) -> Executor:
    from roboaux_lab.tune import FakeExecutor, TuneError

    if scheduler is not None and kind != "dask":
        raise TuneError(f"--scheduler is for --executor dask, not {kind}")
    if kind == "fake":
        from roboaux_lab.db import init_db
        from roboaux_lab.tune.fake import demo_curve

        init_db(url)
        return FakeExecutor(url, demo_curve, key=spec.objective.key, max_retries=retries)
    from roboaux_lab.commands.tune_pool import WorkersExecutor
    from roboaux_lab.runner.options import RunOptions, WorkerOptions
    from roboaux_lab.runner.run import check_run

    baseline = spec.study([spec.baseline])
    if kind == "dask":
        from roboaux_lab.commands.tune_dask import DaskExecutor

        run_options = RunOptions(workers=workers, runs_dir=runs_dir, max_retries=retries)
        return DaskExecutor(baseline, url, run_options, scheduler)
    check_run(baseline, url, RunOptions(workers=workers, runs_dir=runs_dir))
    options = WorkerOptions(
        url=url, runs_dir=runs_dir, study=spec.store_name, max_retries=retries, poll_s=min(poll, 5.0)
    )
    return WorkersExecutor(options, workers)  # envs the trainer can drive and the store made: above


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (kill, a service manager) stops the tuner as Ctrl-C does: its trials stay RUNNING in
    Optuna's storage, and the next `tune run` re-attaches to them."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _where(url: str) -> str:
    from roboaux_lab.db.engine import display_name

    return display_name(url)


@tune_app.command()
@clean_errors
def status(
    name: Name,
    budget: Budget = None,
    db: Db = None,
    jobs: Annotated[
        bool, typer.Option("--jobs", help="Each trial's job hashes too (a wide column).")
    ] = False,
    studies_dir: StudiesDir = None,
) -> None:
    """Every trial: state, value, a column per searched key, epochs trained (--jobs: the job
    hashes); why trials failed or were pruned; the baseline; the best."""
    from roboaux_lab.commands import tune_output
    from roboaux_lab.tune.results import load_results
    from roboaux_lab.tune.storage import dashboard_target

    spec, url = load(name, budget, studies_dir), _url(db)
    Console(highlight=False).print(
        tune_output.status(load_results(spec, url), _where(url), dashboard_target(url), jobs=jobs)
    )


@tune_app.command()
@clean_errors
def best(
    name: Name,
    write: Annotated[Path, typer.Option(help="The study file to write, e.g. studies/NAME-best.toml.")],
    seeds: Annotated[
        str | None, typer.Option(help="Seeds of the study: 0,1,2 or 0-9 (default: the sweep's).")
    ] = None,
    budget: Budget = None,
    db: Db = None,
    studies_dir: StudiesDir = None,
) -> None:
    """Write the best trial as a study (best vs the defaults vs no aux) that `study run` takes as is."""
    from roboaux_lab.studies.validate import parse_seed_text, parse_seeds
    from roboaux_lab.tune.best import write_best
    from roboaux_lab.tune.results import load_results

    spec, url = load(name, budget, studies_dir), _url(db)
    chosen = parse_seeds(parse_seed_text(seeds), "--seeds") if seeds else None
    path = write_best(spec, load_results(spec, url), write, chosen)
    console = Console(highlight=False)
    console.print(f"wrote {path}: run it with `roboaux study run {path}`")
    reused = sorted(set(chosen or spec.seeds) & set(spec.seeds))
    if reused:  # the best trial was picked on these seeds: its score there is biased upward
        fresh = max(spec.seeds) + 1
        console.print(
            f"note: seeds {', '.join(map(str, reused))} are the sweep's own: the best trial won on them, "
            f"so its score there is optimistic (winner's curse); seeds the sweep never saw, e.g. "
            f"--seeds {fresh}-{fresh + 4}, check it honestly",
            style="dim",
        )


@report_app.command("tune")
@clean_errors
@_reported  # inside: nothing to draw is exit 1 there, before clean_errors' exit 2
def report_tune(
    name: Name,
    budget: Budget = None,
    db: Db = None,
    fmt: FormatOpt = None,
    out: OutOpt = Path("reports"),
    studies_dir: StudiesDir = None,
) -> None:
    """A sweep's optimisation history, parameter importances and the intermediate curves of pruned
    vs completed trials (reports/tune-NAME.png)."""
    from roboaux_lab.reports.tune import tune_figure
    from roboaux_lab.tune.results import load_results

    spec = load(name, budget, studies_dir)
    _show(tune_figure(load_results(spec, _url(db)), out, fmt or ["png"]))
