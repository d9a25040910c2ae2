"""Store -> tidy frames for each figure: which runs play which role, their curves, what is missing.

Everything here reads the store through its pandas API (:func:`roboaux_lab.db.curves`,
:func:`roboaux_lab.db.runs`) and returns long-form frames; nothing draws. Arms are mapped to figure
roles from their *stored configs* (``aux.losses``, ``aux.apply_to``, ``norm.name``), never from
their label strings, which only serve as a fallback when a config column is missing.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.stats import BANDS, band_halfwidth

DEFAULT_KEY = "rollout/return_history"
THESIS_ENVS = ("Ant-v5", "HalfCheetah-v5", "Humanoid-v5", "HumanoidStandup-v5")
PRIORS = ("caus", "prop", "repeat", "tc")
"""The four robotic priors: the thesis' "all" arm (predict is not one of them)."""
LOSS_ALIASES = {
    "temporal_coherence": "tc",
    "proportionality": "prop",
    "causality": "caus",
    "repeatability": "repeat",
    "prediction": "predict",
}
NORM_ALIASES = {"no_norm": "none", "clip_norm": "clip", "init_norm": "initial", "cont_norm": "continuous"}
NORM_ORDER = ("none", "clip", "initial", "continuous")
FIGURE7_SEEDS = (1, 2)
"""The thesis' figure 7 compares seeds 1 and 2 (else the first two seeds stored are drawn)."""
NO_AUX_ARMS = {"", "no aux", "no-aux", "noaux", "none", "baseline", "no_aux"}

DEFAULT_STUDIES = {
    "figure4": "actor-critic",
    "figure5": "individual-losses",
    "figure6": "joint-losses",
    "figure7": "joint-losses",
    "figure8": "normalisers",
    "stats": "individual-losses",
}
"""Each figure's default study name (``--study`` overrides)."""

SUCCEEDED = ("succeeded",)


# --- roles: arm -> figure label, from the stored config ----------------------------------------


def _losses(row: pd.Series) -> tuple[str, ...] | None:
    value = row.get("aux.losses")
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, str):
        value = (value,) if value else ()
    return tuple(sorted({LOSS_ALIASES.get(v, v) for v in value}))


def loss_label(losses: Iterable[str]) -> str:
    """The legend label of a set of aux losses: "no aux", "tc", ..., "all" (the four priors), "caus+tc"."""
    names = tuple(sorted({LOSS_ALIASES.get(v, v) for v in losses}))
    if not names:
        return "no aux"
    if names == PRIORS:
        return "all"
    return "+".join(names)


def _arm_fallback(arm: object) -> str:
    text = "" if arm is None or (isinstance(arm, float) and math.isnan(arm)) else str(arm)
    return "no aux" if text.strip().lower() in NO_AUX_ARMS else text


def role_losses(row: pd.Series) -> str:
    """Figures 5-7 and the stats: the arm's aux losses ("no aux", "tc", ..., "all")."""
    losses = _losses(row)
    return _arm_fallback(row.get("arm")) if losses is None else loss_label(losses)


def role_apply(row: pd.Series) -> str:
    """Figure 4: "no aux", or the losses with the representation they train: "caus (actor)"."""
    losses = _losses(row)
    if losses is None:
        return _arm_fallback(row.get("arm"))
    if not losses:
        return "no aux"
    apply_to = row.get("aux.apply_to")
    return f"{loss_label(losses)} ({apply_to})" if isinstance(apply_to, str) else loss_label(losses)


def norm_name(row: pd.Series) -> str:
    """Figure 8's column: the normaliser ("none", "clip", "initial", "continuous")."""
    name = row.get("norm.name")
    if isinstance(name, str):
        return NORM_ALIASES.get(name, name)
    head = re.split(r"[+,]", str(row.get("arm") or ""))[0].strip()  # "clip + caus", "clip, no aux"
    return NORM_ALIASES.get(head, head or "?")


def env_base(env_id: str) -> str:
    """ "Humanoid-v5" -> "Humanoid" (so v4 runs still fill the Humanoid panel)."""
    head, sep, tail = env_id.rpartition("-v")
    return head if sep and tail.isdigit() else env_id


