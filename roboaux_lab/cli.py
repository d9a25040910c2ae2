"""The ``roboaux`` command line: thin commands over importable functions."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from roboaux_lab.config import ConfigError, config_keys
from roboaux_lab.db.cli import db_app
from roboaux_lab.errors import clean_errors, err
from roboaux_lab.reports.cli import report_app
from roboaux_lab.studies.cli import study_app

app = typer.Typer(
    name="roboaux",
    help="Robotic auxiliary losses for DDPG: train, run studies, query the store, draw the thesis' figures.",
    rich_markup_mode="rich",
    context_settings={"help_option_names": ["-h", "--help"]},
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
__all__ = ["app", "clean_errors", "err", "main"]


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", help="Print the version and exit.")] = False,
) -> None:
    """roboaux-lab: reproduce the thesis' experiments and figures from your own runs."""
    if version:
        from roboaux_lab import __version__

        typer.echo(__version__)
        raise typer.Exit()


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


@app.command()
@clean_errors
def train(
    env: Annotated[str, typer.Option(help="Gymnasium env id, e.g. HalfCheetah-v5.")] = "HalfCheetah-v5",
    aux: Annotated[
        str, typer.Option(help="Aux losses, comma-separated: tc,prop,caus,repeat,predict; '' = none.")
    ] = "",
    apply: Annotated[
        str, typer.Option(help="Which representation the aux losses train: actor, critic, both.")
    ] = "both",
    norm: Annotated[str, typer.Option(help="Normaliser: none, clip, initial, continuous.")] = "continuous",
    seed: Annotated[
        list[int] | None, typer.Option(help="Seed; repeat it to train several seeds as one pack.")
    ] = None,
    budget: Annotated[str, typer.Option(help="full (500 epochs), quick (50) or smoke (seconds).")] = "quick",
    epochs: Annotated[int | None, typer.Option(help="Override the budget's number of epochs.")] = None,
    profile: Annotated[
        str, typer.Option(help="thesis (text, bugs fixed) or code (bug-compatible).")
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
    from roboaux_lab.runner.train_one import train_command

    overrides = {
        "aux.losses": [a for a in aux.split(",") if a],
        "aux.apply_to": apply,
        "norm.name": norm,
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


# Sub-commands live with their parts.
app.add_typer(study_app, name="study")
app.add_typer(db_app, name="db")
app.add_typer(report_app, name="report")


def main() -> None:  # pragma: no cover - python -m roboaux_lab
    app(prog_name="roboaux", args=sys.argv[1:])
