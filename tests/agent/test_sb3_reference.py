"""One update of the sb3 profile against Stable-Baselines3's own ``DDPG.train`` on the same batch
and the same initial weights (the [bench] extra; skipped without it).

SB3 steps the critic first and computes the actor's loss on the updated critic; the profile
computes both losses on the same parameters (docs/fidelity.md). So the critics must agree after
one step, and the actors where the critic does not move (its learning rate 0 on both sides)."""

from __future__ import annotations

import pytest
import torch
from lab_fixtures import tiny
from test_pack import params

from roboaux_lab.agent.ddpg import PackAgent, TrainBatch

sb3 = pytest.importorskip("stable_baselines3")

OBS, ACT, B, WIDTH = 3, 1, 16, 8  # Pendulum-v1's sizes


def _batch(seed: int) -> TrainBatch:
    g = torch.Generator().manual_seed(seed)
    r = lambda *shape: torch.randn(*shape, generator=g)  # noqa: E731
    done = (torch.rand(1, B, generator=g) < 0.3).float()
    return TrainBatch(r(1, B, OBS), r(1, B, OBS), None, None, r(1, B, ACT).tanh(), r(1, B, ACT).tanh(),
                      r(1, B), r(1, B), done, None)  # fmt: skip


def _load(seq: torch.nn.Sequential, p: dict[str, torch.Tensor], names: list[str]) -> None:
    linears = [m for m in seq if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for lin, name in zip(linears, names, strict=True):
            lin.weight.copy_(p[f"{name}.w"][0].T)
            lin.bias.copy_(p[f"{name}.b"][0, 0])


def _read(seq: torch.nn.Sequential, names: list[str]) -> dict[str, torch.Tensor]:
    linears = [m for m in seq if isinstance(m, torch.nn.Linear)]
    out = {}
    for lin, name in zip(linears, names, strict=True):
        out[f"{name}.w"], out[f"{name}.b"] = lin.weight.detach().T, lin.bias.detach()[None]
    return out


ACTOR, CRITIC = ["repr.0", "repr.1", "pi"], ["repr.0", "repr.1", "q.out"]


@pytest.mark.parametrize("critic_lr", [1e-3, 0.0])
def test_one_update_equals_sb3_s_ddpg_train(critic_lr: float) -> None:
    from stable_baselines3 import DDPG
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    from roboaux_lab.agent.envs import make_env

    cfg = tiny("sb3", net__width=WIDTH, ddpg__tau=0.05, ddpg__critic_lr=critic_lr)
    ag = PackAgent(cfg, OBS, ACT, [torch.Generator().manual_seed(0)])
    model = DDPG("MlpPolicy", make_env("Pendulum-v1"), learning_rate=1e-3, tau=0.05, gamma=cfg.ddpg.gamma,
                 batch_size=B, policy_kwargs={"net_arch": [WIDTH, WIDTH]}, device="cpu", seed=0)  # fmt: skip
    model.set_logger(Logger(folder=None, output_formats=[]))  # train() records its losses
    for group in model.critic.optimizer.param_groups:
        group["lr"] = critic_lr
    model._update_learning_rate = lambda *_: None  # type: ignore[method-assign]  # keep that lr
    a, c, at, ct = params(ag)
    pol = model.policy
    for seq, p, names in ((pol.actor.mu, a, ACTOR), (pol.actor_target.mu, at, ACTOR),
                          (pol.critic.qf0, c, CRITIC), (pol.critic_target.qf0, ct, CRITIC)):  # fmt: skip
        _load(seq, p, names)
    for step in range(3):  # Adam's state beyond its first step too
        b = _batch(step)
        sample = ReplayBufferSamples(b.obs0[0], b.act[0], b.obs1[0], b.done[0, :, None], b.rew[0, :, None])
        model.replay_buffer.sample = lambda *_args, _s=sample, **_kw: _s  # type: ignore[method-assign]
        model.train(gradient_steps=1, batch_size=B)
        ag.update(b)
    mine = params(ag)
    theirs = (_read(pol.actor.mu, ACTOR), _read(pol.critic.qf0, CRITIC),
              _read(pol.actor_target.mu, ACTOR), _read(pol.critic_target.qf0, CRITIC))  # fmt: skip
    for i, (m, t) in enumerate(zip(mine, theirs, strict=True)):
        if critic_lr and i in (0, 2):  # the actors: SB3's loss reads the updated critic
            assert not torch.allclose(m["pi.w"][0], t["pi.w"], rtol=1e-5, atol=1e-7)
            continue
        for k in t:
            torch.testing.assert_close(m[k][0].detach(), t[k], rtol=1e-5, atol=1e-6)
