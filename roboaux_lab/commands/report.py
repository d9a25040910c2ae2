"""``roboaux report``: the thesis' figures and tables from your own runs.

:mod:`roboaux_lab.commands.app` attaches it with ``app.add_typer(report_app, name="report")``.
Commands are thin: they call :mod:`roboaux_lab.reports.make` / :mod:`roboaux_lab.reports.index` and
print what was written and what is missing. Exit codes: 0 written; 1 nothing at all could be drawn
(an empty store, a study with no finished runs); 2 bad input (unknown key, band, format, env).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from roboaux_lab.commands.errors import clean_errors
from roboaux_lab.reports.errors import ReportError

report_app = typer.Typer(
    help="Draw the thesis' figures 1-8, table 1 and the 'does it help?' statistics from the run store.",
    no_args_is_help=True,
)
out_console = Console(soft_wrap=True, highlight=False)
err_console = Console(stderr=True, soft_wrap=True, highlight=False)
F = TypeVar("F", bound=Callable[..., Any])

DEFAULT_KEY = "rollout/return_history"
StudyOpt = Annotated[
    str | None, typer.Option("--study", help="Study to read (default: the figure's own study).")
]
DbOpt = Annotated[
    str | None,
    typer.Option("--db", help="Database URL or SQLite path (default: $ROBOAUX_DB, else db/roboaux.sqlite)."),
]
KeyOpt = Annotated[str, typer.Option("--key", help="Metric key on the y axis (any stored key).")]
BandOpt = Annotated[
    str, typer.Option("--band", help="t68 (the thesis' 68% t-interval of the mean), std, or ci95.")
]
FormatOpt = Annotated[
    list[str] | None, typer.Option("--format", "-f", help="png, pdf or svg; repeatable (default: png).")
]
OutOpt = Annotated[Path, typer.Option("--out", help="Output folder.")]
EnvOpt = Annotated[
    str | None, typer.Option("--env", help="Env whose spaces size the input and output layers.")
]
ProfileOpt = Annotated[
    str | None,
    typer.Option("--profile", help="Draw the runs of this fidelity profile (default: the study's own)."),
]


def _reported(fn: F) -> F:
    """Nothing to draw -> its missing cells and the reason, exit 1; bad input -> one red line, exit 2."""
    from roboaux_lab.reports.loading import NothingToDraw

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except NothingToDraw as e:
            for line in e.missing:
                out_console.print(f"[yellow]missing[/]: {escape(line)}")
            err_console.print(f"[bold red]nothing to draw:[/] {escape(str(e))}")
            raise typer.Exit(1) from None
        except ReportError as e:
            err_console.print(f"[bold red]error:[/] {escape(str(e))}")
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def _show(res: Any) -> None:
    for path in res.paths:
        out_console.print(f"wrote {escape(str(path))}")
    for line in res.missing:
        out_console.print(f"[yellow]missing[/]: {escape(line)}")


def _curve(
    name: str,
    study: str | None,
    db: str | None,
    key: str,
    band: str,
    fmt: list[str] | None,
    out: Path,
    seeds: list[int] | None = None,
    profile: str | None = None,
) -> None:
    from roboaux_lab.reports import make

    formats = fmt or ["png"]
    _show(
        make.curve_figure(
            name,
            study=study,
            db=db,
            key=key,
            band=band,
            formats=formats,
            out=out,
            seeds=seeds,
            profile=profile,
        )
    )


@report_app.command()
@clean_errors
@_reported
def figure1(
    study: StudyOpt = None,
    db: DbOpt = None,
    env: EnvOpt = None,
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
) -> None:
    """The state-prediction autoencoder schematic, from the predictor's real layer sizes."""
    from roboaux_lab.reports import make

    _show(make.architecture("figure1", study=study, db=db, env=env, formats=format or ["png"], out=out))


