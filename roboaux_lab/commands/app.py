"""The root ``roboaux`` app: ``--version``, ``train``, ``worker``, and the ``study``, ``tune``, ``db``
and ``report`` groups."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from roboaux_lab.commands.db import db_app
from roboaux_lab.commands.report import report_app
from roboaux_lab.commands.study import study_app
from roboaux_lab.commands.train import train
from roboaux_lab.commands.tune import tune_app  # also adds `report tune`
from roboaux_lab.commands.worker import worker

app = typer.Typer(
    name="roboaux",
    help="Robotic auxiliary losses for DDPG: train, run studies, query the store, draw the thesis' figures.",
    rich_markup_mode="rich",
    context_settings={"help_option_names": ["-h", "--help"]},
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from roboaux_lab import __version__

        typer.echo(__version__)
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        # eager: handled before typer asks for a command, so `roboaux --version` alone works
        typer.Option("--version", help="Print the version and exit.", is_eager=True, callback=_print_version),
    ] = False,
) -> None:
    """roboaux-lab: reproduce the thesis' experiments and figures from your own runs."""


# Registration order is the order `roboaux --help` lists them in.
app.command()(train)
app.add_typer(study_app, name="study")
app.add_typer(tune_app, name="tune")
app.command()(worker)
app.add_typer(db_app, name="db")
app.add_typer(report_app, name="report")


def main() -> None:  # pragma: no cover - python -m roboaux_lab
    app(prog_name="roboaux", args=sys.argv[1:])
