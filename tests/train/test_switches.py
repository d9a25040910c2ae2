"""Every knob changes the computation: each config key, flipped in a setting where it matters,
changes the metrics of a short run (the lesson of the released code's dead switches)."""

from __future__ import annotations

import functools
import json
import math
from typing import Any

import pytest
from lab_fixtures import tiny

from roboaux_lab.config import RunConfig, config_keys
from roboaux_lab.config.checks import cpu_has_fast_bf16
from roboaux_lab.train.loop import train_pack
from roboaux_lab.train.sink import MemorySink

CAUS = {"aux.losses": ["caus"]}
BOTH2 = {"aux.losses": ["caus", "tc"]}
# key: (the setting where the key matters, the value flipped to)
SWITCHES: dict[str, tuple[dict[str, Any], Any]] = {
    "env.id": ({}, "MountainCarContinuous-v0"),
    "env.kwargs": ({}, {"g": 5.0}),
    "net.width": ({}, 8),
    "net.depth": ({}, 1),
    "net.layer_norm": ({}, False),
    "net.critic_action": ({"ddpg.backprop": "autograd"}, "input"),  # manual refuses it
    "net.init": ({}, "torch"),
    "net.matmul": ({"net.width": 64, "ddpg.batch_size": 64}, "bf16"),  # tiny's products stay fp32
    "ddpg.actor_lr": ({}, 1e-3),
    "ddpg.critic_lr": ({}, 1e-2),
    "ddpg.critic_l2": ({}, 0.0),
    "ddpg.gamma": ({}, 0.9),
    "ddpg.tau": ({}, 0.01),
    "ddpg.batch_size": ({}, 8),
    "ddpg.replay_size": ({}, 300),
    "ddpg.obs_clip": ({}, 0.5),
    "ddpg.obs_var_floor": ({}, 1.0),
    "ddpg.obs_norm": ({}, False),
    "ddpg.exploration": ({}, "gaussian"),
    "ddpg.action_noise_std": ({"ddpg.exploration": "gaussian"}, 0.5),
    "ddpg.noise_initial_std": ({}, 0.5),
    "ddpg.noise_desired_std": ({}, 2.0),
    "ddpg.noise_coef": ({}, 1.2),
    "ddpg.noise_adapt_interval": ({}, 1),
    "ddpg.adam_eps": ({}, 1e-2),
    "ddpg.backprop": (CAUS, "autograd"),  # rounding only; that it runs the path: tests/agent/gradients
    "aux.losses": ({}, ["caus"]),
    "aux.apply_to": (CAUS, "critic"),
    "aux.lam": (CAUS, 1.0),
    "aux.weights": ({**BOTH2, "norm.name": "none"}, {"tc": 5.0}),
    "aux.update": (CAUS, "joint"),
    "aux.pair_min": (CAUS, 150),
    "aux.pair_max": (CAUS, 120),
    "norm.name": (CAUS, "none"),
    "norm.eps": (CAUS, 1.0),
    "norm.main_losses": ({}, False),
    "norm.aux_ratio": ({**CAUS, "aux.update": "joint"}, 2.0),
    "norm.clip_value": ({"norm.name": "clip"}, 1e-3),
    "norm.clip_mode": ({"norm.name": "clip", "norm.clip_value": 0.1}, "global"),
    "norm.init_samples": ({**CAUS, "norm.name": "initial"}, 17),
    "loop.epochs": ({}, 2),
    "loop.cycles": ({}, 5),
    "loop.rollout_steps": ({}, 90),
    "loop.train_steps": ({}, 12),
    "loop.warmup_cycles": ({}, 2),
    "loop.warmup_actions": ({}, "uniform"),
    "loop.eval_every": ({"loop.epochs": 2}, 1),
    "loop.eval_episodes": ({}, 2),
    "loop.diag_every_epoch": (CAUS, False),
    "fidelity.profile": ({}, "code"),
    "fidelity.timeout_is_terminal": ({}, True),
    "fidelity.legacy_actor_aux_bug": (CAUS, True),
    "fidelity.legacy_ignore_apply_to": ({**CAUS, "aux.apply_to": "critic"}, True),
    "fidelity.legacy_predict_head_only": ({"aux.losses": ["predict"]}, True),
    "fidelity.legacy_dup_l2": ({}, True),
    "fidelity.legacy_pair_range": ({}, True),
    "fidelity.pairs_same_episode": (CAUS, True),
    "fidelity.legacy_aux_lr_actor": ({**CAUS, "aux.apply_to": "critic"}, True),
    "fidelity.legacy_initial_norm_shared": ({**CAUS, "norm.name": "initial"}, True),
    "fidelity.adam_tf_epsilon": ({}, True),
    "seed": ({}, 7),
    "budget": ({}, "smoke"),
}
# A label of the run, not a computation: it changes the job's identity (hash) only.
LABELS = {"fidelity.profile", "budget"}


@functools.cache
def _metrics(cfg_json: str) -> tuple[tuple[int, tuple[tuple[str, float], ...]], ...]:
    from roboaux_lab.config import from_dict

    sink = MemorySink()
    train_pack([from_dict(json.loads(cfg_json))], sink)
    return tuple(
        (ep, tuple(sorted((k, v) for k, v in m.items() if not k.startswith(("perf/", "total/duration")))))
        for _, ep, m in sink.epochs
    )


def run(cfg: RunConfig) -> tuple[Any, ...]:
    return _metrics(cfg.canonical_json())


def _differs(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    def norm(x: Any) -> Any:
        return repr(x).replace("nan", "NaN")

    return norm(a) != norm(b)


def test_every_config_key_has_a_switch_test() -> None:
    assert set(SWITCHES) == set(config_keys())


@pytest.mark.parametrize("key", sorted(SWITCHES))
def test_switch_changes_the_computation(key: str) -> None:
    setting, flipped = SWITCHES[key]
    if key == "net.matmul" and not cpu_has_fast_bf16():
        pytest.skip("net.matmul = bf16 needs a CPU with fast bfloat16")
    base = tiny(**{k.replace(".", "__"): v for k, v in {"loop.epochs": 1, **setting}.items()})
    other = tiny(**{k.replace(".", "__"): v for k, v in {"loop.epochs": 1, **setting, key: flipped}.items()})
    assert base.config_hash() != other.config_hash()
    if key in LABELS:
        return
    assert _differs(run(base), run(other)), f"{key}={flipped!r} left every metric unchanged"


def test_nan_metrics_compare_equal_in_the_helper() -> None:
    assert not _differs(((1, (("x", math.nan),)),), ((1, (("x", math.nan),)),))
