"""Loss normalisers: how the actor, critic and auxiliary terms are scaled (thesis section 6).

A normaliser sees each loss per member, shape (S,), and each gradient list before an optimiser
step. ``combine`` says how one owner's aux terms add up: "ratio" is eq. 15 (aux_ratio x the mean
over tasks, the code's Σ/(2 n) over two owners), "sum" is a plain sum (the nonorm and init_norm
branches).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Literal, Protocol

import torch
from torch import Tensor

from roboaux_lab.config import NormConfig
from roboaux_lab.names import NORMALISER_NAMES
from roboaux_lab.registry import Registry


class Normaliser(Protocol):
    combine: ClassVar[Literal["ratio", "sum"]]
    needs_calibration: ClassVar[bool]
    slope_ignores_key: ClassVar[bool]
    """aux_slope acts elementwise and ignores the key: one call may take many terms stacked."""

    def main(self, loss: Tensor) -> Tensor:
        """The actor or critic loss as it is differentiated."""

    def aux(self, loss: Tensor, key: str) -> Tensor:
        """One aux term ``key`` ("<owner>/<loss>") as it enters the combination."""

    def grads(self, grads: list[Tensor]) -> list[Tensor]:
        """The gradient of one optimiser step (each tensor (S, ...)), as it is applied."""

    def main_slope(self, loss: Tensor) -> Tensor | float:
        """d main(L) / dL per member (the hand-written backward passes scale by it)."""

    def aux_slope(self, loss: Tensor, key: str) -> Tensor | float:
        """d aux(L, key) / dL per member."""

    def calibrate(self, values: dict[str, Tensor]) -> None:
        """Measure constants once before training (``needs_calibration``)."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class Stateless:
    needs_calibration: ClassVar[bool] = False
    slope_ignores_key: ClassVar[bool] = False

    def __init__(self, norm: NormConfig, *, legacy_initial_norm_shared: bool = False) -> None:
        # One signature for every normaliser (see NormaliserFactory); only initial reads the switch.
        self.norm = norm

    def main(self, loss: Tensor) -> Tensor:
        return loss

    def aux(self, loss: Tensor, key: str) -> Tensor:
        return loss

    def grads(self, grads: list[Tensor]) -> list[Tensor]:
        return grads

    # Derived from main and aux by autograd, so an override of either stays right; normalisers
    # with a closed form override these too (tested against this).
    def main_slope(self, loss: Tensor) -> Tensor | float:
        return slope_of(self.main, loss)

    def aux_slope(self, loss: Tensor, key: str) -> Tensor | float:
        return slope_of(lambda v: self.aux(v, key), loss)

    def calibrate(self, values: dict[str, Tensor]) -> None:
        return None

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        return None


def slope_of(fn: Callable[[Tensor], Tensor], loss: Tensor) -> Tensor | float:
    """d fn(L) / dL per member for a map (S,) -> (S,) acting per member; 1.0 for the identity."""
    with torch.enable_grad():
        leaf = loss.detach().requires_grad_(True)
        out = fn(leaf)
        if out is leaf:
            return 1.0
        (d,) = torch.autograd.grad(out.sum(), leaf)
    return d


class NormaliserFactory(Protocol):
    """A registered normaliser class: its config section, and the one fidelity switch it may read."""

    def __call__(self, norm: NormConfig, *, legacy_initial_norm_shared: bool = False) -> Normaliser: ...


NORMALISERS: Registry[NormaliserFactory] = Registry(NORMALISER_NAMES)
