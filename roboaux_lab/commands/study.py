"""``roboaux study``: list, show, plan, run, submit, status and prune studies (thin commands).

Every command takes a study name from ``studies/`` or a path to a study file, and the overrides
``--env`` (repeatable or comma-separated), ``--seeds`` (0,1,2 or 0-4), ``--budget``, ``--profile``
and ``--set key=value`` (repeatable: base overrides, parsed as ``roboaux train --set``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from roboaux_lab.commands import remote_options as ro
from roboaux_lab.commands.errors import clean_errors
from roboaux_lab.commands.study_args import (  # the options' types and helpers, shared with `tune`
    Budget,
    Db,
    Env,
    Name,
    Pack,
    Profile,
    Retries,
    RunsDir,
    Seeds,
    Sets,
    StudiesDir,
    Workers,
    again_command,
    default_studies_dir,
    load,
    sizes_for,
    store_rates,
    store_url,
)
from roboaux_lab.studies.spec import StudySpec, load_study, study_files

study_app = typer.Typer(
    name="study",
    help="The thesis' experiments as declared grids, run on a pool of workers that survives crashes.",
    no_args_is_help=True,
    rich_markup_mode="rich",
)


clean = clean_errors  # known errors (store errors included) -> one red line, no traceback


@study_app.command("list")
@clean
def list_(studies_dir: StudiesDir = None) -> None:
    """The study files in studies/, with what they feed and their size."""
    from roboaux_lab.commands.study_output import list_table
    from roboaux_lab.studies.errors import StudyError
    from roboaux_lab.studies.sweep import sweep_files

    folder = studies_dir or default_studies_dir()
    rows: list[tuple[Path, StudySpec | Exception]] = []
    for path in study_files(folder):
        try:
            rows.append((path, load_study(path, folder)))
        except StudyError as e:
            rows.append((path, e))
    Console().print(list_table(rows) if rows else f"no study files in {folder}")
    if sweeps := [p.stem for p in sweep_files(folder)]:  # run by `roboaux tune`, not `study run`
        hint = "sweeps (roboaux tune list, roboaux tune run NAME)"
        Console(highlight=False).print(f"{hint}: {', '.join(sweeps)}")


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
    packs = plan_packs(jobs, sizes_for(jobs, workers, pack), workers)
    Console().print(study_output.show(spec, jobs, estimate(packs, workers, store_rates(store_url(db), jobs))))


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
    from roboaux_lab.runner.jobs import job_views, stored_epochs
    from roboaux_lab.studies import estimate, expand
    from roboaux_lab.studies.packs import plan_packs

    spec = load(name, env, seeds, budget, studies_dir, profile, set_)
    jobs, url = expand(spec), store_url(db)
    store = RunStore(url)
    views = job_views(store, jobs)
    done = stored_epochs(store, views)  # partly trained jobs cost what they have left
    sizes = sizes_for(jobs, workers, pack)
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
    cost = (
        estimate(plan_packs(todo, sizes, workers, done), workers, store_rates(url, jobs), done)
        if todo
        else None
    )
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
    hint = again_command("status", name, spec, budget)
    if remote is not None:  # workers elsewhere, started by Dask: commands/remote.py
        from roboaux_lab.commands.remote import run_remote_in_foreground

        run_remote_in_foreground(spec, store_url(db), options, remote, Console(), status_hint=hint)
        return
    run_in_foreground(spec, store_url(db), options, Console(), status_hint=hint)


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
    r = submit_study(spec, store_url(db), retries)
    from roboaux_lab.db.engine import display_name

    Console(highlight=False, soft_wrap=True).print(
        f"submitted [bold]{r.study}[/] to {display_name(r.url)}: {r.jobs} jobs, {r.new} new, "
        f"{r.present} already there; {r.runnable} to run; start workers: roboaux worker --db {r.url} "
        f"--study '{r.study}'; watch: {again_command('status', name, spec, budget)}"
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

    spec, url = load(name, env, seeds, budget, studies_dir, profile, set_), store_url(db)
    store = RunStore(url)
    views = job_views(store, expand(spec))
    try:
        run = running(store, views)
    except StoreNotFoundError:
        run = []
    again = again_command("run", name, spec, budget)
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
    result = prune_succeeded(job_views(RunStore(store_url(db)), expand(spec)), runs_dir)
    Console().print(
        f"pruned the replay of {result.jobs} succeeded jobs: {result.freed_bytes / 2**20:.1f} MiB freed"
    )
