"""``roboaux train``: one job (or one pack of seeds) as a one-arm study named "train".

Going through the runner gives a single training everything a study has: its metrics land in
the run store with an attempt and provenance, a rerun resumes from the checkpoint or finds the
job done, and the progress bars are the same.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from roboaux_lab.commands.errors import clean_errors
from roboaux_lab.config import PROFILES, ConfigError, config_keys, make_config
from roboaux_lab.env_ids import env_spec
from roboaux_lab.studies.spec import Arm, StudySpec

STUDY = "train"


def parse_sets(values: list[str] | None) -> dict[str, Any]:
    """--set key=value pairs; values are TOML scalars or arrays (true, 0.01, ["tc", "caus"])."""
    import tomllib

    out: dict[str, Any] = {}
    for item in values or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ConfigError(f"--set {item!r}: expected key=value; keys: {', '.join(config_keys())}")
        try:
            out[key.strip()] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = raw  # a bare word is a string
    return out


@clean_errors
def train(
    env: Annotated[str, typer.Option(help="Gymnasium env id, e.g. HalfCheetah-v5.")] = "HalfCheetah-v5",
    aux: Annotated[
        str, typer.Option(help="Aux losses, comma-separated: tc,prop,caus,repeat,predict; '' = none.")
    ] = "",
    apply: Annotated[
        str, typer.Option(help="Which representation the aux losses train: actor, critic, both.")
    ] = "both",
    norm: Annotated[
        str | None,
        typer.Option(help="Normaliser: none, clip, initial, continuous (default: the profile's; sb3: none)."),
    ] = None,
    seed: Annotated[
        list[int] | None, typer.Option(help="Seed; repeat it to train several seeds as one pack.")
    ] = None,
    budget: Annotated[str, typer.Option(help="full (500 epochs), quick (50) or smoke (seconds).")] = "quick",
    epochs: Annotated[int | None, typer.Option(help="Override the budget's number of epochs.")] = None,
    profile: Annotated[
        str,
        typer.Option(help="thesis (text, bugs fixed), code (bug-compatible) or sb3 (SB3 DDPG's algorithm)."),
    ] = "thesis",
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Any config key=value (repeatable).")
    ] = None,
    db: Annotated[
        str | None, typer.Option(help="Run store URL (default: $ROBOAUX_DB, else db/roboaux.sqlite).")
    ] = None,
    runs_dir: Annotated[Path, typer.Option(help="Where job folders (checkpoints, replay) go.")] = Path(
        "runner"
    ),
    fresh: Annotated[bool, typer.Option(help="Ignore existing checkpoints and start over.")] = False,
) -> None:
    """Train one job (or one pack of seeds) with a progress bar; its metrics land in the run store
    (study "train"), and rerunning the same command resumes it or finds it done."""
    overrides = {
        "aux.losses": [a for a in aux.split(",") if a],
        "aux.apply_to": apply,
        "norm.name": norm if norm is not None else PROFILES.get(profile, {}).get("norm.name", "continuous"),
        **parse_sets(set_),
    }
    train_command(
        env=env,
        seeds=seed or [0],
        budget=budget,
        epochs=epochs,
        profile=profile,
        overrides=overrides,
        db=db,
        runs_dir=runs_dir,
        fresh=fresh,
        console=Console(),
    )


def arm_label(overrides: Mapping[str, Any]) -> str:
    """A readable, unique label: the overrides that differ from the defaults' values."""
    parts = []
    for key, value in sorted(overrides.items()):
        shown = ",".join(map(str, value)) if isinstance(value, list | tuple) else str(value)
        parts.append(f"{key}={shown or 'none'}")
    return " ".join(parts) or "defaults"


def train_spec(
    env: str, seeds: list[int], budget: str, profile: str, overrides: Mapping[str, Any], epochs: int | None
) -> StudySpec:
    arm_overrides = dict(overrides) | ({"loop.epochs": epochs} if epochs is not None else {})
    env_spec(env)  # an unknown env id fails here, before the store, a job folder or a progress bar
    for s in seeds:  # bad keys, values and names fail here, before any store or process exists
        make_config(profile=profile, budget=budget, overrides={**arm_overrides, "env.id": env, "seed": s})
    return StudySpec(
        name=STUDY,
        source="roboaux train",
        description="single trainings (roboaux train)",
        figures=(),
        envs=(env,),
        seeds=tuple(seeds),
        budget=budget,
        profile=profile,
        base={},
        arms=(Arm(arm_label(arm_overrides), arm_overrides),),
        declared_budget=budget,
    )


def train_command(
    *,
    env: str,
    seeds: list[int],
    budget: str,
    epochs: int | None,
    profile: str,
    overrides: dict[str, Any],
    db: str | None,
    runs_dir: Path,
    fresh: bool,
    console: Console,
) -> None:
    # the store, the runner and the trainer load only once a training really starts
    from roboaux_lab.commands.foreground import run_in_foreground
    from roboaux_lab.db import resolve_url
    from roboaux_lab.runner.options import RunOptions
    from roboaux_lab.train.job_dir import job_dir

    spec = train_spec(env, seeds, budget, profile, overrides, epochs)
    if fresh:  # start over from scratch: checkpoints and replay go, stored finished runs stay
        for s in seeds:
            cfg = make_config(
                profile=profile, budget=budget, overrides={**spec.arms[0].overrides, "env.id": env, "seed": s}
            )
            shutil.rmtree(job_dir(runs_dir, cfg), ignore_errors=True)
    options = RunOptions(workers=1, pack=len(seeds), runs_dir=runs_dir)
    run_in_foreground(spec, resolve_url(db), options, console, status_hint="roboaux study status --help")
