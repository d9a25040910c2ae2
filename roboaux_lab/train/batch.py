"""A train cycle's batches: replay rows drawn with each member's RNG, observations normalised.

The normaliser's (mean, 1/std) are taken once at the start of a cycle and stay fixed for its
updates, as in baselines (with ``ddpg.obs_norm = false`` the batches hold raw observations).
Every draw consumes the members' numpy RNGs in a fixed order, so the curves depend on the call
order here: keep it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from roboaux_lab.agent.ddpg import TrainBatch
from roboaux_lab.agent.obs_norm import normalise_
from roboaux_lab.agent.replay import PackReplay, done_flags
from roboaux_lab.config import RunConfig

AHEAD_BYTES = 4 << 20
"""Batches drawn ahead at once fill at most this much observation tensor."""
AHEAD_MAX = 16
AHEAD_BATCH_MAX = 2 << 20
"""A batch with this much observation tensor or more is drawn alone: its fixed overhead is small
beside its copies. With the C gather (replay.gather_obs) a Humanoid-v5 pack of 3 with pairs
(1.07 MB a batch) pays for drawing 3 ahead: 890 -> 630 us a batch between updates (before it,
4 ahead were no faster)."""


@dataclass
class _Ahead:
    """Batches drawn ahead for one (batch size, members), and the replay they came from."""

    key: tuple[int, int | None, int | None]
    batches: list[TrainBatch]
    count: bytes
    """The replay's counts when they were drawn: any transition added since voids them."""
    states: list[list[dict[str, Any]]]
    """Per member, its generator's state after each batch (as one draw per call leaves it)."""
    used: int = 0