@report_app.command()
@clean_errors
@_reported
def figure2(
    study: StudyOpt = None,
    db: DbOpt = None,
    env: EnvOpt = None,
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
) -> None:
    """DDPG + auxiliary losses: actor, critic and aux losses, from the networks' real layer sizes."""
    from roboaux_lab.reports import make

    _show(make.architecture("figure2", study=study, db=db, env=env, formats=format or ["png"], out=out))


@report_app.command()
@clean_errors
@_reported
def figure3(
    env: Annotated[
        list[str] | None, typer.Option("--env", help="Env to render; repeatable (default: the four).")
    ] = None,
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
) -> None:
    """Renders of Ant, HalfCheetah, Humanoid, HumanoidStandup from MuJoCo's offscreen renderer (EGL)."""
    from roboaux_lab.reports import make

    _show(make.renders(envs=env, formats=format or ["png"], out=out))


@report_app.command()
@clean_errors
@_reported
def figure4(
    study: StudyOpt = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    band: BandOpt = "t68",
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
    profile: ProfileOpt = None,
) -> None:
    """Humanoid: causality on the actor / critic / both, and no aux, per epoch (study actor-critic)."""
    _curve("figure4", study, db, key, band, format, out, profile=profile)


@report_app.command()
@clean_errors
@_reported
def figure5(
    study: StudyOpt = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    band: BandOpt = "t68",
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
    profile: ProfileOpt = None,
) -> None:
    """The four envs x {no aux, tc, prop, caus, repeat, predict}, mean and band (study individual-losses)."""
    _curve("figure5", study, db, key, band, format, out, profile=profile)


@report_app.command()
@clean_errors
@_reported
def figure6(
    study: StudyOpt = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    band: BandOpt = "t68",
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
    profile: ProfileOpt = None,
) -> None:
    """The four envs x {no aux, all} (study joint-losses)."""
    _curve("figure6", study, db, key, band, format, out, profile=profile)


@report_app.command()
@clean_errors
@_reported
def figure7(
    study: StudyOpt = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    seed: Annotated[
        list[int] | None,
        typer.Option(
            "--seed", help="Seed to draw; repeatable (default: 1 and 2, as the thesis, else the first two)."
        ),
    ] = None,
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
    profile: ProfileOpt = None,
) -> None:
    """Humanoid, all four losses, two seeds: reward, then each aux loss value (study joint-losses)."""
    _curve("figure7", study, db, key, "t68", format, out, seeds=seed, profile=profile)


@report_app.command()
@clean_errors
@_reported
def figure8(
    study: StudyOpt = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    band: BandOpt = "t68",
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
    profile: ProfileOpt = None,
) -> None:
    """Per normaliser: actor / critic / aux mean |g| and reward, with and without caus (study normalisers)."""
    _curve("figure8", study, db, key, band, format, out, profile=profile)


@report_app.command()
@clean_errors
@_reported
def table1(
    study: Annotated[
        list[str] | None, typer.Option("--study", help="Study; repeatable (default: the figures' studies).")
    ] = None,
    db: DbOpt = None,
    csv: Annotated[bool, typer.Option("--csv", help="Also write table1.csv.")] = False,
    out: OutOpt = Path("reports"),
) -> None:
    """Table 1: the hyperparameters the plotted runs really used, from their stored configs."""
    from roboaux_lab.reports import make

    _show(make.table1(studies=study, db=db, out=out, csv=csv))


@report_app.command()
@clean_errors
@_reported
def stats(
    study: StudyOpt = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    last: Annotated[int, typer.Option("--last", help="Final epochs averaged into each run's score.")] = 10,
    reps: Annotated[int, typer.Option("--reps", help="Bootstrap replications.")] = 10_000,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the bootstrap (same seed, same numbers).")] = 0,
    out: OutOpt = Path("reports"),
    profile: ProfileOpt = None,
) -> None:
    """Does an aux loss help? Mean, IQM, 95% bootstrap CIs, P(improvement over no aux) (individual-losses)."""
    from roboaux_lab.reports import make, scores, tables

    res, table = make.score_stats(
        study=study, db=db, key=key, last=last, reps=reps, seed=seed, out=out, profile=profile
    )
    out_console.print(tables.markdown(scores.score_display(table)), markup=False)
    notes = scores.score_notes(table, study=res.study or "", key=key, last=last, reps=reps, seed=seed)
    out_console.print(notes[1], markup=False)
    _show(res)


