"""Make one figure or table: read its study, build its frames, draw, and write the files.

This is the layer the CLI calls (``roboaux report figure5``); it is importable and torch-free.
Files get deterministic names in ``out`` (``reports/figure5.png``, ``.pdf``, ``.svg``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib as mpl
from matplotlib.figure import Figure

from roboaux_lab.reports import frames as fr
from roboaux_lab.reports import loading, roles
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.stats import BANDS

if TYPE_CHECKING:
    import pandas as pd

    from roboaux_lab.reports.architecture import NetSizes

FIGURES = tuple(f"figure{i}" for i in range(1, 9))
FORMATS = ("png", "pdf", "svg")
DPI = 150
CAPTIONS = {
    "figure1": (
        "The state-prediction network drawn as an autoencoder: the representation g encodes s_t into z_t; "
        "the prediction head decodes [z_t, a_t] into the next state (layer sizes as built)."
    ),
    "figure2": (
        "DDPG with robotic auxiliary losses: actor and critic each own a representation g whose output z "
        "feeds the auxiliary losses (layer sizes as built)."
    ),
    "figure3": "The four MuJoCo environments (gymnasium v5), rendered offscreen after reset(seed=0).",
    "figure4": "Humanoid: the causality loss applied to the actor, the critic, or both, and no aux loss.",
    "figure5": (
        "Individual auxiliary losses per environment: no aux, tc, prop, caus, repeat, predict; "
        "mean over seeds (line) and band."
    ),
    "figure6": "Joint robotic auxiliary losses per environment: no aux and all four priors together.",
    "figure7": (
        "Humanoid with all four priors, two seeds: the reward (top) and each aux loss value during training."
    ),
    "figure8": (
        "Per normaliser: mean |g| of the actor, critic and aux gradients, and the reward, "
        "with and without the causality loss."
    ),
}


@dataclass
class Result:
    """What one report step produced."""

    name: str
    paths: list[Path] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    study: str | None = None
    caption: str = ""
    detail: str = ""
    """One line on what is drawn (key, band, seeds)."""
    runs: list[int] = field(default_factory=list)
    """Attempt ids of the runs drawn (for provenance)."""


def check_formats(formats: Sequence[str] | None) -> list[str]:
    chosen = [f.lower().lstrip(".") for f in (formats or ["png"])]
    bad = [f for f in chosen if f not in FORMATS]
    if bad:
        raise ReportError(f"unknown format {bad[0]!r}; valid: {', '.join(FORMATS)}")
    return list(dict.fromkeys(chosen))


def check_band(band: str) -> str:
    if band not in BANDS:
        raise ReportError(f"unknown band {band!r}; valid: {', '.join(BANDS)}")
    return band


def save(fig: Figure, out: Path, name: str, formats: Sequence[str]) -> list[Path]:
    """Write ``out/name.<fmt>`` for each format; no timestamps in the files (reproducible bytes)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    meta = {"png": {"Software": None}, "pdf": {"CreationDate": None, "Producer": None}, "svg": {"Date": None}}
    for fmt in check_formats(formats):
        path = out / f"{name}.{fmt}"
        with mpl.rc_context({"svg.hashsalt": name}):  # stable SVG ids: same figure, same bytes
            fig.savefig(path, format=fmt, dpi=DPI, bbox_inches="tight", metadata=meta[fmt])
        paths.append(path)
    return paths


# --- figures 1-3: no runs needed -------------------------------------------------------------------


def architecture_sizes(study: str | None, db: str | None, env: str | None) -> tuple[NetSizes, str]:
    """Layer sizes from the study's first run's stored config (or the defaults), for ``env``."""
    from roboaux_lab.config import NetConfig
    from roboaux_lab.reports.architecture import DEFAULT_ENV, net_sizes

    net, env_id, source = NetConfig(), env or DEFAULT_ENV, "default config"
    if study is not None:
        data = loading.load_study(study, db)
        same_env = data.runs[data.runs["env"] == env] if env else data.runs.iloc[:0]
        row = (same_env if len(same_env) else data.runs).iloc[0]
        net = NetConfig(
            width=int(row.get("net.width", net.width)),
            depth=int(row.get("net.depth", net.depth)),
            layer_norm=bool(row.get("net.layer_norm", net.layer_norm)),
        )
        env_id = env or str(row["env"])
        source = f"config of study {study!r} (job {str(row['job'])[:12]})"
    return net_sizes(env_id, net.width, net.depth, net.layer_norm), source


