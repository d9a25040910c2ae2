"""The runs behind the claims: one study's runs of one profile and budget, and each job's final score.

Runs are matched to a claim's arm by the label the study file gave it (stored with the job); in a
store made with other labels, by the label each run's stored config gives (:data:`ROLES`, from
:mod:`~roboaux_lab.reports.roles`), as the figures do.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from roboaux_lab.reports import loading, roles

DEFAULT_PROFILE = "thesis"
FILE_BUDGET = "full"
"""The profile and budget every claims study file declares (tests/reports/test_report_claims.py
checks): ``study run NAME`` runs them, other values need ``--profile`` or ``--budget``."""


def _norm_role(row: pd.Series) -> str:
    return f"{roles.norm_name(row)}, {roles.role_losses(row)}"


def _apply_role(row: pd.Series) -> str:
    losses = roles.role_losses(row)
    apply_to = row.get("aux.apply_to")
    return apply_to if losses == "caus" and isinstance(apply_to, str) else roles.role_apply(row)


ROLES: dict[str, Callable[[pd.Series], str]] = {
    "individual-losses": roles.role_losses,
    "joint-losses": roles.role_losses,
    "actor-critic": _apply_role,
    "normalisers": _norm_role,
}
"""Each claims study's arm label of a run, from its stored config: the study file's label
("tc", "both", "clip, caus"), as the tests check for every arm of the files."""


@dataclass(frozen=True)
class StudyRuns:
    """One claims study as stored: its runs of one profile and budget, and each job's final score."""

    study: str
    store_name: str | None
    """The study's store name read (``NAME``, ``NAME@BUDGET+PROFILE``; the one with the most runs
    if several hold that budget and profile); None when the store holds none."""
    profile: str
    budget: str | None = None
    """The budget read (the one asked for; else full if stored, else the one with the most runs)."""
    runs: pd.DataFrame = field(default_factory=pd.DataFrame)
    scores: pd.Series = field(default_factory=lambda: pd.Series(dtype=float))
    """Job hash -> final score (succeeded runs whose key holds a number; NaN if it diverged)."""
    seeds: int | None = None
    """How many seeds the stored study spec asks for (None: no spec stored)."""
    other_profiles: Mapping[str, int] = field(default_factory=dict)
    """Profile -> number of this study's runs at this budget stored under it (not read)."""

    def hint(self, env: str | None = None) -> str:
        """The ``study run`` command that fills this study (or one env of it)."""
        flags = f" --budget {self.budget}" if self.budget and self.budget != FILE_BUDGET else ""
        flags += f" --profile {self.profile}" if self.profile != DEFAULT_PROFILE else ""
        return f"roboaux study run {self.study}{flags}" + (f" --env {env}" if env else "")


def family(study: str, every: pd.DataFrame) -> pd.DataFrame:
    """The runs stored under ``study`` or a variant of it (``@BUDGET``, ``+PROFILE``), without those
    whose base was changed (``NAME[key=value]``: another config, never averaged in)."""
    from roboaux_lab.studies.store_names import parse_store_name

    parts = every["study"].fillna("").astype(str).map(parse_store_name)
    return every[parts.map(lambda p: p.study == study and not p.sets).astype(bool)]


def _budget(runs: pd.DataFrame, budget: str | None) -> str | None:
    if budget is not None or runs.empty:
        return budget
    have = runs["budget"].astype(str)
    return FILE_BUDGET if (have == FILE_BUDGET).any() else str(have.value_counts().sort_index().idxmax())


def study_runs(
    study: str, every: pd.DataFrame, *, db: str | None, budget: str | None, profile: str | None, last: int
) -> StudyRuns:
    """Read one study's runs of one profile (by ``fidelity.profile``) and budget.

    Args:
        every: The store's runs (:func:`roboaux_lab.db.runs`).
        budget: The budget to read; None: full if stored, else the budget with the most runs.
        profile: The profile to read; None: :data:`DEFAULT_PROFILE`.
        last: Epochs averaged into each run's final score.
    """
    from roboaux_lab.db import final_scores

    chosen = profile or DEFAULT_PROFILE
    runs = family(study, every)
    prof = runs["fidelity.profile" if "fidelity.profile" in runs else "profile"].astype(str)
    read = _budget(runs[prof == chosen], budget)
    at_budget = runs["budget"].astype(str) == str(read)
    others = {
        str(p): int(n) for p, n in prof[at_budget & (prof != chosen)].value_counts().sort_index().items()
    }
    runs = runs[at_budget & (prof == chosen)].reset_index(drop=True)
    if runs.empty:
        return StudyRuns(study, None, chosen, read, other_profiles=others)
    names = runs["study"].astype(str).value_counts().sort_index()
    name = str(names.idxmax())
    spec = loading.stored_spec(name, db) or {}
    seeds = len(spec["seeds"]) if isinstance(spec.get("seeds"), list) else None
    scores = pd.concat([final_scores(study=n, key=roles.DEFAULT_KEY, last=last, db=db) for n in names.index])
    scores = scores[scores["job"].isin(runs["job"])].drop_duplicates("job").set_index("job")["score"]
    return StudyRuns(study, name, chosen, read, runs, scores.astype(float), seeds, others)


def arm_runs(data: StudyRuns, env: str, label: str) -> pd.DataFrame:
    """The runs of one arm on one env (any gymnasium version of it), one row per job."""
    if data.runs.empty:
        return data.runs
    runs = data.runs[[roles.env_base(e) == roles.env_base(env) for e in data.runs["env"]]]
    if (data.runs["arm"] == label).any():
        return runs[runs["arm"] == label].drop_duplicates("job")
    role = ROLES.get(data.study)
    if role is None or runs.empty:
        return runs.iloc[:0]
    return runs[[role(r) == label for _, r in runs.iterrows()]].drop_duplicates("job")


def scored(data: StudyRuns, runs: pd.DataFrame) -> np.ndarray:
    """The finite final scores of ``runs``."""
    v = data.scores.reindex(runs["job"]).to_numpy(dtype=float)
    return v[np.isfinite(v)]


def cell_gap(data: StudyRuns, env: str, label: str) -> str | None:
    """One line on what an (env, arm) cell lacks, with the command that fills it; None if complete."""
    runs = arm_runs(data, env, label)
    v = data.scores.reindex(runs["job"]).to_numpy(dtype=float)
    ok = int(np.isfinite(v).sum())
    expected = data.seeds if data.seeds is not None else len(runs)  # no spec stored: the jobs there
    if ok >= expected > 0:
        return None
    unscored = runs[~np.isfinite(v)]
    told = [
        f"{n} {state}"
        for state, n in unscored["state"].value_counts().sort_index().items()
        if state != "succeeded"
    ]
    if (bad := int((unscored["state"] == "succeeded").sum())) > 0:
        told.append(f"{bad} succeeded without a finite final score")
    have = f"{ok} of {expected}" if expected else "no"
    detail = f" ({', '.join(told)})" if told else ""
    return (
        f"{data.store_name or data.study} {env} / {label}: {have} runs scored{detail}; run {data.hint(env)}"
    )