@report_app.command()
@clean_errors
@_reported
def profiles(
    study: Annotated[str, typer.Argument(help="A study: its runs under the thesis and code profiles.")],
    budget: Annotated[
        str | None,
        typer.Option(help="Budget of the runs (default: the one both profiles have runs at)."),
    ] = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    band: BandOpt = "t68",
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
) -> None:
    """A study's code and thesis runs overlaid per env and arm: what the released code's bugs changed."""
    from roboaux_lab.reports.profile_figure import write_profiles

    _show(write_profiles(study, db=db, budget=budget, key=key, band=band, formats=format or ["png"], out=out))


VERDICT_STYLE = {"supported": "green", "contradicted": "red", "inconclusive": "yellow", "missing": "dim"}


@report_app.command()
@clean_errors
@_reported
def claims(
    profile: Annotated[
        str | None, typer.Option("--profile", help="Profile of the runs to read (default: thesis).")
    ] = None,
    budget: Annotated[
        str | None,
        typer.Option(
            "--budget", help="Budget of the runs to read (default: full if stored, else the most runs)."
        ),
    ] = None,
    db: DbOpt = None,
    last: Annotated[int, typer.Option("--last", help="Final epochs averaged into each run's score.")] = 10,
    reps: Annotated[int, typer.Option("--reps", help="Bootstrap replications.")] = 10_000,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the bootstrap (same seed, same numbers).")] = 0,
    out: OutOpt = Path("reports"),
) -> None:
    """The thesis' claims (figures 4-8), each beside the measured effect and a verdict (reports/claims.md)."""
    from rich.table import Table

    from roboaux_lab.reports import claims_report

    res, result = claims_report.claims_report(
        db=db, budget=budget, profile=profile, last=last, reps=reps, seed=seed, out=out
    )
    shown = claims_report.display(result.table)
    table = Table(title=f"The thesis' claims ({res.detail})", title_justify="left")
    for col in shown.columns:
        table.add_column(str(col), overflow="fold", no_wrap=col in ("claim", "verdict"))
    at = list(shown.columns).index("verdict")
    for row in shown.itertuples(index=False):
        cells = [escape(str(v)) for v in row]
        style = VERDICT_STYLE.get(str(row[at]))
        cells[at] = f"[{style}]{cells[at]}[/]" if style else cells[at]
        table.add_row(*cells)
    out_console.print(table)
    _show(res)


@report_app.command("all")
@clean_errors
@_reported
def all_(
    study: Annotated[
        str | None, typer.Option("--study", help="Read every figure from this study (default: each its own).")
    ] = None,
    db: DbOpt = None,
    key: KeyOpt = DEFAULT_KEY,
    band: BandOpt = "t68",
    format: FormatOpt = None,
    out: OutOpt = Path("reports"),
    profile: ProfileOpt = None,
) -> None:
    """Everything there is data for, plus reports/index.md (figures, tables, provenance, missing cells)."""
    from roboaux_lab.reports.index import report_all
    from roboaux_lab.reports.loading import NothingToDraw, store_name

    formats = format or ["png"]
    report = report_all(study=study, db=db, key=key, band=band, formats=formats, out=out, profile=profile)
    for res in report.results:
        _show(res)
    for name, why in report.skipped.items():
        out_console.print(f"[yellow]skipped {name}[/]: {escape(why[0])}")
    out_console.print(f"wrote {escape(str(report.index))}")
    if not report.store_results:
        raise NothingToDraw(
            f"the store at {store_name(db)} holds no runs to draw; run roboaux study run "
            f"{study or 'individual-losses'} (figures 1-3 and the index were written)"
        )
