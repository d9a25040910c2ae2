"""``roboaux report claims``: the measured claims as ``reports/claims.md`` and ``claims.csv``.

The numbers come from :mod:`roboaux_lab.reports.claims`; this module only formats and writes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from roboaux_lab.reports import make
from roboaux_lab.reports import stats as st
from roboaux_lab.reports.claims import (
    MARGIN,
    MIN_RUNS,
    VERDICTS,
    ClaimsTable,
    check_claims,
)
from roboaux_lab.reports.claims_data import CLAIMS, Claim
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.scores import _ci, _p
from roboaux_lab.reports.tables import markdown

FULL_STEPS = "1M steps (500 epochs)"


def _compared(arm: object, baseline: object) -> str:
    if isinstance(arm, str):
        return f"{arm} vs {baseline}" if isinstance(baseline, str) else arm
    return "—"


def display(table: pd.DataFrame) -> pd.DataFrame:
    """One line per claim, each estimate with its CI in one cell: "+12.3 [-4.0, 30.1]"."""
    return pd.DataFrame(
        {
            "claim": table["id"],
            "compared": [_compared(r.arm, r.baseline) for r in table.itertuples()],
            "expects": table["direction"],
            "Δ final return [95% CI]": [_ci(r.diff, r.diff_lo, r.diff_hi) for r in table.itertuples()],
            "P(arm > baseline) [95% CI]": [_ci(r.p_improve, r.p_lo, r.p_hi, _p) for r in table.itertuples()],
            "n": [f"{r.n_arm}/{r.n_base}" if r.verdict != "not scored" else "—" for r in table.itertuples()],
            "verdict": table["verdict"],
            "why": table["why"],
        }
    )


def counts(table: pd.DataFrame) -> str:
    """ "3 supported, 1 contradicted, ..." in :data:`VERDICTS` order."""
    got = table["verdict"].value_counts()
    return ", ".join(f"{int(got[v])} {v}" for v in VERDICTS if v in got)


def notes(*, budget: str, last: int, reps: int, seed: int) -> list[str]:
    """What the numbers are and what the verdicts can say (one string per point)."""
    out = [
        f"Score of a run: the mean of `rollout/return_history` over its last {last} epochs (succeeded runs, "
        "finite scores). Δ = mean(arm) − mean(baseline), in the claim's one env.",
        f"95% CI: percentile bootstrap, {reps} replications, the two arms' runs resampled independently "
        f"(stratified by arm within the env); generators `default_rng([{seed}, crc32(claim|statistic)])`, "
        "so reruns give the same numbers. P(arm > baseline): the fraction of run pairs where the arm "
        "scores higher, ties ½ (rliable). It is shown, not used by the verdict.",
        f"Verdicts, with m = {MARGIN:.0%} of the baseline's |mean|: *helps* / *better-than* supported when "
        "the CI's lower bound > 0, contradicted when its upper bound < 0; *hurts* the mirror image; "
        "*no effect* supported when the CI lies within ±m, contradicted when it lies wholly outside; "
        "*no gain* supported when the upper bound ≤ +m, contradicted when the lower bound > +m; "
        "*changes* the opposite of *no effect*. Anything else is inconclusive, and so is every claim "
        f"with fewer than {MIN_RUNS} scored runs in an arm.",
        "Why that is honest with 3 seeds: a verdict needs the whole interval on one side, and a CI "
        "that merely contains 0 never counts as *no effect*. A bootstrap of 3 runs has only "
        f"{st.distinct_resamples(3)} distinct resamples per arm and its interval is likely too narrow, so "
        "supported or contradicted means these runs separate, not that the claim is proven or refuted; "
        "across this many claims a few verdicts are expected by chance.",
    ]
    if budget != "full":
        out.append(
            f"The thesis' claims are about {FULL_STEPS}. Runs at a shorter budget "
            f"({budget}) check that each comparison can be made, not the claims themselves."
        )
    return out


def _words(claims: Sequence[Claim]) -> list[str]:
    """The thesis' words, one line per distinct quote, with the claims that rest on it."""
    by_quote: dict[tuple[str, str], list[str]] = {}
    for c in claims:
        by_quote.setdefault((c.quote, c.where), []).append(c.id)
    return [f"- {', '.join(ids)} ({where}): “{quote}”" for (quote, where), ids in by_quote.items()]


def claims_markdown(
    result: ClaimsTable, *, budget: str, profile: str, last: int, reps: int, seed: int
) -> str:
    """The claims as a markdown document: per figure a table, then the quotes, the rules, the gaps."""
    table = result.table
    lines = [
        "# The thesis' claims, checked against the store\n",
        f"Profile `{profile}` · budget `{budget}` · {counts(table)}.\n",
    ]
    for figure, rows in table.groupby("figure", sort=True):
        study = str(rows["study"].iloc[0])
        data = result.studies.get(study)
        read = data.store_name if data is not None and data.store_name else "not in the store"
        lines += [
            f"## {str(figure).replace('figure', 'Figure ')} (`{study}`: {read})\n",
            markdown(display(rows)),
        ]
    lines += ["## The thesis' words\n", *_words(CLAIMS), "", "## How to read the verdicts\n"]
    lines += [f"- {n}" for n in notes(budget=budget, last=last, reps=reps, seed=seed)]
    lines += ["", "## Missing runs\n", *([f"- {m}" for m in result.missing] or ["None."]), ""]
    return "\n".join(lines)


def claims_report(
    *,
    db: str | None = None,
    budget: str | None = None,
    profile: str | None = None,
    last: int = 10,
    reps: int = 10_000,
    seed: int = 0,
    out: Path = Path("reports"),
    name: str = "claims",
) -> tuple[make.Result, ClaimsTable]:
    """Measure every claim and write ``out/claims.md`` and ``out/claims.csv``.

    Raises:
        ReportError: Bad input (last < 1, reps < 100).
        NothingToDraw: No claim's study has runs in the store.
    """
    if last < 1 or reps < 100:
        raise ReportError(f"need --last >= 1 and --reps >= 100, got {last} and {reps}")
    result = check_claims(db=db, budget=budget, profile=profile, last=last, reps=reps, seed=seed)
    stored = [d for d in result.studies.values() if d.store_name]
    shown = budget or ", ".join(sorted({str(d.budget) for d in stored}))  # the budget(s) read
    chosen = next(iter(result.studies.values())).profile
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.md", out / f"{name}.csv"]
    paths[0].write_text(
        claims_markdown(result, budget=shown, profile=chosen, last=last, reps=reps, seed=seed)
    )
    result.table.to_csv(paths[1], index=False)
    attempts = sorted({int(a) for d in stored for a in d.runs["attempt"].dropna()})
    res = make.Result(
        name,
        paths,
        list(result.missing),
        ", ".join(str(d.store_name) for d in stored),
        "The thesis' qualitative claims (figures 4-8) beside the final-return differences measured here.",
        f"profile {chosen}; {counts(result.table)}",
        attempts,
    )
    return res, result
