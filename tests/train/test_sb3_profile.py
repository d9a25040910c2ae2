"""The sb3 profile (SB3 DDPG's algorithm on the thesis' schedule) and the acting switches it uses:
Gaussian action noise, uniform warm-up actions, raw observations."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from lab_fixtures import tiny
from test_loop import ALL_AUX, _resume_matches, assert_same, curves

from roboaux_lab.config import PROFILES, RunConfig, from_dict, make_config
from roboaux_lab.train.explore import Acting
from roboaux_lab.train.loop import PackTrainer, train_pack
from roboaux_lab.train.sink import MemorySink


def test_the_profile_resolves_to_sb3_ddpg_on_the_thesis_schedule() -> None:
    cfg, thesis = make_config(profile="sb3"), make_config()
    n, d, lp = cfg.net, cfg.ddpg, cfg.loop
    assert (n.width, n.depth, n.layer_norm, n.critic_action, n.init) == (64, 2, False, "input", "torch")
    assert (d.actor_lr, d.critic_lr, d.critic_l2, d.obs_norm) == (1e-3, 1e-3, 0.0, False)
    assert (d.exploration, d.action_noise_std, d.backprop) == ("gaussian", 0.2, "autograd")
    assert (d.tau, d.gamma, d.batch_size, d.replay_size, d.adam_eps) == (0.001, 0.99, 64, 1_000_000, 1e-8)
    assert cfg.norm.name == "none" and cfg.fidelity.profile == "sb3"
    assert not cfg.fidelity.timeout_is_terminal and not cfg.fidelity.adam_tf_epsilon
    assert (lp.cycles, lp.rollout_steps, lp.train_steps, lp.warmup_cycles) == (20, 100, 50, 5)
    assert lp.warmup_actions == "uniform"
    assert cfg.loop == dataclasses.replace(thesis.loop, warmup_actions="uniform")  # the thesis schedule
    assert cfg.config_hash() != thesis.config_hash()
    assert set(PROFILES) == {"thesis", "code", "sb3"}


def test_new_fields_at_their_default_stay_out_of_the_hash() -> None:
    cfg = make_config()
    assert "exploration" not in cfg.canonical_json() and "critic_action" not in cfg.canonical_json()
    assert cfg.to_dict()["ddpg"]["exploration"] == "param"  # every field in the plain dict
    sb3 = make_config(profile="sb3")
    assert '"exploration":"gaussian"' in sb3.canonical_json()
    assert '"action_noise_std"' not in sb3.canonical_json()  # 0.2 is its default
    assert from_dict(json.loads(sb3.canonical_json())) == sb3


@pytest.mark.parametrize("losses", [[], ALL_AUX], ids=["no-aux", "all-aux"])
def test_the_profile_trains_and_a_pack_gives_each_member_its_solo_curve(losses: list[str]) -> None:
    cfgs = [tiny("sb3", seed=s, aux__losses=losses) for s in (3, 1)]
    pack = MemorySink()
    assert train_pack(cfgs, pack).states == ["succeeded", "succeeded"]
    _, _, last = pack.epochs[-1]
    assert math.isfinite(last["train/loss_critic"]) and math.isfinite(last["rollout/return_history"])
    assert last["noise/action_stddev"] == 0.2 and "noise/param_stddev" not in last
    assert "noise/distance" not in last  # no parameter noise to adapt
    if losses:
        assert {f"aux/critic/{n}" for n in losses} <= set(last)
    for member, cfg in enumerate(cfgs):
        solo = MemorySink()
        train_pack([cfg], solo)
        assert_same(curves(pack, member), curves(solo, 0))


def test_resume_equals_uninterrupted_on_the_profile(tmp_path: Path) -> None:
    _resume_matches(tiny("sb3", aux__losses=["caus"], loop__epochs=3), tmp_path)


def _acting(cfg: RunConfig, members: int = 2) -> tuple[PackTrainer, Acting]:
    t = PackTrainer([tiny(**{**_over(cfg), "seed": s}) for s in range(members)], MemorySink())
    return t, t.acting


def _over(cfg: RunConfig) -> dict[str, object]:
    return {"ddpg__exploration": cfg.ddpg.exploration, "ddpg__obs_norm": cfg.ddpg.obs_norm,
            "loop__warmup_actions": cfg.loop.warmup_actions}  # fmt: skip


def test_gaussian_actions_are_the_live_actor_plus_noise_from_each_member_s_generator() -> None:
    t, acting = _acting(tiny(ddpg__exploration="gaussian"))
    assert acting.pert == {}  # no perturbed copy: the actor itself acts
    obs = np.random.default_rng(0).normal(size=(2, t.obs_dim)).astype(np.float32)
    mean, std = t.obs_norm.mean_std()
    states = [g.get_state() for g in t.gens]
    got = acting.act(obs, mean, std, warmup=False)
    x = torch.from_numpy(acting.observe(obs, mean, std))
    from roboaux_lab.agent.networks import actor

    mu = actor({k: v.detach() for k, v in t.agent.actor.items()}, x.unsqueeze(1))[:, 0].numpy()
    eps = np.stack([torch.randn(t.act_dim, generator=torch.Generator().set_state(s)).numpy() for s in states])
    np.testing.assert_allclose(got, np.clip(mu + 0.2 * eps, -1, 1), rtol=1e-5, atol=1e-6)
    with torch.no_grad():  # the acting policy follows the actor's updates (views, no copy)
        t.agent.actor["pi.b"].add_(0.5)
    assert not np.allclose(acting.act(obs, mean, std, warmup=False), got)


def test_uniform_warm_up_actions_come_from_each_member_s_generator() -> None:
    t, acting = _acting(tiny(loop__warmup_actions="uniform"))
    states = [g.get_state() for g in t.gens]
    mean, std = t.obs_norm.mean_std()
    got = acting.act(np.zeros((2, t.obs_dim), np.float32), mean, std, warmup=True)
    want = np.stack([(torch.rand(t.act_dim, generator=torch.Generator().set_state(s)) * 2 - 1).numpy()
                     for s in states])  # fmt: skip
    np.testing.assert_array_equal(got, want)
    assert tiny().loop.warmup_actions == "policy"  # the default: the warm-up acts with the policy
    t, acting = _acting(tiny(loop__warmup_actions="uniform", ddpg__exploration="gaussian"))
    g = torch.Generator().set_state(t.gens[0].get_state())
    got = acting.act(np.zeros((2, t.obs_dim), np.float32), mean, std, warmup=True)[0]
    u = (torch.rand(t.act_dim, generator=g) * 2 - 1).numpy()  # as SB3: uniform, then its action noise
    np.testing.assert_allclose(got, np.clip(u + 0.2 * torch.randn(t.act_dim, generator=g).numpy(), -1, 1))


def test_without_observation_normalisation_the_networks_see_raw_observations() -> None:
    t, acting = _acting(tiny(ddpg__obs_norm=False))
    obs = np.full((2, t.obs_dim), 30.0, np.float32)  # far outside obs_clip = 5
    mean, std = t.obs_norm.mean_std()
    np.testing.assert_array_equal(acting.observe(obs, mean, std), obs)
    t.run()  # and the batches: raw rows of the replay
    from roboaux_lab.train.batch import CycleBatches

    b = CycleBatches(t.cfg, t.replay, t.rngs, False, None).train(4)
    assert float(b.obs0.abs().max()) > 0 and torch.equal(b.obs_all[:, :4], b.obs0)
    normed = CycleBatches(t.cfg, t.replay, [np.random.default_rng(0)] * 2, False, t.obs_norm.normaliser())
    raw = CycleBatches(t.cfg, t.replay, [np.random.default_rng(0)] * 2, False, None)
    assert not torch.equal(normed.train(4).obs0, raw.train(4).obs0)
