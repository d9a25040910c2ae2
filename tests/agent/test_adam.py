"""StackedAdam: deferred steps (one_launch) give the bits of immediate ones."""

from __future__ import annotations

import pytest
import torch

from roboaux_lab.agent.adam import StackedAdam, one_launch


def _optimisers(tf_epsilon: bool) -> list[StackedAdam]:
    g = torch.Generator().manual_seed(0)
    return [
        StackedAdam(
            [(torch.randn(2, 32, generator=g), 1e-3), (torch.randn(2, 16, generator=g), lr)], 1e-8, tf_epsilon
        )
        for lr in (1e-3, 3e-4)
    ]


@pytest.mark.parametrize("tf_epsilon", [False, True])
def test_one_launch_equals_one_step_each(tf_epsilon: bool) -> None:
    now, later = _optimisers(tf_epsilon), _optimisers(tf_epsilon)
    g = torch.Generator().manual_seed(1)
    for step in range(3):
        grads = [[torch.randn(b.shape, generator=g) for b in o.buffers] for o in now]
        for o, gr in zip(now, grads, strict=True):
            o.step(gr)
        before = [b.clone() for o in later for b in o.buffers]
        with one_launch():
            for o, gr in zip(later, grads, strict=True):
                o.step(gr)
            after = [b for o in later for b in o.buffers]
            assert all(torch.equal(x, y) for x, y in zip(before, after, strict=True))  # not yet
        for a, b in zip(now, later, strict=True):
            for x, y in zip(a.buffers + a.m + a.v, b.buffers + b.m + b.v, strict=True):
                assert torch.equal(x, y), step
            assert float(a.t) == float(b.t) == step + 1


def test_stepping_twice_in_one_launch_is_refused() -> None:
    (o, _) = _optimisers(False)
    grads = [torch.ones_like(b) for b in o.buffers]
    with pytest.raises(RuntimeError, match="twice"), one_launch():
        o.step(grads)
        o.step(grads)
