"""Fidelity profiles (thesis, code, sb3) and budgets (full, quick, smoke), and :func:`make_config`.

The flow is one direction: defaults -> fidelity profile -> budget -> overrides (study file, arm,
command line) -> canonical names -> range checks -> a frozen :class:`RunConfig`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from roboaux_lab.config.checks import canonical_names, check_values
from roboaux_lab.config.overrides import apply_overrides
from roboaux_lab.config.schema import ConfigError, RunConfig

PROFILES: dict[str, dict[str, Any]] = {
    # What the text describes, with the released code's bugs fixed. Where the text is silent
    # (loss norms, normalising the main losses), the code's choice is already the default.
    "thesis": {"fidelity.profile": "thesis"},
    # Bug-compatible with github.com/TCherici/RoboticAuxiliaryLosses (spec section 7).
    "code": {
        "fidelity.profile": "code",
        "fidelity.timeout_is_terminal": True,
        "fidelity.legacy_actor_aux_bug": True,
        "fidelity.legacy_ignore_apply_to": True,
        "fidelity.legacy_predict_head_only": True,
        "fidelity.legacy_dup_l2": True,
        "fidelity.legacy_pair_range": True,
        "fidelity.legacy_aux_lr_actor": True,
        "fidelity.legacy_initial_norm_shared": True,
        "fidelity.adam_tf_epsilon": True,
        "ddpg.tau": 0.01,
        "ddpg.noise_adapt_interval": 1,
        "norm.eps": 1e-9,  # the published runs; the final released code's 1e-5 is the default
    },
    # Stable-Baselines3 DDPG's algorithm (MlpPolicy) on the thesis' schedule and sizes: a trusted
    # reference to check the trainer against (bench/learning.py) and a modern baseline for the aux
    # losses. Time-outs bootstrap (SB3's handle_timeout_termination), Adam eps 1e-8 on sqrt(v_hat),
    # tau 0.001, width 64 x 2, batch 64: the defaults. Its warm-up acts uniformly at random for the
    # 500 warm-up steps (SB3 learning_starts = 500 trains first after 600 steps, as here).
    "sb3": {
        "fidelity.profile": "sb3",
        "net.layer_norm": False,
        "net.critic_action": "input",
        "net.init": "torch",
        "ddpg.obs_norm": False,
        "ddpg.critic_l2": 0.0,
        "ddpg.actor_lr": 1e-3,
        "ddpg.critic_lr": 1e-3,
        "ddpg.exploration": "gaussian",
        "ddpg.action_noise_std": 0.2,
        # the hand-written passes implement the action after the representation only
        "ddpg.backprop": "autograd",
        "norm.name": "none",
        "loop.warmup_actions": "uniform",
    },
}

BUDGETS: dict[str, dict[str, Any]] = {
    "full": {"loop.epochs": 500},
    "quick": {"loop.epochs": 50},
    # Seconds per MuJoCo env: for tests and the demo. 300 warm-up steps keep pairs (k <= j+200)
    # and the code profile's j <= N-202 range valid from the first train step.
    "smoke": {
        "loop.epochs": 3,
        "loop.cycles": 5,
        "loop.rollout_steps": 100,
        "loop.train_steps": 20,
        "loop.warmup_cycles": 3,
        "loop.eval_every": 3,
        "loop.eval_episodes": 1,
    },
}


def make_config(
    *,
    profile: str = "thesis",
    budget: str = "full",
    overrides: Mapping[str, Any] | None = None,
    epochs: int | None = None,
) -> RunConfig:
    """Resolve a run config: defaults -> profile -> budget -> overrides -> epochs."""
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; valid: {', '.join(PROFILES)}")
    if budget not in BUDGETS:
        raise ConfigError(f"unknown budget {budget!r}; valid: {', '.join(BUDGETS)}")
    cfg = apply_overrides(RunConfig(budget=budget), PROFILES[profile])
    cfg = apply_overrides(cfg, BUDGETS[budget])
    cfg = apply_overrides(cfg, dict(overrides or {}))
    if epochs is not None:
        cfg = apply_overrides(cfg, {"loop.epochs": epochs})
    cfg = canonical_names(cfg)
    check_values(cfg)
    return cfg
