"""``roboaux study``: list, show, plan, run, status and prune studies (thin commands).

Every command takes a study name from ``studies/`` or a path to a study file, and the overrides
``--env`` (repeatable or comma-separated), ``--seeds`` (0,1,2 or 0-4), ``--budget``, ``--profile``
and ``--set key=value`` (repeatable: base overrides, parsed as ``roboaux train --set``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from roboaux_lab.commands import remote_options as ro
from roboaux_lab.commands.errors import clean_errors
from roboaux_lab.commands.train import parse_sets
from roboaux_lab.config import PROFILES
from roboaux_lab.studies.overriding import with_overrides
from roboaux_lab.studies.spec import StudySpec, load_study, study_files
from roboaux_lab.studies.store_names import run_flags
from roboaux_lab.studies.validate import parse_seed_text

study_app = typer.Typer(
    name="study",
    help="The thesis' experiments as declared grids, run on a pool of workers that survives crashes.",
    no_args_is_help=True,
    rich_markup_mode="rich",
)


clean = clean_errors  # known errors (store errors included) -> one red line, no traceback


def default_studies_dir() -> Path:
    """./studies, or the studies folder of the source tree this package is installed from."""
    here = Path("studies")
    repo = Path(__file__).resolve().parents[2] / "studies"  # roboaux_lab/commands/ -> the repo
    return here if here.is_dir() or not repo.is_dir() else repo


Name = Annotated[str, typer.Argument(help="A study in studies/ (see `roboaux study list`) or a study file.")]
Env = Annotated[
    list[str] | None, typer.Option("--env", help="Envs instead of the study's (repeat or comma-separate).")
]
Seeds = Annotated[str | None, typer.Option(help="Seeds instead of the study's: 0,1,2 or 0-4.")]
Budget = Annotated[str | None, typer.Option(help="smoke, quick or full instead of the study's budget.")]
Profile = Annotated[
    str | None,
    typer.Option(help=f"Fidelity profile instead of the study's: {', '.join(PROFILES)} (docs/fidelity.md)."),
]
Sets = Annotated[
    list[str] | None,
    typer.Option(
        "--set", help="A base config key=value for every arm (repeatable), as `roboaux train --set`."
    ),
]
Db = Annotated[
    str | None,
    typer.Option("--db", help="Store URL or SQLite path (default $ROBOAUX_DB, then db/roboaux.sqlite)."),
]
Workers = Annotated[int, typer.Option(help="Worker processes.")]
Pack = Annotated[
    int | None,
    typer.Option(help="Most jobs per pack (default: all jobs that may share one, bounded by memory)."),
]
Retries = Annotated[int, typer.Option(help="Retries of a failed job.")]
RunsDir = Annotated[Path, typer.Option(help="Where job folders (log, checkpoints, replay) go.")]
StudiesDir = Annotated[Path | None, typer.Option(help="Where study names are looked up.", hidden=True)]


def load(
    name: str,
    env: list[str] | None = None,
    seeds: str | None = None,
    budget: str | None = None,
    studies_dir: Path | None = None,
    profile: str | None = None,
    sets: list[str] | None = None,
) -> StudySpec:
    """The study with the command line's overrides, validated."""
    spec = load_study(name, studies_dir or default_studies_dir())
    envs = [e.strip() for item in env for e in item.split(",") if e.strip()] if env else None
    return with_overrides(
        spec,
        envs=envs,
        seeds=parse_seed_text(seeds) if seeds else None,
        budget=budget,
        profile=profile,
        sets=parse_sets(sets) if sets else None,
    )


def _again(verb: str, name: str, spec: StudySpec, budget: str | None) -> str:
    """The command that addresses the same store study (e.g. ``roboaux study run NAME --budget B``)."""
    flags = run_flags(spec.store_name)
    if budget and "--budget" not in flags:  # --budget as typed, even the file's own
        flags = f"--budget {budget} {flags}".strip()
    return f"roboaux study {verb} {name}" + (f" {flags}" if flags else "")


def _url(db: str | None) -> str:
    from roboaux_lab.db import resolve_url

    return resolve_url(db)


def _sizes(jobs: list[Any], workers: int, pack: int | None) -> dict[str, int]:
    from roboaux_lab.runner.memory import pack_sizes

    return pack_sizes(jobs, workers, pack)


