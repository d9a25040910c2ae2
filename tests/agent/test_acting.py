"""The numpy acting policy is the torch actor, to float rounding, member by member."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roboaux_lab.agent.acting import NumpyActor
from roboaux_lab.agent.networks import actor, init_actor
from roboaux_lab.config import NetConfig


@pytest.mark.parametrize(("depth", "layer_norm", "act_dim"), [(2, True, 2), (1, True, 1), (3, False, 3)])
def test_numpy_actor_matches_the_torch_actor(depth: int, layer_norm: bool, act_dim: int) -> None:
    gens = [torch.Generator().manual_seed(s) for s in range(3)]
    p = init_actor(5, act_dim, NetConfig(width=16, depth=depth, layer_norm=layer_norm), gens)
    g = torch.Generator().manual_seed(9)
    p = {k: v + 0.3 * torch.randn(v.shape, generator=g) for k, v in p.items()}  # off the init
    x = torch.randn(3, 5, generator=g)
    expected = actor(p, x.unsqueeze(1)).squeeze(1).numpy()
    got = NumpyActor(p).act(x.numpy())
    assert got.shape == (3, act_dim) and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)


def test_numpy_actor_follows_in_place_updates_and_members_ignore_each_other() -> None:
    gens = [torch.Generator().manual_seed(s) for s in range(2)]
    p = init_actor(4, 2, NetConfig(width=8), gens)
    acting = NumpyActor(p)
    x = np.random.default_rng(0).standard_normal((2, 4)).astype(np.float32)
    before = acting.act(x)
    with torch.no_grad():
        p["pi.w"][1] += 1.0  # what a re-perturbation of member 1 does
    after = acting.act(x)
    assert np.array_equal(after[0], before[0]) and not np.array_equal(after[1], before[1])
    alone = NumpyActor({k: v[1:] for k, v in p.items()}).act(x[1:])
    assert np.array_equal(alone[0], after[1])  # bit for bit the same alone as in the pack
