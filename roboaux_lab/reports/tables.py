"""Table 1: the hyperparameters the plotted runs really used, beside the thesis' values.

It reads the store through its pandas API and returns a DataFrame; the markdown renderer formats
it. The "does it help?" statistics live in :mod:`roboaux_lab.reports.scores`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd

from roboaux_lab.reports import loading, roles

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
