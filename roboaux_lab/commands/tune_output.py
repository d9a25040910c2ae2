"""What ``roboaux tune`` prints: live trial lines while it runs, and the status table."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rich.console import Console, Group, RenderableType
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from roboaux_lab.tune.results import SweepResults, TrialRow, sweep_epochs
from roboaux_lab.tune.tuner import NOT_RECORDED

STYLES = {"COMPLETE": "green", "PRUNED": "yellow", "FAIL": "red", "RUNNING": "cyan", "WAITING": "dim"}


def params_text(params: Mapping[str, Any], *, short: bool = False) -> str:
    """``key=value, ...``; short: each key's last part (``aux.weights.caus`` -> ``caus``)."""
    items = [(k.rsplit(".", 1)[-1] if short else k, v) for k, v in params.items()]
    return ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in items)


class TrialLines:
    """The tuner's events as one line each (:class:`roboaux_lab.tune.TuneEvents`)."""

    def __init__(self, console: Console) -> None:
        self.console = console

    def trial_started(self, number: int, label: str, params: Mapping[str, Any], resumed: bool) -> None:
        how = "resumed" if resumed else "started"
        name = f" ({label})" if label else ""
        self.console.print(
            f"trial {number}{escape(name)} {how}: {escape(params_text(params))}", highlight=False
        )

    def trial_ended(self, number: int, state: str, value: float | None, reason: str | None) -> None:
        what = f"{value:.4g}" if value is not None else escape(reason or "")
        self.console.print(f"trial {number} [{STYLES.get(state, '')}]{state}[/]: {what}", highlight=False)


def _value(t: TrialRow) -> str:
    if t.value is not None:
        return f"{t.value:.4g}"
    if t.intermediate:
        last = max(t.intermediate)
        return f"({t.intermediate[last]:.4g} at {last})"
    return ""


def param_headers(results: SweepResults) -> dict[str, str]:
    """Each searched key's column header: its last part (``aux.weights.caus`` -> ``caus``), or the
    whole key where two keys end alike. Keys a trial has beyond the sweep's search come last."""
    keys = list(
        dict.fromkeys([d.key for d in results.sweep.search] + [k for t in results.trials for k in t.params])
    )
    short = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: s if short.count(s) == 1 else k for k, s in zip(keys, short, strict=True)}


def _param(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def spans(numbers: list[int]) -> str:
    """``trials 0-23, 30`` (``trial 4`` for one): sorted numbers as runs."""
    runs: list[list[int]] = []
    for n in sorted(numbers):
        if runs and n == runs[-1][1] + 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    text = ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)
    return f"trial{'s' if len(numbers) > 1 else ''} {text}"


def rules_line(results: SweepResults, kind: str) -> Text | None:
    """``pruner: RULE (trials 24-29); not recorded (trials 0-23)``: each rule the asked trials ran
    under (``kind`` "pruner" or "sampler"), first trial first, unrecorded ones last; None before any."""
    groups: dict[str, list[int]] = {}
    for t in results.trials:
        if t.state != "WAITING":  # not asked yet: it ran under nothing
            groups.setdefault(getattr(t, kind) or NOT_RECORDED, []).append(t.number)
    if not groups:
        return None
    order = sorted(groups, key=lambda r: (r == NOT_RECORDED, min(groups[r])))
    return Text(f"{kind}: " + "; ".join(f"{r} ({spans(groups[r])})" for r in order))


def _reason(t: TrialRow) -> str:
    """Why it ended so, with the rule that pruned it where the pruner did (and recorded it)."""
    return f"{t.reason} by {t.pruned_by}" if t.pruned_by else str(t.reason)


def status(results: SweepResults, where: str, dashboard: str, *, jobs: bool = False) -> RenderableType:
    """The sweep's head line, a table of its trials (a column per searched key, 3 significant
    digits, so that it fits 80 columns), why trials failed or were pruned, the no-aux reference and
    the best trial with its whole keys. ``jobs``: each trial's job hashes as a last column."""
    sweep = results.sweep
    counts = results.counts()
    head = Text.assemble(
        (sweep.store_name, "bold"),
        f" beside {where}: {len(results.trials)} of {sweep.trials} trials (",
        ", ".join(f"{n} {s.lower()}" for s, n in counts.items()) or "none yet",
        f"); objective {sweep.objective.aggregate} of {sweep.objective.key}"
        + (" relative to no aux" if sweep.objective.normalise else "")
        + f", {sweep.direction}",
    )
    headers = param_headers(results)
    table = Table(box=None, header_style="bold", padding=(0, 1), collapse_padding=True, pad_edge=False)
    table.add_column("trial")  # with its label, if any: a label column of its own would not fit 80
    table.add_column("state")
    table.add_column("value", justify="right")
    for h in headers.values():
        table.add_column(h, justify="right")
    table.add_column("epochs", justify="right")
    if jobs:
        table.add_column("jobs")
    epochs = sweep_epochs(sweep)
    for t in results.trials:
        trained = sum(results.job_epochs.get(j, 0) for j in t.jobs)
        planned = len(t.jobs) * epochs
        row: list[RenderableType] = [
            Text(f"{t.number} {t.label}".rstrip()),
            Text(t.state.lower(), style=STYLES.get(t.state, "")),
            _value(t),
            *(Text(_param(t.params[k]) if k in t.params else "") for k in headers),
            f"{trained}/{planned}" if t.jobs else "",
        ]
        table.add_row(*row, *([" ".join(j[:8] for j in t.jobs)] if jobs else []))
    lines: list[RenderableType] = [head, table]
    # the rules: a resumed sweep may have changed them, and its trials would then not compare
    lines += [r for r in (rules_line(results, k) for k in ("pruner", "sampler")) if r is not None]
    why = [t for t in results.trials if t.reason]  # below the table: a reason is a sentence, too wide
    lines += [Text(f"trial {t.number}: {_reason(t)}", style=STYLES.get(t.state, "")) for t in why]
    scores = ", ".join(f"{e} {v:.4g}" for e, v in results.baseline_scores.items() if not math.isnan(v))
    base = (
        "jobs " + " ".join(c.job[:8] for c in results.baseline) if jobs else f"{len(results.baseline)} jobs"
    )
    lines.append(Text(f"no aux (reference, not a trial): {scores or 'not finished'}; {base}"))
    saved, trained = results.epochs_saved()
    if saved:
        share = saved / (saved + trained)
        lines.append(
            Text(f"pruning saved {saved} job-epochs ({share:.0%} of what the sweep would have trained)")
        )
    best = results.best
    if best is not None:
        lines.append(Text(f"best: trial {best.number}, {best.value:.4g}: {params_text(best.params)}"))
    lines.append(Text(f"dashboard: optuna-dashboard {dashboard}", style="dim"))
    if not jobs:
        lines.append(Text(f"job hashes: roboaux tune status {sweep.name} --jobs", style="dim"))
    return Group(*lines)
