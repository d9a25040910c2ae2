"""Store -> tidy frames for each figure: their curves, summaries, and what is missing.

Runs are read by :mod:`roboaux_lab.reports.loading` and given figure roles by
:mod:`roboaux_lab.reports.roles`; everything here returns long-form frames; nothing draws.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from roboaux_lab.names import NORM_ORDER
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.loading import StudyData, load_curves, study_hint, with_labels
from roboaux_lab.reports.roles import (
    DEFAULT_KEY,
    FIGURE7_SEEDS,
    SUCCEEDED,
    arm_normalisers,
    env_base,
    norm_name,
    role_apply,
    role_losses,
    thesis_env_order,
)
from roboaux_lab.reports.stats import BANDS, band_halfwidth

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
    profile: str = ""
    """The fidelity profile of the runs drawn (said on the figure)."""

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
    seeds = _seeds(curves, "panel")
    return CurveSet(
        figure, data.study, key, band, summary, panels, labels, cs, seeds, list(notes), data.profile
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
    asked = arm_normalisers(data.spec)  # "initial, no aux" runs the none job, in its own column
    runs["norm"] = [asked.get(str(r["arm"])) or norm_name(r) for _, r in runs.iterrows()] if len(runs) else []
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
    profile: str = ""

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
    return SeedCurves(data.study, env, "all", key, df, chosen, losses, aux_keys, cs, notes, data.profile)
