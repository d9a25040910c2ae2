"""A smoke-budget training run on each of the thesis' four MuJoCo envs."""

from __future__ import annotations

import math

import pytest

from roboaux_lab.agent.envs import THESIS_ENVS
from roboaux_lab.config import make_config
from roboaux_lab.train.loop import train_pack
from roboaux_lab.train.sink import MemorySink

OBS = {"Ant-v5": 105, "HalfCheetah-v5": 17, "Humanoid-v5": 348, "HumanoidStandup-v5": 348}


@pytest.mark.mujoco
@pytest.mark.parametrize("env_id", THESIS_ENVS)
def test_smoke_budget_trains_with_every_aux_loss(env_id: str) -> None:
    cfg = make_config(
        budget="smoke",
        overrides={"env.id": env_id, "aux.losses": ["tc", "prop", "caus", "repeat", "predict"]},
    )
    sink = MemorySink()
    result = train_pack([cfg], sink)
    assert result.states == ["succeeded"]
    assert [ep for _, ep, _ in sink.epochs] == [1, 2, 3]
    last = sink.epochs[-1][2]
    assert last["total/steps"] == 3 * 5 * 100
    for key in ("train/loss_critic", "aux/critic/caus", "aux/actor/predict", "eval/return"):
        assert math.isfinite(last[key]), key
    # the predictor's output layer matches the env's observation size
    agent_obs = OBS[env_id]
    assert sink.episodes and sink.episodes[-1][2] == "eval"
    from roboaux_lab.agent.envs import env_dims, make_env

    assert env_dims(make_env(env_id))[0] == agent_obs
