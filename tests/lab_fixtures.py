"""Tiny, fast configs on Pendulum-v1 (no MuJoCo, 200-step time limit)."""

from __future__ import annotations

from typing import Any

from roboaux_lab.config import RunConfig, make_config

TINY: dict[str, Any] = {
    "env.id": "Pendulum-v1",
    "loop.epochs": 2,
    "loop.cycles": 4,
    "loop.rollout_steps": 100,
    "loop.train_steps": 10,
    "loop.warmup_cycles": 3,  # 300 steps: pairs (k <= j + 200) and the code's j <= N-202 both valid
    "loop.eval_every": 2,
    "loop.eval_episodes": 1,
    "ddpg.batch_size": 16,
    "net.width": 16,
}


def tiny(profile: str = "thesis", **overrides: Any) -> RunConfig:
    """A run of ~400 env steps and ~20 updates; keyword names use __ for dots (aux__losses)."""
    flat = {k.replace("__", "."): v for k, v in overrides.items()}
    return make_config(profile=profile, overrides={**TINY, **flat})