def architecture(
    name: str,
    *,
    study: str | None = None,
    db: str | None = None,
    env: str | None = None,
    formats: Sequence[str] = ("png",),
    out: Path = Path("reports"),
) -> Result:
    """Figure 1 (predictor) or 2 (DDPG + aux losses)."""
    from roboaux_lab.reports import architecture as arch

    sizes, source = architecture_sizes(study, db, env)
    draw = arch.figure1 if name == "figure1" else arch.figure2
    paths = save(draw(sizes), out, name, formats)
    return Result(name, paths, [], study, CAPTIONS[name], f"sizes from the {source}")


def renders(
    *, envs: Sequence[str] | None = None, formats: Sequence[str] = ("png",), out: Path = Path("reports")
) -> Result:
    """Figure 3: offscreen renders of the envs (default: the thesis' four, v5)."""
    from roboaux_lab.reports.render import figure3, render_envs

    ids = list(envs or roles.THESIS_ENVS)
    paths = save(figure3(render_envs(ids)), out, "figure3", formats)
    return Result("figure3", paths, [], None, CAPTIONS["figure3"], "MuJoCo offscreen (EGL), 480x360")


# --- figures 4-8: from the store ---------------------------------------------------------------------

CURVE_FRAMES: dict[str, Callable[[loading.StudyData, str, str], fr.CurveSet]] = {
    "figure4": fr.figure4_frames,
    "figure5": fr.figure5_frames,
    "figure6": fr.figure6_frames,
    "figure8": fr.figure8_frames,
}


def _attempts(data: loading.StudyData) -> list[int]:
    plotted = data.plotted()
    return sorted(int(a) for a in plotted["attempt"].dropna().unique())


def curve_figure(
    name: str,
    *,
    study: str | None = None,
    db: str | None = None,
    key: str = roles.DEFAULT_KEY,
    band: str = "t68",
    formats: Sequence[str] = ("png",),
    out: Path = Path("reports"),
    seeds: Sequence[int] | None = None,
    profile: str | None = None,
) -> Result:
    """Figures 4-8 from the store, from the runs of one fidelity ``profile`` (None: the study's own).

    Raises:
        NothingToDraw: Nothing at all can be drawn (no store, no runs, or none finished); its
            ``missing`` attribute lists the cells.
        ReportError: Bad input (unknown figure, band or key).
    """
    from roboaux_lab.reports import figures

    check_band(band)
    check_formats(formats)
    study = study or roles.DEFAULT_STUDIES[name]
    data = loading.load_study(study, db, profile)
    study = data.study
    loading.check_key(data, key)
    if name == "figure7":
        sc = fr.figure7_frames(data, key, seeds)
        missing, empty = sc.missing, sc.curves.empty
        fig_fn: Callable[[], Figure] = partial(figures.figure7, sc)
        seeds_text = ", ".join(map(str, sc.seeds)) or "none"
        detail = f"study {study!r} (profile {data.profile}), {sc.env}, seeds {seeds_text}; y = {key}"
    else:
        if name not in CURVE_FRAMES:
            raise ReportError(f"unknown figure {name!r}; valid: {', '.join(FIGURES)}")
        cs = CURVE_FRAMES[name](data, key, band)
        missing, empty = cs.missing, cs.summary.empty
        fig_fn = partial(figures.figure8 if name == "figure8" else figures.curves_figure, cs)
        detail = f"study {study!r} (profile {data.profile}); y = {key}; {figures.seed_note(cs) or 'no seeds'}"
    if empty:
        raise loading.NothingToDraw(
            f"{name}: no finished runs to draw in study {study!r} at {data.where}; "
            f"run {loading.study_hint(study, profile=profile)}",
            missing,
        )
    paths = save(fig_fn(), out, name, formats)
    return Result(name, paths, missing, study, CAPTIONS[name], detail, _attempts(data))