def thesis_env_order(envs: Iterable[str]) -> list[str]:
    """Panels in the thesis' order (Ant, HalfCheetah, Humanoid, HumanoidStandup), then any others.

    A thesis env with no runs keeps its panel under its v5 id, so the figure shows what is missing.
    """
    envs = sorted(set(envs))
    out = []
    for default in THESIS_ENVS:
        found = [e for e in envs if env_base(e) == env_base(default)]
        out += found or [default]
    return out + [e for e in envs if e not in out]


# --- loading -------------------------------------------------------------------------------------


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


# --- summaries ------------------------------------------------------------------------------------


def summarise(df: pd.DataFrame, band: str, by: Sequence[str] = ("env", "label")) -> pd.DataFrame:
    """Mean and band over seeds, per group and epoch.

    NaN values (a seed with no finished episode yet) are left out of that epoch, so ``n`` may vary by
    epoch.

    Args:
        df: Long frame with columns ``by``, ``seed``, ``epoch``, ``value`` (one key).
        band: ``t68``, ``std`` or ``ci95`` (see :data:`roboaux_lab.reports.stats.BANDS`).
        by: Grouping columns besides the epoch.

    Returns:
        Columns ``by``, epoch, n, mean, sd, lower, upper (lower = upper = NaN when n < 2).
    """
    if band not in BANDS:
        raise ReportError(f"unknown band {band!r}; valid: {', '.join(BANDS)}")
    cols = [*by, "epoch", "n", "mean", "sd", "lower", "upper"]
    ok = df[np.isfinite(df["value"].to_numpy(dtype=float))] if len(df) else df
    if ok.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
    g = ok.groupby([*by, "epoch"], sort=True)["value"]
    out = g.agg(n="count", mean="mean", sd=lambda v: v.std(ddof=1) if len(v) > 1 else math.nan).reset_index()
    half = band_halfwidth(out["sd"].to_numpy(), out["n"].to_numpy(), band)
    out["lower"], out["upper"] = out["mean"] - half, out["mean"] + half
    return out[cols]


# --- what is missing --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cell:
    """One (panel, arm) cell a figure expects, and what the store has for it."""

    figure: str
    panel: str
    label: str
    plotted: int
    states: dict[str, int] = field(default_factory=dict)
    hint: str = ""

    @property
    def complete(self) -> bool:
        return self.plotted > 0 and set(self.states) <= {"succeeded"}

    def line(self) -> str:
        """One line for the console and the index, e.g. ``figure5 Ant-v5 / tc: no runs; run ...``."""
        where = f"{self.figure} {self.panel} / {self.label}"
        others = ", ".join(f"{n} {s}" for s, n in sorted(self.states.items()) if s != "succeeded")
        if not self.states:
            return f"{where}: no runs; run {self.hint}"
        if self.plotted == 0:
            return f"{where}: nothing plotted ({others}); run {self.hint}"
        total = sum(self.states.values())
        return f"{where}: {self.plotted} of {total} runs plotted ({others})"


def cells(
    figure: str,
    labelled: pd.DataFrame,
    panels: Sequence[str],
    labels: Sequence[str],
    study: str,
    panel_col: str = "env",
    states: Sequence[str] = SUCCEEDED,
) -> list[Cell]:
    """The expected (panel, label) cells of a figure, with their plotted and other run counts."""
    out = []
    for panel in panels:
        for label in labels:
            rows = labelled[(labelled[panel_col] == panel) & (labelled["label"] == label)]
            counts = rows["state"].value_counts().to_dict()
            plotted = int(rows["state"].isin(states).sum())
            env = panel if panel_col == "env" else None
            out.append(
                Cell(
                    figure,
                    panel,
                    label,
                    plotted,
                    {str(k): int(v) for k, v in counts.items()},
                    study_hint(study, env),
                )
            )
    return out


def incomplete(cs: Iterable[Cell]) -> list[str]:
    """One line per cell that is missing, unfinished, failed or diverged."""
    return [c.line() for c in cs if not c.complete]


