"""The fused LayerNorm + affine + ReLU kernels (:mod:`roboaux_lab.agent.kernels`) as a torch op.

``roboaux::ln_relu(h, gamma, beta, eps) -> (out, mean, rstd)`` is a ``torch.library.custom_op``
whose autograd formula is the C backward kernel (``roboaux::ln_relu_backward``), so autograd
runs a LayerNorm block as one node each way instead of layer_norm, addcmul and relu (three
nodes, three passes over the (N, B, D) tensor). Both ops have fake implementations, so
``torch.library.opcheck`` and tracing see their shapes without running C.

:func:`ln_relu` is what :func:`roboaux_lab.stacked.block` calls inside
``stacked.fused_blocks(ln_relu)`` (the autograd path does that when the kernels are loaded).
Where the kernels cannot take a tensor (not float32 on the CPU, gamma not one row per member)
it computes the torch ops instead, so it is safe to call on anything ``block`` sees.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from roboaux_lab.agent import kernels
from roboaux_lab.stacked import LN_EPS


def _lib() -> Any:
    lib = kernels.library()
    if lib is None:
        raise RuntimeError("roboaux::ln_relu needs the C kernels (ROBOAUX_KERNELS=c and a C compiler)")
    return lib


@torch.library.custom_op("roboaux::ln_relu", mutates_args=())
def ln_relu_op(h: Tensor, gamma: Tensor, beta: Tensor, eps: float) -> tuple[Tensor, Tensor, Tensor]:
    """relu(LN(h) * gamma + beta) of h (N, B, D), gamma and beta (N, 1, D); LN's mean, rstd (N, B)."""
    return kernels.ln_relu_fwd(_lib(), h.contiguous(), gamma, beta, eps)


@ln_relu_op.register_fake
def _(h: Tensor, gamma: Tensor, beta: Tensor, eps: float) -> tuple[Tensor, Tensor, Tensor]:
    n, b, _ = h.shape
    return torch.empty_like(h), h.new_empty(n, b), h.new_empty(n, b)


@torch.library.custom_op("roboaux::ln_relu_backward", mutates_args=())
def ln_relu_backward_op(
    gy: Tensor, out: Tensor, h: Tensor, mean: Tensor, rstd: Tensor, gamma: Tensor, params: bool
) -> tuple[Tensor, Tensor, Tensor]:
    """dL/dh, and (``params``) dL/dgamma and dL/dbeta (N, 1, D); empty tensors otherwise."""
    dh, pg = kernels.ln_relu_bwd(_lib(), gy.contiguous(), out, h, mean, rstd, gamma, None, params)
    if pg is None:
        return dh, h.new_empty(0), h.new_empty(0)
    return dh, pg[0], pg[1]  # pg[2], the linear bias's gradient, is autograd's to compute


@ln_relu_backward_op.register_fake
def _(
    gy: Tensor, out: Tensor, h: Tensor, mean: Tensor, rstd: Tensor, gamma: Tensor, params: bool
) -> tuple[Tensor, Tensor, Tensor]:
    n, _, d = h.shape
    if not params:
        return torch.empty_like(h), h.new_empty(0), h.new_empty(0)
    return torch.empty_like(h), h.new_empty(n, 1, d), h.new_empty(n, 1, d)


def _setup_context(ctx: Any, inputs: tuple[Any, ...], output: tuple[Tensor, Tensor, Tensor]) -> None:
    h, gamma, _, _ = inputs
    out, mean, rstd = output
    ctx.save_for_backward(out, h, mean, rstd, gamma)
    ctx.mark_non_differentiable(mean, rstd)


def _backward(ctx: Any, gy: Tensor, _gmean: Any, _grstd: Any) -> tuple[Tensor | None, ...]:
    out, h, mean, rstd, gamma = ctx.saved_tensors
    params = bool(ctx.needs_input_grad[1] or ctx.needs_input_grad[2])
    dh, dgamma, dbeta = ln_relu_backward_op(gy, out, h, mean, rstd, gamma, params)
    if not params:
        return dh, None, None, None
    return dh, dgamma, dbeta, None


ln_relu_op.register_autograd(_backward, setup_context=_setup_context)


def fits(h: Tensor, gamma: Tensor) -> bool:
    """Whether the C kernels can read h and gamma: float32 CPU rows, one gamma row per member."""
    return (
        h.dim() == 3
        and h.dtype == torch.float32
        and h.device.type == "cpu"
        and gamma.dtype == torch.float32
        and tuple(gamma.shape) == (h.shape[0], 1, h.shape[2])
        and gamma.stride(-1) == 1
    )


def ln_relu(h: Tensor, gamma: Tensor, beta: Tensor) -> Tensor:
    """relu(LN(h) * gamma + beta) through the fused op, or the torch ops where it cannot run."""
    if fits(h, gamma) and fits(h, beta):
        return ln_relu_op(h, gamma, beta, LN_EPS)[0]
    return torch.relu(torch.addcmul(beta, F.layer_norm(h, h.shape[-1:], eps=LN_EPS), gamma))
