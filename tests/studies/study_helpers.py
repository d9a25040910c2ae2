"""Writing small study files for tests (TOML by hand: the stdlib reads TOML but cannot write it)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

REPO_STUDIES = Path(__file__).resolve().parents[2] / "studies"
THESIS_STUDIES = ("actor-critic", "individual-losses", "joint-losses", "normalisers")

# ~400 env steps and ~10 updates per epoch on Pendulum-v1 (no MuJoCo): a fraction of a second
TINY_BASE: dict[str, Any] = {
    "loop.cycles": 4,
    "loop.rollout_steps": 100,
    "loop.train_steps": 10,
    "loop.warmup_cycles": 3,
    "loop.eval_every": 2,
    "loop.eval_episodes": 1,
    "ddpg.batch_size": 16,
    "net.width": 16,
}


def toml_value(v: Any) -> str:
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return json.dumps(v)  # strings, ints, floats, booleans read the same in TOML


def study_text(
    fields: Mapping[str, Any], base: Mapping[str, Any] | None = None, arms: Sequence[Mapping[str, Any]] = ()
) -> str:
    lines = [f"{k} = {toml_value(v)}" for k, v in fields.items()]
    if base is not None:
        lines += ["", "[base]", *(f"{json.dumps(k)} = {toml_value(v)}" for k, v in base.items())]
    for arm in arms:
        lines += ["", "[[arms]]", *(f"{k} = {toml_value(v)}" for k, v in arm.items())]
    return "\n".join(lines) + "\n"


def write_study(
    folder: Path,
    name: str,
    *,
    arms: Mapping[str, Mapping[str, Any]],
    seeds: Sequence[int] = (0,),
    envs: Sequence[str] = ("Pendulum-v1",),
    epochs: int = 2,
    budget: str = "quick",
    extra_base: Mapping[str, Any] | None = None,
) -> Path:
    """A study file of tiny Pendulum jobs; ``arms`` maps labels to overrides."""
    base = {**TINY_BASE, "loop.epochs": epochs, **(extra_base or {})}
    text = study_text(
        {"name": name, "envs": list(envs), "seeds": list(seeds), "budget": budget},
        base,
        [{"label": label, "overrides": dict(o)} for label, o in arms.items()],
    )
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path
