"""What every ``roboaux study`` command takes (the study name, its overrides, the store), and the
helpers they share: loading a study with the command line's overrides, the command that addresses
the same store study again, pack sizes and measured rates."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from roboaux_lab.commands.train import parse_sets
from roboaux_lab.config import PROFILES
from roboaux_lab.studies.overriding import with_overrides
from roboaux_lab.studies.spec import StudySpec, load_study
from roboaux_lab.studies.store_names import run_flags
from roboaux_lab.studies.validate import parse_seed_text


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


def again_command(verb: str, name: str, spec: StudySpec, budget: str | None) -> str:
    """The command that addresses the same store study (e.g. ``roboaux study run NAME --budget B``)."""
    flags = run_flags(spec.store_name)
    if budget and "--budget" not in flags:  # --budget as typed, even the file's own
        flags = f"--budget {budget} {flags}".strip()
    return f"roboaux study {verb} {name}" + (f" {flags}" if flags else "")


def store_url(db: str | None) -> str:
    from roboaux_lab.db import resolve_url

    return resolve_url(db)


def sizes_for(jobs: list[Any], workers: int, pack: int | None) -> dict[str, int]:
    from roboaux_lab.runner.memory import pack_sizes

    return pack_sizes(jobs, workers, pack)


def store_rates(url: str, jobs: list[Any]) -> Any:
    """Per-env rates measured in the store from these jobs' trained epochs; the table elsewhere.
    Each measured member's steps count at its arm's factor, so the rate is the factor-1 member's
    that member_seconds scales (a store of no-aux runs alone does not make aux arms look cheap)."""
    from roboaux_lab.db import RunStore, StoreError
    from roboaux_lab.studies.cost import Rates, aux_factor, store_step_seconds

    def weight(cfg: dict[str, Any]) -> float:
        return aux_factor(cfg["aux"]["losses"])

    try:
        with RunStore(url) as store:
            measured = store.member_rates([j.hash for j in jobs], weight)
    except StoreError:  # no database yet: nothing measured
        measured = {}
    return Rates({e: store_step_seconds(r.seconds, r.packs, r.weighted_steps) for e, r in measured.items()})
