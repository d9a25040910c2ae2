"""Layers whose weights carry a leading member axis, so S independent networks run as one.

At width 64 a DDPG update costs per-operation overhead, not arithmetic: one batched matmul for S
members costs about as much as one plain matmul. Member s only ever touches slice [s] of every
tensor, so members never interact (NaN included). Parameters are plain dicts of leaf tensors.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

import torch
import torch.nn.functional as F
from torch import Tensor

Params = dict[str, Tensor]
LN_EPS = 1e-12  # tf.contrib.layers.layer_norm's variance epsilon


@functools.cache
def _const(value: float, dtype: torch.dtype) -> Tensor:
    return torch.tensor(value, dtype=dtype)


def const(value: float, like: Tensor) -> Tensor:
    """``value`` as a cached 0-d tensor of ``like``'s dtype. An op with a Python float converts it
    to a tensor every call (~3 us here, as much as the op): at width 64 that is a third of an
    elementwise op's cost. Never write into the result."""
    return _const(value, like.dtype)


def glorot(fan_in: int, fan_out: int, gens: list[torch.Generator]) -> Tensor:
    """Glorot-uniform kernels (S, in, out), one draw per member from its own generator."""
    lim = math.sqrt(6.0 / (fan_in + fan_out))
    return torch.stack([(torch.rand(fan_in, fan_out, generator=g) * 2 - 1) * lim for g in gens])


def uniform(fan_in: int, fan_out: int, lim: float, gens: list[torch.Generator]) -> Tensor:
    return torch.stack([(torch.rand(fan_in, fan_out, generator=g) * 2 - 1) * lim for g in gens])


def dense_block(
    p: Params, name: str, fan_in: int, width: int, gens: list[torch.Generator], layer_norm: bool
) -> None:
    """Adds the parameters of Dense(width) -> LayerNorm -> ReLU under ``name``.

    Vectors are stored (S, 1, width), ready to broadcast over the batch: no unsqueeze (and no
    autograd node for one) at every use.
    """
    s = len(gens)
    p[f"{name}.w"] = glorot(fan_in, width, gens)
    p[f"{name}.b"] = torch.zeros(s, 1, width)
    if layer_norm:
        p[f"{name}.ln_g"] = torch.ones(s, 1, width)
        p[f"{name}.ln_b"] = torch.zeros(s, 1, width)


def linear(x: Tensor, w: Tensor, b: Tensor) -> Tensor:
    """x (S, B, in) @ w (S, in, out) + b (S, 1, out)."""
    if w.shape[-1] == 1:
        # A matrix-vector product takes a gemv path for S = 1 and gemm for S > 1, which round
        # differently; a product and a sum give each member the same bits in any pack.
        return (x * w.transpose(1, 2)).sum(-1, keepdim=True) + b
    return torch.baddbmm(b, x, w)


LnRelu = Callable[[Tensor, Tensor, Tensor], Tensor]
"""(h, gamma, beta) -> relu(LN(h) * gamma + beta): a fused implementation of a block's tail."""
_FUSED: ContextVar[LnRelu | None] = ContextVar("roboaux_fused_ln_relu", default=None)


@contextmanager
def fused_blocks(op: LnRelu | None) -> Iterator[None]:
    """Within the context, :func:`block` runs LN + affine + ReLU as ``op`` (None: the torch ops).

    The agent's autograd path passes the fused C op here (:mod:`roboaux_lab.agent.fused`); this
    module stays free of the agent, and every other caller keeps the torch ops' bits.
    """
    token = _FUSED.set(op)
    try:
        yield
    finally:
        _FUSED.reset(token)


def block(p: Params, name: str, x: Tensor) -> Tensor:
    """ReLU(LN(x W + b)); LN normalises the feature axis, then scales per member."""
    h = linear(x, p[f"{name}.w"], p[f"{name}.b"])
    g = p.get(f"{name}.ln_g")
    if g is not None:
        fused = _FUSED.get()
        if fused is not None:
            return fused(h, g, p[f"{name}.ln_b"])
        h = torch.addcmul(p[f"{name}.ln_b"], F.layer_norm(h, h.shape[-1:], eps=LN_EPS), g)
    return torch.relu(h)


def is_perturbable(name: str) -> bool:
    """Parameter noise perturbs dense kernels and biases, never LayerNorm's gamma and beta."""
    return ".ln_" not in name


ALIGN = 16  # floats per AVX-512 register


def flat_width(params: Params) -> int:
    """Floats per member of ``params`` laid out flat, padded to a multiple of ALIGN."""
    total = sum(v[0].numel() for v in params.values())
    return -(-total // ALIGN) * ALIGN


def flat_views(buf: Tensor, shapes: dict[str, tuple[int, ...]]) -> Params:
    """Views {name: (N, *shape)} into the rows of a flat (N, width) buffer, in layout order."""
    out: Params = {}
    off = 0
    for k, shape in shapes.items():
        n = math.prod(shape)
        out[k] = buf[:, off : off + n].view(buf.shape[0], *shape)
        off += n
    return out


class FlatParams:
    """Stacked parameters living in one (S, P) buffer, P padded to a multiple of 16.

    Elementwise kernels (Adam, the target update) take a SIMD path for most elements and a
    scalar path for the tail, which can round differently; with every member's segment a whole
    number of registers, member s's bits do not depend on how many members share the buffer.
    ``params`` are leaf views into the buffer, so in-place updates of ``flat`` are theirs.
    ``buf`` (S, P) places the buffer in a larger bank (several networks' layers side by side).
    """

    def __init__(self, params: Params, requires_grad: bool = True, buf: Tensor | None = None) -> None:
        first = next(iter(params.values()))
        self.members = first.shape[0]
        self.shapes = {k: tuple(v.shape[1:]) for k, v in params.items()}
        self.sizes = {k: v[0].numel() for k, v in params.items()}
        total = sum(self.sizes.values())
        self.width = flat_width(params)
        if buf is not None and tuple(buf.shape) != (self.members, self.width):
            raise ValueError(f"bank slice {tuple(buf.shape)} != {(self.members, self.width)}")
        self.flat = torch.zeros(self.members, self.width) if buf is None else buf
        self._pad = torch.zeros(self.members, self.width - total) if self.width > total else None
        self.params: Params = flat_views(self.flat, self.shapes)
        with torch.no_grad():
            for k, v in params.items():
                self.params[k].copy_(v)
        if requires_grad:
            for v in self.params.values():
                v.requires_grad_(True)

    def flatten(self, grads: list[Tensor]) -> Tensor:
        """Gradients of ``params`` (in order) laid out like ``flat``, zeros in the padding."""
        parts = [g.reshape(g.shape[0], -1) for g in grads]
        if self._pad is not None:
            parts.append(
                self._pad
                if parts[0].shape[0] == self.members
                else self._pad[:1].expand(parts[0].shape[0], -1)
            )
        return torch.cat(parts, 1)