def figure(name: str, **kw: Any) -> Result:
    """Any figure by name (``figure1`` ... ``figure8``); keyword arguments as the functions above."""
    if name not in FIGURES:
        raise ReportError(f"unknown figure {name!r}; valid: {', '.join(FIGURES)}")
    if name in ("figure1", "figure2"):
        return architecture(
            name, **{k: v for k, v in kw.items() if k in ("study", "db", "env", "formats", "out")}
        )
    if name == "figure3":
        return renders(**{k: v for k, v in kw.items() if k in ("envs", "formats", "out")})
    keys = ("study", "db", "key", "band", "formats", "out", "seeds", "profile")
    return curve_figure(name, **{k: v for k, v in kw.items() if k in keys})


# --- tables ----------------------------------------------------------------------------------------------


def table1(
    *,
    studies: Sequence[str] | None = None,
    db: str | None = None,
    out: Path = Path("reports"),
    csv: bool = False,
) -> Result:
    """Table 1 from the stored configs of the plotted (succeeded) runs: ``out/table1.md`` (+ ``.csv``)."""
    from roboaux_lab.reports import tables

    runs, chosen = tables.plotted_runs(studies, db)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "table1.md"
    path.write_text(tables.table1_markdown(runs, chosen))
    paths = [path]
    if csv:
        tables.table1(runs).to_csv(out / "table1.csv", index=False)
        paths.append(out / "table1.csv")
    attempts = sorted(int(a) for a in runs["attempt"].dropna().unique())
    return Result(
        "table1",
        paths,
        [],
        ", ".join(chosen) or None,
        "Model hyperparameters of the plotted runs.",
        f"{len(runs)} succeeded runs",
        attempts,
    )


def score_stats(
    *,
    study: str | None = None,
    db: str | None = None,
    key: str = roles.DEFAULT_KEY,
    last: int = 10,
    reps: int = 10_000,
    seed: int = 0,
    out: Path = Path("reports"),
    csv: bool = True,
    name: str = "stats",
    profile: str | None = None,
) -> tuple[Result, pd.DataFrame]:
    """The "does it help?" table: ``out/stats.md`` and ``out/stats.csv``; also returns the DataFrame."""
    import math

    from roboaux_lab.reports import scores as sc

    if last < 1 or reps < 100:
        raise ReportError(f"need --last >= 1 and --reps >= 100, got {last} and {reps}")
    study = study or roles.DEFAULT_STUDIES["stats"]
    data = loading.load_study(study, db, profile)
    study = data.study
    scores = sc.final_frame(data, key, last)
    if scores.empty:
        raise loading.NothingToDraw(
            f"stats: no finished runs in study {study!r} at {data.where}; run {loading.study_hint(study)}"
        )
    table = sc.score_table(scores, reps=reps, seed=seed)
    text = sc.score_markdown(table, study=study, key=key, last=last, reps=reps, seed=seed)
    bad = scores[[not math.isfinite(v) for v in scores["score"]]]
    missing = [
        f"{name} {r.env} / {r.label}: seed {r.seed} has a non-finite final score, left out"
        for r in bad.itertuples()
    ]
    labelled = loading.with_labels(data.runs, roles.role_losses)
    left_out = labelled[labelled["state"] != "succeeded"]
    for (env, label), rows in left_out.groupby(["env", "label"]):
        counts = ", ".join(f"{n} {s}" for s, n in sorted(rows["state"].value_counts().items()))
        missing.append(f"{name} {env} / {label}: left out ({counts})")
    if "no aux" not in set(scores["label"]):
        missing.append(f"{name}: no 'no aux' runs in study {study!r}: no probability of improvement")
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.md"]
    paths[0].write_text(text + "".join(f"- {m}\n" for m in missing))
    if csv:
        table.to_csv(out / f"{name}.csv", index=False)
        paths.append(out / f"{name}.csv")
    res = Result(
        name,
        paths,
        missing,
        study,
        "Final-score statistics per env and arm.",
        f"study {study!r} (profile {data.profile}); last {last} epochs of {key}",
        _attempts(data),
    )
    return res, table
