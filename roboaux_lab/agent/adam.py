"""Adam over flat stacked buffers (:class:`roboaux_lab.stacked.FlatParams`), one fused kernel each.

torch.optim.Adam spends ~300 us of Python per step at these sizes; the fused kernel it wraps
takes ~50. Adam is elementwise, so the leading member axis needs nothing special, and the
16-float padding of each member's segment keeps a member's bits independent of its pack.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

BETAS = (0.9, 0.999)


class StackedAdam:
    def __init__(self, groups: list[tuple[Tensor, float]], eps: float, tf_epsilon: bool) -> None:
        """``groups``: (flat buffer (S, P), learning rate) pairs, updated in place."""
        self.buffers = [b for b, _ in groups]
        self.lrs = [lr for _, lr in groups]
        self.m = [torch.zeros_like(b) for b in self.buffers]
        self.v = [torch.zeros_like(b) for b in self.buffers]
        self.t = torch.zeros(())
        self.eps, self.tf_epsilon = eps, tf_epsilon
        self._by_lr: dict[float, list[int]] = {}
        for i, lr in enumerate(self.lrs):
            self._by_lr.setdefault(lr, []).append(i)

    def step(self, grads: list[Tensor]) -> None:
        self.t += 1
        eps = self.eps
        if self.tf_epsilon:
            # MpiAdam adds eps to sqrt(v); PyTorch adds it to sqrt(v_hat) = sqrt(v)/sqrt(1-b2^t)
            eps = eps / math.sqrt(1 - BETAS[1] ** float(self.t))
        with torch.no_grad():
            for lr, idx in self._by_lr.items():  # one kernel launch per learning rate
                torch._fused_adam_(
                    [self.buffers[i] for i in idx],
                    [grads[i] for i in idx],
                    [self.m[i] for i in idx],
                    [self.v[i] for i in idx],
                    [],
                    [self.t] * len(idx),
                    lr=lr,
                    beta1=BETAS[0],
                    beta2=BETAS[1],
                    weight_decay=0.0,
                    eps=eps,
                    amsgrad=False,
                    maximize=False,
                )

    def member_state(self, s: int) -> dict[str, Any]:
        return {"m": [x[s].clone() for x in self.m], "v": [x[s].clone() for x in self.v], "t": float(self.t)}

    def load_member_states(self, states: list[dict[str, Any]]) -> None:
        with torch.no_grad():
            for i in range(len(self.m)):
                self.m[i].copy_(torch.stack([st["m"][i] for st in states]))
                self.v[i].copy_(torch.stack([st["v"][i] for st in states]))
            self.t.fill_(states[0]["t"])
