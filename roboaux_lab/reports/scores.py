"""The "does an aux loss help?" statistics from the store's final scores.

They follow Agarwal et al. 2021 (rliable): per env and arm, the mean and the IQM of the final
scores with 95% stratified-bootstrap CIs, and the probability of improvement over no aux. The
functions return DataFrames; the markdown renderer formats them.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable

import numpy as np
import pandas as pd

from roboaux_lab.reports import loading, roles
from roboaux_lab.reports import stats as st
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.palette import arm_order
from roboaux_lab.reports.tables import markdown


def final_frame(data: loading.StudyData, key: str = roles.DEFAULT_KEY, last: int = 10) -> pd.DataFrame:
    """Final score per run: the mean of ``key`` over its last ``last`` epochs, with its arm label.

    Returns:
        Columns env, label, seed, job, score, epochs.
    """
    from roboaux_lab.db import final_scores

    loading.check_key(data, key)
    labelled = loading.with_labels(data.runs, roles.role_losses)
    scores = final_scores(study=data.study, key=key, last=last, db=data.db)
    df = scores.merge(labelled[["job", "arm", "label"]], on=["job", "arm"], how="inner")
    return df[["env", "label", "seed", "job", "score", "epochs"]]


def _rng(seed: int, *parts: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32("|".join(parts).encode())])


def score_table(
    scores: pd.DataFrame, *, baseline: str = "no aux", reps: int = 10_000, seed: int = 0, size: float = 0.95
) -> pd.DataFrame:
    """Per env and arm: n, mean and IQM with bootstrap CIs, and P(arm > baseline) with its CI.

    Each cell's bootstrap uses its own generator, ``default_rng([seed, crc32(env|arm|statistic)])``,
    so a cell's numbers do not depend on which other cells exist. The "all envs" rows give the
    probability of improvement averaged over the envs where both the arm and the baseline have runs,
    with a CI from the stratified bootstrap over those envs' runs (rliable); means and IQMs are not
    pooled across envs, whose returns have different scales.

    Args:
        scores: Columns env, label, score (NaN scores are left out).
        baseline: The arm label to compare against.
        reps: Bootstrap replications.
        seed: Seed of the bootstrap generators.
        size: Confidence level.
    """
    ok = scores[np.isfinite(scores["score"].to_numpy(dtype=float))]
    rows: list[dict[str, object]] = []
    envs = roles.thesis_env_order(ok["env"].unique())
    labels = arm_order(ok["label"].unique())
    for env in envs:
        base = ok[(ok["env"] == env) & (ok["label"] == baseline)]["score"].to_numpy(dtype=float)
        for label in labels:
            x = ok[(ok["env"] == env) & (ok["label"] == label)]["score"].to_numpy(dtype=float)
            if x.size == 0:
                continue
            m = st.stratified_bootstrap_ci(
                x, "mean", rng=_rng(seed, env, label, "mean"), reps=reps, size=size
            )
            q = st.stratified_bootstrap_ci(x, "iqm", rng=_rng(seed, env, label, "iqm"), reps=reps, size=size)
            p = (
                st.poi_bootstrap_ci(x, base, rng=_rng(seed, env, label, "poi"), reps=reps, size=size)
                if base.size and label != baseline
                else (math.nan,) * 3
            )
            rows.append(
                {
                    "env": env,
                    "arm": label,
                    "n": int(x.size),
                    "mean": m[0],
                    "mean_lo": m[1],
                    "mean_hi": m[2],
                    "iqm": q[0],
                    "iqm_lo": q[1],
                    "iqm_hi": q[2],
                    "p_improve": p[0],
                    "p_lo": p[1],
                    "p_hi": p[2],
                }
            )
    for label in labels:
        if label == baseline:
            continue
        pairs = [
            (
                ok[(ok["env"] == e) & (ok["label"] == label)]["score"].to_numpy(dtype=float),
                ok[(ok["env"] == e) & (ok["label"] == baseline)]["score"].to_numpy(dtype=float),
            )
            for e in envs
        ]
        pairs = [(x, y) for x, y in pairs if x.size and y.size]
        if len(pairs) < 2:
            continue
        p = st.poi_bootstrap_ci(
            [x for x, _ in pairs],
            [y for _, y in pairs],
            rng=_rng(seed, "all", label, "poi"),
            reps=reps,
            size=size,
        )
        rows.append(
            {
                "env": f"all envs ({len(pairs)})",
                "arm": label,
                "n": sum(x.size for x, _ in pairs),
                "p_improve": p[0],
                "p_lo": p[1],
                "p_hi": p[2],
            }
        )
    cols = [
        "env",
        "arm",
        "n",
        "mean",
        "mean_lo",
        "mean_hi",
        "iqm",
        "iqm_lo",
        "iqm_hi",
        "p_improve",
        "p_lo",
        "p_hi",
    ]
    return pd.DataFrame(rows, columns=cols)


def _num(v: float) -> str:
    if not np.isfinite(v):
        return "—"
    a = abs(v)
    return f"{v:,.0f}" if a >= 1000 else f"{v:.1f}" if a >= 10 else f"{v:.3g}"


def _ci(point: float, lo: float, hi: float, fmt: Callable[[float], str] = _num) -> str:
    if not np.isfinite(point):
        return "—"
    return f"{fmt(point)} [{fmt(lo)}, {fmt(hi)}]"


def score_notes(
    table: pd.DataFrame, *, study: str, key: str, last: int, reps: int, seed: int, baseline: str = "no aux"
) -> list[str]:
    """What the numbers are, and how little few seeds can say (one string per point)."""
    per_cell = table[~table["env"].str.startswith("all envs")]["n"]
    nmin, nmax = int(per_cell.min()), int(per_cell.max())
    return [
        f"Score: the mean of `{key}` over each run's last {last} epochs (fewer if it has fewer); "
        f"succeeded runs only. Study `{study}`.",
        f"Seeds per cell: {nmin}"
        + (f"–{nmax}" if nmax != nmin else "")
        + ". "
        + ("With fewer than 4 runs the IQM trims nothing and equals the mean. " if nmin < 4 else "")
        + f"A bootstrap of n runs has only C(2n−1, n) distinct resamples ({st.distinct_resamples(nmin)} for "
        f"n = {nmin}), so these percentile intervals are coarse and, with so few runs, likely too narrow; "
        f"a probability of improvement from n·m pairs moves in steps of 1/(2·n·m). "
        "Read them as a description of these runs, not as a test.",
        f"95% CIs: percentile bootstrap, {reps} replications, stratified over envs for the 'all envs' rows; "
        f"generators `default_rng([{seed}, crc32(env|arm|statistic)])`, so reruns give the same numbers.",
        f"P(arm > {baseline}): the fraction of (arm run, {baseline} run) pairs where the arm scores higher, "
        "ties counting ½ (Mann-Whitney U / n·m, rliable's convention), averaged over envs in the "
        "'all envs' rows "
        '(Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice").',
    ]


def score_display(table: pd.DataFrame, baseline: str = "no aux") -> pd.DataFrame:
    """The table with each estimate and its CI in one cell: "1,234 [1,100, 1,300]"."""
    return pd.DataFrame(
        {
            "env": table["env"],
            "arm": table["arm"],
            "n": table["n"],
            "mean [95% CI]": [_ci(r.mean, r.mean_lo, r.mean_hi) for r in table.itertuples()],
            "IQM [95% CI]": [_ci(r.iqm, r.iqm_lo, r.iqm_hi) for r in table.itertuples()],
            f"P(arm > {baseline}) [95% CI]": [
                _ci(r.p_improve, r.p_lo, r.p_hi, _p) for r in table.itertuples()
            ],
        }
    )


def _p(v: float) -> str:
    return f"{v:.2f}"


def score_markdown(
    table: pd.DataFrame, *, study: str, key: str, last: int, reps: int, seed: int, baseline: str = "no aux"
) -> str:
    """The statistics as a markdown section, with what the numbers can and cannot say."""
    if table.empty:
        raise ReportError(f"no final scores of {key!r} in study {study!r}")
    notes = score_notes(table, study=study, key=key, last=last, reps=reps, seed=seed, baseline=baseline)
    return "\n".join(
        [
            f"# Does an auxiliary loss help? (`{study}`)\n",
            markdown(score_display(table, baseline)),
            *[f"- {n}" for n in notes],
            "",
        ]
    )
