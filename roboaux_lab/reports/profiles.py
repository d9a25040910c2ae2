"""``report profiles``: one study's runs under the ``thesis`` and ``code`` profiles, side by side.

The two profiles differ only where the released code departs from the text (docs/fidelity.md),
so the gap between a study's ``code`` and ``thesis`` curves is what those bugs changed. Runs are
the study's own store variants (``NAME`` and ``NAME+code``, or ``NAME@BUDGET...``) at one budget;
arms are the study's arm labels (the same file, so the same arms under both profiles). Frames
only; :mod:`roboaux_lab.reports.profile_figure` draws them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import pandas as pd

from roboaux_lab.reports import loading
from roboaux_lab.reports.frames import Cell, incomplete, summarise
from roboaux_lab.reports.roles import DEFAULT_KEY, SUCCEEDED, thesis_env_order
from roboaux_lab.studies.store_names import parse_store_name

COMPARED = ("thesis", "code")
"""The text (bugs fixed) and the released code, in legend order."""
LINESTYLES = ("-", "--", ":", "-.")
"""Per profile, in order: thesis solid, code dashed."""
BY = ("panel", "label", "profile")
RUN_COLS = ["env", "label", "profile", "state"]


@dataclass(frozen=True)
class ProfileCurves:
    """Per (env, arm, profile, epoch): mean and band over seeds, and what is missing.

    ``summary`` has columns panel (env), label (arm), profile, epoch, n, mean, sd, lower, upper.
    """

    study: str
    key: str
    band: str
    budget: str | None
    """The budget drawn (None: the store holds no run of either profile)."""
    profiles: tuple[str, ...]
    stores: dict[str, str | None]
    """profile -> the store study drawn (None: no runs at this budget)."""
    summary: pd.DataFrame
    panels: list[str]
    labels: list[str]
    cells: list[Cell]
    seeds: dict[tuple[str, str, str], int]
    """(panel, label, profile) -> number of seeds plotted."""
    notes: list[str] = field(default_factory=list)
    attempts: list[int] = field(default_factory=list)
    """Attempt ids of the runs drawn (for provenance)."""

    @property
    def missing(self) -> list[str]:
        return [*incomplete(self.cells), *self.notes]

    def hint(self, profile: str, env: str | None = None) -> str:
        """The command that fills a profile's cells (the store name it ran under, else the study
        run with ``--profile`` and the budget drawn)."""
        store = self.stores.get(profile)
        if store is not None:
            return loading.study_hint(store, env)
        budget = f" --budget {self.budget}" if self.budget else ""
        return f"roboaux study run {self.study}{budget} --profile {profile}" + (
            f" --env {env}" if env else ""
        )

    def linestyle(self, profile: str) -> str:
        return LINESTYLES[self.profiles.index(profile) % len(LINESTYLES)]


def variants(study: str, every: pd.DataFrame) -> pd.DataFrame:
    """The store studies holding ``study``'s runs without ``--set``: name, profile, budget, runs,
    own_budget (stored under the file's budget: no ``@``)."""
    base = parse_store_name(study).study
    cols = ["name", "profile", "budget", "runs", "own_budget"]
    parts = every["study"].fillna("").astype(str).map(parse_store_name)
    rows = every[parts.map(lambda p: p.study == base and not p.sets).astype(bool)] if len(every) else every
    if rows.empty:
        return pd.DataFrame(columns=cols)
    g = rows.groupby(["study", "profile", "budget"]).size().reset_index(name="runs")
    g = g.rename(columns={"study": "name"})
    g["own_budget"] = g["name"].map(lambda n: parse_store_name(n).budget is None)
    return g[cols]


def choose_budget(found: pd.DataFrame, profiles: tuple[str, ...], budget: str | None) -> str | None:
    """``budget`` if given; else the one most compared profiles have runs at (then the study file's
    own budget, then the most runs)."""
    if budget is not None or found.empty:
        return budget
    rows = found[found["profile"].isin(profiles)]
    if rows.empty:
        return None
    score = rows.groupby("budget").agg(
        profiles=("profile", "nunique"), own=("own_budget", "any"), runs=("runs", "sum")
    )
    return str(score.sort_values(["profiles", "own", "runs"], ascending=False).index[0])


def profiles_frames(
    study: str,
    db: str | None,
    *,
    key: str = DEFAULT_KEY,
    band: str = "t68",
    budget: str | None = None,
    profiles: tuple[str, ...] = COMPARED,
) -> ProfileCurves:
    """Read ``study``'s runs under each profile at one budget and summarise them per env and arm.

    Raises:
        NothingToDraw: No store, or no run of the study under any of ``profiles`` at the budget
            (``missing`` holds the commands that would make them).
    """
    from roboaux_lab.db import StoreNotFoundError, runs

    name = parse_store_name(study).study
    try:
        every = runs(db=db)
    except StoreNotFoundError:
        where = loading.store_name(db)
        raise loading.NothingToDraw(
            f"there is no store at {where}; run roboaux study run {name} --profile code"
        ) from None
    found = variants(name, every)
    chosen = choose_budget(found, profiles, budget)
    stores: dict[str, str | None] = {}
    for p in profiles:
        rows = found[(found["profile"] == p) & (found["budget"] == chosen)].sort_values(
            ["own_budget", "runs"], ascending=False
        )
        stores[p] = str(rows["name"].iloc[0]) if len(rows) else None
    data = {p: loading.load_study(s, db, p) for p, s in stores.items() if s is not None}
    labelled, curves = [], []
    for p, d in data.items():
        runs_p = d.runs.assign(label=d.runs["arm"], profile=p)  # arms by label: one file, two profiles
        labelled.append(runs_p)
        plotted = runs_p[runs_p["state"].isin(SUCCEEDED)]
        if len(plotted):
            curves.append(loading.load_curves(d, [key], plotted).assign(profile=p))
    every_run = pd.concat(labelled, ignore_index=True) if labelled else pd.DataFrame(columns=RUN_COLS)
    long = pd.concat(curves, ignore_index=True).rename(columns={"env": "panel"}) if curves else None
    summary = summarise(long if long is not None else pd.DataFrame(), band, by=BY)
    panels = thesis_env_order(every_run["env"].unique()) if len(every_run) else []
    panels = [e for e in panels if (every_run["env"] == e).any()]
    frame = ProfileCurves(
        name, key, band, chosen, profiles, stores, summary, panels, _arm_order(data, every_run), [], {}
    )
    seeds = long.groupby(list(BY))["seed"].nunique().to_dict() if long is not None else {}
    notes = [
        f"profiles: no {p} runs of {name}{f' at budget {chosen}' if chosen else ''}; run {frame.hint(p)}"
        for p in profiles
        if stores[p] is None
    ]
    drawn = every_run[every_run["state"].isin(SUCCEEDED)]
    attempts = sorted({int(a) for a in drawn["attempt"].dropna()}) if "attempt" in drawn else []
    out = replace(frame, cells=_cells(frame, every_run), seeds=seeds, notes=notes, attempts=attempts)
    if summary.empty:
        raise loading.NothingToDraw(
            f"profiles: no finished {' or '.join(profiles)} runs of study {name!r} at "
            f"{loading.store_name(db)}; run {out.hint(profiles[-1])}",
            out.missing,
        )
    return out


def _arm_order(data: dict[str, loading.StudyData], runs: pd.DataFrame) -> list[str]:
    """The study file's arm order (from a stored spec), then any other arm, in store order."""
    order: list[str] = []
    for d in data.values():
        order += [str(a["label"]) for a in (d.spec or {}).get("arms", [])]
    if len(runs):
        order += [str(a) for a in runs["label"]]
    present = set(runs["label"]) if len(runs) else set()
    return [a for a in dict.fromkeys(order) if a in present]


def _cells(frame: ProfileCurves, runs: pd.DataFrame) -> list[Cell]:
    """One cell per (env, arm, profile), labelled ``arm (profile)``, with the command that fills it."""
    out = []
    for panel in frame.panels:
        for label in frame.labels:
            for p in frame.profiles:
                rows = runs[(runs["env"] == panel) & (runs["label"] == label) & (runs["profile"] == p)]
                states = {str(k): int(v) for k, v in rows["state"].value_counts().items()}
                plotted = int(rows["state"].isin(SUCCEEDED).sum())
                out.append(Cell("profiles", panel, f"{label} ({p})", plotted, states, frame.hint(p, panel)))
    return out
