"""Which runs play which role in a figure: arm -> label, from the stored config.

Arms are mapped to figure roles from their *stored configs* (``aux.losses``, ``aux.apply_to``,
``norm.name``, or the normaliser the arm asks for in the study's stored spec), never from their
label strings, which only serve as a fallback when a config column is missing. Also the names
every report shares: default key, studies, env order. Loss and normaliser names, aliases and the
four priors come from :mod:`roboaux_lab.names`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

import pandas as pd

from roboaux_lab.names import AUX_LOSS_NAMES, NORMALISER_NAMES, PRIORS

DEFAULT_KEY = "rollout/return_history"
THESIS_ENVS = ("Ant-v5", "HalfCheetah-v5", "Humanoid-v5", "HumanoidStandup-v5")
FIGURE7_SEEDS = (1, 2)
"""The thesis' figure 7 compares seeds 1 and 2 (else the first two seeds stored are drawn)."""
NO_AUX_ARMS = {"", "no aux", "no-aux", "noaux", "none", "baseline", "no_aux"}

DEFAULT_STUDIES = {
    "figure4": "actor-critic",
    "figure5": "individual-losses",
    "figure6": "joint-losses",
    "figure7": "joint-losses",
    "figure8": "normalisers",
    "stats": "individual-losses",
}
"""Each figure's default study name (``--study`` overrides)."""

SUCCEEDED = ("succeeded",)


# --- roles: arm -> figure label, from the stored config ----------------------------------------


def _losses(row: pd.Series) -> tuple[str, ...] | None:
    value = row.get("aux.losses")
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, str):
        value = (value,) if value else ()
    return tuple(sorted({AUX_LOSS_NAMES.resolve(v) for v in value}))


def loss_label(losses: Iterable[str]) -> str:
    """The legend label of a set of aux losses: "no aux", "tc", ..., "all" (the four priors), "caus+tc"."""
    names = tuple(sorted({AUX_LOSS_NAMES.resolve(v) for v in losses}))
    if not names:
        return "no aux"
    if names == PRIORS:
        return "all"
    return "+".join(names)


def _arm_fallback(arm: object) -> str:
    text = "" if arm is None or (isinstance(arm, float) and math.isnan(arm)) else str(arm)
    return "no aux" if text.strip().lower() in NO_AUX_ARMS else text


def role_losses(row: pd.Series) -> str:
    """Figures 5-7 and the stats: the arm's aux losses ("no aux", "tc", ..., "all")."""
    losses = _losses(row)
    return _arm_fallback(row.get("arm")) if losses is None else loss_label(losses)


def role_apply(row: pd.Series) -> str:
    """Figure 4: "no aux", or the losses with the representation they train: "caus (actor)"."""
    losses = _losses(row)
    if losses is None:
        return _arm_fallback(row.get("arm"))
    if not losses:
        return "no aux"
    apply_to = row.get("aux.apply_to")
    return f"{loss_label(losses)} ({apply_to})" if isinstance(apply_to, str) else loss_label(losses)


def norm_name(row: pd.Series) -> str:
    """Figure 8's column: the normaliser ("none", "clip", "initial", "continuous")."""
    name = row.get("norm.name")
    if isinstance(name, str):
        return NORMALISER_NAMES.resolve(name)
    head = re.split(r"[+,]", str(row.get("arm") or ""))[0].strip()  # "clip + caus", "clip, no aux"
    return NORMALISER_NAMES.resolve(head) if head else "?"


def arm_normalisers(spec: Mapping[str, Any] | None) -> dict[str, str]:
    """Arm label -> the normaliser the arm asks for in the study's stored spec (its overrides, else
    the base). An arm whose normaliser cannot act runs the ``none`` job (figure 8's "initial, no
    aux"), so its stored config says ``none``: this keeps it in its own column."""
    if not spec:
        return {}
    base = {**spec.get("base", {}), **spec.get("sets", {})}
    out = {}
    for arm in spec.get("arms", []):
        name = arm.get("overrides", {}).get("norm.name", base.get("norm.name"))
        if isinstance(name, str):
            out[str(arm.get("label"))] = NORMALISER_NAMES.resolve(name)
    return out


def env_base(env_id: str) -> str:
    """ "Humanoid-v5" -> "Humanoid" (so v4 runs still fill the Humanoid panel)."""
    head, sep, tail = env_id.rpartition("-v")
    return head if sep and tail.isdigit() else env_id


def thesis_env_order(envs: Iterable[str]) -> list[str]:
    """Panels in the thesis' order (Ant, HalfCheetah, Humanoid, HumanoidStandup), then any others.

    A thesis env with no runs keeps its panel under its v5 id, so the figure shows what is missing.
    """
    envs = sorted(set(envs))
    out = []
    for default in THESIS_ENVS:
        found = [e for e in envs if env_base(e) == env_base(default)]
        out += found or [default]
    return out + [e for e in envs if e not in out]
