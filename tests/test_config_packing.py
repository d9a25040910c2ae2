"""Which jobs may share a pack (roboaux_lab.config.packing)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from roboaux_lab.config import AuxConfig, NormConfig, RunConfig, make_config, pack_config, pack_key
from roboaux_lab.config.packing import AUX_SIDE_SWITCHES, main_norm


def _cfg(**aux: object) -> RunConfig:
    return replace(RunConfig(), aux=replace(AuxConfig(), **aux))


ARM_VARIANTS = [
    _cfg(losses=("caus",)),
    _cfg(losses=("tc", "prop", "caus", "repeat")),
    _cfg(losses=("predict",), apply_to="actor"),
    _cfg(losses=("caus",), lam=3.0, weights={"caus": 2.0}),
    replace(RunConfig(), seed=7),
    replace(RunConfig(), norm=replace(NormConfig(), aux_ratio=0.25, init_samples=64)),
]


@pytest.mark.parametrize("other", ARM_VARIANTS)
def test_arm_fields_leave_the_pack_key(other: RunConfig) -> None:
    assert other.config_hash() != RunConfig().config_hash()
    assert pack_key(other) == pack_key(RunConfig())


@pytest.mark.parametrize("switch", AUX_SIDE_SWITCHES)
def test_aux_side_switches_leave_the_pack_key(switch: str) -> None:
    cfg = replace(RunConfig(), fidelity=replace(RunConfig().fidelity, **{switch: True}))
    assert pack_key(cfg) == pack_key(RunConfig())


MAIN_VARIANTS = [
    replace(RunConfig(), env=replace(RunConfig().env, id="Ant-v5")),
    replace(RunConfig(), ddpg=replace(RunConfig().ddpg, tau=0.01)),
    replace(RunConfig(), net=replace(RunConfig().net, width=128)),
    replace(RunConfig(), loop=replace(RunConfig().loop, epochs=3)),
    replace(RunConfig(), fidelity=replace(RunConfig().fidelity, legacy_dup_l2=True)),
    replace(RunConfig(), norm=replace(NormConfig(), eps=1e-9)),  # continuous normalises the main losses
    replace(RunConfig(), norm=NormConfig(name="clip")),
    _cfg(update="joint"),
    _cfg(pair_min=10),
]


@pytest.mark.parametrize("other", MAIN_VARIANTS)
def test_main_step_fields_change_the_pack_key(other: RunConfig) -> None:
    assert pack_key(other) != pack_key(RunConfig())


def test_normalisers_that_leave_the_main_step_alone_share_a_pack() -> None:
    none = replace(RunConfig(), norm=NormConfig(name="none"))
    initial = replace(RunConfig(), norm=NormConfig(name="initial"), aux=AuxConfig(losses=("caus",)))
    quiet = replace(RunConfig(), norm=NormConfig(name="continuous", main_losses=False))
    assert pack_key(none) == pack_key(initial) == pack_key(quiet)
    assert pack_key(none) != pack_key(RunConfig())  # continuous on the main losses
    clip2 = replace(RunConfig(), norm=NormConfig(name="clip", clip_value=2.0))
    assert pack_key(clip2) != pack_key(replace(RunConfig(), norm=NormConfig(name="clip")))
    assert main_norm(NormConfig(name="clip", aux_ratio=0.1)) == NormConfig(name="clip")


def test_joint_update_packs_seeds_only() -> None:
    joint = _cfg(update="joint", losses=("caus",))
    assert pack_key(replace(joint, seed=3)) == pack_key(joint)
    assert pack_key(replace(joint, aux=replace(joint.aux, losses=("tc",)))) != pack_key(joint)


def test_figure5_arms_of_one_env_are_one_pack() -> None:
    arms = [(), ("tc",), ("prop",), ("caus",), ("repeat",), ("predict",)]
    for profile in ("thesis", "code"):
        keys = {
            pack_key(make_config(profile=profile, overrides={"aux.losses": list(a), "seed": s}))
            for a in arms
            for s in range(3)
        }
        assert len(keys) == 1
    assert pack_config(RunConfig()).seed == 0
