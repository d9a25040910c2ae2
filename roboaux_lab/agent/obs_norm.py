"""Running observation statistics per member (baselines RunningMeanStd, epsilon 1e-2).

float64 sum, sumsq (starts at eps) and count (starts at eps); mean = sum / count,
std = sqrt(max(sumsq / count - mean^2, var_floor)). Updated with every stored s_t; networks see
clip((s - mean) / std, -clip, clip) with the *current* statistics, the buffer keeps raw s.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor


class PackObsNorm:
    def __init__(self, members: int, dim: int, var_floor: float, clip: float, eps: float = 1e-2) -> None:
        self.sum = np.zeros((members, dim))
        self.sumsq = np.full((members, dim), eps)
        self.count = np.full((members, 1), eps)
        self.var_floor, self.clip = var_floor, clip

    def update(self, s: int, obs: np.ndarray) -> None:
        self.sum[s] += obs
        self.sumsq[s] += np.square(obs, dtype=np.float64)
        self.count[s] += 1.0

    def update_many(self, members: np.ndarray, obs: np.ndarray) -> None:
        """:meth:`update` for distinct members at once, row r of obs (float32) for members[r]."""
        sq = np.square(obs, dtype=np.float64)
        if members.tobytes() == np.arange(len(self.sum)).tobytes():  # every member, in order
            self.sum += obs  # in place: the same sums as the indexed form, one pass each
            self.sumsq += sq
            self.count += 1.0
            return
        self.sum[members] += obs
        self.sumsq[members] += sq
        self.count[members] += 1.0

    def mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        mean = self.sum / self.count
        return mean, np.sqrt(np.maximum(self.sumsq / self.count - mean**2, self.var_floor))

    def normaliser(self) -> tuple[Tensor, Tensor]:
        """(mean, 1/std) as float32 (S, 1, D) tensors for the batched forward passes."""
        mean, std = self.mean_std()
        return (
            torch.from_numpy(mean.astype(np.float32)).unsqueeze(1),
            torch.from_numpy((1.0 / std).astype(np.float32)).unsqueeze(1),
        )

    def state_dict(self, s: int) -> dict[str, Any]:
        return {"sum": self.sum[s].copy(), "sumsq": self.sumsq[s].copy(), "count": self.count[s].copy()}

    def load_state_dict(self, s: int, st: dict[str, Any]) -> None:
        self.sum[s], self.sumsq[s], self.count[s] = st["sum"], st["sumsq"], st["count"]


def normalise(x: Tensor, mean: Tensor, inv_std: Tensor, clip: float) -> Tensor:
    return ((x - mean) * inv_std).clamp_(-clip, clip)


def normalise_(x: Tensor, mean: Tensor, inv_std: Tensor, clip: float) -> Tensor:
    """:func:`normalise` in place (the same operations, so the same bits; no temporaries)."""
    return x.sub_(mean).mul_(inv_std).clamp_(-clip, clip)
