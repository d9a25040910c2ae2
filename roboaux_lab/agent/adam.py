"""Adam over flat stacked buffers (:class:`roboaux_lab.stacked.FlatParams`), one fused kernel each.

torch.optim.Adam spends ~300 us of Python per step at these sizes; the fused kernel it wraps
takes ~50. Adam is elementwise, so the leading member axis needs nothing special, and the
16-float padding of each member's segment keeps a member's bits independent of its pack.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

import torch
from torch import Tensor

BETAS = (0.9, 0.999)

# (lr, eps) -> the tensor lists of one fused launch: params, grads, m, v, steps
Launches = dict[tuple[float, float], tuple[list[Tensor], ...]]
_DEFERRED: ContextVar[tuple[Launches, set[int]] | None] = ContextVar("roboaux_adam_deferred", default=None)


@contextmanager
def one_launch() -> Iterator[None]:
    """Steps taken within the context run at its end, one fused kernel per (lr, eps) for all.

    The aux groups of a mixed pack each have an optimiser over their own rows: Adam is elementwise
    and the groups' tensors are disjoint, so one launch over their lists gives the bits of one
    launch each (each tensor keeps its own step count). Nothing in the context may read a
    parameter a deferred step updates; an optimiser steps at most once per context.
    """
    launches: Launches = {}
    token = _DEFERRED.set((launches, set()))
    try:
        yield
    finally:
        _DEFERRED.reset(token)
    for (lr, eps), lists in launches.items():
        _launch(lr, eps, *lists)


def _launch(lr: float, eps: float, *lists: list[Tensor]) -> None:
    params, grads, m, v, steps = lists
    with torch.no_grad():
        torch._fused_adam_(
            params,
            grads,
            m,
            v,
            [],
            steps,
            lr=lr,
            beta1=BETAS[0],
            beta2=BETAS[1],
            weight_decay=0.0,
            eps=eps,
            amsgrad=False,
            maximize=False,
        )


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
        deferred = _DEFERRED.get()
        if deferred is not None:
            if id(self) in deferred[1]:
                raise RuntimeError(
                    "StackedAdam.step twice within one_launch(): the second would read stale t"
                )
            deferred[1].add(id(self))
        self.t += 1
        eps = self.eps
        if self.tf_epsilon:
            # MpiAdam adds eps to sqrt(v); PyTorch adds it to sqrt(v_hat) = sqrt(v)/sqrt(1-b2^t)
            eps = eps / math.sqrt(1 - BETAS[1] ** float(self.t))
        for lr, idx in self._by_lr.items():  # one kernel launch per learning rate
            lists = (
                [self.buffers[i] for i in idx],
                [grads[i] for i in idx],
                [self.m[i] for i in idx],
                [self.v[i] for i in idx],
                [self.t] * len(idx),
            )
            if deferred is None:
                _launch(lr, eps, *lists)
                continue
            pending = deferred[0].setdefault((lr, eps), ([], [], [], [], []))
            for acc, xs in zip(pending, lists, strict=True):
                acc.extend(xs)

    def member_state(self, s: int) -> dict[str, Any]:
        return {"m": [x[s].clone() for x in self.m], "v": [x[s].clone() for x in self.v], "t": float(self.t)}

    def load_member_states(self, states: list[dict[str, Any]]) -> None:
        with torch.no_grad():
            for i in range(len(self.m)):
                self.m[i].copy_(torch.stack([st["m"][i] for st in states]))
                self.v[i].copy_(torch.stack([st["v"][i] for st in states]))
            self.t.fill_(states[0]["t"])
