"""Reading one study's runs and curves from the store, through its pandas API
(:func:`roboaux_lab.db.runs`, :func:`roboaux_lab.db.curves`), with the errors a report shows.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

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
    profile: str = ""
    """The fidelity profile of the runs ("thesis", "code"; several comma-separated if mixed)."""
    spec: Mapping[str, Any] | None = None
    """The study's spec as ``study run`` stored it (its arms' overrides), if it did."""

    def plotted(self, states: Sequence[str] = SUCCEEDED) -> pd.DataFrame:
        return self.runs[self.runs["state"].isin(states)]


def store_name(db: str | None) -> str:
    from roboaux_lab.db import resolve_url
    from roboaux_lab.db.engine import display_name

    return display_name(resolve_url(db))


def study_hint(study: str, env: str | None = None, profile: str | None = None) -> str:
    """The command that would produce a study's (or one env's) runs: ``NAME@BUDGET+PROFILE[k=v]`` is
    NAME run with ``--budget BUDGET --profile PROFILE --set k=v``."""
    from roboaux_lab.studies.store_names import parse_store_name, run_flags

    flags = run_flags(study)
    if profile and "--profile" not in flags:
        flags = f"{flags} --profile {profile}".strip()
    flags += f" --env {env}" if env else ""
    return f"roboaux study run {parse_store_name(study).study}" + (
        f" {flags.strip()}" if flags.strip() else ""
    )


class NothingToDraw(ReportError):
    """Nothing at all can be drawn: no store, no runs in it, none in the study, or none finished.

    ``missing`` holds one line per expected cell that has no data (for the console).
    """

    def __init__(self, message: str, missing: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.missing = list(missing)


def load_study(study: str, db: str | None, profile: str | None = None) -> StudyData:
    """Read one study's runs from the store, under one fidelity profile.

    ``study`` is a store name. Without runs under that name (or under ``profile``), its variant
    that has them is read: ``study run NAME --budget smoke --profile code`` stores
    ``NAME@smoke+code``, so a smoke or code run never mixes with the real one. ``profile`` None
    means the study file's own profile (names without ``+PROFILE``).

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
        raise NothingToDraw(
            f"there is no store at {where}; run {study_hint(study, profile=profile)}"
        ) from None
    if profile is not None:
        df = df[df["profile"] == profile].reset_index(drop=True)
    if df.empty:
        every = runs(db=db)
        variant = pick_variant(study, every, profile)
        if variant is not None:
            study, df = variant, runs(study=variant, db=db)
            df = df[df["profile"] == profile].reset_index(drop=True) if profile is not None else df
    if df.empty:
        every = runs(db=db)
        hint = study_hint(study, profile=profile)
        if every.empty:
            raise NothingToDraw(f"the store at {where} holds no runs; run {hint}")
        have = sorted({s for s in every["study"].dropna().unique() if s})
        under = f" under profile {profile}" if profile else ""
        raise NothingToDraw(
            f"the store at {where} holds no runs of study {study!r}{under} "
            f"(it has: {', '.join(have) or 'none'}); run {hint}"
        )
    shown = ", ".join(sorted(df["profile"].dropna().astype(str).unique()))
    return StudyData(study=study, db=db, where=where, runs=df, profile=shown, spec=stored_spec(study, db))


def pick_variant(
    study: str, every: pd.DataFrame, profile: str | None, budget: str | None = None
) -> str | None:
    """The store study with runs of ``study`` under ``profile`` (None: the file's own, no
    ``+PROFILE``) and ``budget`` (None: any; the file's own first), same ``--set`` base; among
    several, the one with the most runs."""
    from roboaux_lab.studies.store_names import parse_store_name

    if every.empty:
        return None
    want = parse_store_name(study)
    names = every["study"].fillna("").astype(str)
    parts = names.map(parse_store_name)
    same = parts.map(lambda p: p.study == want.study and p.sets == want.sets).astype(bool)
    if profile is not None:
        same &= every["profile"] == profile
    else:
        same &= parts.map(lambda p: p.profile == want.profile).astype(bool)
    if budget is not None or want.budget is not None:
        same &= every["budget"] == (budget or want.budget)
    rows = names[same]
    if rows.empty:
        return None
    counts = rows.value_counts().sort_index()
    own = [n for n in counts.index if parse_store_name(n).budget is None]
    return str(own[0] if own else counts.idxmax())


def stored_spec(study: str, db: str | None) -> Mapping[str, Any] | None:
    """The spec ``study run`` stored with the study (None for studies made without one)."""
    from roboaux_lab.db import RunStore

    with RunStore(db) as store:
        record = store.get_study(study)
    if record is None or not record.spec_json:
        return None
    spec: Mapping[str, Any] = json.loads(record.spec_json)
    return spec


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