def _rates(url: str, jobs: list[Any]) -> Any:
    """Per-env rates measured in the store from these jobs' trained epochs; the table elsewhere."""
    from roboaux_lab.db import RunStore, StoreError
    from roboaux_lab.studies.cost import Rates, store_step_seconds

    try:
        with RunStore(url) as store:
            measured = store.member_rates([j.hash for j in jobs])
    except StoreError:  # no database yet: nothing measured
        measured = {}
    return Rates({env: store_step_seconds(r.seconds, r.packs, r.member_steps) for env, r in measured.items()})


@study_app.command("list")
@clean
def list_(studies_dir: StudiesDir = None) -> None:
    """The study files in studies/, with what they feed and their size."""
    from roboaux_lab.commands.study_output import list_table
    from roboaux_lab.studies.errors import StudyError

    folder = studies_dir or default_studies_dir()
    rows: list[tuple[Path, StudySpec | Exception]] = []
    for path in study_files(folder):
        try:
            rows.append((path, load_study(path, folder)))
        except StudyError as e:
            rows.append((path, e))
    Console().print(list_table(rows) if rows else f"no study files in {folder}")


@study_app.command()
@clean
def show(
    name: Name,
    env: Env = None,
    seeds: Seeds = None,
    budget: Budget = None,
    profile: Profile = None,
    set_: Sets = None,
    db: Db = None,
    workers: Workers = 2,
    pack: Pack = None,
    studies_dir: StudiesDir = None,
) -> None:
    """Arms x envs x seeds, the job count, the packs and an estimated cost (rates measured in the
    store where it has trained epochs of these jobs, else the calibrated table)."""
    from roboaux_lab.commands import study_output
    from roboaux_lab.studies import estimate, expand
    from roboaux_lab.studies.packs import plan_packs

    spec = load(name, env, seeds, budget, studies_dir, profile, set_)
    jobs = expand(spec)
    packs = plan_packs(jobs, _sizes(jobs, workers, pack))
    Console().print(study_output.show(spec, jobs, estimate(packs, workers, _rates(_url(db), jobs))))


@study_app.command()
@clean
def plan(
    name: Name,
    env: Env = None,
    seeds: Seeds = None,
    budget: Budget = None,
    profile: Profile = None,
    set_: Sets = None,
    db: Db = None,
    workers: Workers = 2,
    pack: Pack = None,
    retries: Retries = 2,
    studies_dir: StudiesDir = None,
) -> None:
    """Dry run: per cell, the jobs new / done / running / failed, and what `study run` would run."""
    from roboaux_lab.commands import study_output
    from roboaux_lab.db import RunStore
    from roboaux_lab.runner.jobs import job_views
    from roboaux_lab.studies import estimate, expand
    from roboaux_lab.studies.packs import plan_packs

    spec = load(name, env, seeds, budget, studies_dir, profile, set_)
    jobs, url = expand(spec), _url(db)
    store = RunStore(url)
    views = job_views(store, jobs)
    sizes = _sizes(jobs, workers, pack)
    todo = [v.job for v in views if v.runnable(retries)]
    console = Console()
    console.print(f"[bold]{spec.store_name}[/] against {url}")
    changed = study_output.changed_since_last_run(store, spec)
    if changed:
        console.print(
            f"[yellow]note[/]: {', '.join(changed)} changed since the study last ran; the jobs of "
            "the old version stay in the store under this study"
        )
    console.print(study_output.plan_table(views, retries, [a.label for a in spec.arms]))
    cost = estimate(plan_packs(todo, sizes), workers, _rates(url, jobs)) if todo else None
    console.print(study_output.plan_summary(views, retries, cost))


