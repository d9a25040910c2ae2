"""Reading one study's runs and curves from the store, through its pandas API
(:func:`roboaux_lab.db.runs`, :func:`roboaux_lab.db.curves`), with the errors a report shows.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import pandas as pd

from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.roles import SUCCEEDED


@dataclass(frozen=True)
class StudyData:
    """One study's runs (one row per job and arm, config flattened) and the store's display name."""

    study: str
    db: str | None
    where: str
    runs: pd.DataFrame

    def plotted(self, states: Sequence[str] = SUCCEEDED) -> pd.DataFrame:
        return self.runs[self.runs["state"].isin(states)]


def store_name(db: str | None) -> str:
    from roboaux_lab.db import resolve_url
    from roboaux_lab.db.engine import display_name

    return display_name(resolve_url(db))


def study_hint(study: str, env: str | None = None) -> str:
    """The command that would produce a study's (or one env's) runs; NAME@BUDGET is NAME run
    with --budget BUDGET."""
    name, _, budget = study.partition("@")
    flags = (f" --budget {budget}" if budget else "") + (f" --env {env}" if env else "")
    return f"roboaux study run {name}{flags}"


class NothingToDraw(ReportError):
    """Nothing at all can be drawn: no store, no runs in it, none in the study, or none finished.

    ``missing`` holds one line per expected cell that has no data (for the console).
    """

    def __init__(self, message: str, missing: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.missing = list(missing)


def load_study(study: str, db: str | None) -> StudyData:
    """Read one study's runs from the store.

    Raises:
        ReportError: If the store holds no runs at all, or none for ``study`` (the message names the
            store and the command to run).
        StoreNotFoundError: If the database file does not exist.
    """
    from roboaux_lab.db import StoreNotFoundError, runs

    where = store_name(db)
    try:
        df = runs(study=study, db=db)
    except StoreNotFoundError:
        raise NothingToDraw(f"there is no store at {where}; run {study_hint(study)}") from None
    if df.empty and "@" not in study:
        # `study run NAME --budget smoke` stores NAME@smoke, so a smoke run never mixes with the
        # real one; with no runs of NAME itself, draw its budget variant with the most runs.
        every = runs(db=db)
        variants = every[every["study"].astype(str).str.startswith(study + "@")]
        if not variants.empty:
            study = str(variants["study"].value_counts().sort_index().idxmax())
            df = runs(study=study, db=db)
    if df.empty:
        every = runs(db=db)
        if every.empty:
            raise NothingToDraw(f"the store at {where} holds no runs; run {study_hint(study)}")
        have = sorted({s for s in every["study"].dropna().unique() if s})
        raise NothingToDraw(
            f"the store at {where} holds no runs of study {study!r} (it has: {', '.join(have) or 'none'}); "
            f"run {study_hint(study)}"
        )
    return StudyData(study=study, db=db, where=where, runs=df)


def with_labels(
    runs: pd.DataFrame, role: Callable[[pd.Series], str], within: Sequence[str] = ("env",)
) -> pd.DataFrame:
    """``runs`` plus a ``label`` column (the figure role of each run's arm).

    Two different arms that map to one role within one panel (``within``: e.g. the same losses
    under two profiles on one env) stay apart as ``"label [arm]"``, so seeds of different configs
    are never averaged together.
    """
    out = runs.copy()
    out["label"] = [role(r) for _, r in out.iterrows()] if len(out) else pd.Series(dtype=object)
    if out.empty:
        return out
    arms = out.groupby([*within, "label"])["arm"].transform("nunique")
    clash = arms > 1
    out.loc[clash, "label"] = [
        f"{lab} [{arm}]" for lab, arm in zip(out.loc[clash, "label"], out.loc[clash, "arm"], strict=True)
    ]
    return out


def load_curves(data: StudyData, keys: Sequence[str], labelled: pd.DataFrame) -> pd.DataFrame:
    """The long frame (study, arm, env, seed, job, epoch, key, value, label) of the plotted runs.

    Raises:
        ReportError: If none of ``keys`` is stored for the study (the message lists the stored keys).
    """
    from roboaux_lab.db import curves

    df = curves(study=data.study, keys=list(keys), db=data.db)
    jobs = labelled[["job", "arm", "label"]].drop_duplicates()
    df = df.merge(jobs, on=["job", "arm"], how="inner")
    if df.empty and len(data.plotted()):
        stored = stored_keys(data)
        raise ReportError(
            f"no stored values of {', '.join(map(repr, keys))} in study {data.study!r}; "
            f"stored keys: {', '.join(stored) or 'none'}"
        )
    return df


def stored_keys(data: StudyData) -> list[str]:
    from roboaux_lab.db import curves

    return sorted(curves(study=data.study, db=data.db)["key"].unique())


def check_key(data: StudyData, key: str) -> None:
    """Raise a ReportError listing the stored keys if ``key`` is not stored for any succeeded run."""
    from roboaux_lab.db import curves

    if len(data.plotted()) and curves(study=data.study, keys=[key], db=data.db).empty:
        raise ReportError(
            f"unknown key {key!r} for study {data.study!r}; stored keys: {', '.join(stored_keys(data))}"
        )
