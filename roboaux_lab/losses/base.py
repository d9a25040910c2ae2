"""What every auxiliary loss sees, and the registry that names them.

A loss is a small registered object with declared inputs. It returns the *unweighted,
un-normalised* loss per member, shape (S,); weighting, normalisation and combination happen in
one place (:func:`roboaux_lab.losses.combine.combine_aux`).
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple, Protocol

import torch
from torch import Tensor

from roboaux_lab.names import AUX_LOSS_NAMES
from roboaux_lab.registry import Registry
from roboaux_lab.stacked import Params


class AuxBatch(NamedTuple):
    """One owner's view of a sampled batch (all (S, B, ...) with S the member axis).

    z0 = g(s_j), z1 = g(s_{j+1}), zk = g(s_k), zk1 = g(s_{k+1}) of the owner's representation g
    (None when no loss needs them); a, ak are the stored actions in [-1, 1]; r, rk the rewards;
    mask marks valid pairs (j, k); obs1 is the normalised, clipped s_{j+1} (predict's target);
    head is this loss's own head parameters for this owner (predict), else None.
    """

    z0: Tensor
    z1: Tensor | None
    zk: Tensor | None
    zk1: Tensor | None
    a: Tensor
    ak: Tensor
    r: Tensor
    rk: Tensor
    mask: Tensor | None
    obs1: Tensor
    head: Params | None


class HeadShape(NamedTuple):
    z_dim: int
    act_dim: int
    obs_dim: int
    width: int
    layer_norm: bool


class AuxLoss(Protocol):
    needs: ClassVar[frozenset[str]]
    """Which of z1, zk, zk1 the loss reads (z0 always exists)."""
    trains_representation: ClassVar[bool]
    """False for predict: in the released code its gradient never reached g (docs/fidelity.md)."""

    def __call__(self, x: AuxBatch, lam: float) -> Tensor: ...

    def init_head(self, shape: HeadShape, gens: list[torch.Generator]) -> Params | None: ...

    # Optional: ``grad(t: PairTerms) -> (loss (S,), coefficients)``, the analytic gradient as
    # per-sample coefficients on the batch's shared differences (see functional.PairTerms).
    # With it the aux step runs without autograd (``ddpg.backprop = manual``). A loss with a
    # head gives instead ``head_grad(out, x) -> (loss (S,), d loss / d out)`` on its head's
    # output (predict; agent/gradients/heads.py); a loss with neither makes the step use autograd.


class NoHead:
    """Mixin for losses without parameters of their own."""

    trains_representation: ClassVar[bool] = True

    def init_head(self, shape: HeadShape, gens: list[torch.Generator]) -> Params | None:
        return None


AUX_LOSSES: Registry[type[AuxLoss]] = Registry(AUX_LOSS_NAMES)
