"""Replay: one copy per observation, pair sampling, episode boundaries, time limits."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roboaux_lab.agent import kernels
from roboaux_lab.agent.obs_norm import normalise_
from roboaux_lab.agent.replay import PackReplay, done_flags


def filled(n: int, episode_len: int, capacity: int = 10_000, members: int = 1) -> PackReplay:
    """Observation of step t is [t]; every episode_len steps the episode is truncated."""
    rp = PackReplay(members, capacity, 1, 1)
    for s in range(members):
        ep = 0
        for t in range(n):
            end = (t + 1) % episode_len == 0
            rp.add(
                s,
                np.array([t], np.float32),
                np.array([0.5], np.float32),
                float(t),
                np.array([t + 1 if not end else -(t + 1)], np.float32),
                False,
                end,
                ep,
            )
            ep += end
    return rp


def test_next_obs_follows_the_sequence_and_uses_the_stored_final_obs_at_episode_ends() -> None:
    rp = filled(50, episode_len=10)
    idx = np.array([[0, 8, 9, 19, 23]])
    # inside an episode s_{t+1} is the next row; at an end it is the stored terminal observation
    assert rp.next_obs(idx)[0, :, 0].tolist() == [1, 9, -10, -20, 24]
    assert int(rp.final_count[0]) == 5


def test_pair_offsets_lie_in_100_to_200_and_pairs_within_the_buffer() -> None:
    rp = filled(3000, episode_len=1000)
    rngs = [np.random.default_rng(0)]
    smp = rp.sample(rngs, 4096, 100, 200, legacy_range=False, cross_episodes=True)
    off = (smp.k - smp.j)[smp.mask]
    assert off.min() == 100 and off.max() == 200
    assert set(np.unique(off)) == set(range(100, 201))  # uniform on {100..200}, both ends included
    assert smp.j.min() == 0 and smp.j.max() <= 3000 - 2  # the newest s_{t+1} is not stored yet
    assert (smp.k[smp.mask] <= 3000 - 2).all()
    late = smp.j > 2998 - 100  # no k within the buffer exists for these: never a valid pair
    assert late.any() and not smp.mask[late].any()
    assert smp.mask[smp.j <= 2998 - 200].all()  # every offset fits: always valid


def test_pairs_across_an_episode_boundary_are_masked_unless_allowed() -> None:
    rp = filled(3000, episode_len=300)
    rngs = lambda: [np.random.default_rng(1)]  # noqa: E731
    same = rp.sample(rngs(), 4096, 100, 200, legacy_range=False, cross_episodes=False)
    cross = rp.sample(rngs(), 4096, 100, 200, legacy_range=False, cross_episodes=True)
    np.testing.assert_array_equal(same.j, cross.j)
    ep = rp.episode[0]
    assert (ep[same.j[same.mask]] == ep[same.k[same.mask]]).all()
    assert (ep[same.j[~same.mask]] != ep[same.k[~same.mask]]).any()
    assert cross.mask.sum() > same.mask.sum()


def test_legacy_range_is_sampletwice() -> None:
    rp = filled(1000, episode_len=1000)
    smp = rp.sample([np.random.default_rng(2)], 20_000, 100, 200, legacy_range=True, cross_episodes=True)
    # j ~ U[1, N - 202] inclusive: index 0 and the newest ~200 transitions are never drawn
    assert smp.j.min() == 1 and smp.j.max() == 1000 - 202
    assert smp.mask.all()


def test_ring_keeps_the_newest_transitions() -> None:
    rp = filled(130, episode_len=1000, capacity=100)
    assert rp.size(0) == 100
    smp = rp.sample([np.random.default_rng(3)], 5000, 1, 1, legacy_range=False, cross_episodes=True)
    values = rp.obs[0, smp.j, 0]
    assert values.min() == 30 and values.max() == 128
    assert (rp.next_obs(smp.j[None, 0])[0, :, 0] == rp.obs[0, smp.j[0], 0] + 1).all()


def test_members_sample_from_their_own_rows_and_generators() -> None:
    rp = filled(500, episode_len=1000, members=2)
    rp.obs[1] += 10_000
    smp = rp.sample(
        [np.random.default_rng(5), np.random.default_rng(5)],
        64,
        100,
        200,
        legacy_range=False,
        cross_episodes=True,
    )
    np.testing.assert_array_equal(smp.j[0], smp.j[1])
    rows = np.arange(2)[:, None]
    assert (rp.obs[rows, smp.j][1] - rp.obs[rows, smp.j][0] == 10_000).all()


@pytest.mark.parametrize(("timeout_is_terminal", "expected"), [(False, [0, 1, 0]), (True, [0, 1, 1])])
def test_done_stops_bootstrapping_at_terminations_and_optionally_at_time_limits(
    timeout_is_terminal: bool, expected: list[int]
) -> None:
    term = np.array([False, True, False])
    trunc = np.array([False, False, True])
    assert done_flags(term, trunc, timeout_is_terminal).astype(int).tolist() == expected


@pytest.mark.parametrize("members", [None, slice(1, 3)])
def test_gather_obs_is_each_part_s_t_then_s_t1_side_by_side(members: slice | None) -> None:
    rp = PackReplay(3, 100, 2, 1)
    for s in range(3):
        for t in range(130):  # wrapped ring; episodes of 7 + s steps, terminal obs = -obs
            end = (t + 1) % (7 + s) == 0
            o = np.array([t, 1000 * s], np.float32)
            rp.add(s, o, np.zeros(1, np.float32), 0.0, -o, end, False, t // (7 + s))
    m = 3 if members is None else 2
    rows = np.arange(3)[:, None] if members is None else np.arange(1, 3)[:, None]
    g = np.random.default_rng(0)
    j, k = g.integers(0, 100, (m, 32)), g.integers(0, 100, (m, 32))
    assert (rp.fidx[rows, j] >= 0).any()  # terminal observations are among those gathered
    got = rp.gather_obs([j, k], members, torch.empty(m, 4 * 32, 2)).numpy()
    want = np.concatenate(
        [rp.obs[rows, j], rp.next_obs(j, members), rp.obs[rows, k], rp.next_obs(k, members)], 1
    )
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("path", ["c", "torch"])
@pytest.mark.parametrize("members", [None, slice(1, 3)])
def test_gather_obs_normalises_as_normalise_does_bit_for_bit(
    path: str, members: slice | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The C gather (one pass: rows, terminal rows, normalisation, clip) and the torch path give
    normalise_'s bits, NaN and clipped values included, for a stack of batches drawn ahead too."""
    monkeypatch.setenv(kernels.ENV_SWITCH, path)
    kernels.reset()
    try:
        assert (kernels.library() is not None) == (path == "c")
        rp = PackReplay(3, 50, 19, 1)  # 19 features: not a multiple of any vector width
        g = np.random.default_rng(1)
        for t in range(70):
            o = (g.standard_normal((3, 19)) * 4).astype(np.float32)
            o[0, 3] = np.nan if t == 5 else o[0, 3]
            end = g.random(3) < 0.1
            rp.add_many(np.arange(3), o, np.zeros((3, 1), np.float32), np.zeros(3, np.float32), o + 9,
                        end, np.zeros(3, bool), np.full(3, t))  # fmt: skip
        m = 3 if members is None else 2
        rows = np.arange(3)[:, None] if members is None else np.arange(1, 3)[:, None]
        mean, inv = torch.randn(m, 1, 19), torch.rand(m, 1, 19) * 3
        j, k = g.integers(0, 50, (2, m, 16)), g.integers(0, 50, (2, m, 16))
        got = rp.gather_obs([j, k], members, torch.empty(2, m, 4 * 16, 19), (mean, inv, 2.5))
        for i in range(2):
            raw = [
                rp.obs[rows, j[i]],
                rp.next_obs(j[i], members),
                rp.obs[rows, k[i]],
                rp.next_obs(k[i], members),
            ]
            want = normalise_(torch.from_numpy(np.concatenate(raw, 1)), mean, inv, 2.5)
            assert torch.equal(got[i].view(torch.int32), want.view(torch.int32))
        assert got.isnan().any() or not np.isnan(rp.obs[rows, j]).any()
        assert got.abs().max() == 2.5
    finally:
        kernels.reset()


