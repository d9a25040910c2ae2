"""Table 1 (the hyperparameters the plotted runs really used) and the "does it help?" statistics.

Both read the store through its pandas API and return DataFrames; the markdown renderers format
them. The statistics follow Agarwal et al. 2021 (rliable): per env and arm the mean and the IQM of
the final scores with 95% stratified-bootstrap CIs, and the probability of improvement over no aux.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from roboaux_lab.reports import loading, roles
from roboaux_lab.reports import stats as st
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.palette import arm_order

# (row, config key, thesis Table 1 value); None = not in the thesis' table
TABLE1_ROWS: list[tuple[str, str, str | None]] = [
    ("Layer normalization", "net.layer_norm", "True"),
    ("Observations normalization (clip)", "ddpg.obs_clip", "True"),
    ("L2-regularization value", "ddpg.critic_l2", "1e-2"),
    ("Actor learning rate", "ddpg.actor_lr", "1e-4"),
    ("Critic learning rate", "ddpg.critic_lr", "1e-3"),
    ("Gamma (γ)", "ddpg.gamma", "0.99"),
    ("Tau (τ)", "ddpg.tau", "0.001"),
    ("Similarity coefficient (λ)", "aux.lam", "10"),
    ("Adaptive Noise", "ddpg.noise_desired_std", "0.2"),
    ("Epochs", "loop.epochs", "500"),
    ("Cycles per Epoch", "loop.cycles", "20"),
    ("Rollout steps", "loop.rollout_steps", "100"),
    ("Train steps", "loop.train_steps", "50"),
    ("Batch size", "ddpg.batch_size", "64"),
    ("Representation layers", "net.depth", "2"),
    ("Layers' width", "net.width", "64"),
    ("Fidelity profile", "fidelity.profile", None),
    ("Loss normaliser", "norm.name", None),
    ("Normaliser eps", "norm.eps", None),
    ("Aux update", "aux.update", None),
    ("Replay size", "ddpg.replay_size", None),
]
NOT_CONFIG = {
    "study",
    "arm",
    "job",
    "env",
    "seed",
    "budget",
    "profile",
    "epochs",
    "state",
    "attempts",
    "attempt",
    "last_epoch",
    "started_at",
    "ended_at",
    "error",
    "schema_version",
    "label",
}


def _fmt(v: object) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, tuple):
        return ", ".join(map(str, v)) or "none"
    return str(v)


def _values(col: pd.Series) -> str:
    """ "64" if all runs agree, else "64 (12 runs), 256 (4 runs)"."""
    counts = col.map(_fmt).value_counts(sort=False)
    if len(counts) == 1:
        return str(counts.index[0])
    return ", ".join(
        f"{v} ({n} run{'s' if n > 1 else ''})" for v, n in sorted(counts.items(), key=lambda kv: -kv[1])
    )


def _same(thesis: str, col: pd.Series) -> bool:
    vals = set(col.map(_fmt))
    if thesis == "True" and all(v.startswith("True") for v in vals):  # obs normalisation: always on
        return True
    try:
        return all(math.isclose(float(v), float(thesis)) for v in vals)
    except ValueError:
        return vals == {thesis}


def plotted_runs(studies: Sequence[str] | None, db: str | None) -> tuple[pd.DataFrame, list[str]]:
    """The succeeded runs of ``studies`` (default: the figures' studies that exist, else every run)."""
    from roboaux_lab.db import StoreNotFoundError, runs

    try:
        every = runs(db=db)
    except StoreNotFoundError:
        raise loading.NothingToDraw(
            f"there is no store at {loading.store_name(db)}; run roboaux study run ..."
        ) from None
    have = set(every["study"].dropna())
    chosen = (
        list(studies) if studies else [s for s in dict.fromkeys(roles.DEFAULT_STUDIES.values()) if s in have]
    )
    df = every[every["study"].isin(chosen)] if chosen else every
    df = df[df["state"] == "succeeded"].drop_duplicates("job")
    if df.empty:
        where = loading.store_name(db)
        scope = f"studies {', '.join(chosen)}" if chosen else "any study"
        raise loading.NothingToDraw(
            f"the store at {where} holds no succeeded runs of {scope}; run roboaux study run ..."
        )
    return df, chosen


def table1(runs: pd.DataFrame) -> pd.DataFrame:
    """Thesis Table 1 against the stored configs of ``runs`` (one row per run, as ``db.runs``).

    Returns:
        Columns hyperparameter, thesis, runs (the value, or each value with its run count), key,
        note ("differs from the thesis" / "not in the thesis' table").
    """
    rows = []
    for name, key, thesis in TABLE1_ROWS:
        if key not in runs.columns:
            continue
        col = runs[key] if key != "ddpg.obs_clip" else runs[key].map(lambda c: f"True (clip ±{_fmt(c)})")
        note = (
            "not in the thesis' table"
            if thesis is None
            else ("" if _same(thesis, col) else "differs from the thesis")
        )
        rows.append(
            {"hyperparameter": name, "thesis": thesis or "—", "runs": _values(col), "key": key, "note": note}
        )
    return pd.DataFrame(rows, columns=["hyperparameter", "thesis", "runs", "key", "note"])


def varying(runs: pd.DataFrame) -> pd.DataFrame:
    """Config keys whose value differs between the runs (the study's factors), besides the seed."""
    rows = []
    for col in runs.columns:
        if col in NOT_CONFIG or "." not in col:
            continue
        if runs[col].map(_fmt).nunique() > 1:
            rows.append({"key": col, "values": _values(runs[col])})
    return pd.DataFrame(rows, columns=["key", "values"])


def markdown(df: pd.DataFrame) -> str:
    """A GitHub-flavoured markdown table (no tabulate dependency)."""
    if df.empty:
        return "_(none)_\n"
    cols = [str(c) for c in df.columns]
    esc = [[str(v).replace("|", "\\|") for v in row] for row in df.itertuples(index=False)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in esc]
    return "\n".join(lines) + "\n"


def table1_markdown(runs: pd.DataFrame, studies: Sequence[str]) -> str:
    n, envs = len(runs), ", ".join(sorted(runs["env"].unique()))
    scope = f"studies {', '.join(studies)}" if studies else "all studies"
    out = [
        "# Table 1: model hyperparameters\n",
        f"From the stored configs of the {n} succeeded runs of {scope} "
        f"(envs: {envs}). The thesis column is its Table 1.\n",
        markdown(table1(runs)),
    ]
    var = varying(runs)
    if len(var):
        out += ["\nConfig keys that differ between these runs (the studies' factors):\n", markdown(var)]
    return "\n".join(out)


# --- does an aux loss help? ------------------------------------------------------------------------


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
