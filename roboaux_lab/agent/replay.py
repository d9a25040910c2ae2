"""Replay for a pack of members: one float32 copy of each observation, lazily allocated.

Transition i of member s holds s_t = obs[s, i]; its next observation is obs[s, i + 1] unless the
episode ended at i, in which case it is final_obs[s, fidx[s, i]] (the terminal observation, the
only one stored twice-free: the reset observation starts the next transition). Arrays come from
np.zeros, whose pages the OS maps only when written, so a 1e6-transition buffer costs what it
holds. Checkpoints append only the rows added since the last one (:mod:`roboaux_lab.train.checkpoint`).

Sampling is per member from its own numpy Generator, so a member sees the same batches in a
pack as alone. Pairs: k = j + U{pair_min..pair_max}.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from roboaux_lab.agent import kernels
from roboaux_lab.agent.obs_norm import normalise_


class Sample(NamedTuple):
    """Indices of one batch per member, (S, B) each; mask marks valid pairs (j, k)."""

    j: np.ndarray
    k: np.ndarray
    mask: np.ndarray


def done_flags(term: np.ndarray, trunc: np.ndarray, timeout_is_terminal: bool) -> np.ndarray:
    """Where the TD target stops bootstrapping: at terminations only, or (gym's ``done``, as the
    released code did) at time-limit truncations too."""
    return term | trunc if timeout_is_terminal else term.copy()


class PackReplay:
    def __init__(self, members: int, capacity: int, obs_dim: int, act_dim: int) -> None:
        s, c = members, capacity
        self.capacity = c
        self.obs = np.zeros((s, c, obs_dim), np.float32)
        self.final_obs = np.zeros((s, c, obs_dim), np.float32)
        self.act = np.zeros((s, c, act_dim), np.float32)
        self.rew = np.zeros((s, c), np.float32)
        self.term = np.zeros((s, c), np.bool_)
        self.trunc = np.zeros((s, c), np.bool_)
        self.fidx = np.full((s, c), -1, np.int64)
        self.episode = np.zeros((s, c), np.int64)
        self.count = np.zeros(s, np.int64)  # transitions ever stored (the logical clock)
        self.final_count = np.zeros(s, np.int64)

    def size(self, s: int) -> int:
        return int(min(self.count[s], self.capacity))

    def add(
        self,
        s: int,
        obs: np.ndarray,
        act: np.ndarray,
        rew: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        episode: int,
    ) -> None:
        i = int(self.count[s] % self.capacity)
        self.obs[s, i], self.act[s, i], self.rew[s, i] = obs, act, rew
        self.term[s, i], self.trunc[s, i], self.episode[s, i] = terminated, truncated, episode
        if terminated or truncated:
            f = int(self.final_count[s] % self.capacity)
            self.final_obs[s, f] = next_obs
            self.fidx[s, i] = f
            self.final_count[s] += 1
        else:
            self.fidx[s, i] = -1
        self.count[s] += 1

    def add_many(
        self,
        members: np.ndarray,
        obs: np.ndarray,
        act: np.ndarray,
        rew: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        episode: np.ndarray,
    ) -> None:
        """:meth:`add` for one step of several distinct members at once (row r is member members[r])."""
        i = self.count[members] % self.capacity
        everyone = members.tobytes() == np.arange(len(self.count)).tobytes()  # cheaper than np ops
        if everyone and len(set(i.tolist())) == 1:
            at: tuple[slice, int] | tuple[np.ndarray, np.ndarray] = (slice(None), int(i[0]))  # a column
        else:
            at = (members, i)
        self.obs[at], self.act[at], self.rew[at] = obs, act, rew
        self.term[at], self.trunc[at], self.episode[at], self.fidx[at] = terminated, truncated, episode, -1
        for r in np.flatnonzero(terminated | truncated):
            s = members[r]
            f = int(self.final_count[s] % self.capacity)
            self.final_obs[s, f] = next_obs[r]
            self.fidx[s, i[r]] = f
            self.final_count[s] += 1
        self.count[members] += 1

    def _physical(self, s: int, logical: np.ndarray) -> np.ndarray:
        start = self.count[s] - self.size(s)
        return (start + logical) % self.capacity

    def sample(
        self,
        rngs: list[np.random.Generator],
        batch: int,
        pair_min: int,
        pair_max: int,
        *,
        legacy_range: bool,
        cross_episodes: bool,
        members: slice | None = None,
        batches: int | None = None,
    ) -> Sample:
        """j uniform over stored transitions (the newest excluded: its s_{t+1} is not stored
        yet), k = j + U{pair_min..pair_max}; a pair is valid when k is stored too and, unless
        ``cross_episodes``, in j's episode. ``legacy_range``: the code's sampletwice,
        j ~ U[1, N - pair_max - 2], so every pair is valid and the newest ~200 never drawn.
        ``members``: the pack rows [a, b) that ``rngs`` belong to (default: every row); the
        indices are theirs, (b - a, B), and only their generators are consumed. ``batches``: that
        many batches at once, (batches, b - a, B) each, drawn as by that many calls.
        """
        sl = self._rows(members, len(rngs))
        count, episode = self.count[sl], self.episode[sl]
        m, nb = len(rngs), batches or 1
        u = np.empty((m, nb, 2, batch))
        for s, rng in enumerate(rngs):  # per member from its own stream, per batch: j, then offset
            rng.random(out=u[s])
        n = np.minimum(count, self.capacity)[:, None, None]
        legacy = legacy_range & (n - pair_max - 2 >= 1)
        # q[..., 0, :] -> j, q[..., 1, :] -> k: both draws in one array, one numpy call a step
        scale = np.empty((m, 1, 2, 1), np.int64)
        scale[:, :, 0] = np.where(legacy, n - pair_max - 2, np.maximum(n - 1, 1))  # j's span
        scale[:, :, 1] = pair_max - pair_min + 1  # the offsets
        # floor(u * span) is uniform on {0..span-1}; the minimum guards u * span rounding up to span
        q = (u * scale).astype(np.int64)
        np.minimum(q, scale - 1, out=q)
        j, k = q[:, :, 0], q[:, :, 1]
        j += np.where(legacy, 1, 0)
        k += j + pair_min
        last = n - 2
        valid = k <= last
        np.minimum(k, np.maximum(last, 0), out=k)
        q += (count[:, None, None] - n)[..., None]
        q %= self.capacity
        if not cross_episodes:
            flat, rows = episode.reshape(-1), np.arange(m)[:, None, None] * self.capacity
            valid &= np.take(flat, j + rows) == np.take(flat, k + rows)
        if batches is None:
            return Sample(j[:, 0], k[:, 0], valid[:, 0])
        return Sample(*(np.ascontiguousarray(x.swapaxes(0, 1)) for x in (j, k, valid)))

    def _rows(self, members: slice | None, m: int) -> slice:
        """The selected members as a step-1 slice, checked against the number of generators."""
        r = range(len(self.count))[members if members is not None else slice(None)]
        if r.step != 1 or len(r) != m:
            raise ValueError(f"{m} generators for replay members {members} (a contiguous slice)")
        return slice(r.start, r.stop)

    def sample_plain(
        self, rngs: list[np.random.Generator], batch: int, members: slice | None = None
    ) -> np.ndarray:
        """Physical indices (S, B) of a uniform batch (the noise adaptation's memory.sample);
        ``members`` as in :meth:`sample`."""
        a = self._rows(members, len(rngs)).start
        return np.stack(
            [
                self._physical(a + s, rng.integers(0, max(self.size(a + s) - 1, 1), size=batch))
                for s, rng in enumerate(rngs)
            ]
        )

    def gather_obs(
        self,
        ends: list[np.ndarray],
        members: slice | None,
        out: Tensor,
        norm: tuple[Tensor, Tensor, float] | None = None,
    ) -> Tensor:
        """[s_t, s_{t+1}] of each index array in ``ends`` (physical, (S, B) or (K, S, B) each),
        side by side on the batch axis of ``out`` ([K,] S, 2 * len(ends) * B, D): one gather over
        the flat rows (no per-part copies, no concatenation), the terminal observations where an
        episode ended at t. The values are obs[rows, t] and :meth:`next_obs`'s. ``norm``: (mean,
        1/std (S, 1, D), clip) of the selected members, applied as
        :func:`~roboaux_lab.agent.obs_norm.normalise_` (the C kernel does both in one pass)."""
        lead = ends[0].shape[:-2]
        m, b = ends[0].shape[-2:]
        first = self._rows(members, m).start if members is not None else 0
        c, d = self.capacity, self.obs.shape[-1]
        idx = np.empty((*lead, m, len(ends), 2, b), np.int64)
        for p, t in enumerate(ends):
            idx[..., p, 0, :] = t
            idx[..., p, 1, :] = t
        idx[..., 1, :] += 1
        idx[..., 1, :] %= c
        idx += (np.arange(first, first + m, dtype=np.int64) * c)[:, None, None, None]
        f = self.fidx.reshape(-1)[idx[..., 0, :]]  # t's final row, ([K,] S, parts, B)
        ended = np.nonzero(f >= 0)
        lib = kernels.library()
        if lib is not None and self.obs.flags.c_contiguous and self.final_obs.flags.c_contiguous:
            row = d * self.obs.itemsize
            addr = idx.astype(np.uintp) * np.uintp(row) + np.uintp(self.obs.ctypes.data)
            if len(ended[0]):  # the s_{t+1} slot of those parts reads the terminal observation
                *at, es, ep, epos = ended  # (member, part, row) of each ended transition
                fin = (first + es) * c + f[ended]
                one = np.full_like(epos, 1)  # the s_{t+1} slot
                addr[(*at, es, ep, one, epos)] = fin.astype(np.uintp) * np.uintp(row) + np.uintp(
                    self.final_obs.ctypes.data
                )
            return kernels.gather_norm(lib, addr.reshape(-1), 2 * len(ends) * b, norm, out)
        flat = torch.from_numpy(self.obs).view(-1, d)
        torch.index_select(flat, 0, torch.from_numpy(idx.reshape(-1)), out=out.view(-1, d))
        if len(ended[0]):
            *at, es, ep, epos = ended
            dest = (2 * ep + 1) * b + epos  # the s_{t+1} slot of that part
            out.numpy()[(*at, es, dest)] = self.final_obs[first + es, f[ended]]  # numpy: no index_put
        return out if norm is None else normalise_(out, *norm)

    def next_obs(self, idx: np.ndarray, members: slice | None = None) -> np.ndarray:
        """s_{t+1} for physical indices (S, B) of members [a, b) (default: rows 0..S-1) -> (S, B, D)."""
        sl = slice(0, idx.shape[0]) if members is None else self._rows(members, idx.shape[0])
        rows = np.arange(sl.start, sl.stop)[:, None]
        out = self.obs[rows, (idx + 1) % self.capacity]
        f = self.fidx[rows, idx]
        ended = f >= 0
        if ended.any():
            out[ended] = self.final_obs[np.broadcast_to(rows, idx.shape)[ended], f[ended]]
        return out
