"""Time limits: bootstrapping through truncation learns the infinite-horizon value (SB3's
test_infinite_horizon, here for the thesis' DDPG); the released code's time-out-is-terminal
learns a finite-horizon one."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from lab_fixtures import tiny

from roboaux_lab.train.loop import train_pack
from roboaux_lab.train.sink import MemorySink

GAMMA, LIMIT = 0.8, 10
ENV_ID = "roboaux-test/ConstantReward-v0"


class ConstantReward(gym.Env[np.ndarray, np.ndarray]):
    """Reward 1 at every step, never terminates, one constant observation."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return np.zeros(1, np.float32), 1.0, False, False, {}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=ConstantReward, max_episode_steps=LIMIT)


@pytest.mark.parametrize("timeout_is_terminal", [False, True])
def test_critic_value_under_a_time_limit(timeout_is_terminal: bool) -> None:
    cfg = tiny(
        env__id=ENV_ID,
        ddpg__gamma=GAMMA,
        ddpg__critic_l2=0.0,
        ddpg__critic_lr=3e-3,
        ddpg__tau=0.05,
        norm__name="none",
        loop__epochs=4,
        loop__train_steps=100,
        loop__eval_every=0,
        fidelity__timeout_is_terminal=timeout_is_terminal,
    )
    sink = MemorySink()
    train_pack([cfg], sink)
    q = sink.curve(0, "train/q_mean")[-1]
    infinite = 1 / (1 - GAMMA)  # 5.0
    # The critic cannot see the step count, so with terminal time-outs its TD fixed point is
    # Q = 1 + g Q (L - 1) / L (one transition in L does not bootstrap): 3.57, well below 5.
    finite = 1 / (1 - GAMMA * (LIMIT - 1) / LIMIT)
    expected = finite if timeout_is_terminal else infinite
    assert abs(q - expected) < 0.3, (q, expected)
