"""``roboaux train``: one job (or one pack of seeds) as a one-arm study named "train".

Going through the runner gives a single training everything a study has: its metrics land in
the run store with an attempt and provenance, a rerun resumes from the checkpoint or finds the
job done, and the progress bars are the same.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rich.console import Console

from roboaux_lab.config import make_config
from roboaux_lab.runner.options import RunOptions
from roboaux_lab.studies.spec import Arm, StudySpec
from roboaux_lab.train.run import job_dir

STUDY = "train"


def arm_label(overrides: Mapping[str, Any]) -> str:
    """A readable, unique label: the overrides that differ from the defaults' values."""
    parts = []
    for key, value in sorted(overrides.items()):
        shown = ",".join(map(str, value)) if isinstance(value, list | tuple) else str(value)
        parts.append(f"{key}={shown or 'none'}")
    return " ".join(parts) or "defaults"


def train_spec(
    env: str, seeds: list[int], budget: str, profile: str, overrides: Mapping[str, Any], epochs: int | None
) -> StudySpec:
    arm_overrides = dict(overrides) | ({"loop.epochs": epochs} if epochs is not None else {})
    for s in seeds:  # bad keys, values and names fail here, before any store or process exists
        make_config(profile=profile, budget=budget, overrides={**arm_overrides, "env.id": env, "seed": s})
    return StudySpec(
        name=STUDY,
        source="roboaux train",
        description="single trainings (roboaux train)",
        figures=(),
        envs=(env,),
        seeds=tuple(seeds),
        budget=budget,
        profile=profile,
        base={},
        arms=(Arm(arm_label(arm_overrides), arm_overrides),),
        declared_budget=budget,
    )


def train_command(
    *,
    env: str,
    seeds: list[int],
    budget: str,
    epochs: int | None,
    profile: str,
    overrides: dict[str, Any],
    db: str | None,
    runs_dir: Path,
    fresh: bool,
    console: Console,
) -> None:
    from roboaux_lab.db import resolve_url
    from roboaux_lab.studies.cli import run_in_foreground

    spec = train_spec(env, seeds, budget, profile, overrides, epochs)
    if fresh:  # start over from scratch: checkpoints and replay go, stored finished runs stay
        for s in seeds:
            cfg = make_config(
                profile=profile, budget=budget, overrides={**spec.arms[0].overrides, "env.id": env, "seed": s}
            )
            shutil.rmtree(job_dir(runs_dir, cfg), ignore_errors=True)
    options = RunOptions(workers=1, pack=len(seeds), runs_dir=runs_dir)
    run_in_foreground(spec, resolve_url(db), options, console, status_hint="roboaux study status --help")