@pytest.mark.parametrize("order", [[0, 1, 2], [2, 0], [1, 0, 2]])
def test_add_many_stores_what_add_stores_member_by_member(order: list[int]) -> None:
    one, many = PackReplay(3, 8, 2, 1), PackReplay(3, 8, 2, 1)
    g = np.random.default_rng(0)
    for t in range(20):  # past the ring's end; member 1 sometimes skipped, so positions differ
        members = np.array(order if t % 3 else [0, 1, 2])
        obs, nxt = g.normal(size=(len(members), 2)).astype(np.float32), g.normal(size=(len(members), 2))
        act, rew = g.normal(size=(len(members), 1)).astype(np.float32), g.normal(size=len(members))
        term, trunc, ep = g.random(len(members)) < 0.2, g.random(len(members)) < 0.2, np.full(len(members), t)
        many.add_many(members, obs, act, rew.astype(np.float32), nxt.astype(np.float32), term, trunc, ep)
        for r, s in enumerate(members):
            rr, nr = float(np.float32(rew[r])), nxt[r].astype(np.float32)
            one.add(int(s), obs[r], act[r], rr, nr, bool(term[r]), bool(trunc[r]), int(ep[r]))
    for k, v in vars(one).items():
        np.testing.assert_array_equal(getattr(many, k), v, err_msg=k)
