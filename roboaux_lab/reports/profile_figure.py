"""``report profiles``: one panel per env, one colour per arm, one line style per profile; and
the files (:func:`write_profiles`, what the command calls)."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from roboaux_lab.config import BUDGETS
from roboaux_lab.reports.annotate import profile_note
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.figures import BAND_NOTES, MISSING_COLOUR, plot_curves, plot_missing, style, y_label
from roboaux_lab.reports.make import Result, check_band, check_formats, save
from roboaux_lab.reports.palette import ordered_palette
from roboaux_lab.reports.profiles import ProfileCurves, profiles_frames
from roboaux_lab.reports.roles import DEFAULT_KEY

STYLE_NAMES = {"-": "solid", "--": "dashed", ":": "dotted", "-.": "dash-dot"}


def line_label(arm: str, profile: str) -> str:
    """A drawn line's label (Line2D.get_label): ``tc (code)``."""
    return f"{arm} ({profile})"


def profiles_figure(pc: ProfileCurves, ncols: int = 2) -> Figure:
    """Each env's arms under every profile: the same colour per arm, a line style per profile, the
    band as in the other figures. A profile with no runs in a panel says so, with its command."""
    colours = ordered_palette(pc.labels)
    with style():
        n = max(len(pc.panels), 1)
        cols = max(1, min(ncols, n))
        rows = math.ceil(n / cols)
        size = (5.6, 3.9) if n > 1 else (7.6, 4.6)
        fig = Figure(figsize=(size[0] * cols, size[1] * rows + 1.1), layout="constrained")
        axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel().tolist()
        for ax in axes[n:]:
            ax.set_visible(False)
        for ax, panel in zip(axes, pc.panels, strict=False):
            ax.set_title(panel)
            here = pc.summary[pc.summary["panel"] == panel]
            absent = [p for p in pc.profiles if here[here["profile"] == p].empty]
            if here.empty:
                plot_missing(ax, "no runs: " + "; ".join(pc.hint(p, panel) for p in pc.profiles))
                continue
            for profile in pc.profiles:
                mine = here[here["profile"] == profile]
                if mine.empty:
                    continue
                mine = mine.assign(label=[line_label(a, profile) for a in mine["label"]])
                palette = {line_label(a, profile): colours[a] for a in pc.labels}
                order = [line_label(a, profile) for a in pc.labels]
                plot_curves(mine, ax=ax, palette=palette, order=order, linestyle=pc.linestyle(profile))
            if absent:
                text = "; ".join(f"no {p} runs: {pc.hint(p, panel)}" for p in absent)
                ax.text(0.02, 0.98, textwrap.fill(text, 60), transform=ax.transAxes, ha="left", va="top",
                        color=MISSING_COLOUR, fontsize="x-small", style="italic", zorder=5,
                        bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none"})  # fmt: skip
            ax.set_xlabel("epochs")
            ax.set_ylabel(y_label(pc.key))
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 5))
            ax.margins(x=0.01)
        drawn = [a for a in pc.labels if a in set(pc.summary["label"])]
        handles = [Line2D([], [], color=colours[a], lw=2.2, label=a) for a in drawn]
        handles += [
            Line2D(
                [], [], color="0.2", lw=1.6, ls=pc.linestyle(p), label=f"{p} ({STYLE_NAMES[pc.linestyle(p)]})"
            )
            for p in pc.profiles
        ]
        ncols = min(len(handles), 4 * cols)  # about four entries per panel width
        fig.legend(handles=handles, loc="outside upper center", ncols=ncols, fontsize="medium")
        _footer(fig, pc)
        versus = " vs ".join(pc.profiles)
        budget = f", budget {pc.budget}" if pc.budget else ""
        profile_note(fig, versus, f"study {pc.study}{budget}: what the released code's bugs changed")
    return fig


def _footer(fig: Figure, pc: ProfileCurves) -> None:
    """Seeds and band; then what is missing: a whole profile in one line, else the cells per env."""
    ns = sorted(set(pc.seeds.values()))
    lines = []
    if ns == [1]:
        lines.append("one seed per curve: no band")
    elif ns:
        seeds = f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}–{ns[-1]}"
        lines.append(f"mean over {seeds} seeds; band: {BAND_NOTES.get(pc.band, pc.band)}")
    gone = [p for p in pc.profiles if pc.stores.get(p) is None]
    at = f" at budget {pc.budget}" if pc.budget else ""
    lines += [f"no {p} runs{at}: {pc.hint(p)}" for p in gone]
    lacking: dict[str, list[str]] = {}
    for c in pc.cells:
        drawn_here = not pc.summary[pc.summary["panel"] == c.panel].empty
        if c.plotted == 0 and drawn_here and not any(c.label.endswith(f" ({p})") for p in gone):
            lacking.setdefault(c.panel, []).append(c.label)
    if lacking:
        lines.append("missing: " + "; ".join(f"{p}: {', '.join(labs)}" for p, labs in lacking.items()))
    if lines:
        text = "\n".join(textwrap.fill(line, 150) for line in lines)
        fig.supxlabel(text, fontsize="x-small", color=MISSING_COLOUR, ha="left", x=0.01)


def write_profiles(
    study: str,
    *,
    db: str | None = None,
    budget: str | None = None,
    key: str = DEFAULT_KEY,
    band: str = "t68",
    formats: Sequence[str] = ("png",),
    out: Path = Path("reports"),
) -> Result:
    """``out/profiles-STUDY.png``: the study's ``thesis`` and ``code`` runs overlaid (what the released
    code's bugs changed), per env and arm, at one budget (default: the one both profiles have)."""
    check_band(band)
    check_formats(formats)
    if budget is not None and budget not in BUDGETS:
        raise ReportError(f"unknown budget {budget!r}; valid: {', '.join(BUDGETS)}")
    pc = profiles_frames(study, db, key=key, band=band, budget=budget)
    name = f"profiles-{pc.study}"
    paths = save(profiles_figure(pc), out, name, formats)
    stores = ", ".join(f"{p}: {s or 'no runs'}" for p, s in pc.stores.items())
    caption = f"Study {pc.study}, {' vs '.join(pc.profiles)} profiles: what the released code's bugs changed."
    detail = f"budget {pc.budget}; stored as {stores}; y = {key}"
    return Result(name, paths, pc.missing, pc.study, caption, detail, pc.attempts)
