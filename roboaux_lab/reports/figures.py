"""Drawing: precomputed frames in, matplotlib Axes / Figures out (rliable's plot_utils style).

Nothing here reads the store or computes a statistic. The axes-level functions take ``ax=None``
(a new figure is made if needed) and return the Axes; the figure-level functions compose them.
Figures are plain :class:`matplotlib.figure.Figure` objects (no pyplot state), styled with
seaborn's "whitegrid" theme, colours from :mod:`roboaux_lab.reports.palette`.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from roboaux_lab.reports.annotate import profile_note
from roboaux_lab.reports.frames import GRAD_KEYS, CurveSet, SeedCurves
from roboaux_lab.reports.palette import SEED_COLOURS, arm_palette
from roboaux_lab.reports.roles import DEFAULT_KEY
from roboaux_lab.reports.stats import BANDS

BAND_ALPHA = 0.18
MISSING_COLOUR = "0.35"
KEY_LABELS = {
    DEFAULT_KEY: "cumulative reward",
    "grads/actor": "actor gradient (mean |g|)",
    "grads/critic": "critic gradient (mean |g|)",
    "grads/aux": "aux gradient (mean |g|)",
}
BAND_NOTES = {
    "t68": "68% t-interval of the mean",
    "std": "± 1 sample std",
    "ci95": "95% t-interval of the mean",
}


@contextmanager
def style() -> Iterator[None]:
    """seaborn's whitegrid theme with readable fonts, for figures made inside the block."""
    import seaborn as sns

    rc: dict[str, Any] = {**sns.axes_style("whitegrid"), **sns.plotting_context("notebook", font_scale=0.95)}
    rc.update(
        {"savefig.dpi": 150, "savefig.bbox": "tight", "legend.frameon": False, "axes.titleweight": "bold"}
    )
    with mpl.rc_context(rc):  # type: ignore[arg-type]
        yield


def new_axes(ax: Axes | None, figsize: tuple[float, float] = (6.4, 4.2)) -> Axes:
    if ax is not None:
        return ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig.subplots()


def y_label(key: str) -> str:
    return KEY_LABELS.get(key, key)


# --- axes level -------------------------------------------------------------------------------------


def plot_curves(
    summary: pd.DataFrame,
    *,
    ax: Axes | None = None,
    palette: Mapping[str, str],
    order: Sequence[str] | None = None,
    linewidth: float = 1.4,
    linestyle: str = "-",
) -> Axes:
    """Mean curves with their bands, one per label.

    Args:
        summary: Columns label, epoch, mean, lower, upper (one panel; see ``frames.summarise``).
        ax: Where to draw; None makes a new figure.
        palette: label -> colour.
        order: Labels to draw, in legend order (default: as they come).
        linewidth: Of the mean lines.
        linestyle: Of the mean lines (``report profiles`` draws one profile dashed).

    Returns:
        The Axes: one Line2D per label (label = the legend text, ydata = the mean) and one
        fill_between PolyCollection per label with a band (edges lower and upper).
    """
    ax = new_axes(ax)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # epochs
    labels = list(order) if order is not None else list(dict.fromkeys(summary["label"]))
    for label in labels:
        rows = summary[summary["label"] == label].sort_values("epoch")
        if rows.empty:
            continue
        x = rows["epoch"].to_numpy(dtype=float)
        colour = palette[label]
        mean = rows["mean"].to_numpy(dtype=float)
        ax.plot(x, mean, color=colour, lw=linewidth, ls=linestyle, label=label, zorder=3)
        lo, hi = rows["lower"].to_numpy(dtype=float), rows["upper"].to_numpy(dtype=float)
        ok = np.isfinite(lo) & np.isfinite(hi)
        if ok.any():
            ax.fill_between(
                x,
                lo,
                hi,
                where=ok,
                color=colour,
                alpha=BAND_ALPHA,
                lw=0,
                label=f"_{label} band",
                interpolate=False,
                zorder=2,
            )
    return ax


def plot_missing(ax: Axes, text: str) -> Axes:
    """Say in the panel itself that it has no data, and which command would produce it."""
    ax.text(
        0.5,
        0.5,
        textwrap.fill(text, 34),
        transform=ax.transAxes,
        ha="center",
        va="center",
        color=MISSING_COLOUR,
        fontsize="small",
        style="italic",
    )
    ax.set_xticks([])
    ax.set_yticks([])
    return ax