class CycleBatches:
    """Batches are drawn several at a time (the Python and numpy overhead of one draw is paid once
    for up to AHEAD_MAX of them) and handed out one per call, each member's generator advanced
    after every call exactly as far as that call's own draw moves it, so what any caller sees,
    the batches and the generators' states, is what one draw per call gives. Needs each member's
    own PCG64 (whose ``advance`` skips draws); else it draws one batch per call."""

    def __init__(
        self,
        cfg: RunConfig,
        replay: PackReplay,
        rngs: list[np.random.Generator],
        pairs: bool,
        norm: tuple[Tensor, Tensor] | None,
        ahead_bytes: int = AHEAD_BYTES,
    ) -> None:
        """``ahead_bytes`` 0: one draw per call."""
        self.cfg, self.replay, self.rngs, self.pairs = cfg, replay, rngs, pairs
        self.ahead_bytes = ahead_bytes
        self.norm = norm
        self.rows = np.arange(len(rngs))[:, None]  # one row per member
        gens = [r.bit_generator for r in rngs]
        self._skips = all(type(g) is np.random.PCG64 for g in gens) and len({id(g) for g in gens}) == len(
            gens
        )
        self._ahead: _Ahead | None = None

    def train(self, batch_size: int, members: slice | None = None) -> TrainBatch:
        """An update's batch; with paired losses also the second transitions k and their mask.
        ``members`` [a, b): only those members' batches (b - a rows), drawn with only their
        generators, from their replay rows, normalised with their statistics."""
        sl = slice(None) if members is None else members
        rngs = self.rngs[sl]
        per_batch = len(rngs) * (4 if self.pairs else 2) * batch_size * self.replay.obs.shape[-1] * 4
        ahead = min(AHEAD_MAX, self.ahead_bytes // max(per_batch, 1))
        if not self._skips or per_batch >= AHEAD_BATCH_MAX:
            ahead = 1
        if ahead <= 1:
            self._ahead = None  # the generators are where the calls so far leave them
            return self._draw(batch_size, members, None)[0]
        key = (batch_size, sl.start, sl.stop)
        a = self._ahead
        if a is None or a.key != key or a.used == len(a.batches) or a.count != self.replay.count.tobytes():
            start = [dict(r.bit_generator.state) for r in rngs]
            batches = self._draw(batch_size, members, ahead)
            after = _after(rngs, start, 2 * batch_size, ahead)
            a = self._ahead = _Ahead(key, batches, self.replay.count.tobytes(), after)
        batch = a.batches[a.used]
        for r, states in zip(rngs, a.states, strict=True):  # where this call's own draw leaves it
            r.bit_generator.state = states[a.used]
        a.used += 1
        return batch

    def _draw(self, batch_size: int, members: slice | None, ahead: int | None) -> list[TrainBatch]:
        """``ahead`` batches from one sample, gather and normalisation (None: one, as one call)."""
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
            batches=ahead,
        )
        j, k = sample.j, sample.k
        ends = [j, k] if self.pairs else [j]
        x = torch.empty(*j.shape[:-1], 2 * len(ends) * batch_size, rp.obs.shape[-1])
        norm = None if self.norm is None else (self.norm[0][sl], self.norm[1][sl], cfg.ddpg.obs_clip)
        x = rp.gather_obs(ends, members, x, norm)  # normalised as :meth:`_seen` does
        # flat rows and np.take: ~5x faster than indexing with (rows, j) at these sizes
        jf, kf = j + rows * rp.capacity, k + rows * rp.capacity
        acts, rews = rp.act.reshape(-1, rp.act.shape[-1]), rp.rew.reshape(-1)
        term, trunc = np.take(rp.term.reshape(-1), jf), np.take(rp.trunc.reshape(-1), jf)
        done = done_flags(term, trunc, cfg.fidelity.timeout_is_terminal)
        fields = [np.take(acts, jf, 0), np.take(acts, kf, 0), np.take(rews, jf), np.take(rews, kf)]
        fields.append(done.astype(np.float32))
        act, actk, rew, rewk, done_t = (torch.from_numpy(f) for f in fields)
        mask = torch.from_numpy(sample.mask) if self.pairs else None
        if ahead is None:  # one batch: as a batch of a stack of one
            x, act, actk, rew, rewk, done_t = (t[None] for t in (x, act, actk, rew, rewk, done_t))
            mask = mask[None] if mask is not None else None
        parts = len(ends) * 2
        out = []
        for i, xi in enumerate(x.unbind(0)):  # views; each part as split(batch_size, 1) gives it
            xs = xi.view(xi.shape[0], parts, batch_size, xi.shape[-1]).unbind(1)
            out.append(
                TrainBatch(
                    obs0=xs[0],
                    obs1=xs[1],
                    obsk=xs[2] if self.pairs else None,
                    obsk1=xs[3] if self.pairs else None,
                    act=act[i],
                    actk=actk[i],
                    rew=rew[i],
                    rewk=rewk[i],
                    done=done_t[i],
                    mask=mask[i] if mask is not None else None,
                    obs_all=xi,
                )
            )
        return out

    def observations(self, batch_size: int, members: slice | None = None) -> Tensor:
        """Normalised observations only, (S, B, D): what the parameter-noise adaptation compares."""
        self._ahead = None  # it draws from the generators too: what was drawn ahead is not next
        sl = slice(None) if members is None else members
        idx = self.replay.sample_plain(self.rngs[sl], batch_size, members)
        return self._seen(torch.from_numpy(self.replay.obs[self.rows[sl], idx]), sl)

    def _seen(self, obs: Tensor, members: slice) -> Tensor:
        """Raw observations as the networks see them (normalised and clipped, or raw)."""
        if self.norm is None:
            return obs
        return normalise_(obs, self.norm[0][members], self.norm[1][members], self.cfg.ddpg.obs_clip)


def _after(
    rngs: list[np.random.Generator], start: list[dict[str, Any]], draws: int, batches: int
) -> list[list[dict[str, Any]]]:
    """Each generator's state after each of ``batches`` batches, from its state ``start`` before
    them: ``draws`` 64-bit draws apiece (a uniform for j and one for the pair offset).
    ``advance`` drops the buffered 32-bit half that uniforms never touch; it is put back, so
    the states are those that drawing leaves."""
    out = []
    for r, st in zip(rngs, start, strict=True):
        r.bit_generator.state = st
        bg = r.bit_generator
        assert isinstance(bg, np.random.PCG64)  # CycleBatches draws ahead with PCG64s only
        states: list[dict[str, Any]] = []
        for _ in range(batches):
            bg.advance(draws)
            nxt = dict(bg.state)
            nxt["has_uint32"], nxt["uinteger"] = st["has_uint32"], st["uinteger"]
            states.append(nxt)
        out.append(states)
    return out
