"""make_config: thesis defaults, profiles, budgets, overrides, canonical names and the job hash."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from typing import Any

import pytest

from roboaux_lab.config import (
    BUDGETS,
    ConfigError,
    FidelityConfig,
    RunConfig,
    check_values,
    config_keys,
    from_dict,
    make_config,
)

LEGACY_NAMED = {"timeout_is_terminal", "adam_tf_epsilon"}


def _legacy_switches() -> list[str]:
    names = [f.name for f in dataclasses.fields(FidelityConfig) if f.type in (bool, "bool")]
    return [n for n in names if n.startswith("legacy_") or n in LEGACY_NAMED]


# --- defaults and profiles --------------------------------------------------------------------


def test_thesis_defaults() -> None:
    cfg = make_config()
    assert cfg.ddpg.actor_lr == 1e-4
    assert cfg.ddpg.critic_lr == 1e-3
    assert cfg.ddpg.gamma == 0.99
    assert cfg.ddpg.batch_size == 64
    assert cfg.ddpg.replay_size == 1_000_000
    assert cfg.ddpg.tau == 0.001
    assert cfg.loop.epochs == 500
    assert cfg.budget == "full"
    assert cfg.fidelity.profile == "thesis"
    assert cfg.aux.losses == ()
    assert cfg.norm.name == "continuous"


def test_code_profile_tau_and_quick_budget() -> None:
    assert make_config(profile="code").ddpg.tau == 0.01
    assert make_config(profile="code").fidelity.profile == "code"
    # continuous-norm eps: the published runs' 1e-9 under code; the final code's 1e-5 by default
    assert (make_config(profile="code").norm.eps, make_config().norm.eps) == (1e-9, 1e-5)
    quick = make_config(budget="quick")
    assert quick.loop.epochs == 50
    assert quick.budget == "quick"
    assert make_config(budget="full").loop.epochs == 500


def test_legacy_switch_list_is_complete() -> None:
    bools = {f.name for f in dataclasses.fields(FidelityConfig) if f.type in (bool, "bool")}
    # every bool in FidelityConfig is a legacy switch but one: forbidding cross-episode pairs is
    # an option neither the text nor the code had, off in both profiles
    assert set(_legacy_switches()) == bools - {"pairs_same_episode"}
    assert LEGACY_NAMED <= bools
    assert len(bools) >= 10
    assert not make_config(profile="code").fidelity.pairs_same_episode
    assert not make_config(profile="thesis").fidelity.pairs_same_episode


def test_code_profile_turns_on_every_legacy_switch() -> None:
    fid = make_config(profile="code").fidelity
    off = [n for n in _legacy_switches() if getattr(fid, n) is not True]
    assert off == []


def test_thesis_profile_leaves_every_legacy_switch_off() -> None:
    fid = make_config(profile="thesis").fidelity
    on = [n for n in _legacy_switches() if getattr(fid, n) is not False]
    assert on == []


def test_overrides_beat_profile() -> None:
    cfg = make_config(profile="code", overrides={"ddpg.tau": 0.05, "fidelity.legacy_dup_l2": False})
    assert cfg.ddpg.tau == 0.05
    assert cfg.fidelity.legacy_dup_l2 is False
    assert cfg.fidelity.legacy_actor_aux_bug is True


def test_unknown_profile_and_budget() -> None:
    with pytest.raises(ConfigError, match=r"unknown profile 'paper'.*thesis, code"):
        make_config(profile="paper")
    with pytest.raises(ConfigError, match=r"unknown budget 'huge'.*full, quick, smoke"):
        make_config(budget="huge")


# --- budgets and epochs -----------------------------------------------------------------------


def test_smoke_budget_overrides_loop_fields() -> None:
    cfg = make_config(budget="smoke")
    assert cfg.loop.epochs == 3
    assert cfg.loop.cycles == 5
    assert cfg.loop.rollout_steps == 100
    assert cfg.loop.train_steps == 20
    assert cfg.loop.warmup_cycles == 3
    assert cfg.loop.eval_every == 3
    assert cfg.loop.eval_episodes == 1
    assert cfg.budget == "smoke"
    # only loop fields
    full = make_config()
    assert dataclasses.replace(cfg, loop=full.loop, budget="full") == full
    assert all(k.startswith("loop.") for k in BUDGETS["smoke"])


def test_epochs_override_wins() -> None:
    assert make_config(epochs=7).loop.epochs == 7
    assert make_config(budget="smoke", epochs=7).loop.epochs == 7
    # applied after the overrides too
    assert make_config(overrides={"loop.epochs": 9}, epochs=7).loop.epochs == 7
    assert make_config(overrides={"loop.epochs": 9}).loop.epochs == 9


# --- bad keys and values ----------------------------------------------------------------------


def test_unknown_key_names_it_and_lists_valid_keys() -> None:
    with pytest.raises(ConfigError) as info:
        make_config(overrides={"ddpg.gama": 0.9})
    msg = str(info.value)
    assert "'ddpg.gama'" in msg
    assert "ddpg.gamma" in msg and "ddpg.tau" in msg
    with pytest.raises(ConfigError) as info:
        make_config(overrides={"sed": 3})
    msg = str(info.value)
    assert "'sed'" in msg
    assert "seed" in msg and "loop.epochs" in msg


def test_unknown_section() -> None:
    with pytest.raises(ConfigError, match=re.escape("'optim.lr'")):
        make_config(overrides={"optim.lr": 0.1})


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("ddpg.batch_size", "64"),
        ("ddpg.batch_size", 64.0),
        ("ddpg.batch_size", True),
        ("ddpg.gamma", "0.9"),
        ("ddpg.gamma", True),
        ("ddpg.gamma", float("nan")),
        ("ddpg.gamma", float("inf")),
        ("net.layer_norm", 1),
        ("norm.clip_mode", "sometimes"),
        ("aux.apply_to", "neither"),
        ("aux.losses", [1, 2]),
        ("aux.weights", 3.0),
        ("env.id", 5),
        ("ddpg", 3),
        ("seed.x", 1),
    ],
)
def test_wrong_type_raises(key: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=re.escape(f"'{key}'")):
        make_config(overrides={key: value})


def test_int_accepted_for_float_and_sections_as_tables() -> None:
    cfg = make_config(overrides={"ddpg.gamma": 1, "net": {"width": 32}, "ddpg": {"tau": 0.5}})
    assert cfg.ddpg.gamma == 1.0 and isinstance(cfg.ddpg.gamma, float)
    assert cfg.net.width == 32
    assert cfg.ddpg.tau == 0.5
    assert make_config(overrides={"aux.losses": "tc"}).aux.losses == ("tc",)
    assert make_config(overrides={"aux.losses": ""}).aux.losses == ()


def test_unknown_loss_lists_choices() -> None:
    with pytest.raises(ConfigError) as info:
        make_config(overrides={"aux.losses": ["tc", "curiosity"]})
    msg = str(info.value)
    assert "'curiosity'" in msg
    for name in ("tc", "prop", "caus", "repeat", "predict"):
        assert name in msg


def test_unknown_normaliser_lists_choices() -> None:
    with pytest.raises(ConfigError) as info:
        make_config(overrides={"norm.name": "batchnorm"})
    msg = str(info.value)
    assert "'batchnorm'" in msg
    for name in ("none", "clip", "initial", "continuous"):
        assert name in msg


def test_unknown_weight_name() -> None:
    with pytest.raises(ConfigError, match="curiosity"):
        make_config(overrides={"aux.losses": ["tc"], "aux.weights": {"curiosity": 1.0}})
    with pytest.raises(ConfigError, match=re.escape("aux.weights")):
        make_config(overrides={"aux.losses": ["tc"], "aux.weights": {"caus": 1.0}})


def test_duplicate_loss_refused() -> None:
    with pytest.raises(ConfigError, match="twice"):
        make_config(overrides={"aux.losses": ["tc", "temporal_coherence"]})
    with pytest.raises(ConfigError, match="twice"):
        make_config(overrides={"aux.losses": ["caus", "caus"]})


# --- canonical names and hashing --------------------------------------------------------------


def test_aliases_canonicalised() -> None:
    cfg = make_config(
        overrides={
            "aux.losses": ["causality", "temporal_coherence"],
            "norm.name": "cont_norm",
            "aux.weights": {"causality": 2.0},
        }
    )
    assert cfg.aux.losses == ("caus", "tc")
    assert cfg.norm.name == "continuous"
    assert cfg.aux.weights == {"caus": 2.0}
    plain = make_config(overrides={"aux.losses": ["caus", "tc"], "aux.weights": {"caus": 2.0}})
    assert cfg == plain
    assert cfg.config_hash() == plain.config_hash()


def test_loss_order_does_not_change_hash() -> None:
    a = make_config(overrides={"aux.losses": ["tc", "caus"]})
    b = make_config(overrides={"aux.losses": ["caus", "tc"]})
    assert a.aux.losses == b.aux.losses == ("caus", "tc")
    assert a.config_hash() == b.config_hash()
    c = make_config(overrides={"aux.losses": ["tc"]})
    assert c.config_hash() != a.config_hash()


def test_seed_changes_hash_but_not_without_seed() -> None:
    a, b = make_config(overrides={"seed": 1}), make_config(overrides={"seed": 2})
    assert a.config_hash() != b.config_hash()
    assert a.without_seed().config_hash() == b.without_seed().config_hash()
    assert a.without_seed().seed == 0
    assert a.without_seed() == make_config()
    assert a.seed == 1  # without_seed does not touch the original


def test_any_field_changes_hash() -> None:
    base = make_config().config_hash()
    for key, value in {
        "ddpg.gamma": 0.98,
        "net.width": 32,
        "norm.name": "none",
        "env.id": "Ant-v5",
        "fidelity.adam_tf_epsilon": True,
        "aux.lam": 5.0,
    }.items():
        assert make_config(overrides={key: value}).config_hash() != base, key
    assert make_config().config_hash() == base


def test_hashes_are_pinned() -> None:
    # stored jobs are found by these hashes: a refactor that changes one orphans every stored run
    # (bump SCHEMA_VERSION on purpose instead). Values from the code before config became a package.
    assert make_config().config_hash() == "e63f1333cbf69dca39599e129bb58725b404b6c9871095f28c83fe1937c6795a"
    aliased = {"aux.losses": ["repeatability", "prediction"], "norm.name": "init_norm"}
    # the code profile's eps was 1e-5 (the final code's) until it became the published runs' 1e-9:
    # with eps 1e-5 set by hand the pinned hash is unchanged
    cfg = make_config(profile="code", budget="smoke", overrides={**aliased, "norm.eps": 1e-5})
    assert cfg.config_hash() == "6c2df7a2992d7a35a494cf47937f709d5456db9c0754f3f696022bd77113d262"
    cfg = make_config(profile="code", budget="smoke", overrides=aliased)
    assert cfg.config_hash() == "a067292abe7c18e6970f99dda5d176178d505b0d7387a848448a11cc8a03b1ee"


def test_hash_is_sha256_of_canonical_json() -> None:
    cfg = make_config()
    js = cfg.canonical_json()
    assert cfg.config_hash() == hashlib.sha256(js.encode()).hexdigest()
    data = json.loads(js)
    assert data["schema_version"] == 1
    assert js == json.dumps(data, sort_keys=True, separators=(",", ":"))


def test_canonical_json_round_trip() -> None:
    cfg = make_config(
        profile="code",
        budget="quick",
        overrides={
            "aux.losses": ["tc", "caus", "predict"],
            "aux.weights": {"tc": 0.5},
            "seed": 7,
            "env.kwargs": {"use_contact_forces": True},
            "norm.name": "clip",
            "norm.clip_mode": "global",
        },
    )
    back = from_dict(json.loads(cfg.canonical_json()))
    assert isinstance(back, RunConfig)
    assert back == cfg
    assert back.config_hash() == cfg.config_hash()
    assert back.aux.losses == ("caus", "predict", "tc")
    assert from_dict(cfg.to_dict()) == cfg


def test_config_is_frozen() -> None:
    cfg = make_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3  # type: ignore[misc]


def test_config_keys_cover_sections() -> None:
    keys = config_keys()
    assert "seed" in keys and "budget" in keys
    assert "ddpg.gamma" in keys and "fidelity.legacy_dup_l2" in keys and "norm.clip_mode" in keys
    assert "ddpg" not in keys


# --- range checks -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key",
    [
        "loop.epochs",
        "loop.cycles",
        "loop.rollout_steps",
        "ddpg.batch_size",
        "ddpg.replay_size",
        "net.width",
        "net.depth",
        "ddpg.noise_adapt_interval",
    ],
)
@pytest.mark.parametrize("value", [0, -1])
def test_check_values_rejects_non_positive_sizes(key: str, value: int) -> None:
    with pytest.raises(ConfigError, match=re.escape(f"'{key}' must be positive")):
        make_config(overrides={key: value})


def test_check_values_direct() -> None:
    cfg = make_config()
    check_values(cfg)  # the defaults pass
    bad = dataclasses.replace(cfg, ddpg=dataclasses.replace(cfg.ddpg, batch_size=0))
    with pytest.raises(ConfigError, match=re.escape("ddpg.batch_size")):
        check_values(bad)


def test_check_values_warmup_and_pairs() -> None:
    # smoke: 3 epochs x 5 cycles = 15 cycles; 15 warm-up cycles leave none for training
    with pytest.raises(ConfigError, match="warmup_cycles"):
        make_config(budget="smoke", overrides={"loop.warmup_cycles": 15})
    assert make_config(budget="smoke", overrides={"loop.warmup_cycles": 14}).loop.warmup_cycles == 14
    with pytest.raises(ConfigError, match="warmup_cycles"):
        make_config(overrides={"loop.warmup_cycles": -1})
    with pytest.raises(ConfigError, match="pair_min"):
        make_config(overrides={"aux.pair_min": 300})
    with pytest.raises(ConfigError, match="pair_min"):
        make_config(overrides={"aux.pair_min": 0})
    assert make_config(overrides={"aux.pair_min": 200}).aux.pair_min == 200
