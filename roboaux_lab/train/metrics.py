"""What the sink receives each epoch: the members' episode counters, update statistics, metrics.

The update statistics (train/*, aux/*, grads/*) are per-step tensors, (S,) or an aux group's
(its members,), summed without a host sync until the epoch ends; they are means over the epoch's
last train cycle, as the original code logs them. Names and meanings of the keys: docs/metrics.md.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor


@dataclass
class MemberRuntime:
    """A member's env-side state and the episode counters its metrics come from (no tensors)."""

    obs: np.ndarray
    episode: int = 0
    ep_return: float = 0.0
    ep_len: int = 0
    history: deque[float] = field(default_factory=lambda: deque(maxlen=100))
    all_returns_sum: float = 0.0
    episodes: int = 0
    total_steps: int = 0
    duration: float = 0.0
    active: bool = True


class CycleStats:
    """Sums of a train cycle's per-step statistics, kept as tensors until the epoch ends (no syncs).

    An update reports pieces (start, stop, stats): the main step's over every member, each aux
    group's over its own members [start, stop), so a member's means hold only its own keys."""

    def __init__(self, members: int) -> None:
        self.members = members
        self.sums: dict[tuple[int, int, str], Tensor] = {}
        self.counts: dict[tuple[int, int, str], int] = {}
        self.ok: Tensor | None = None
        self.noise: list[np.ndarray] = []

    def add(self, pieces: Iterable[tuple[int, int, dict[str, Tensor]]]) -> None:
        for start, stop, stats in pieces:
            for k, v in stats.items():
                if k == "health":  # 0 while the losses are finite, NaN once any step's was not
                    assert (start, stop) == (0, self.members), "health is the main step's, every member's"
                    self.ok = v if self.ok is None else self.ok + v
                    continue
                key = (start, stop, k)
                if key in self.sums:
                    self.sums[key] = self.sums[key] + v
                    self.counts[key] += 1
                else:
                    self.sums[key], self.counts[key] = v, 1

    def add_noise(self, d: np.ndarray) -> None:
        self.noise.append(d)

    def finite(self) -> np.ndarray:
        return np.ones(self.members, bool) if self.ok is None else torch.isfinite(self.ok).numpy()

    def means(self, s: int) -> dict[str, float]:
        out = {
            k: float(v[s - a]) / self.counts[(a, b, k)] for (a, b, k), v in self.sums.items() if a <= s < b
        }
        if self.noise:
            out["noise/distance"] = float(np.mean([d[s] for d in self.noise]))
        return out


def epoch_metrics(
    m: MemberRuntime,
    stats: CycleStats,
    s: int,
    *,
    returns: list[float],
    lengths: list[int],
    actions: list[np.ndarray],
    act_dim: int,
    noise: dict[str, float],
    duration: float,
    updates: int,
) -> dict[str, float]:
    """Member s's metrics of one epoch; ``returns``, ``lengths``, ``actions`` are that epoch's,
    ``noise`` the exploration's scale (:meth:`roboaux_lab.train.explore.Acting.metrics`)."""
    nan = math.nan
    acts = np.stack(actions) if actions else np.zeros((1, act_dim))
    out = {
        "rollout/return_history": float(np.mean(m.history)) if m.history else nan,
        "rollout/return": float(np.mean(returns)) if returns else nan,
        "rollout/return_all": m.all_returns_sum / m.episodes if m.episodes else nan,
        "rollout/episodes": float(m.episodes),
        "rollout/episode_steps": float(np.mean(lengths)) if lengths else nan,
        "rollout/actions_mean": float(acts.mean()),
        "rollout/actions_std": float(acts.std()),
        **noise,  # noise/param_stddev, or noise/action_stddev (gaussian exploration)
        "perf/env_steps_per_s": len(actions) / duration if duration > 0 else nan,
        "perf/updates_per_s": updates / duration if duration > 0 else nan,
        "total/steps": float(m.total_steps),
        "total/episodes": float(m.episodes),
        "total/duration": m.duration,
    }
    out.update(stats.means(s))
    return out
