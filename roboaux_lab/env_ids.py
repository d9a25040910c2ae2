"""Env ids: the thesis' four envs and the check of an id against gymnasium's registry.

Torch-free and cheap to import (gymnasium is imported only when an id is checked), so study files
are validated, and reports name the thesis' envs, without loading the trainer.
"""

from __future__ import annotations

import difflib
from typing import Any

THESIS_ENVS = ("Ant-v5", "HalfCheetah-v5", "Humanoid-v5", "HumanoidStandup-v5")


class EnvError(ValueError):
    """An env id gymnasium does not know, or one the trainer cannot drive."""


def env_spec(env_id: str) -> Any:
    """gymnasium's EnvSpec of ``env_id``.

    Raises:
        EnvError: Unknown id; the message suggests close ids (else the thesis' envs).
    """
    import gymnasium as gym

    try:
        return gym.spec(env_id)
    except Exception:
        close = sorted(difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6), reverse=True)
        hint = ", ".join(close) if close else ", ".join(THESIS_ENVS)
        raise EnvError(f"unknown gymnasium env {env_id!r}; did you mean: {hint}") from None