# --- per-figure frames ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class CurveSet:
    """What a curve figure draws: per (panel, label, epoch) summaries, plus what is missing.

    ``summary`` has columns ``panel, label, [key,] epoch, n, mean, sd, lower, upper``.
    """

    figure: str
    study: str
    key: str
    band: str
    summary: pd.DataFrame
    panels: list[str]
    labels: list[str]
    cells: list[Cell]
    seeds: dict[tuple[str, str], int]
    """(panel, label) -> number of seeds plotted."""
    notes: list[str] = field(default_factory=list)
    """Lines about what was drawn or left out beyond the cells (e.g. ignored envs)."""

    @property
    def missing(self) -> list[str]:
        return [*incomplete(self.cells), *self.notes]

    def panel_hint(self, panel: str) -> str:
        hints = [c.hint for c in self.cells if c.panel == panel and c.hint]
        return hints[0] if hints else study_hint(self.study)


def _present(labelled: pd.DataFrame, col: str) -> list[str]:
    return sorted(labelled[col].dropna().astype(str).unique())


def _seeds(curves: pd.DataFrame, panel_col: str) -> dict[tuple[str, str], int]:
    if curves.empty:
        return {}
    n = curves.groupby([panel_col, "label"])["seed"].nunique()
    return {(str(p), str(lab)): int(v) for (p, lab), v in n.items()}


def _curve_set(
    figure: str,
    data: StudyData,
    labelled: pd.DataFrame,
    *,
    key: str,
    band: str,
    panels: list[str],
    expected: Sequence[str],
    panel_col: str = "env",
    keys: Sequence[str] | None = None,
    notes: Sequence[str] = (),
) -> CurveSet:
    from roboaux_lab.reports.palette import arm_order

    keys = list(keys or [key])
    plotted = labelled[labelled["state"].isin(SUCCEEDED)]
    labels = arm_order([*expected, *plotted["label"].unique()])
    labels = [lab for lab in labels if lab in expected or lab in set(plotted["label"])]
    curves = (
        load_curves(data, keys, plotted)
        if len(plotted)
        else pd.DataFrame(columns=["env", "label", "seed", "epoch", "key", "value", "job", "arm"])
    )
    if panel_col != "env" and len(curves):
        curves = curves.merge(plotted[["job", "arm", panel_col]], on=["job", "arm"], how="inner")
    curves = curves.rename(columns={panel_col: "panel"}) if len(curves) else curves.assign(panel=[])
    by = ("panel", "label", "key") if len(keys) > 1 else ("panel", "label")
    summary = summarise(curves, band, by=by)
    cs = cells(figure, labelled, panels, labels, data.study, panel_col=panel_col)
    return CurveSet(
        figure, data.study, key, band, summary, panels, labels, cs, _seeds(curves, "panel"), list(notes)
    )


def figure5_frames(data: StudyData, key: str = DEFAULT_KEY, band: str = "t68") -> CurveSet:
    """Figure 5: the four envs x {no aux, tc, prop, caus, repeat, predict}, mean and band over seeds."""
    from roboaux_lab.reports.palette import THESIS_ORDER

    labelled = with_labels(data.runs, role_losses)
    return _curve_set(
        "figure5",
        data,
        labelled,
        key=key,
        band=band,
        panels=thesis_env_order(_present(labelled, "env")),
        expected=THESIS_ORDER,
    )


def figure6_frames(data: StudyData, key: str = DEFAULT_KEY, band: str = "t68") -> CurveSet:
    """Figure 6: the four envs x {no aux, all (the four priors)}."""
    labelled = with_labels(data.runs, role_losses)
    return _curve_set(
        "figure6",
        data,
        labelled,
        key=key,
        band=band,
        panels=thesis_env_order(_present(labelled, "env")),
        expected=("no aux", "all"),
    )


def _one_env(labelled: pd.DataFrame, base: str, figure: str) -> tuple[pd.DataFrame, str, list[str]]:
    """Keep one env: the thesis' ``base`` (any version), else the first env the study has."""
    envs = _present(labelled, "env")
    match = [e for e in envs if env_base(e) == base]
    env = match[0] if match else (envs[0] if envs else f"{base}-v5")
    notes = [] if match or not envs else [f"{figure}: the study has no {base} runs; drawing {env} instead"]
    return labelled[labelled["env"] == env], env, notes


def figure4_frames(data: StudyData, key: str = DEFAULT_KEY, band: str = "t68") -> CurveSet:
    """Figure 4: Humanoid, caus on the actor / critic / both representations, and no aux."""
    labelled, env, notes = _one_env(with_labels(data.runs, role_apply), "Humanoid", "figure4")
    expected = ("no aux", "caus (actor)", "caus (critic)", "caus (both)")
    return _curve_set(
        "figure4", data, labelled, key=key, band=band, panels=[env], expected=expected, notes=notes
    )


