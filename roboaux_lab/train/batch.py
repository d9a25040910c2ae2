"""A train cycle's batches: replay rows drawn with each member's RNG, observations normalised.

The normaliser's (mean, 1/std) are taken once at the start of a cycle and stay fixed for its
updates, as in baselines (with ``ddpg.obs_norm = false`` the batches hold raw observations).
Every draw consumes the members' numpy RNGs in a fixed order, so the curves depend on the call
order here: keep it.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from roboaux_lab.agent.ddpg import TrainBatch
from roboaux_lab.agent.obs_norm import normalise_
from roboaux_lab.agent.replay import PackReplay, done_flags
from roboaux_lab.config import RunConfig


class CycleBatches:
    def __init__(
        self,
        cfg: RunConfig,
        replay: PackReplay,
        rngs: list[np.random.Generator],
        pairs: bool,
        norm: tuple[Tensor, Tensor] | None,
    ) -> None:
        self.cfg, self.replay, self.rngs, self.pairs = cfg, replay, rngs, pairs
        self.norm = norm
        self.rows = np.arange(len(rngs))[:, None]  # one row per member

    def train(self, batch_size: int, members: slice | None = None) -> TrainBatch:
        """An update's batch; with paired losses also the second transitions k and their mask.
        ``members`` [a, b): only those members' batches (b - a rows), drawn with only their
        generators, from their replay rows, normalised with their statistics."""
        cfg, rp = self.cfg, self.replay
        sl = slice(None) if members is None else members
        rows = self.rows[sl]
        sample = rp.sample(
            self.rngs[sl],
            batch_size,
            cfg.aux.pair_min,
            cfg.aux.pair_max,
            legacy_range=cfg.fidelity.legacy_pair_range,
            cross_episodes=not cfg.fidelity.pairs_same_episode,
            members=members,
        )
        j, k = sample.j, sample.k
        ends = [j, k] if self.pairs else [j]
        x = torch.empty(len(j), 2 * len(ends) * batch_size, rp.obs.shape[-1])
        x = self._seen(rp.gather_obs(ends, members, x), sl)
        xs = x.split(batch_size, 1)
        done = done_flags(rp.term[rows, j], rp.trunc[rows, j], cfg.fidelity.timeout_is_terminal)
        return TrainBatch(
            obs0=xs[0],
            obs1=xs[1],
            obsk=xs[2] if self.pairs else None,
            obsk1=xs[3] if self.pairs else None,
            act=torch.from_numpy(rp.act[rows, j]),
            actk=torch.from_numpy(rp.act[rows, k]),
            rew=torch.from_numpy(rp.rew[rows, j]),
            rewk=torch.from_numpy(rp.rew[rows, k]),
            done=torch.from_numpy(done.astype(np.float32)),
            mask=torch.from_numpy(sample.mask) if self.pairs else None,
            obs_all=x,
        )

    def observations(self, batch_size: int, members: slice | None = None) -> Tensor:
        """Normalised observations only, (S, B, D): what the parameter-noise adaptation compares."""
        sl = slice(None) if members is None else members
        idx = self.replay.sample_plain(self.rngs[sl], batch_size, members)
        return self._seen(torch.from_numpy(self.replay.obs[self.rows[sl], idx]), sl)

    def _seen(self, obs: Tensor, members: slice) -> Tensor:
        """Raw observations as the networks see them (normalised and clipped, or raw)."""
        if self.norm is None:
            return obs
        return normalise_(obs, self.norm[0][members], self.norm[1][members], self.cfg.ddpg.obs_clip)