def plot_seed_curves(
    df: pd.DataFrame, *, key: str, seeds: Sequence[int], ax: Axes | None = None, logy: bool | None = None
) -> Axes:
    """One line per seed of one key (figure 7): columns seed, epoch, key, value."""
    ax = new_axes(ax)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    rows = df[df["key"] == key]
    for i, seed in enumerate(seeds):
        r = rows[rows["seed"] == seed].sort_values("epoch")
        if len(r):
            ax.plot(
                r["epoch"],
                r["value"],
                color=SEED_COLOURS[i % len(SEED_COLOURS)],
                lw=1.3,
                label=f"seed {seed}",
            )
    values = rows["value"].to_numpy(dtype=float)
    values = values[np.isfinite(values)]
    if logy is None:
        logy = bool(values.size) and values.min() > 0 and values.max() / values.min() > 100
    if logy:
        ax.set_yscale("log")
    return ax


# --- figure level -------------------------------------------------------------------------------------


def _grid(n: int, ncols: int, panel_size: tuple[float, float]) -> tuple[Figure, list[Axes]]:
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows + 0.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel().tolist()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def _footer(fig: Figure, lines: Sequence[str]) -> None:
    if lines:
        text = "\n".join(textwrap.fill(line, 150) for line in lines)
        fig.supxlabel(text, fontsize="x-small", color=MISSING_COLOUR, ha="left", x=0.01)


def seed_note(cs: CurveSet) -> str:
    ns = sorted(set(cs.seeds.values()))
    if not ns:
        return ""
    if ns[-1] == 1:
        return "one seed per curve: no band"
    seeds = f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}–{ns[-1]}"
    return f"mean over {seeds} seeds; band: {BAND_NOTES.get(cs.band, cs.band)}"


def _legend(fig: Figure, labels: Sequence[str], palette: Mapping[str, str], title: str | None = None) -> None:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=palette[lab], lw=2.2, label=lab) for lab in labels]
    if handles:
        fig.legend(
            handles=handles,
            loc="outside upper center",
            ncols=min(len(handles), 7),
            title=title,
            fontsize="medium",
            handlelength=1.8,
        )


def curves_figure(cs: CurveSet, *, palette: Mapping[str, str] | None = None, ncols: int = 2) -> Figure:
    """Figures 4, 5, 6: one panel per env, one curve and band per arm.

    Panels without any run say so (and name the study command); arms missing from a panel are
    listed under the figure.
    """
    palette = dict(palette or arm_palette(cs.labels))
    drawn_labels = [lab for lab in cs.labels if lab in set(cs.summary["label"])]
    with style():
        fig, axes = _grid(len(cs.panels), ncols, (5.6, 3.9) if len(cs.panels) > 1 else (7.6, 4.6))
        for ax, panel in zip(axes, cs.panels, strict=True):
            rows = cs.summary[cs.summary["panel"] == panel]
            ax.set_title(panel)
            if rows.empty:
                plot_missing(ax, f"no runs: {cs.panel_hint(panel)}")
                continue
            plot_curves(rows, ax=ax, palette=palette, order=cs.labels)
            ax.set_xlabel("epochs")
            ax.set_ylabel(y_label(cs.key))
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 5))
            ax.margins(x=0.01)
        _legend(fig, drawn_labels, palette)
        _footer(fig, [seed_note(cs), *_partial_lines(cs)])
        profile_note(fig, cs.profile)
    return fig


def _partial_lines(cs: CurveSet) -> list[str]:
    """'missing: Ant-v5: tc, prop' for panels that have data but lack some arms, and one line per
    cell with only some of its runs drawn (the others failed, diverged or are unfinished)."""
    out = []
    for panel in cs.panels:
        if cs.summary[cs.summary["panel"] == panel].empty:
            continue
        lacking = [c.label for c in cs.cells if c.panel == panel and c.plotted == 0]
        if lacking:
            out.append(f"{panel}: {', '.join(lacking)}")
    partial = [c.line().removeprefix(f"{c.figure} ") for c in cs.cells if c.plotted and not c.complete]
    return (["missing: " + "; ".join(out)] if out else []) + partial


