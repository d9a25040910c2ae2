"""``roboaux report all``: every figure and table there is data for, and ``reports/index.md``.

The index shows each figure with its caption and what it was drawn from, Table 1, the statistics,
the provenance of the runs drawn (git commits and package versions, from their stored attempts),
and one line per cell that is missing, unfinished, failed or diverged.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import pandas as pd

from roboaux_lab.reports import loading, make, roles
from roboaux_lab.reports.claims_report import claims_report
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.tables import markdown

STORE_FIGURES = ("figure4", "figure5", "figure6", "figure7", "figure8")
ARCH_ENV = "Humanoid-v5"
"""Figures 1 and 2 in ``report all``: the thesis' main env, sized by the study's stored net config."""
STATS_STUDIES = ("individual-losses", "joint-losses")
PROVENANCE = [
    "git_commit",
    "git_dirty",
    "python_version",
    "torch_version",
    "gymnasium_version",
    "mujoco_version",
    "roboaux_version",
]


@dataclass
class Report:
    """What ``report all`` wrote, and what it could not draw (name -> why)."""

    results: list[make.Result] = field(default_factory=list)
    skipped: dict[str, list[str]] = field(default_factory=dict)
    index: Path | None = None

    @property
    def store_results(self) -> list[make.Result]:
        return [r for r in self.results if r.name not in ("figure1", "figure2", "figure3")]


def provenance(attempts: Sequence[int], db: str | None) -> pd.DataFrame:
    """Distinct (commit, dirty, versions) of the given attempts, with how many runs each."""
    from roboaux_lab.db import RunStore

    records = []
    with RunStore(db) as store:
        for a in sorted(set(attempts)):
            rec = store.get_attempt(a)
            if rec is not None:
                records.append({k: getattr(rec, k) for k in PROVENANCE})
    cols = [*PROVENANCE, "runs"]
    if not records:
        return pd.DataFrame(columns=cols)
    df = pd.DataFrame(records).astype(object).fillna("?")
    df["git_commit"] = df["git_commit"].map(lambda c: str(c)[:12])
    out = df.groupby(PROVENANCE, dropna=False).size().reset_index(name="runs")
    return out.sort_values("runs", ascending=False, ignore_index=True)[cols]


def _try(report: Report, name: str, fn: Callable[[], Any]) -> make.Result | None:
    try:
        res = fn()
    except loading.NothingToDraw as e:
        report.skipped[name] = [str(e), *e.missing]
        return None
    except ReportError as e:
        report.skipped[name] = [str(e)]
        return None
    result: make.Result = res[0] if isinstance(res, tuple) else res
    report.results.append(result)
    return result


def report_all(
    *,
    study: str | None = None,
    db: str | None = None,
    key: str = roles.DEFAULT_KEY,
    band: str = "t68",
    formats: Sequence[str] = ("png",),
    out: Path = Path("reports"),
    reps: int = 10_000,
    seed: int = 0,
    profile: str | None = None,
) -> Report:
    """Write every figure and table there is data for, then ``out/index.md``.

    Args:
        study: Read every figure from this one study (default: each figure's own study).
        db, key, band, formats, out: As for the single figures.
        reps, seed: Of the bootstrap in the statistics.
        profile: The fidelity profile of the runs drawn (default: each study's own).
    """
    make.check_band(band)
    formats = make.check_formats(formats)
    report = Report()
    arch_study = study or roles.DEFAULT_STUDIES["figure5"]
    for name in ("figure1", "figure2"):
        drawn = _try(
            report,
            name,
            partial(make.architecture, name, study=arch_study, db=db, env=ARCH_ENV, formats=formats, out=out),
        )
        if drawn is None:  # no runs to read the sizes from: draw the default config instead
            report.skipped.pop(name, None)
            _try(report, name, partial(make.architecture, name, env=ARCH_ENV, formats=formats, out=out))
    _try(report, "figure3", partial(make.renders, formats=formats, out=out))
    for name in STORE_FIGURES:
        fig = partial(
            make.curve_figure,
            name,
            study=study,
            db=db,
            key=key,
            band=band,
            formats=formats,
            out=out,
            profile=profile,
        )
        _try(report, name, fig)
    _try(report, "table1", partial(make.table1, studies=[study] if study else None, db=db, out=out, csv=True))
    for s in [study] if study else STATS_STUDIES:
        name = "stats" if s in (study, roles.DEFAULT_STUDIES["stats"]) else f"stats-{s}"
        _try(
            report,
            name,
            partial(
                make.score_stats,
                study=s,
                db=db,
                key=key,
                reps=reps,
                seed=seed,
                out=out,
                name=name,
                profile=profile,
            ),
        )
    _try(report, "claims", partial(claims_report, db=db, profile=profile, reps=reps, seed=seed, out=out))
    report.index = write_index(report, out=out, db=db, key=key, band=band)
    return report


def _figure_section(res: make.Result, out: Path) -> list[str]:
    title = res.name.replace("figure", "Figure ")
    png = next((p for p in res.paths if p.suffix == ".png"), res.paths[0] if res.paths else None)
    lines = [f"## {title}\n", res.caption + "\n"]
    if png is not None:
        lines.append(f"![{res.name}]({png.relative_to(out).as_posix()})\n")
    others = [p.name for p in res.paths if p != png]
    lines.append(f"_{res.detail}_" + (f" · also: {', '.join(others)}" if others else "") + "\n")
    if res.missing:
        lines += ["Missing or incomplete:\n", *[f"- {m}" for m in res.missing], ""]
    return lines


def write_index(report: Report, *, out: Path, db: str | None, key: str, band: str) -> Path:
    """``out/index.md``: figures, tables, provenance and the missing cells."""
    from roboaux_lab.reports.stats import BANDS

    out.mkdir(parents=True, exist_ok=True)
    lines = [
        "# roboaux-lab report\n",
        f"Store: `{loading.store_name(db)}` · y axis: `{key}` · band: {BANDS[band]}.\n",
    ]
    by_name = {r.name: r for r in report.results}
    for name in make.FIGURES:
        if name in by_name:
            lines += _figure_section(by_name[name], out)
        elif name in report.skipped:
            lines += [
                f"## {name.replace('figure', 'Figure ')}\n",
                make.CAPTIONS[name] + "\n",
                "**Not drawn:** " + report.skipped[name][0] + "\n",
                *[f"- {m}" for m in report.skipped[name][1:]],
                "",
            ]
    for res in report.results:
        if res.name == "table1" or res.name.startswith("stats"):
            body = res.paths[0].read_text().split("\n", 1)[1] if res.paths else ""
            heading = (
                "Table 1: model hyperparameters"
                if res.name == "table1"
                else f"Does an auxiliary loss help? (`{res.study}`)"
            )
            lines += [
                f"## {heading}\n",
                body.strip() + "\n",
                f"Files: {', '.join(p.name for p in res.paths)}\n",
            ]
        if res.name == "claims" and len(res.paths) == 2:  # its own file: figure headings of its own
            md, csv = (p.name for p in res.paths)
            lines += ["## The thesis' claims, checked\n", f"{res.detail}: [{md}]({md}) · also: {csv}\n"]
    for name, why in report.skipped.items():
        if name in ("table1", "claims") or name.startswith("stats"):
            lines += [f"## {name}\n", "**Not made:** " + why[0] + "\n"]
    attempts = [a for r in report.store_results for a in r.runs]
    if attempts:
        lines += ["## Provenance of the runs drawn\n", markdown(provenance(attempts, db))]
    all_missing = [m for r in report.results for m in r.missing]
    all_missing += [m for why in report.skipped.values() for m in why[1:]]
    lines += [
        "## Missing, unfinished, failed or diverged cells\n",
        *([f"- {m}" for m in dict.fromkeys(all_missing)] or ["None: every expected cell has all its runs."]),
        "",
    ]
    path = out / "index.md"
    path.write_text("\n".join(lines))
    return path
