"""``roboaux report tune NAME``: a sweep in one figure (reports/tune-NAME.png).

Three panels: the optimisation history (each completed trial's value, the best so far, pruned
trials at their last reported value, the untuned defaults and, when normalised, no aux at 0); the
searched keys' importances (PED-ANOVA over the completed trials); and the intermediate values per
epoch that the pruner compared, completed trials against pruned and failed ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from roboaux_lab.reports.figures import style
from roboaux_lab.reports.loading import NothingToDraw
from roboaux_lab.reports.make import Result, save
from roboaux_lab.tune.results import SweepResults

COLOURS = {"COMPLETE": "#1b9e77", "PRUNED": "#d95f02", "FAIL": "#7f7f7f", "RUNNING": "#7570b3"}


def tune_figure(results: SweepResults, out: Path, formats: Sequence[str]) -> Result:
    sweep = results.sweep
    if not any(t.value is not None or t.intermediate for t in results.trials):
        raise NothingToDraw(
            f"sweep {sweep.store_name!r} has no trial with a value yet", [f"roboaux tune run {sweep.name}"]
        )
    with style():
        fig = Figure(figsize=(16, 4.6), layout="constrained")
        history, importance, curves = fig.subplots(1, 3, width_ratios=[1.2, 0.8, 1.2])
        _history(history, results)
        _importances(importance, results)
        _curves(curves, results)
        fig.suptitle(f"sweep {sweep.store_name}: {len(results.trials)} trials", fontweight="bold")
    name = f"tune-{sweep.store_name}"
    caption = (
        "Optimisation history, parameter importances, and the intermediate values the pruner compared "
        "(completed vs pruned trials)."
    )
    return Result(name, save(fig, out, name, formats), [], sweep.store_name, caption, _ylabel(results))


def _ylabel(results: SweepResults) -> str:
    o = results.sweep.objective
    return f"{o.aggregate} final {o.key.rsplit('/', 1)[-1]}" + (", relative to no aux" if o.normalise else "")


def _history(ax: Axes, results: SweepResults) -> None:
    done = [(t.number, t.value) for t in results.trials if t.state == "COMPLETE" and t.value is not None]
    pruned = [(t.number, t.intermediate[max(t.intermediate)]) for t in results.trials
              if t.state == "PRUNED" and t.intermediate]  # fmt: skip
    if done:
        x, y = map(np.asarray, zip(*done, strict=True))
        ax.scatter(x, y, color=COLOURS["COMPLETE"], label="completed", zorder=3)
        best = np.maximum.accumulate(y) if results.sweep.direction == "maximize" else np.minimum.accumulate(y)
        ax.step(x, best, where="post", color="black", lw=1.2, label="best so far")
    if pruned:
        x, y = map(np.asarray, zip(*pruned, strict=True))
        ax.scatter(x, y, marker="x", color=COLOURS["PRUNED"], label="pruned (last reported)", zorder=3)
    defaults = [t.value for t in results.trials if t.label == "defaults" and t.value is not None]
    if defaults:
        ax.axhline(defaults[0], ls="--", color="#7570b3", lw=1, label="defaults")
    if results.sweep.objective.normalise:
        ax.axhline(0.0, ls=":", color="grey", lw=1, label="no aux")
    ax.set(title="optimisation history", xlabel="trial", ylabel=_ylabel(results))
    ax.legend(loc="best", fontsize="small")


def _importances(ax: Axes, results: SweepResults) -> None:
    ax.set_title("parameter importances")
    if not results.importances:
        ax.text(0.5, 0.5, "needs 2+ completed trials", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    import seaborn as sns

    df = pd.DataFrame({"key": list(results.importances), "importance": list(results.importances.values())})
    sns.barplot(df, x="importance", y="key", ax=ax, color=COLOURS["COMPLETE"])
    ax.set(xlabel="share (PED-ANOVA)", ylabel="")


def _curves(ax: Axes, results: SweepResults) -> None:
    rows = [(t.number, t.state, e, v) for t in results.trials for e, v in sorted(t.intermediate.items())]
    ax.set(title="intermediate values", xlabel="epoch", ylabel="reported value")
    if not rows:
        ax.text(0.5, 0.5, "no epoch reported yet", ha="center", va="center", transform=ax.transAxes)
        return
    import seaborn as sns

    df = pd.DataFrame(rows, columns=["trial", "state", "epoch", "value"])
    df["state"] = df["state"].str.lower()
    palette = {k.lower(): c for k, c in COLOURS.items()}
    sns.lineplot(df, x="epoch", y="value", hue="state", units="trial", estimator=None, ax=ax,
                 palette=palette, lw=1, alpha=0.8)  # fmt: skip
    ax.legend(title=None, fontsize="small")