GRAD_KEYS = ("grads/actor", "grads/critic", "grads/aux")


def figure8_frames(data: StudyData, key: str = DEFAULT_KEY, band: str = "t68") -> CurveSet:
    """Figure 8: per normaliser (panels), with and without the aux loss (labels): the mean |g| of the
    actor, critic and aux gradients and the reward (``summary`` has a ``key`` column)."""
    runs = data.runs.copy()
    runs["norm"] = [norm_name(r) for _, r in runs.iterrows()] if len(runs) else []
    labelled = with_labels(runs, role_losses, within=("env", "norm"))
    labelled, _, notes = _one_env(labelled, "Humanoid", "figure8")
    present = _present(labelled, "norm")
    norms = [*NORM_ORDER, *(n for n in present if n not in NORM_ORDER)]
    aux = [lab for lab in _present(labelled, "label") if lab != "no aux"] or ["caus"]
    return _curve_set(
        "figure8",
        data,
        labelled,
        key=key,
        band=band,
        panels=norms,
        expected=["no aux", *aux],
        panel_col="norm",
        keys=[*GRAD_KEYS, key],
        notes=notes,
    )


@dataclass(frozen=True)
class SeedCurves:
    """Figure 7: per-seed curves (no averaging) of one arm: the reward key and each aux loss value."""

    study: str
    env: str
    label: str
    key: str
    curves: pd.DataFrame
    """Columns seed, epoch, key, value (key: the reward key or ``aux/<owner>/<loss>``)."""
    seeds: list[int]
    losses: list[str]
    aux_keys: dict[str, str]
    """loss -> the stored key drawn for it (``aux/critic/<loss>``, else ``aux/actor/<loss>``)."""
    cells: list[Cell]
    notes: list[str]

    @property
    def missing(self) -> list[str]:
        return [*incomplete(self.cells), *self.notes]


def figure7_frames(data: StudyData, key: str = DEFAULT_KEY, seeds: Sequence[int] | None = None) -> SeedCurves:
    """Figure 7: Humanoid, "all" (the four priors), two seeds: reward and the four aux loss values."""
    from roboaux_lab.db import curves as read_curves

    labelled, env, notes = _one_env(with_labels(data.runs, role_losses), "Humanoid", "figure7")
    plotted = labelled[labelled["state"].isin(SUCCEEDED) & (labelled["label"] == "all")]
    have = sorted(int(s) for s in plotted["seed"].unique())
    thesis = [s for s in FIGURE7_SEEDS if s in have]
    chosen = [s for s in have if s in set(seeds)] if seeds else thesis if len(thesis) == 2 else have[:2]
    if seeds and (absent := sorted(set(seeds) - set(have))):
        notes.append(f"figure7 {env} / all: seeds {absent} have no succeeded run")
    elif len(chosen) < 2:
        notes.append(f"figure7 {env} / all: {len(chosen)} seed(s) plotted, the thesis compares two")
    losses = ["tc", "prop", "caus", "repeat"]  # the thesis' order
    stored: set[str] = set()
    df = pd.DataFrame(columns=["seed", "epoch", "key", "value"])
    if chosen:
        raw = read_curves(study=data.study, db=data.db)
        raw = raw[raw["job"].isin(plotted[plotted["seed"].isin(chosen)]["job"])]
        stored = set(raw["key"].unique())
        df = raw[["seed", "epoch", "key", "value"]]
    aux_keys = {}
    for loss in losses:
        found = [k for k in (f"aux/critic/{loss}", f"aux/actor/{loss}") if k in stored]
        aux_keys[loss] = found[0] if found else f"aux/critic/{loss}"
        if chosen and not found:
            notes.append(f"figure7 {env} / all: no stored aux/*/{loss} values")
    if chosen and key not in stored:
        raise ReportError(
            f"unknown key {key!r} for study {data.study!r}; stored keys: {', '.join(sorted(stored))}"
        )
    wanted = {key, *aux_keys.values()}
    df = df[df["key"].isin(wanted)].reset_index(drop=True)
    cs = cells("figure7", labelled, [env], ["all"], data.study)
    return SeedCurves(data.study, env, "all", key, df, chosen, losses, aux_keys, cs, notes)
