"""The thesis' claims (:mod:`~roboaux_lab.reports.claims_data`) beside what the store measures.

For each scored claim: the final-return difference arm − baseline (each run's score is the mean of
``rollout/return_history`` over its last ``last`` epochs, as in ``report stats``), with a 95%
stratified percentile-bootstrap CI (:func:`~roboaux_lab.reports.stats.difference_bootstrap_ci`: the
two arms' seeds resampled independently, within the claim's one env), P(arm > baseline) with its
CI, and a verdict. With ``m = MARGIN · |mean of the baseline|`` and the CI ``[lo, hi]``:

- helps, better-than: supported when lo > 0, contradicted when hi < 0;
- hurts: supported when hi < 0, contradicted when lo > 0;
- no effect: supported when −m ≤ lo and hi ≤ m, contradicted when lo > m or hi < −m;
- no gain: supported when hi ≤ m, contradicted when lo > m;
- changes: supported when lo > m or hi < −m, contradicted when −m ≤ lo and hi ≤ m;
- anything else: inconclusive.

A claim whose arm or baseline has fewer than ``MIN_RUNS`` runs with a final score is inconclusive
whatever its CI (one run has no spread: its bootstrap CI is a point); one with none is missing.

Why this is honest at 3 seeds: a verdict needs the *whole* interval on one side, so it is never
the default, and no effect is never read from a CI that merely straddles 0 (that is inconclusive:
absence of evidence); the margin rule is the region-of-practical-equivalence test (Kruschke). With
3 runs an arm has only 10 distinct bootstrap resamples and the percentile interval tends to be too
narrow, not too wide, so a supported or contradicted verdict says these runs separate, not that
the thesis is proven or refuted; and across some 30 claims a few verdicts are expected by chance.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from roboaux_lab.reports import loading
from roboaux_lab.reports import stats as st
from roboaux_lab.reports.claims_data import CLAIMS, Claim
from roboaux_lab.reports.claims_store import StudyRuns, arm_runs, cell_gap, scored, study_runs

MARGIN = 0.10
"""The no-effect band: ±10% of the baseline's |mean| final return."""
MIN_RUNS = 2
VERDICTS = ("supported", "contradicted", "inconclusive", "missing", "not scored")
COLUMNS = [
    "id",
    "figure",
    "study",
    "env",
    "arm",
    "baseline",
    "direction",
    "n_arm",
    "n_base",
    "arm_mean",
    "base_mean",
    "diff",
    "diff_lo",
    "diff_hi",
    "margin",
    "p_improve",
    "p_lo",
    "p_hi",
    "verdict",
    "why",
]


def verdict(direction: str, lo: float, hi: float, margin: float) -> tuple[str, str]:
    """The verdict of one claim from its CI of arm − baseline (the module docstring's table), and why."""
    inside, outside = -margin <= lo and hi <= margin, lo > margin or hi < -margin
    band = f"±{margin:.3g}"
    rules: dict[str, tuple[bool, bool, str, str]] = {
        "helps": (lo > 0, hi < 0, "CI above 0", "CI below 0"),
        "better-than": (lo > 0, hi < 0, "CI above 0", "CI below 0"),
        "hurts": (hi < 0, lo > 0, "CI below 0", "CI above 0"),
        "no effect": (inside, outside, f"CI within {band}", f"CI outside {band}"),
        "no gain": (hi <= margin, lo > margin, f"CI below +{margin:.3g}", f"CI above +{margin:.3g}"),
        "changes": (outside, inside, f"CI outside {band}", f"CI within {band}"),
    }
    if direction not in rules:
        raise ValueError(f"no verdict rule for direction {direction!r}")
    yes, no, why_yes, why_no = rules[direction]
    if not all(map(math.isfinite, (lo, hi))):
        return "inconclusive", "no CI"
    if yes:
        return "supported", why_yes
    if no:
        return "contradicted", why_no
    return "inconclusive", "CI overlaps " + ("0" if direction in ("helps", "hurts", "better-than") else band)


# --- measuring each claim ------------------------------------------------------------------------


def _rng(seed: int, *parts: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32("|".join(parts).encode())])


