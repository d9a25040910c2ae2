"""Running observation statistics: updating several members at once equals one by one."""

from __future__ import annotations

import numpy as np
import pytest

from roboaux_lab.agent.obs_norm import PackObsNorm


@pytest.mark.parametrize("order", [[0, 1, 2], [2, 0, 1], [1]])
def test_update_many_equals_updates_member_by_member(order: list[int]) -> None:
    one, many = PackObsNorm(3, 4, 1e-2, 5.0), PackObsNorm(3, 4, 1e-2, 5.0)
    g = np.random.default_rng(0)
    for _ in range(50):
        obs = (g.normal(size=(len(order), 4)) * 100).astype(np.float32)
        many.update_many(np.array(order), obs)
        for r, s in enumerate(order):
            one.update(s, obs[r])
    for k in ("sum", "sumsq", "count"):
        np.testing.assert_array_equal(getattr(many, k), getattr(one, k), err_msg=k)
    assert one.count[order[0], 0] > 50  # the members named were updated
