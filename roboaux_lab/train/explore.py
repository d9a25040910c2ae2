"""How the members act in their training envs: the behaviour policy and its exploration.

``ddpg.exploration``:

- ``param`` (the thesis, baselines' adaptive parameter noise): a perturbed copy of the actor,
  re-drawn at every episode start (:class:`~roboaux_lab.agent.noise.PackParamNoise`) and adapted
  every ``ddpg.noise_adapt_interval`` train steps; acting reads the copy.
- ``gaussian`` (SB3's ``NormalActionNoise``): a = clip(mu(s) + N(0, std^2), -1, 1) on the live
  actor, std = ``ddpg.action_noise_std``, one draw per member and step from the member's own
  torch generator, so a member's actions are the same alone or in a pack.

``loop.warmup_actions = uniform`` replaces the warm-up cycles' policy by U(-1, 1) draws from the
same generators (SB3 acts so before ``learning_starts``, its Gaussian action noise added and
clipped). The networks see observations through the running normaliser, or raw with
``ddpg.obs_norm = false``.
"""

from __future__ import annotations

import numpy as np
import torch

from roboaux_lab.agent.acting import NumpyActor
from roboaux_lab.agent.noise import PackParamNoise
from roboaux_lab.config import RunConfig
from roboaux_lab.stacked import Params


class Acting:
    def __init__(self, cfg: RunConfig, actor: Params, gens: list[torch.Generator], act_dim: int) -> None:
        d = cfg.ddpg
        self.cfg, self.actor, self.gens, self.act_dim = cfg, actor, gens, act_dim
        self.param = d.exploration == "param"
        self.noise = PackParamNoise(len(gens), d.noise_initial_std, d.noise_desired_std, d.noise_coef)
        # param: the perturbed copy the members act with; gaussian acts with the actor itself
        self.pert: Params = {k: v.detach().clone() for k, v in actor.items()} if self.param else {}
        self.policy = NumpyActor(self.pert if self.param else actor)  # views: never stale

    def episode_start(self, s: int) -> None:
        """Member s begins an episode: parameter noise re-draws its acting copy."""
        if self.param:
            self.noise.perturb_member(self.actor, self.pert, s, self.gens[s])

    def adapts(self, train_step: int) -> bool:
        """Whether the parameter-noise scale adapts before this train step."""
        return self.param and train_step % self.cfg.ddpg.noise_adapt_interval == 0

    def observe(self, obs: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """What the networks see of raw observations (float32): normalised and clipped, or raw."""
        d = self.cfg.ddpg
        if not d.obs_norm:
            return obs.astype(np.float32)
        return np.clip((obs - mean) / std, -d.obs_clip, d.obs_clip).astype(np.float32)

    def act(self, obs: np.ndarray, mean: np.ndarray, std: np.ndarray, warmup: bool) -> np.ndarray:
        """Every member's action (S, A) in [-1, 1] for its raw observation (S, D)."""
        if warmup and self.cfg.loop.warmup_actions == "uniform":
            mu = np.stack([(torch.rand(self.act_dim, generator=g) * 2 - 1).numpy() for g in self.gens])
        else:
            mu = self.policy.act(self.observe(obs, mean, std))
        if not self.param:  # SB3 adds its action noise to the warm-up's random actions too
            eps = np.stack([torch.randn(self.act_dim, generator=g).numpy() for g in self.gens])
            mu = mu + eps * np.float32(self.cfg.ddpg.action_noise_std)
        return np.clip(mu, -1.0, 1.0)

    def metrics(self, s: int) -> dict[str, float]:
        if self.param:
            return {"noise/param_stddev": float(self.noise.sigma[s])}
        return {"noise/action_stddev": float(self.cfg.ddpg.action_noise_std)}