def measure(claim: Claim, data: StudyRuns, *, reps: int = 10_000, seed: int = 0) -> dict[str, object]:
    """One claim's row (:data:`COLUMNS`): the measured difference, its CI, P(improvement), the verdict."""
    row: dict[str, object] = {
        c: getattr(claim, c) for c in ("id", "figure", "study", "env", "arm", "baseline", "direction")
    }
    row |= {c: math.nan for c in COLUMNS if c not in row} | {"n_arm": 0, "n_base": 0}
    if not claim.scored:
        return row | {"verdict": "not scored", "why": claim.note}
    assert claim.env is not None and claim.arm is not None and claim.baseline is not None
    if data.store_name is None:
        return row | {"verdict": "missing", "why": "no runs of the study (see missing runs)"}
    x = scored(data, arm_runs(data, claim.env, claim.arm))
    y = scored(data, arm_runs(data, claim.env, claim.baseline))
    row |= {"n_arm": int(x.size), "n_base": int(y.size)}
    if not x.size or not y.size:
        lacking = claim.arm if not x.size else claim.baseline
        return row | {
            "verdict": "missing",
            "why": f"no scored runs of {lacking!r} (see missing runs)",
        }
    diff = st.difference_bootstrap_ci(x, y, rng=_rng(seed, claim.id, "diff"), reps=reps)
    poi = st.poi_bootstrap_ci(x, y, rng=_rng(seed, claim.id, "poi"), reps=reps)
    margin = MARGIN * abs(float(y.mean()))
    row |= {
        "arm_mean": float(x.mean()),
        "base_mean": float(y.mean()),
        "diff": diff[0],
        "diff_lo": diff[1],
        "diff_hi": diff[2],
        "margin": margin,
        "p_improve": poi[0],
        "p_lo": poi[1],
        "p_hi": poi[2],
    }
    if min(x.size, y.size) < MIN_RUNS:
        few = f"{min(x.size, y.size)} run" + ("s" if min(x.size, y.size) != 1 else "")
        return row | {
            "verdict": "inconclusive",
            "why": f"{few} in an arm: no spread; add seeds (--seeds 0-2)",
        }
    v, why = verdict(claim.direction, diff[1], diff[2], margin)
    return row | {"verdict": v, "why": why}


@dataclass(frozen=True)
class ClaimsTable:
    """Every claim measured, the cells missing runs (one line each), and the studies read."""

    table: pd.DataFrame
    missing: list[str]
    studies: dict[str, StudyRuns]


def check_claims(
    *,
    db: str | None = None,
    budget: str | None = None,
    profile: str | None = None,
    last: int = 10,
    reps: int = 10_000,
    seed: int = 0,
    claims: Sequence[Claim] = CLAIMS,
) -> ClaimsTable:
    """Measure every claim in the store.

    Raises:
        NothingToDraw: There is no store, or no claim's study has runs in it (``missing`` says which
            commands would make them).
    """
    from roboaux_lab.db import StoreNotFoundError, runs

    where = loading.store_name(db)
    try:
        every = runs(db=db)
    except StoreNotFoundError:
        raise loading.NothingToDraw(
            f"there is no store at {where}; run {loading.study_hint(claims[0].study)}"
        ) from None
    studies = {
        s: study_runs(s, every, db=db, budget=budget, profile=profile, last=last)
        for s in dict.fromkeys(c.study for c in claims)
    }
    read = {d.budget for d in studies.values() if d.store_name}
    if budget is None and len(read) == 1:  # the studies not stored: hint the budget the others have
        studies = {s: d if d.store_name else replace(d, budget=next(iter(read))) for s, d in studies.items()}
    table = pd.DataFrame(
        [measure(c, studies[c.study], reps=reps, seed=seed) for c in claims], columns=COLUMNS
    )
    missing: list[str] = []
    for name, data in studies.items():
        mine = [c for c in claims if c.study == name and c.scored]
        if data.store_name is None:
            figures = ", ".join(dict.fromkeys(c.figure for c in mine))
            missing.append(f"{name}: no runs in the store ({len(mine)} claims, {figures}); run {data.hint()}")
            continue
        for p, n in data.other_profiles.items():
            missing.append(f"{data.store_name}: {n} runs under profile {p!r} not read (--profile {p})")
        cells = dict.fromkeys((c.env, a) for c in mine for a in (c.arm, c.baseline) if c.env and a)
        missing += [gap for env, label in cells if (gap := cell_gap(data, env, label))]
    if all(d.store_name is None for d in studies.values()):
        most = max(studies, key=lambda n: sum(c.study == n and c.scored for c in claims))
        first = studies[most].hint()
        raise loading.NothingToDraw(
            f"the store at {where} holds no runs of the claims' studies; run {first}", missing
        )
    return ClaimsTable(table, missing, studies)