def figure8(cs: CurveSet, *, palette: Mapping[str, str] | None = None) -> Figure:
    """Figure 8: columns = normalisers; rows = actor, critic, aux mean |g| (log scale), then reward."""
    palette = dict(palette or arm_palette(cs.labels))
    rows_keys = [*GRAD_KEYS, cs.key]
    drawn = [lab for lab in cs.labels if lab in set(cs.summary["label"])]
    with style():
        fig = Figure(figsize=(3.6 * len(cs.panels), 2.6 * len(rows_keys) + 0.9), layout="constrained")
        axes = fig.subplots(len(rows_keys), len(cs.panels), squeeze=False, sharex="col", sharey="row")
        for j, panel in enumerate(cs.panels):
            for i, key in enumerate(rows_keys):
                ax = axes[i][j]
                rows = cs.summary[(cs.summary["panel"] == panel) & (cs.summary["key"] == key)]
                if i == 0:
                    ax.set_title(panel)
                if j == 0:
                    ax.set_ylabel(y_label(key), fontsize="small")
                if i == len(rows_keys) - 1:
                    ax.set_xlabel("epochs")
                if rows.empty:
                    no_data = cs.summary[cs.summary["panel"] == panel].empty
                    ax.text(
                        0.5,
                        0.5,
                        f"no runs: {cs.panel_hint(panel)}" if no_data and i == 0 else "no data",
                        transform=ax.transAxes,
                        ha="center",
                        va="center",
                        color=MISSING_COLOUR,
                        fontsize="x-small",
                        style="italic",
                        wrap=True,
                    )
                    continue
                plot_curves(rows, ax=ax, palette=palette, order=cs.labels)
                if key in GRAD_KEYS and _wide_positive(cs.summary[cs.summary["key"] == key]["mean"]):
                    ax.set_yscale("log")
                else:
                    ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 5))
        _legend(fig, drawn, palette)
        _footer(fig, [seed_note(cs), *_partial_lines(cs)])
        profile_note(fig, cs.profile)
    return fig


def _wide_positive(values: pd.Series, decades: float = 1.3) -> bool:
    """Log scale only for positive values spanning more than ``decades`` (e.g. 1e-6 and 1e-2 aux grads)."""
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return bool(v.size) and v.min() > 0 and math.log10(v.max() / v.min()) > decades


def figure7(sc: SeedCurves) -> Figure:
    """Figure 7: the reward of each seed on top, then one panel per aux loss value (2 x 2)."""
    with style():
        fig = Figure(figsize=(10.5, 9.5), layout="constrained")
        grid = fig.add_gridspec(3, 2)
        top = fig.add_subplot(grid[0, :])
        top.set_title(f"{sc.env}: {sc.label}")
        if sc.curves.empty:
            plot_missing(top, f"no runs: roboaux study run {sc.study} --env {sc.env}")
        else:
            plot_seed_curves(sc.curves, key=sc.key, seeds=sc.seeds, ax=top, logy=False)
            top.set_ylabel(y_label(sc.key))
            top.set_xlabel("epochs")
        for n, loss in enumerate(sc.losses):
            ax = fig.add_subplot(grid[1 + n // 2, n % 2], sharex=top if not sc.curves.empty else None)
            key = sc.aux_keys[loss]
            ax.set_title(loss)
            if sc.curves[sc.curves["key"] == key].empty:
                ax.text(
                    0.5,
                    0.5,
                    f"no stored {key}",
                    transform=ax.transAxes,
                    ha="center",
                    va="center",
                    color=MISSING_COLOUR,
                    fontsize="small",
                    style="italic",
                )
                continue
            plot_seed_curves(sc.curves, key=key, seeds=sc.seeds, ax=ax)
            ax.set_ylabel(f"{key} (loss value)", fontsize="small")
            ax.set_xlabel("epochs")
        if sc.seeds:
            from matplotlib.lines import Line2D

            handles = [
                Line2D([], [], color=SEED_COLOURS[i % len(SEED_COLOURS)], lw=2.2, label=f"seed {s}")
                for i, s in enumerate(sc.seeds)
            ]
            fig.legend(handles=handles, loc="outside upper center", ncols=len(handles))
        _footer(fig, sc.notes)
        profile_note(fig, sc.profile)
    return fig


def band_description(band: str) -> str:
    return BANDS[band]
