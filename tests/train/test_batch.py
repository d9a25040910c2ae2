"""Update batches: a member subset draws what a pack of just those members draws."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from lab_fixtures import tiny

from roboaux_lab.agent.obs_norm import PackObsNorm
from roboaux_lab.agent.replay import PackReplay
from roboaux_lab.train.batch import CycleBatches

OBS, ACT = 5, 2


def filled(members: int, steps: int, seed: int = 0) -> tuple[PackReplay, PackObsNorm]:
    """Random transitions, episodes of varying length per member (terminal observations stored)."""
    g = np.random.default_rng(seed)
    rp = PackReplay(members, 1_000, OBS, ACT)
    norm = PackObsNorm(members, OBS, 1e-2, 5.0)
    for s in range(members):
        ep, ep_len = 0, 250 + 30 * s
        for t in range(steps + 40 * s):
            obs = g.normal(s, 1 + s, OBS).astype(np.float32)
            end = (t + 1) % ep_len == 0
            rp.add(
                s, obs, g.uniform(-1, 1, ACT).astype(np.float32), float(g.normal()), obs * 2, end, False, ep
            )
            norm.update(s, obs)
            ep += end
    return rp, norm


def subset_pack(rp: PackReplay, norm: PackObsNorm, a: int, b: int) -> tuple[PackReplay, PackObsNorm]:
    """A pack of members [a, b) alone: their replay rows and statistics copied."""
    sub = PackReplay(b - a, rp.capacity, OBS, ACT)
    for k, v in vars(rp).items():
        if isinstance(v, np.ndarray):
            setattr(sub, k, v[a:b].copy())
    sn = PackObsNorm(b - a, OBS, norm.var_floor, norm.clip)
    sn.sum, sn.sumsq, sn.count = norm.sum[a:b].copy(), norm.sumsq[a:b].copy(), norm.count[a:b].copy()
    return sub, sn


@pytest.mark.parametrize("same_episode", [False, True])
def test_a_member_slice_draws_what_a_pack_of_those_members_draws(same_episode: bool) -> None:
    cfg = tiny(fidelity__pairs_same_episode=same_episode)
    rp, norm = filled(4, 600)
    rngs = [np.random.default_rng(10 + s) for s in range(4)]
    untouched = [r.bit_generator.state for r in (rngs[0], rngs[3])]
    part = CycleBatches(cfg, rp, rngs, True, norm.normaliser())
    got = [part.train(32, members=slice(1, 3)) for _ in range(3)]
    got_obs = part.observations(32, members=slice(1, 3))
    assert [r.bit_generator.state for r in (rngs[0], rngs[3])] == untouched

    sub, sn = subset_pack(rp, norm, 1, 3)
    alone = CycleBatches(cfg, sub, [np.random.default_rng(10 + s) for s in (1, 2)], True, sn.normaliser())
    full = CycleBatches(cfg, rp, [np.random.default_rng(10 + s) for s in range(4)], True, norm.normaliser())
    for b in got:
        want, whole = alone.train(32), full.train(32)
        for f in dataclasses.fields(b):
            v, w = getattr(b, f.name), getattr(want, f.name)
            name = f.name
            if v is None:
                assert w is None
                continue
            assert v.shape[0] == 2
            assert torch.equal(v, w), name
            assert torch.equal(v, getattr(whole, name)[1:3]), name
        assert not b.mask.all() and b.mask.any()  # both valid and invalid pairs were drawn
    assert torch.equal(got_obs, alone.observations(32))


def test_next_obs_of_a_subset_reads_that_members_terminal_observations() -> None:
    rp, _ = filled(3, 300)
    idx = np.array([[279, 280], [309, 5]])  # member 1's first episode ends at 279, member 2's at 309
    got = rp.next_obs(idx, slice(1, 3))
    np.testing.assert_array_equal(got[0, 0], rp.obs[1, 279] * 2)
    np.testing.assert_array_equal(got[0, 1], rp.obs[1, 281])
    np.testing.assert_array_equal(got[1, 0], rp.obs[2, 309] * 2)
    np.testing.assert_array_equal(got[1, 1], rp.obs[2, 6])


def test_a_slice_must_match_the_generators() -> None:
    rp, _ = filled(3, 300)
    with pytest.raises(ValueError, match="3 generators for replay members"):
        rp.sample(
            [np.random.default_rng(0)] * 3,
            4,
            1,
            2,
            legacy_range=False,
            cross_episodes=True,
            members=slice(1, 3),
        )


@pytest.mark.parametrize("pairs", [False, True])
def test_batches_drawn_ahead_are_those_one_draw_per_call_gives(pairs: bool) -> None:
    cfg = tiny(fidelity__pairs_same_episode=True)
    rp, norm = filled(3, 600)
    gens = lambda: [np.random.default_rng(20 + s) for s in range(3)]  # noqa: E731
    one, ahead = gens(), gens()
    a = CycleBatches(cfg, rp, one, pairs, norm.normaliser(), ahead_bytes=0)
    b = CycleBatches(cfg, rp, ahead, pairs, norm.normaliser())
    calls = [("train", 16, None)] * 5 + [("obs", 16, None), ("train", 16, slice(1, 3)), ("train", 64, None)]
    calls += [("train", 16, None)] * 3 + [("add", 0, None)] + [("train", 16, None)] * 20
    kept = []
    for what, n, members in calls:
        if what == "add":  # a transition stored between calls: what was drawn ahead is stale
            rp.add(
                0,
                np.ones(OBS, np.float32),
                np.zeros(ACT, np.float32),
                0.0,
                np.ones(OBS, np.float32),
                False,
                False,
                9,
            )
        elif what == "obs":
            assert torch.equal(a.observations(n, members), b.observations(n, members))
        else:
            x, y = a.train(n, members), b.train(n, members)
            kept.append((x, y))
        assert [g.bit_generator.state for g in one] == [g.bit_generator.state for g in ahead]
    assert b._ahead is not None and len(b._ahead.batches) > 1  # it did draw ahead
    for x, y in kept:  # every batch as drawn alone, and none overwritten by a later one
        for f in dataclasses.fields(x):
            v, w = getattr(x, f.name), getattr(y, f.name)
            assert (v is None and w is None) or torch.equal(v, w), f.name


def test_a_generator_shared_by_two_members_draws_one_batch_per_call() -> None:
    rp, _ = filled(2, 400)
    shared, ref = np.random.default_rng(3), np.random.default_rng(3)
    b = CycleBatches(tiny(), rp, [shared, shared], False, None)
    a = CycleBatches(tiny(), rp, [ref, ref], False, None, ahead_bytes=0)
    for _ in range(4):
        assert torch.equal(a.train(16).obs0, b.train(16).obs0)
    assert shared.bit_generator.state == ref.bit_generator.state