@study_app.command()
@clean
def run(
    name: Name,
    budget: Budget = None,
    profile: Profile = None,
    set_: Sets = None,
    workers: Workers = 2,
    pack: Pack = None,
    env: Env = None,
    seeds: Seeds = None,
    db: Db = None,
    runs_dir: RunsDir = Path("runner"),
    retries: Retries = 2,
    prune: Annotated[bool, typer.Option(help="Delete each job's replay files when it succeeds.")] = False,
    studies_dir: StudiesDir = None,
    executor: ro.Executor = "local",
    scheduler: ro.Scheduler = None,
    idle_exit: ro.IdleExit = None,
    job_cores: ro.JobCores = None,
    job_memory: ro.JobMemory = None,
    walltime: ro.Walltime = None,
    partition: ro.Partition = None,
    account: ro.Account = None,
    job_directive: ro.Directive = None,
    job_prologue: ro.Prologue = None,
    interface: ro.Interface = None,
) -> None:
    """Run (or resume) every job of a study on a pool of workers, with live progress.

    Finished jobs are skipped, so running the same command again is how a study resumes.
    """
    from roboaux_lab.commands.foreground import run_in_foreground
    from roboaux_lab.runner import RunOptions

    remote = ro.remote_from_cli(
        executor, scheduler, idle_exit, job_cores, job_memory, walltime, partition, account,
        job_directive, job_prologue, interface,
    )  # fmt: skip
    spec = load(name, env, seeds, budget, studies_dir, profile, set_)
    options = RunOptions(workers=workers, pack=pack, runs_dir=runs_dir, max_retries=retries, prune=prune)
    hint = _again("status", name, spec, budget)
    if remote is not None:  # workers elsewhere, started by Dask: commands/remote.py
        from roboaux_lab.commands.remote import run_remote_in_foreground

        run_remote_in_foreground(spec, _url(db), options, remote, Console(), status_hint=hint)
        return
    run_in_foreground(spec, _url(db), options, Console(), status_hint=hint)


@study_app.command()
@clean
def submit(
    name: Name,
    budget: Budget = None,
    profile: Profile = None,
    set_: Sets = None,
    env: Env = None,
    seeds: Seeds = None,
    db: Db = None,
    retries: Retries = 2,
    studies_dir: StudiesDir = None,
) -> None:
    """Put the study's jobs in the store and return: `roboaux worker` processes anywhere run them.

    Jobs are deduped by config hash (a job another study already has is not added twice, and a
    finished one never runs again); the store is created or migrated if needed.
    """
    from roboaux_lab.runner import submit_study

    spec = load(name, env, seeds, budget, studies_dir, profile, set_)
    r = submit_study(spec, _url(db), retries)
    from roboaux_lab.db.engine import display_name

    Console(highlight=False, soft_wrap=True).print(
        f"submitted [bold]{r.study}[/] to {display_name(r.url)}: {r.jobs} jobs, {r.new} new, "
        f"{r.present} already there; {r.runnable} to run; start workers: roboaux worker --db {r.url} "
        f"--study '{r.study}'; watch: {_again('status', name, spec, budget)}"
    )


@study_app.command()
@clean
def status(
    name: Name,
    env: Env = None,
    seeds: Seeds = None,
    budget: Budget = None,
    profile: Profile = None,
    set_: Sets = None,
    db: Db = None,
    retries: Retries = 2,
    studies_dir: StudiesDir = None,
) -> None:
    """Counts by state, each running job's epoch and heartbeat age, an ETA and the last error."""
    from roboaux_lab.commands import study_output
    from roboaux_lab.db import RunStore, StoreNotFoundError
    from roboaux_lab.runner.jobs import job_views, running
    from roboaux_lab.studies import expand

    spec, url = load(name, env, seeds, budget, studies_dir, profile, set_), _url(db)
    store = RunStore(url)
    views = job_views(store, expand(spec))
    try:
        run = running(store, views)
    except StoreNotFoundError:
        run = []
    again = _again("run", name, spec, budget)
    Console().print(study_output.status(spec.store_name, url, views, run, retries, again))


@study_app.command("prune")
@clean
def prune_(
    name: Name,
    env: Env = None,
    seeds: Seeds = None,
    budget: Budget = None,
    profile: Profile = None,
    set_: Sets = None,
    db: Db = None,
    runs_dir: RunsDir = Path("runner"),
    studies_dir: StudiesDir = None,
) -> None:
    """Delete the replay files (runner/<job>/replay/*.bin) of the study's succeeded jobs."""
    from roboaux_lab.db import RunStore
    from roboaux_lab.runner import job_views, prune_succeeded
    from roboaux_lab.studies import expand

    spec = load(name, env, seeds, budget, studies_dir, profile, set_)
    result = prune_succeeded(job_views(RunStore(_url(db)), expand(spec)), runs_dir)
    Console().print(
        f"pruned the replay of {result.jobs} succeeded jobs: {result.freed_bytes / 2**20:.1f} MiB freed"
    )
